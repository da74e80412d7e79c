"""Policy folders: every committed policy against a hand-written forward pass, save/load round
trip, export from a run checkpoint, the settings a policy acts through, clear errors."""

import json
import shutil

import flax.serialization
import jax
import numpy as np
import pytest
from brax.training.agents.ppo import losses as ppo_losses

from kangaroo_mjx import config as config_lib
from kangaroo_mjx import policy as P
from kangaroo_mjx.envs.observation_names import obs_names
from kangaroo_mjx.envs.push_recovery import OBS_NAMES
from kangaroo_mjx.training import checkpoint, export, train

# every policy folder committed under assets/policies
COMMITTED = sorted(d for d in P.POLICY_DIR.iterdir() if (d / P.POLICY_FILE).is_file())


@pytest.fixture(scope="module")
def committed():
    return P.Policy.load(P.DEFAULT_POLICY)


def _reference_action(path, obs):
    """tanh of the Gaussian mean of a 2 x 256 SiLU MLP on (obs - mean) / std (clipped to
    +-``obs_clip_std`` where the folder's PPO settings give one), in numpy, read straight from
    the file's leaves (the normaliser's leaves first, then the actor's kernels and biases in
    layer order)."""
    blob = flax.serialization.msgpack_restore((path / P.POLICY_FILE).read_bytes())
    arrs = [np.asarray(blob["leaves"][k], np.float64) for k in sorted(blob["leaves"])]
    n_obs = len(json.loads(blob["header"])["obs_names"])  # 25, or 26 for a residual policy
    vec = [a for a in arrs if a.shape == (n_obs,)]
    mean, std = vec[0], vec[1]  # RunningStatisticsState(mean, std, ...): the first two
    mats = [a for a in arrs if a.ndim == 2]
    biases = [a for a in arrs if a.ndim == 1 and a.shape[0] in (256, 6)]
    x = (obs - mean) / std
    clip = json.loads((path / "config.json").read_text())["ppo"].get("obs_clip_std", 0.0)
    if clip:
        x = np.clip(x, -clip, clip)
    for i, (W, b) in enumerate(zip(mats, biases, strict=True)):
        x = x @ W + b
        if i < len(mats) - 1:
            x = x / (1.0 + np.exp(-x))  # SiLU
    return np.tanh(x[..., :3])


def test_default_policy_is_committed_on_the_code_defaults(committed):
    """The default policy acts through the code's default setup (planner, WBC, controller,
    environment): the one ``make train`` trains and the baseline runs on."""
    assert P.DEFAULT_POLICY in COMMITTED
    assert committed.setup == config_lib.resolve("default")
    assert train.setup_of(train.resolve_config("cpu", [])) == committed.setup


