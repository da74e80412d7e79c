"""training (ppo, checkpoint, train): PPO from Brax's pieces learns a small task, a run resumed
in a fresh process equals the same run made straight, a changed configuration is refused, and
the command line trains the push-recovery environment.

The runs go in subprocesses: a fresh interpreter for the resume, and JAX's float32 default
(the test conftest turns float64 on), as in a real run.
"""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from toy_envs import TOY, checkpoint_leaves

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.policy import DEFAULT_POLICY, Policy
from kangaroo_mjx.training import train


def _python(code, timeout_s=600):
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                       text=True, timeout=timeout_s)
    assert r.returncode == 0, r.stderr[-4000:]
    return r


def _toy_run(run_dir, iterations, resume=False, env_state=True, build="build"):
    sets = [f"ppo.{k}={json.dumps(v)}" for k, v in TOY.items()]
    return _python(f"""
        import logging, sys
        sys.path.insert(0, "tests")
        import toy_envs
        from kangaroo_mjx.training import train
        logging.basicConfig(level=logging.INFO, stream=sys.stderr)
        cfg = train.resolve_config("cpu", {sets!r})
        cfg["run"]["iterations"] = {iterations}
        cfg["run"]["checkpoint_every"] = 2
        cfg["run"]["checkpoint_env_state"] = {env_state}
        row = train.train(cfg, {str(run_dir)!r}, resume={resume}, build_fn=toy_envs.{build})
        print(row["step_reward"])
    """)





def test_tiny_ppo_improves_its_return(tmp_path):
    _toy_run(tmp_path / "learn", 30)
    rows = [line.split(",") for line in (tmp_path / "learn" / "progress.csv").read_text()
            .splitlines()]
    head, body = rows[0], rows[1:]
    r = np.array([float(x[head.index("step_reward")]) for x in body])
    assert len(r) == 30
    assert r[-5:].mean() > r[:3].mean() + 0.1, r
    assert r[-5:].mean() > 0.9, r
    # PPO's health, logged: an explained variance (at most 1; the toy's returns barely vary,
    # so it is far below 0) and the clip fraction of mostly unclipped updates
    ev = np.array([float(x[head.index("explained_variance")]) for x in body])
    clip = np.array([float(x[head.index("clip_fraction")]) for x in body])
    assert np.all(np.isfinite(ev)) and np.all(ev <= 1.0), ev
    assert np.all((clip >= 0) & (clip <= 1)) and clip.mean() < 0.5, clip


def test_tiny_ppo_learns_with_a_privileged_critic(tmp_path):
    """A dict observation (the actor's "state", the critic's "privileged_state"): the same
    task is learned, and the checkpoint's value network reads the wider input."""
    _toy_run(tmp_path / "priv", 20, build="build_privileged")
    rows = [line.split(",") for line in (tmp_path / "priv" / "progress.csv").read_text()
            .splitlines()]
    head, body = rows[0], rows[1:]
    r = np.array([float(x[head.index("step_reward")]) for x in body])
    assert r[-5:].mean() > 0.9, r
    leaves, _ = checkpoint_leaves(tmp_path / "priv")
    # the first layers' kernels (and their optimiser moments): the actor's [1, 32], the
    # critic's [2, 32]
    assert {a.shape for a in leaves if a.ndim == 2 and a.shape[1] == 32
            and a.shape[0] < 32} == {(1, 32), (2, 32)}


@pytest.mark.slow
def test_resume_in_a_fresh_process_equals_the_straight_run(tmp_path):
    _toy_run(tmp_path / "straight", 4)
    _toy_run(tmp_path / "halves", 2)
    _toy_run(tmp_path / "halves", 4, resume=True)
    a, meta_a = checkpoint_leaves(tmp_path / "straight")
    b, meta_b = checkpoint_leaves(tmp_path / "halves")
    assert meta_a["iteration"] == meta_b["iteration"] == 4
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    # the progress log of the resumed run holds each iteration once
    lines = (tmp_path / "halves" / "progress.csv").read_text().splitlines()
    assert len(lines) == 1 + 4


