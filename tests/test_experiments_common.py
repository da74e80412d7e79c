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


def test_split_sim_overrides_routes_sim_keys_to_simconfig():
    """``sim.KEY=VALUE`` goes to SimConfig's keywords, the rest stays a setup override; an
    unknown SimConfig field or a value SimConfig refuses is an error naming it."""
    from experiments.common import split_sim_overrides

    setup, sim = split_sim_overrides(["wbc.solver.max_iter=40", "sim.shared_forward=true",
                                      "sim.log_every=5"])
    assert setup == ["wbc.solver.max_iter=40"]
    assert sim == {"shared_forward": True, "log_every": 5}
    with pytest.raises(ValueError, match="no field 'nope'"):
        split_sim_overrides(["sim.nope=1"])
    with pytest.raises(ValueError, match="sim.shared_forward takes a value like False"):
        split_sim_overrides(["sim.shared_forward=3"])
    with pytest.raises(ValueError, match="log_every"):
        split_sim_overrides(["sim.log_every=0"])