@pytest.mark.parametrize("folder", COMMITTED, ids=lambda d: d.name)
def test_committed_policy_matches_a_numpy_forward_pass(folder):
    """Every committed folder: the actor against the numpy forward pass, the paper's 2 x 256
    actor, and metrics that say how it was made (PPO policy steps, or an imitation's states)."""
    pol = P.Policy.load(folder)
    rng = np.random.default_rng(0)
    n_obs = len(obs_names(pol.config.get("env", {}).get("action_mode", "direct")))
    obs = rng.normal(size=(16, n_obs)) * 0.3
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
    n_obs = len(obs_names(committed.config["env"]["action_mode"]))
    obs = np.linspace(-1, 1, 3 * n_obs).reshape(3, -1).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(again.act(obs)), np.asarray(committed.act(obs)))
    assert json.loads((tmp_path / "p" / "metrics.json").read_text())["note"] == "copy"
    assert not list((tmp_path / "p").glob("*.tmp"))


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A run folder as training leaves it: config.json and a checkpoint whose first leaves are
    the networks' parameters and the normaliser (random, from the paper's 2 x 256 networks),
    for the paper's direct action and a critic of the actor's inputs (the setup ``capacity``)."""
    run = tmp_path_factory.mktemp("runs") / "ppo-test"
    cfg = train.resolve_config("cpu", [], setup="capacity")
    networks = P._networks(len(OBS_NAMES), 3, cfg["ppo"])
    normalizer, policy_params = P._template(networks, len(OBS_NAMES))
    normalizer = normalizer.replace(mean=normalizer.mean + 0.1, std=normalizer.std * 2.0)
    params = ppo_losses.PPONetworkParams(
        policy=policy_params, value=networks.value_network.init(jax.random.PRNGKey(1)))
    checkpoint.save(run, (params, normalizer), dict(config=cfg, iteration=3, env_steps=15360,
                                                    wall_s=12.0, device="cpu"))
    (run / "config.json").write_text(json.dumps(cfg))
    return run, networks, normalizer, policy_params


def test_export_of_a_run_checkpoint(run_folder, tmp_path):
    """The checkpoint exports to a policy folder that loads, acts as the networks do with
    those parameters, and records the run."""
    run, networks, normalizer, policy_params = run_folder
    out = export.export(run, tmp_path / "cpu")
    pol = P.Policy.load(out)
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["iteration"] == 3 and meta["env_steps"] == 15360 and meta["run"] == "ppo-test"
    obs = np.random.default_rng(2).normal(size=(4, len(OBS_NAMES))).astype(np.float32)
    infer = ppo_networks_inference(networks, normalizer, policy_params)
    np.testing.assert_allclose(np.asarray(pol.act(obs)), np.asarray(infer(obs)), atol=1e-6)
    assert pol.setup == config_lib.resolve("capacity")


def ppo_networks_inference(networks, normalizer, policy_params):
    from brax.training.agents.ppo import networks as ppo_networks

    f = ppo_networks.make_inference_fn(networks)((normalizer, policy_params), deterministic=True)
    return lambda o: f(o, jax.random.PRNGKey(0))[0]


def test_export_command_writes_a_folder_named_after_the_run(run_folder, tmp_path, monkeypatch):
    """Without --out the export goes to assets/policies/<run name>, never over the default."""
    monkeypatch.setattr(P, "POLICY_DIR", tmp_path)
    assert export.main([str(run_folder[0])]) == 0
    assert (tmp_path / "ppo-test" / P.POLICY_FILE).is_file()
    assert [d.name for d in tmp_path.iterdir()] == ["ppo-test"]


def test_load_errors_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="policy.msgpack"):
        P.Policy.load(tmp_path)
    (tmp_path / P.POLICY_FILE).write_bytes(flax.serialization.msgpack_serialize(
        {"leaves": {}, "header": json.dumps({"format": "other"})}))
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ValueError, match="not a kangaroo_mjx-policy-1 file"):
        P.Policy.load(tmp_path)


def test_driver_refuses_a_simulation_in_another_mode(committed):
    other = next(m for m in ("parametrised", "parametrised_qp") if m != committed.sim_mode)
    with pytest.raises(ValueError, match=f"acts through a '{committed.sim_mode}'"):
        P.PolicyDriver(committed.setup.sim(mode=other), committed)
    P.PolicyDriver(committed.make_sim(), committed)


def test_settings_travel_with_the_policy(committed, tmp_path):
    """A policy folder's setup sections set the controller it acts through, whatever the
    code's defaults are; ``make_sim`` builds that simulation, the driver refuses one with
    other settings, and ``with_setup`` moves the policy onto other settings."""
    folder = tmp_path / "changed"
    shutil.copytree(P.DEFAULT_POLICY, folder)
    cfg = json.loads((folder / "config.json").read_text())
    cfg["planner"]["T_ss_min_s"] = 0.2
    cfg["wbc"]["solver"]["max_iter"] = 30
    (folder / "config.json").write_text(json.dumps(cfg))
    pol = P.Policy.load(folder)
    assert pol.setup.planner.T_ss_min_s == 0.2 and pol.setup.wbc.solver.max_iter == 30
    assert pol.fingerprint != committed.fingerprint
    sim = pol.make_sim(max_pushes=2)
    assert sim.ctl.planner_cfg == pol.setup.planner and sim.cfg.mode == pol.sim_mode
    assert sim.cfg.max_pushes == 2
    P.PolicyDriver(sim, pol)
    with pytest.raises(ValueError, match="other planner settings"):
        P.PolicyDriver(committed.make_sim(m=sim.m), pol)
    moved = pol.with_setup(committed.setup)
    P.PolicyDriver(committed.make_sim(m=sim.m), moved)
    assert pol.setup.planner.T_ss_min_s == 0.2  # the original is untouched


def _fake_run(run, cfg: dict, sizes, rng):
    """A run folder with a checkpoint of fresh networks for the observation ``sizes`` (an int
    or Brax's dict of sizes) and a normaliser fitted to random data: (run, networks,
    normalizer, params)."""
    from brax.training.acme import running_statistics

    from kangaroo_mjx.training.ppo import observation_spec

    networks = P._networks(sizes, 3, cfg["ppo"])

    def draw(n):
        return jax.numpy.asarray(rng.normal(size=(64, n)) * 2.0 + 0.5, jax.numpy.float32)

    data = ({k: draw(n) for k, n in sizes.items()} if isinstance(sizes, dict) else draw(sizes))
    normalizer = running_statistics.update(
        running_statistics.init_state(observation_spec(sizes)), data)
    params = ppo_losses.PPONetworkParams(
        policy=networks.policy_network.init(jax.random.PRNGKey(1)),
        value=networks.value_network.init(jax.random.PRNGKey(2)))
    checkpoint.save(run, (params, normalizer), dict(config=cfg, iteration=1, env_steps=5120,
                                                    wall_s=1.0, device="cpu"))
    (run / "config.json").write_text(json.dumps(cfg))
    return run, networks, normalizer, params


def test_export_of_a_privileged_critic_run(tmp_path):
    """A run whose critic reads the privileged observation (a dict normaliser, a wider value
    network) exports a policy folder like any other: the actor acts on the 25 observations as
    Brax's dict-observation networks act on their "state" entry."""

    from kangaroo_mjx.envs.push_recovery import PRIVILEGED_NAMES

    cfg = train.resolve_config("cpu", ["env.privileged_critic=true"], setup="capacity")
    sizes = {"state": len(OBS_NAMES),
             "privileged_state": len(OBS_NAMES) + len(PRIVILEGED_NAMES)}
    rng = np.random.default_rng(3)
    run, networks, normalizer, params = _fake_run(tmp_path / "priv", cfg, sizes, rng)
    pol = P.Policy.load(export.export(run, tmp_path / "out"))
    obs = rng.normal(size=(4, len(OBS_NAMES))).astype(np.float32)
    infer = ppo_networks_inference(networks, normalizer, params.policy)
    full = {"state": obs, "privileged_state": np.zeros((4, sizes["privileged_state"]),
                                                       np.float32)}
    np.testing.assert_allclose(np.asarray(pol.act(obs)), np.asarray(infer(full)), atol=1e-6)


