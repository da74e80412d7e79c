"""results_io: atomic JSON writes keep the old file on failure and leave no temporary file;
tree_commit names HEAD and a dirty tree."""

import json
import subprocess

import numpy as np
import pytest

from kangaroo_mjx import results_io
from kangaroo_mjx.results_io import json_text, write_json_atomic


def test_writes_creates_folders_and_leaves_no_tmp(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    write_json_atomic(target, {"x": 1.5, "ok": True})
    assert json.loads(target.read_text()) == {"x": 1.5, "ok": True}
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]


def test_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.json"
    write_json_atomic(target, {"run": 1})
    with pytest.raises(TypeError):
        write_json_atomic(target, {"run": 2, "bad": object()})
    assert json.loads(target.read_text()) == {"run": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_non_finite_floats_are_written_as_null(tmp_path):
    obj = {"a": float("nan"), "b": [1.0, float("inf"), np.float32(-np.inf)],
           "c": (np.float64(2.5), np.int64(3), np.bool_(True)), "d": {"e": -float("inf")}}
    want = {"a": None, "b": [1.0, None, None], "c": [2.5, 3, True], "d": {"e": None}}
    text = json_text(obj)
    assert "NaN" not in text and "Infinity" not in text
    # the standard library's strict parser refuses NaN/Infinity tokens when told to
    assert json.loads(text, parse_constant=_refuse) == want
    target = tmp_path / "out.json"
    write_json_atomic(target, obj)
    assert json.loads(target.read_text(), parse_constant=_refuse) == want


def _refuse(token):
    raise ValueError(f"non-standard JSON token {token}")


def _git(repo, *args):
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True,
                   env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
                        "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t",
                        "PATH": "/usr/bin:/bin:/usr/local/bin", "HOME": str(repo)})


def test_tree_commit_names_head_and_a_dirty_tree(tmp_path, monkeypatch):
    monkeypatch.delenv("KANGAROO_COMMIT", raising=False)
    assert results_io.tree_commit(tmp_path) is None  # not a repository
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.txt").write_text("1\n")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-q", "-m", "one")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tmp_path,
                          capture_output=True, text=True, check=True).stdout.strip()
    assert results_io.tree_commit(tmp_path) == head
    (tmp_path / "b.txt").write_text("untracked\n")  # untracked files do not count
    assert results_io.tree_commit(tmp_path) == head
    (tmp_path / "a.txt").write_text("2\n")
    assert results_io.tree_commit(tmp_path) == head + "-dirty"
    monkeypatch.setenv("KANGAROO_COMMIT", "abc1234")
    assert results_io.tree_commit(tmp_path) == "abc1234"
