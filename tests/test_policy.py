"""Policy folders: every committed policy against a hand-written forward pass, save/load round
trip, export from a run checkpoint, clear errors."""

import json

import flax.serialization
import numpy as np
import pytest

from kangaroo_mjx import policy as P
from kangaroo_mjx.envs.push_recovery import OBS_NAMES

# every policy folder committed under assets/policies
COMMITTED = sorted(d for d in P.POLICY_DIR.iterdir() if (d / P.POLICY_FILE).is_file())
# a committed PPO policy whose folder has no controller section (trained with the defaults)
PLAIN = P.POLICY_DIR / "ppo-push-recovery"


@pytest.fixture(scope="module")
def committed():
    return P.Policy.load(P.DEFAULT_POLICY)


def _reference_action(path, obs):
    """tanh of the Gaussian mean of a 2 x 256 SiLU MLP on (obs - mean) / std, in numpy, read
    straight from the file's leaves (the normaliser's leaves first, then the actor's kernels and
    biases in layer order)."""
    blob = flax.serialization.msgpack_restore((path / P.POLICY_FILE).read_bytes())
    arrs = [np.asarray(blob["leaves"][k], np.float64) for k in sorted(blob["leaves"])]
    vec = [a for a in arrs if a.shape == (len(OBS_NAMES),)]
    mean, std = vec[0], vec[1]  # RunningStatisticsState(mean, std, ...): the first two [25]
    mats = [a for a in arrs if a.ndim == 2]
    biases = [a for a in arrs if a.ndim == 1 and a.shape[0] in (256, 6)]
    x = (obs - mean) / std
    for i, (W, b) in enumerate(zip(mats, biases, strict=True)):
        x = x @ W + b
        if i < len(mats) - 1:
            x = x / (1.0 + np.exp(-x))  # SiLU
    return np.tanh(x[..., :3])


def test_default_policy_is_committed():
    assert P.DEFAULT_POLICY in COMMITTED and PLAIN in COMMITTED


@pytest.mark.parametrize("folder", COMMITTED, ids=lambda d: d.name)
def test_committed_policy_matches_a_numpy_forward_pass(folder):
    """Every committed folder: the actor against the numpy forward pass, the paper's 2 x 256
    actor, and metrics that say how it was made (PPO policy steps, or an imitation's states)."""
    pol = P.Policy.load(folder)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(16, len(OBS_NAMES))) * 0.3
    obs[:, 0] = rng.choice([-1.0, 1.0], 16)
    got = np.asarray(pol.act(obs.astype(np.float32)))
    ref = _reference_action(pol.path, obs)
    assert got.shape == (16, 3) and np.all(np.abs(got) <= 1.0)
    np.testing.assert_allclose(got, ref, atol=2e-5)
    assert pol.config["ppo"]["policy_hidden_layer_sizes"] == [256, 256]
    assert pol.metrics["device"]
    if pol.metrics.get("kind") == "imitation":
        assert pol.metrics["states"] > 0 and pol.metrics["env_steps"] == 0
    else:
        assert pol.metrics["env_steps"] > 0


def test_save_load_round_trip(committed, tmp_path):
    P.save_policy(tmp_path / "p", committed._normalizer, committed._params, committed.config,
                  dict(committed.metrics, note="copy"))
    again = P.Policy.load(tmp_path / "p")
    obs = np.linspace(-1, 1, 3 * len(OBS_NAMES)).reshape(3, -1).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(again.act(obs)), np.asarray(committed.act(obs)))
    assert json.loads((tmp_path / "p" / "metrics.json").read_text())["note"] == "copy"
    assert not list((tmp_path / "p").glob("*.tmp"))


def test_export_of_the_committed_run_checkpoint(tmp_path):
    """runs/ppo-cpu-0 (a full training checkpoint) exports to a policy folder that loads."""
    from kangaroo_mjx.training.export import export

    out = export(P.POLICY_DIR.parent.parent / "runs" / "ppo-cpu-0", tmp_path / "cpu")
    pol = P.Policy.load(out)
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["iteration"] >= 1 and meta["env_steps"] > 0 and meta["run"] == "ppo-cpu-0"
    assert "episode_return" in meta["last_iteration"]
    a = np.asarray(pol.act(np.zeros(len(OBS_NAMES), np.float32)))
    assert a.shape == (3,) and np.all(np.isfinite(a))


def test_export_command_writes_a_folder_named_after_the_run(tmp_path, monkeypatch):
    """Without --out the export goes to assets/policies/<run name>, never over the default."""
    from kangaroo_mjx.training import export

    monkeypatch.setattr(P, "POLICY_DIR", tmp_path)
    assert export.main([str(P.DEFAULT_POLICY.parent.parent.parent / "runs" / "ppo-cpu-0")]) == 0
    assert (tmp_path / "ppo-cpu-0" / P.POLICY_FILE).is_file()
    assert [d.name for d in tmp_path.iterdir()] == ["ppo-cpu-0"]


def test_load_errors_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="policy.msgpack"):
        P.Policy.load(tmp_path)
    (tmp_path / P.POLICY_FILE).write_bytes(flax.serialization.msgpack_serialize(
        {"leaves": {}, "header": json.dumps({"format": "other"})}))
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ValueError, match="not a kangaroo_mjx-policy-1 file"):
        P.Policy.load(tmp_path)


def test_driver_refuses_a_simulation_in_another_mode(committed):
    from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim

    other = next(m for m in ("parametrised", "parametrised_qp") if m != committed.sim_mode)
    with pytest.raises(ValueError, match=f"acts through a '{committed.sim_mode}'"):
        P.PolicyDriver(WalkingSim(cfg=SimConfig(mode=other)), committed)
    P.PolicyDriver(committed.make_sim(), committed)


def test_controller_settings_travel_with_the_policy(committed, tmp_path):
    """A policy folder's ``controller`` section sets the controller it acts through (a folder
    without it, like ``ppo-push-recovery``, the defaults); ``make_sim`` builds that simulation
    and the driver refuses one with other controller settings."""
    import shutil

    from kangaroo_mjx.controller import ControllerConfig
    from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim

    plain = P.Policy.load(PLAIN)
    assert "controller" not in plain.config
    assert plain.controller_cfg == ControllerConfig()
    # the default policy's section, e.g. leg_clearance_m = 0.02 and swing_cross_lag = 0
    section = committed.config["controller"]
    assert section and all(getattr(committed.controller_cfg, k) == v for k, v in section.items())
    assert committed.controller_cfg != ControllerConfig()
    folder = tmp_path / "lagged"
    shutil.copytree(PLAIN, folder)
    cfg = json.loads((folder / "config.json").read_text())
    cfg["controller"] = {"swing_cross_lag": 0.4}
    (folder / "config.json").write_text(json.dumps(cfg))
    pol = P.Policy.load(folder)
    assert pol.controller_cfg.swing_cross_lag == 0.4
    assert pol.fingerprint != plain.fingerprint
    sim = pol.make_sim(max_pushes=2)
    assert sim.ctl.cfg == pol.controller_cfg and sim.cfg.mode == pol.sim_mode
    assert sim.cfg.max_pushes == 2
    P.PolicyDriver(sim, pol)
    with pytest.raises(ValueError, match="acts through a controller with"):
        P.PolicyDriver(WalkingSim(sim.m, cfg=SimConfig(mode=pol.sim_mode)), pol)