def test_export_of_a_rule_residual_run(tmp_path):
    """A run that acts around the capture-region rule (``env.action_mode`` ``rule_residual``)
    exports a folder whose actor reads the 26 inputs (the rule's theta last), as Brax's own
    inference does, and whose header names them; a folder whose header disagrees with its
    configuration is refused."""

    from kangaroo_mjx.envs.push_recovery import RULE_OBS_NAMES

    cfg = train.resolve_config("cpu", ['env.action_mode="rule_residual"'], setup="capacity")
    n = len(OBS_NAMES) + len(RULE_OBS_NAMES)
    rng = np.random.default_rng(4)
    run, networks, normalizer, params = _fake_run(tmp_path / "res", cfg, n, rng)
    folder = export.export(run, tmp_path / "out")
    pol = P.Policy.load(folder)
    assert pol.env_cfg.action_mode == "rule_residual"
    obs = rng.normal(size=(4, n)).astype(np.float32)
    infer = ppo_networks_inference(networks, normalizer, params.policy)
    np.testing.assert_allclose(np.asarray(pol.act(obs)), np.asarray(infer(obs)), atol=1e-6)
    np.testing.assert_allclose(np.asarray(pol.act(obs)), _reference_action(folder, obs),
                               atol=2e-5)
    cfg_direct = dict(cfg, env=dict(cfg["env"], action_mode="direct"))
    (folder / "config.json").write_text(json.dumps(cfg_direct))
    with pytest.raises(ValueError, match="rule_theta"):
        P.Policy.load(folder)