def test_compact_checkpoint_resumes_with_fresh_episodes(tmp_path):
    """Without the environment states the checkpoint is smaller, and a resume goes on from the
    same parameters and counters (the episodes start afresh, so it is not the straight run)."""
    _toy_run(tmp_path / "full", 2)
    _toy_run(tmp_path / "compact", 2, env_state=False)
    full, _ = checkpoint_leaves(tmp_path / "full")
    compact, meta = checkpoint_leaves(tmp_path / "compact")
    assert meta["env_state"] is False and len(compact) < len(full)
    # TrainState's leaves: parameters, normaliser, optimiser state, [environments], key, counters
    n = len(compact) - 3
    for x, y in zip(full[:n] + full[-3:], compact, strict=True):
        np.testing.assert_array_equal(x, y)
    r = _toy_run(tmp_path / "compact", 4, resume=True, env_state=False)
    assert "fresh episode" in r.stderr
    after, meta = checkpoint_leaves(tmp_path / "compact")
    assert meta["iteration"] == 4 and len(after) == len(compact)


def test_push_curriculum_moves_each_cell_to_its_capacity(tmp_path):
    """The curriculum through the training loop (PushThreshold: survival below a known force
    per cell): after 16 iterations every cell's level lies near its capacity, the force it
    survives half the time; curriculum.csv logs the cells; a resume from a compact checkpoint
    goes on from the saved levels, not from the initial 300 N."""
    from kangaroo_mjx.envs.push_recovery import CELL_NAMES

    run = tmp_path / "cur"
    _toy_run(run, 16, env_state=False, build="build_curriculum")
    cap = 250.0 + 10.0 * np.arange(len(CELL_NAMES))

    def levels(row):
        return np.array([float(row[f"cell/{n}/level_N"]) for n in CELL_NAMES])

    import csv
    with (run / "curriculum.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 16
    assert (run / "curriculum_cells.png").is_file()  # drawn at the checkpoints
    last = np.mean([levels(r) for r in rows[-5:]], axis=0)
    assert np.all(np.abs(last - cap) < 40.0), np.round(last - cap)
    with (run / "progress.csv").open() as f:
        prog = list(csv.DictReader(f))
    success = float(prog[-1]["push_success_curriculum"])
    assert 0.35 < success < 0.65, success
    r = _toy_run(run, 17, resume=True, env_state=False, build="build_curriculum")
    assert "fresh episode" in r.stderr
    with (run / "curriculum.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 17
    assert np.all(np.abs(levels(rows[-1]) - levels(rows[-2])) <= 40.0 + 1e-3)


def test_changed_configuration_is_refused(tmp_path):
    _toy_run(tmp_path / "run", 2)
    cfg_path = tmp_path / "run" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["ppo"]["learning_rate"] = 1e-4
    cfg_path.write_text(json.dumps(cfg))
    r = subprocess.run([sys.executable, "-m", "kangaroo_mjx.training.train", "--resume",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert "ppo.learning_rate: 0.003 -> 0.0001" in r.stderr


def test_configuration_sections_resolve_and_validate():
    """The run's configuration: a ``config.Setup``'s sections (every field, the code's
    defaults or the paper's preset) and the training's; --set reaches every section (nested
    fields too), and a value out of range names the field and its range."""
    cfg = train.resolve_config("cpu", [])
    assert set(cfg) >= {*config_lib.SECTIONS, "ppo", "bank", "run", "preset", "setup"}
    assert train.setup_of(cfg) == config_lib.resolve("default")
    # the default setup trains in the paper's mode with its direct action (f, r, theta)
    assert (cfg["env"]["controller_mode"], cfg["env"]["action_mode"]) == ("parametrised", "direct")
    assert train.resolve_config("cpu", [], setup="learn")["env"]["controller_mode"] == (
        "parametrised_qp")
    paper = train.resolve_config("gpu", [], setup="paper")
    assert paper["env"]["controller_mode"] == "parametrised"
    assert paper["wbc"]["leg_clear_m"] is None
    assert paper["ppo"]["num_envs"] == train.PRESETS["gpu"]["ppo"]["num_envs"]
    cfg = train.resolve_config("cpu", ["planner.T_ss_min_s=0.2", "wbc.solver.max_iter=30",
                                       "ppo.learning_rate=1e-4", "run.iterations=7"])
    assert (cfg["planner"]["T_ss_min_s"], cfg["wbc"]["solver"]["max_iter"]) == (0.2, 30)
    assert (cfg["ppo"]["learning_rate"], cfg["run"]["iterations"]) == (1e-4, 7)
    with pytest.raises(ValueError, match=r"T_ss_min_s must lie in \[0.001, 10.0\]"):
        train.resolve_config("cpu", ["planner.T_ss_min_s=-1"])
    with pytest.raises(ValueError, match="ppo has no field 'lr'"):
        train.resolve_config("cpu", ["ppo.lr=1"])
    with pytest.raises(ValueError, match="SECTION one of"):
        train.resolve_config("cpu", ["optimizer.lr=1"])


def test_state_bank_cache_key_names_the_controller():
    """A cached state bank is taken up only by a run of the same controller, bank settings and
    speed: a controller, WBC or planner setting changes the key, a PPO or run setting does
    not."""
    key = train.bank_key(train.resolve_config("cpu", []))
    assert key == train.bank_key(train.resolve_config("cpu", ["ppo.learning_rate=1e-4",
                                                              "run.iterations=3"]))
    for change in ("wbc.w_swing=31.0", "planner.T_ss_min_s=0.2", "bank.n_robots=2",
                   "env.v_ref_mps=0.2"):
        assert train.bank_key(train.resolve_config("cpu", [change])) != key, change
    assert train.bank_key(train.resolve_config("cpu", [], setup="paper")) != key


@pytest.mark.slow
def test_command_line_trains_the_push_recovery_env(tmp_path):
    """``make train``'s command on the push-recovery environment, made small: one iteration,
    its checkpoint, progress and curve; a fresh start in the same folder is refused. (Resuming
    is checked above on a small task, and the environment state's checkpoint round trip in
    tests/test_push_recovery.py.)"""
    import os

    env = dict(os.environ)
    run = tmp_path / "rl"
    small = ["--set", "ppo.num_envs=2", "--set", "ppo.batch_size=2", "--set",
             "ppo.num_minibatches=2", "--set", "ppo.unroll_length=3", "--set",
             "ppo.num_updates_per_batch=1", "--set", "bank.n_robots=1", "--set",
             "bank.seconds=2.6", "--set", "bank.every_s=0.05"]
    base = [sys.executable, "-m", "kangaroo_mjx.training.train", "--quiet"]
    r = subprocess.run(base + ["--preset", "cpu", "--out", str(run), "--iterations", "1"]
                       + small, capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stderr[-4000:]
    _, meta = checkpoint_leaves(run)
    assert meta["iteration"] == 1 and meta["env_steps"] == 2 * 2 * 3
    assert (run / "training_curve.png").is_file() and (run / "config.json").is_file()
    assert len((run / "progress.csv").read_text().splitlines()) == 2
    # the run records the setup it trains (exported with the policy): the default policy's
    saved = json.loads((run / "config.json").read_text())
    assert train.setup_of(saved) == Policy.load(DEFAULT_POLICY).setup
    # a second fresh start in the same folder is refused
    r = subprocess.run(base + ["--preset", "cpu", "--out", str(run)] + small,
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 2 and "--resume" in r.stderr


def test_sharded_over_four_cpu_devices_equals_one_device():
    """The environments sharded over 4 (forced) CPU devices: the same parameters after two
    iterations as on one device with the same seed and total batch, up to float32 summation
    order; num_envs not a multiple of the devices is refused."""
    r = _python(f"TOY = {TOY!r}\n" + textwrap.dedent("""
        import os, sys
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        sys.path.insert(0, "tests")
        import jax, numpy as np, toy_envs
        from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer
        assert len(jax.devices()) == 4
        cfg = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v
                           for k, v in TOY.items()})
        env = toy_envs.HalfTarget()
        out = []
        for devs in (jax.devices()[:1], jax.devices()):
            tr = PPOTrainer(env, cfg, episode_length=10, nv=1, devices=devs)
            ts = tr.init()
            for _ in range(2):
                ts, m = tr.iteration(ts)
            out.append(ts)
            print(len(ts.env_state.obs.sharding.device_set))
        for a, b in zip(jax.tree.leaves(out[0].params), jax.tree.leaves(out[1].params)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)
        try:
            PPOTrainer(env, PPOConfig(num_envs=6, batch_size=6, num_minibatches=1), 10, nv=1)
        except ValueError as e:
            print("refused:", e)
    """))
    counts = [line for line in r.stdout.splitlines() if line.isdigit()]
    assert counts == ["1", "4"], r.stdout  # devices holding the environment states
    assert "must be a multiple of the number of devices, 4" in r.stdout, r.stdout


@pytest.mark.parametrize("std", [0.1, 0.3, 1.0])
def test_initial_policy_starts_near_nominal_with_the_set_std(std):
    import jax
    import jax.numpy as jnp
    from brax.training.agents.ppo import networks as ppo_networks

    from kangaroo_mjx.training.ppo import initial_policy_params

    nets = ppo_networks.make_ppo_networks(25, 3, policy_hidden_layer_sizes=(256, 256))
    brax_params = nets.policy_network.init(jax.random.PRNGKey(0))
    params = initial_policy_params(brax_params, std, 0.01)
    assert jax.tree.structure(params) == jax.tree.structure(brax_params)
    obs = jax.random.normal(jax.random.PRNGKey(1), (512, 25))
    dist = nets.parametric_action_distribution
    # Brax's own sampler, pre-tanh: the spread around the mean is the requested std in every
    # state, and the mean is near zero (the nominal step parameters)
    raw = nets.policy_network.apply(None, params, obs)
    keys = jax.random.split(jax.random.PRNGKey(2), 512)
    samples = jax.vmap(lambda k: dist.sample_no_postprocessing(raw, k))(keys)  # [512, 512, 3]
    spread = jnp.std(samples, axis=0)
    np.testing.assert_allclose(spread, std, rtol=0.15)
    assert float(jnp.max(jnp.abs(jnp.mean(samples, axis=0)))) < 0.05 + 0.25 * std
    # Brax's initialisation, for contrast: a mean far from nominal in some states
    raw0 = nets.policy_network.apply(None, brax_params, obs)
    assert float(jnp.max(jnp.abs(raw0[:, :3]))) > 10 * float(jnp.max(jnp.abs(raw[:, :3])))


def test_initial_std_out_of_range_is_refused():
    from kangaroo_mjx.training.ppo import PPOConfig

    with pytest.raises(ValueError, match="init_action_std"):
        PPOConfig(init_action_std=0.0)
    with pytest.raises(ValueError, match="init_mean_scale"):
        PPOConfig(init_mean_scale=2.0)


def test_ppo_diagnostics_against_their_definitions():
    """The logged explained variance is 0 for any constant critic ("no better than the
    returns' mean"), whatever the constant, and the clip fraction is 0 for the behaviour
    policy itself and about 1 for a policy whose mean moved far from it."""
    import jax
    import jax.numpy as jnp
    from brax.training import acting
    from toy_envs import HalfTarget

    from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer

    cfg = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in TOY.items()})
    trainer = PPOTrainer(HalfTarget(), cfg, episode_length=10, nv=1)
    ts = trainer.init()
    policy = trainer.make_policy((ts.normalizer, ts.params.policy), deterministic=False)
    _, data = acting.generate_unroll(trainer.env, ts.env_state, policy, jax.random.PRNGKey(2),
                                     cfg.unroll_length, extra_fields=(
                                         "truncation", "episode_metrics", "episode_done"))
    data = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)  # [B, T, ...], as the loop

    def with_value_bias(params, c):
        v = jax.tree.map(jnp.zeros_like, params.value)
        last = max(v["params"], key=lambda k: int(k.split("_")[-1]))
        v["params"][last]["bias"] = jnp.full_like(v["params"][last]["bias"], c)
        return params.replace(value=v)

    for c in (0.0, 3.0):
        p = with_value_bias(ts.params, c)
        out = trainer._diagnostics(p, p, ts.normalizer, data)
        assert abs(float(out["explained_variance"])) < 1e-6, (c, out)
        assert float(out["clip_fraction"]) == 0.0
    pol = jax.tree.map(lambda x: x, ts.params.policy)
    last = max(pol["params"], key=lambda k: int(k.split("_")[-1]))
    pol["params"][last]["bias"] = pol["params"][last]["bias"].at[0].add(5.0)  # the mean
    moved = trainer._diagnostics(ts.params, ts.params.replace(policy=pol), ts.normalizer, data)
    assert float(moved["clip_fraction"]) > 0.9, moved


def test_critic_warmup_leaves_the_actor_where_it_was():
    """``critic_warmup_iterations``: the first iterations move the critic alone (the actor's
    parameters stay bit for bit), the next ones both."""
    import jax
    from toy_envs import HalfTarget

    from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer

    cfg = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in TOY.items()},
                    critic_warmup_iterations=2)
    trainer = PPOTrainer(HalfTarget(), cfg, episode_length=10, nv=1)
    ts0 = trainer.init()
    ts, out = ts0, []
    for _ in range(3):
        ts, m = trainer.iteration(ts)
        same_actor = all(np.array_equal(a, b) for a, b in zip(
            jax.tree.leaves(ts.params.policy), jax.tree.leaves(ts0.params.policy),
            strict=True))
        same_critic = all(np.array_equal(a, b) for a, b in zip(
            jax.tree.leaves(ts.params.value), jax.tree.leaves(ts0.params.value), strict=True))
        out.append((same_actor, same_critic, float(m["actor_updated"])))
    assert out == [(True, False, 0.0), (True, False, 0.0), (False, False, 1.0)]
    with pytest.raises(ValueError, match="critic_warmup_iterations"):
        PPOConfig(critic_warmup_iterations=-1)
