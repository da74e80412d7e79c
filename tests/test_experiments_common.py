"""experiments.common: the commit a result header names (START_COMMIT; ``results_io.tree_commit``
itself in tests/test_results_io.py); the benchmark scripts' argument checks."""

import pytest

from experiments import bench_env, common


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


def test_bench_env_refuses_ticks_off_the_log_interval(capsys):
    with pytest.raises(SystemExit) as e:
        bench_env.main(["--sizes", "1", "--ticks", "15", "--out", "/dev/null"])
    assert e.value.code == 2
    assert "--ticks must be a multiple of 10" in capsys.readouterr().err
