"""experiments.common: the commit a result header names (tree_commit, START_COMMIT)."""

import subprocess

from experiments import common


def _git(repo, *args):
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True,
                   env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
                        "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t",
                        "PATH": "/usr/bin:/bin:/usr/local/bin", "HOME": str(repo)})


def test_tree_commit_names_head_and_a_dirty_tree(tmp_path, monkeypatch):
    monkeypatch.delenv("KANGAROO_COMMIT", raising=False)
    assert common.tree_commit(tmp_path) is None  # not a repository
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.txt").write_text("1\n")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-q", "-m", "one")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tmp_path,
                          capture_output=True, text=True, check=True).stdout.strip()
    assert common.tree_commit(tmp_path) == head
    (tmp_path / "b.txt").write_text("untracked\n")  # untracked files do not count
    assert common.tree_commit(tmp_path) == head
    (tmp_path / "a.txt").write_text("2\n")
    assert common.tree_commit(tmp_path) == head + "-dirty"
    monkeypatch.setenv("KANGAROO_COMMIT", "abc1234")
    assert common.tree_commit(tmp_path) == "abc1234"


def test_run_info_names_the_commit_read_at_start(monkeypatch):
    """run_info reports START_COMMIT, read when the module was imported, not git's state when
    the header is written."""
    monkeypatch.setattr(common, "START_COMMIT", "0000000-start")
    monkeypatch.setenv("KANGAROO_COMMIT", "1111111-later")
    info = common.run_info(extra_key=1)
    assert info["commit"] == "0000000-start"
    assert info["extra_key"] == 1
    for k in ("date", "device", "platform", "jax", "python", "host_cpu"):
        assert k in info
