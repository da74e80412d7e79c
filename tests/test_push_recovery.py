"""envs.push_recovery and envs.state_bank: the RL environment's contract with Brax, its reward
terms against the paper's formulas, the action map, eta gating, the push schedule, and the
state bank's round trip.

One bank, one environment and one jitted reset/step (module fixtures) are shared, so the
controlled step compiles once.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kangaroo_mjx.envs.push_recovery import (
    CELL_NAMES,
    N_CELLS,
    OBS_NAMES,
    PRIVILEGED_NAMES,
    REWARD_TERMS,
    PushRecoveryConfig,
    PushRecoveryEnv,
    dcm_end_error,
    push_cell,
    reward_dcm,
    reward_freq,
    reward_reg,
    reward_ss,
    update_push_levels,
)
from kangaroo_mjx.envs.state_bank import StateBank, record_bank
from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim

CFG = PushRecoveryConfig()


@pytest.fixture(scope="module")
def base_sim():
    return WalkingSim(cfg=SimConfig(mode="baseline"))


@pytest.fixture(scope="module")
def bank(base_sim):
    # walking states of the first steps (a short recording keeps the suite fast)
    return record_bank(base_sim, n_robots=2, seconds=0.7, t_from_s=0.3, every_s=0.1, seed=1)


@pytest.fixture(scope="module")
def env(bank):
    sim = WalkingSim(cfg=SimConfig(mode="parametrised"))
    return PushRecoveryEnv(sim, bank, CFG)


@pytest.fixture(scope="module")
def fns(env):
    return jax.jit(env.reset), jax.jit(env.step)


@pytest.fixture(scope="module")
def rollout(env, fns):
    """40 policy steps (0.8 s) from one reset with random actions: the states and actions."""
    reset, step = fns
    st = reset(jax.random.PRNGKey(3))
    rng = np.random.default_rng(0)
    states, actions = [st], []
    for _ in range(40):
        a = jnp.asarray(rng.uniform(-1, 1, 3) * np.array([0.3, 0.3, 0.2]))
        st = step(st, a)
        states.append(st)
        actions.append(np.asarray(a))
    return states, actions


def test_bank_holds_walking_states(bank):
    # 4 snapshots (0.4-0.7 s, every 0.1 s) x 2 robots, snapshot-major, none fallen
    assert bank.size == 8
    assert not np.asarray(bank.state.fell).any()
    t = np.asarray(bank.state.ctl.t_s).reshape(4, 2)
    np.testing.assert_allclose(t, np.array([[0.4] * 2, [0.5] * 2, [0.6] * 2, [0.7] * 2]),
                               atol=1e-9)
    np.testing.assert_allclose(np.asarray(bank.log.t_s).reshape(4, 2), t, atol=1e-9)


def test_bank_save_load_round_trip(base_sim, bank, tmp_path):
    path = bank.save(tmp_path / "bank.npz")
    back = StateBank.load(path, bank)
    for a, b in zip(jax.tree.leaves(bank), jax.tree.leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    wrong = jax.tree.map(lambda a: a[:, None] if a.ndim == 2 else a, bank)
    with pytest.raises(ValueError, match="array"):
        StateBank.load(path, wrong)
    # the structure a resumed training run checks its cached bank against, built without
    # simulating, takes the recorded bank as it is
    again = StateBank.load_for(path, base_sim)
    for a, b in zip(jax.tree.leaves(bank), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_shapes_dtypes_and_no_nan(env, rollout):
    states, _ = rollout
    first = states[0]
    assert first.obs.shape == (env.observation_size,) == (len(OBS_NAMES),)
    assert env.action_size == 3
    ref = jax.tree.map(lambda a: (a.shape, a.dtype), first)
    for st in states[1:]:
        assert jax.tree.map(lambda a: (a.shape, a.dtype), st) == ref
        assert bool(jnp.all(jnp.isfinite(st.obs))) and bool(jnp.isfinite(st.reward))
    assert set(first.metrics) == {f"reward/{k}" for k in REWARD_TERMS} | {
        "fell", "self_collision", "pushes"}


def test_reward_terms_are_the_papers_formulas(env, rollout):
    cfg = CFG
    assert float(reward_freq(cfg, 0.7)) == pytest.approx(2.0 * math.exp(-0.7))
    assert float(reward_ss(cfg, -0.2)) == pytest.approx(1.0 * math.exp(-5 * 0.2))
    assert float(reward_reg(cfg, 1.2)) == pytest.approx(0.1 * math.exp(-2 * 1.2))
    assert float(reward_dcm(cfg, jnp.array([0.3, 0.4]))) == pytest.approx(
        10.0 * math.exp(-0.5))
    # in the rollout, the step's reward is the sum of its terms, each as the formula gives it
    states, actions = rollout
    for st, a in zip(states[1:], actions, strict=True):
        f_hat, r_hat, theta = (float(x) for x in env.action_to_step(jnp.asarray(a)))
        m = {k: float(v) for k, v in st.metrics.items()}
        assert m["reward/freq"] == pytest.approx(2.0 * math.exp(-abs(f_hat)), rel=1e-6)
        assert m["reward/ss"] == pytest.approx(math.exp(-5 * abs(r_hat)), rel=1e-6)
        assert m["reward/reg"] == pytest.approx(0.1 * math.exp(-2 * abs(theta)), rel=1e-6)
        log = st.pipeline_state.log
        d = float(np.linalg.norm(np.asarray(log.xi_end_W) - np.asarray(log.xi_end_des_W)))
        assert m["reward/dcm"] == pytest.approx(10.0 * math.exp(-d), rel=1e-6)
        assert float(st.reward) == pytest.approx(sum(m[f"reward/{k}"] for k in REWARD_TERMS),
                                                 rel=1e-6, abs=1e-9)


def test_action_map_reaches_the_planner_bounds(env):
    pc = env.sim.ctl.planner_cfg
    f, r, th = (float(x) for x in env.action_to_step(jnp.array([1.0, -1.0, 0.5])))
    assert pc.f_nom_hz + f == pytest.approx(pc.f_max_hz)
    assert pc.r_ss_nom + r == pytest.approx(pc.r_ss_min)
    assert th == pytest.approx(math.pi / 4)
    f, r, th = (float(x) for x in env.action_to_step(jnp.array([-1.0, 1.0, -1.0])))
    assert pc.f_nom_hz + f == pytest.approx(pc.f_min_hz)
    assert pc.r_ss_nom + r == pytest.approx(pc.r_ss_max)
    assert th == pytest.approx(-math.pi / 2)
    assert [float(x) for x in env.action_to_step(jnp.zeros(3))] == [0.0, 0.0, 0.0]


def test_eta_gating_of_the_timing(env, rollout):
    """The applied f, r are nominal while the ankle strategy suffices (eta = 0) and
    f_nom + f_hat, r_nom + r_hat otherwise (paper eq. timing)."""
    pc = env.sim.ctl.planner_cfg
    states, actions = rollout
    for st, a in zip(states[1:], actions, strict=True):
        f_hat, r_hat, _ = (float(x) for x in env.action_to_step(jnp.asarray(a)))
        log = st.pipeline_state.log
        eta = float(log.eta)
        assert eta in (0.0, 1.0)
        assert float(log.f_hz) == pytest.approx(pc.f_nom_hz + eta * f_hat, abs=1e-9)
        assert float(log.r_ss) == pytest.approx(pc.r_ss_nom + eta * r_hat, abs=1e-9)


def test_push_schedule(env, fns):
    """Onsets every 1.5 s from a first push 0.5-2.0 s after the reset, forces in 200-400 N,
    directions in [0, 360) deg, each drawn when its onset falls inside a policy step."""
    reset, _ = fns
    nxt = jax.jit(env._next_push)
    for seed in range(4):
        st = reset(jax.random.PRNGKey(seed))
        ps = st.pipeline_state
        t0 = float(ps.sim.ctl.t_s)
        assert CFG.first_push_min_s <= float(ps.t_next_push_s) - t0 <= (
            CFG.first_push_min_s + CFG.push_period_s)
        key = jax.random.PRNGKey(100 + seed)
        onsets = []
        for _ in range(300):  # 6 s of policy steps, the clock advanced by hand
            key, sub = jax.random.split(key)
            push, t_next, new, _, _ = nxt(ps, sub)
            if bool(new):
                onsets.append(float(push.t_onset_s[0]))
                assert 200.0 <= float(push.force_N[0]) <= 400.0
                assert 0.0 <= float(push.dir_deg[0]) < 360.0
                # the onset falls in this step
                t = float(ps.sim.ctl.t_s)
                assert t - 1e-9 <= onsets[-1] < t + 0.02
            ps = ps.replace(push=push, t_next_push_s=t_next,
                            sim=ps.sim.replace(ctl=ps.sim.ctl.replace(
                                t_s=ps.sim.ctl.t_s + 0.02)))
        assert len(onsets) == 4 or len(onsets) == 3
        np.testing.assert_allclose(np.diff(onsets), CFG.push_period_s, atol=1e-9)


def test_brax_wrappers_take_the_env(env):
    """Brax's training wrappers (episode limit, auto-reset, vmap) take the env as it is: the
    wrapped reset and step trace, with the state's structure kept (shapes only, no compile)."""
    from brax.envs.wrappers import training as wrappers

    w = wrappers.wrap(env, episode_length=CFG.episode_length, action_repeat=1)
    st = jax.eval_shape(w.reset, jax.random.split(jax.random.PRNGKey(0), 2))
    st2 = jax.eval_shape(w.step, st, jax.ShapeDtypeStruct((2, 3), jnp.float32))
    assert st2.obs.shape == (2, env.observation_size)
    assert st2.info["truncation"].shape == (2,)
    assert "push_key" in st2.info
    assert jax.tree.structure(st2) == jax.tree.structure(st)


def test_training_state_checkpoint_round_trip(env, tmp_path):
    """A PPO training state holding this env's states (MJX data included) is written and read
    back leaf for leaf, and a differing configuration is refused."""
    from kangaroo_mjx.training import checkpoint
    from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer

    tr = PPOTrainer(env, PPOConfig(num_envs=2, batch_size=2, num_minibatches=1,
                                   policy_hidden_layer_sizes=(8,), value_hidden_layer_sizes=(8,)),
                    CFG.episode_length)
    ts = tr.init(jax.random.PRNGKey(5))
    cfg = {"ppo": {"num_envs": 2}}
    checkpoint.save(tmp_path, ts, {"config": cfg, "wall_s": 1.0})
    back, meta = checkpoint.load(tmp_path, tr.init(jax.random.PRNGKey(6)), cfg)
    assert meta["wall_s"] == 1.0
    for a, b in zip(jax.tree.leaves(ts), jax.tree.leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="ppo.num_envs: 2 -> 4"):
        checkpoint.load(tmp_path, ts, {"ppo": {"num_envs": 4}})


def test_config_errors_name_the_argument(base_sim, bank, env):
    with pytest.raises(ValueError, match="ticks_per_step"):
        PushRecoveryConfig(ticks_per_step=0)
    with pytest.raises(ValueError, match="push_force_max_N"):
        PushRecoveryConfig(push_force_min_N=300.0, push_force_max_N=200.0)
    with pytest.raises(ValueError, match="needs a state bank"):
        PushRecoveryEnv(env.sim, None).reset(jax.random.PRNGKey(0))
    assert PushRecoveryEnv(base_sim, bank).sim.cfg.mode == "baseline"  # the paper's baseline
    with pytest.raises(ValueError, match="baseline"):
        record_bank(env.sim)
    with pytest.raises(ValueError, match="every_s"):
        record_bank(base_sim, every_s=0.0005)


def test_dcm_residual_is_the_terminal_error_carried_back_over_the_preview(env, rollout):
    """``dcm_error="residual"``: the terminal error divided by exp(T_h / b), T_h = T_rem + K / f
    the preview's length, against the recursion's own amplification: a DCM error e at the
    preview's start grows to e exp(T_h / b) at its end with the VRPs held (the closed form
    xi(t) = v + (xi_0 - v) exp(t / b), integrated here with scipy)."""
    from scipy.integrate import solve_ivp

    pc = env.sim.ctl.planner_cfg
    b = math.sqrt(pc.com_height_m / pc.gravity_mps2)
    res_cfg = PushRecoveryConfig(dcm_error="residual", dcm_residual_clip_m=0.05)
    states, _ = rollout
    log = states[-1].pipeline_state.log
    T_h = float(log.T_rem_s) + pc.n_preview_steps / float(log.f_hz)
    e_end = np.asarray(log.xi_end_W - log.xi_end_des_W, np.float64)
    # d xi / dt = (xi - v) / b from xi - v = e_back: reaches e_end at T_h
    e_back = np.asarray(dcm_end_error(res_cfg.replace(dcm_residual_clip_m=100.0), log, b,
                                      pc.n_preview_steps), np.float64)
    sol = solve_ivp(lambda t, x: x / b, (0.0, T_h), e_back, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sol.y[:, -1], e_end, rtol=2e-4, atol=1e-6)
    clipped = np.asarray(dcm_end_error(res_cfg, log, b, pc.n_preview_steps))
    np.testing.assert_allclose(clipped, np.clip(e_back, -0.05, 0.05), rtol=1e-5, atol=1e-7)
    # the terminal form is the error itself
    np.testing.assert_array_equal(np.asarray(dcm_end_error(CFG, log, b, 3)), e_end.astype(
        np.float32))
    with pytest.raises(ValueError, match="dcm_error"):
        PushRecoveryConfig(dcm_error="raw")


def test_leg_touches_cost_once_each_and_end_no_episode(env, fns, monkeypatch):
    """``colli_ends_episode=False``: a touch costs colli_penalty on its first policy step only,
    the episode goes on, and the metric counts touches; the default ends the episode. The
    simulation is replaced by one that reports contact on a fixed schedule."""
    reset, _ = fns
    st0 = reset(jax.random.PRNGKey(1))
    schedule = [False, True, True, False, True, False]

    def run(cfg):
        e = PushRecoveryEnv(env.sim, env.bank, cfg)
        calls = iter(schedule)

        def advance(sim, n, v_ref, push, params):
            touch = next(calls)
            assert not bool(sim.self_collision) or cfg.colli_ends_episode
            return sim.replace(self_collision=sim.self_collision | touch), st0.pipeline_state.log

        monkeypatch.setattr(e.sim, "advance", advance)
        st, out = st0, []
        for _ in schedule:
            st = e.step(st, jnp.zeros(3))
            out.append((float(st.metrics["reward/colli"]), float(st.done),
                        float(st.metrics["self_collision"])))
        monkeypatch.undo()
        return out

    going_on = run(CFG.replace(colli_ends_episode=False))
    assert [c for c, _, _ in going_on] == [0.0, -200.0, 0.0, 0.0, -200.0, 0.0]
    assert [d for _, d, _ in going_on] == [0.0] * 6
    assert [m for _, _, m in going_on] == [0.0, 1.0, 0.0, 0.0, 1.0, 0.0]
    ending = run(CFG)
    assert ending[1] == (-200.0, 1.0, 1.0)


@pytest.mark.parametrize("dir_deg, swing_left, in_ss, second, name", [
    (0.0, True, False, False, "DS1/fwd"),
    (90.0, True, True, False, "SS1/swing"),     # left push, left foot swings
    (90.0, False, True, True, "SS2/stance"),    # left push, right foot swings
    (270.0, False, False, True, "DS2/swing"),
    (225.0, True, True, True, "SS2/back_stance"),  # back and right, the right foot stands
    (225.0, False, True, True, "SS2/back_swing"),
    (337.0, True, False, False, "DS1/fwd_stance"),
    (359.0, False, True, False, "SS1/fwd"),
])
def test_push_cell_names_the_quarter_and_the_side(dir_deg, swing_left, in_ss, second, name):
    """The cell of a push: its phase quarter and its 45-deg sector measured toward the swing
    foot's side, so a push to the left with the left foot swinging is toward the swing side."""
    assert CELL_NAMES[int(push_cell(jnp.float32(dir_deg), swing_left, in_ss, second))] == name


def test_push_levels_move_toward_the_target_survival():
    """update_push_levels against the rule written out: a cell with more survivals than the
    target moves up, fewer down, by gain (rate - target) / 0.5 scaled by the pushes it
    resolved (min_pushes for the full step), clipped to the bounds; paper-range pushes and
    steps without a resolved push do not count."""
    cfg = PushRecoveryConfig(push_curriculum=True, curriculum_gain_N=40.0,
                             curriculum_min_pushes=4, curriculum_force_max_N=420.0)
    levels = jnp.full((N_CELLS,), 400.0)
    # cell 0: 4 pushes, 3 survive; cell 1: 2 pushes, none survives; cell 2: 4 of 4 (clipped);
    # cell 3: only paper pushes; the rest: none
    cells = np.array([0, 0, 0, 0, 1, 1, 2, 2, 2, 2, 3, 3, -1, -1])
    ok = np.array([1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 0, 0, 1, 0])
    paper = np.array([0] * 10 + [1, 1, 0, 0])
    new, n, rate = update_push_levels(cfg, levels, jnp.asarray(cells), jnp.asarray(ok),
                                      jnp.asarray(paper))
    want = np.full(N_CELLS, 400.0)
    want[0] = 400.0 + 40.0 * 1.0 * (0.75 - 0.5) / 0.5
    want[1] = 400.0 + 40.0 * 0.5 * (0.0 - 0.5) / 0.5
    want[2] = 420.0
    np.testing.assert_allclose(np.asarray(new), want, rtol=1e-6)
    assert list(np.asarray(n)[:4]) == [4, 2, 4, 0] and float(jnp.sum(n)) == 10
    np.testing.assert_allclose(np.asarray(rate)[:3], [0.75, 0.0, 1.0])
    # the trainer's step: the same update where the episodes have settled, none before
    from kangaroo_mjx.training.ppo import curriculum_step
    extras = dict(push_resolved_cell=jnp.asarray(cells), push_resolved_ok=jnp.asarray(ok),
                  push_resolved_paper=jnp.asarray(paper))
    moved, m = curriculum_step(cfg, levels, extras, jnp.asarray(True))
    np.testing.assert_allclose(np.asarray(moved), want, rtol=1e-6)
    assert float(m["push_success_paper"]) == 0.0 and float(m["pushes_resolved_paper"]) == 2
    assert float(m["push_success_curriculum"]) == pytest.approx(7 / 10)
    waited, m = curriculum_step(cfg, levels, extras, jnp.asarray(False))
    np.testing.assert_array_equal(np.asarray(waited), np.asarray(levels))
    assert float(m["curriculum_settled"]) == 0.0


def test_curriculum_draws_from_the_level_and_resolves_each_push_once(env, fns, monkeypatch):
    """With the curriculum, pushes come at their cell's level +- spread (none from the paper's
    range at share 0), each push is resolved once: survived where the next one starts, failed
    where the robot falls. The simulation is replaced by a clock that falls on step 13."""
    reset, _ = fns
    cfg = CFG.replace(push_curriculum=True, curriculum_paper_share=0.0, push_period_s=0.1,
                      first_push_min_s=0.0, first_push_window_s=0.01, colli_ends_episode=False)
    e = PushRecoveryEnv(env.sim, env.bank, cfg)
    assert e.curriculum_settle_steps == 10  # two push periods of 0.1 s at 20 ms
    st = e.reset(jax.random.PRNGKey(2))
    assert st.info["push_level_N"].shape == (N_CELLS,)
    st.info["push_level_N"] = jnp.full((N_CELLS,), 700.0)
    log0 = st.pipeline_state.log
    calls = iter(range(100))

    def advance(sim, n, v_ref, push, params):
        k = next(calls)
        return sim.replace(fell=sim.fell | (k == 13),
                           ctl=sim.ctl.replace(t_s=sim.ctl.t_s + 0.02)), log0

    monkeypatch.setattr(e.sim, "advance", advance)
    starts, resolved = 0, []
    for _ in range(14):
        st = e.step(st, jnp.zeros(3))
        if float(st.metrics["pushes"]):
            starts += 1
            assert 650.0 <= float(st.pipeline_state.push.force_N[0]) <= 750.0
        c = int(st.info["push_resolved_cell"])
        if c >= 0:
            resolved.append((c, float(st.info["push_resolved_ok"])))
            assert float(st.info["push_resolved_paper"]) == 0.0
    # a push every 5 steps from step 1: pushes at steps 1, 6, 11; the fall on step 14 fails
    # the third; the first two survive
    assert starts == 3
    assert [ok for _, ok in resolved] == [1.0, 1.0, 0.0]
    assert all(0 <= c < N_CELLS for c, _ in resolved)
    assert not bool(st.pipeline_state.push_open)


def test_privileged_inputs_against_mujoco_and_the_push(env, rollout):
    """The critic's extra inputs on rollout states: gravity in the base frame against MuJoCo's
    quaternion-to-matrix of the base body's orientation, the base height, and the push terms
    by hand for a push 30 ms into its 0.1 s; the dict observation of ``privileged_critic``
    holds the actor's 25 first."""
    import mujoco

    states, _ = rollout
    for st in states[::10]:
        ps = st.pipeline_state
        priv = np.asarray(env.privileged(ps))
        assert priv.shape == (len(PRIVILEGED_NAMES),)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(ps.sim.data.xquat[env.sim.base_body], np.float64))
        g_B = R.reshape(3, 3).T @ np.array([0.0, 0.0, -1.0])
        i = PRIVILEGED_NAMES.index("gravity_x_B")
        np.testing.assert_allclose(priv[i:i + 3], g_B, atol=1e-5)
        assert priv[PRIVILEGED_NAMES.index("base_z")] == pytest.approx(
            float(ps.sim.data.qpos[2]))
    ps = states[5].pipeline_state
    t = float(ps.sim.ctl.t_s)
    yaw = float(ps.sim.ctl.planner.yaw_rad)
    ps = ps.replace(push=ps.push.replace(force_N=jnp.asarray([300.0]),
                                         dir_deg=jnp.asarray([90.0]),
                                         t_onset_s=jnp.asarray([t - 0.03])))
    p = dict(zip(PRIVILEGED_NAMES, np.asarray(env.privileged(ps)), strict=True))
    # the heading-frame force of a push at 90 deg (to the left) is +y whatever the yaw
    assert (p["push_x_H_N"], p["push_y_H_N"]) == (pytest.approx(0.0, abs=1e-3),
                                                  pytest.approx(300.0, rel=1e-5))
    assert p["t_since_push_s"] == pytest.approx(0.03, abs=1e-5)
    assert p["impulse_left_Ns"] == pytest.approx(300.0 * 0.07, rel=1e-4)
    assert p["t_to_next_push_s"] == pytest.approx(float(ps.t_next_push_s) - t, abs=1e-6)
    assert abs(yaw) < 1.0
    e = PushRecoveryEnv(env.sim, env.bank, CFG.replace(privileged_critic=True))
    assert e.observation_size == {"state": 25, "privileged_state": 25 + len(PRIVILEGED_NAMES)}
    out = e._obs_out(ps, env.observation(ps))
    np.testing.assert_array_equal(np.asarray(out["privileged_state"][:25]),
                                  np.asarray(out["state"]))


def test_rule_residual_acts_around_the_rule(env, rollout, monkeypatch):
    """``action_mode="rule_residual"``: the 26th input is the capture-region rule's theta
    (``region_rule.rule_theta`` on the 25), action 0 gives the controller the same step
    parameters, rewards and previous action as the direct mode given the rule's action, a
    correction adds to it and the sum is clipped; ``PolicyDriver`` applies the same sum. The
    state is a rollout state with a lateral base velocity toward the stance side (a capture
    point outside the unturned region, so that the rule turns), and the simulation is replaced
    by one that records the step parameters."""
    import types

    from kangaroo_mjx import config as config_lib
    from kangaroo_mjx.frames import rot2d
    from kangaroo_mjx.policy import PolicyCarry, PolicyDriver
    from kangaroo_mjx.region_rule import RegionRuleConfig, rule_theta

    rule_cfg = RegionRuleConfig(w_theta_m_per_rad=0.05)
    res = PushRecoveryEnv(env.sim, env.bank, CFG.replace(action_mode="rule_residual"),
                          rule_cfg)
    assert res.observation_size == 26 and env.observation_size == 25
    states, _ = rollout
    st = states[30]
    ps = st.pipeline_state
    toward_stance = -1.0 if bool(ps.sim.ctl.planner.swing_left) else 1.0
    v_W = np.asarray(rot2d(ps.sim.ctl.planner.yaw_rad)) @ np.array([0.2, 0.9 * toward_stance])
    qvel = ps.sim.data.qvel.at[0].set(v_W[0]).at[1].set(v_W[1])
    ps = ps.replace(sim=ps.sim.replace(data=ps.sim.data.replace(qvel=qvel)))
    obs25, obs26 = env.observation(ps), res.observation(ps)
    np.testing.assert_array_equal(np.asarray(obs26[:25]), np.asarray(obs25))
    th = float(rule_theta(obs25, planner_cfg=env.sim.ctl.planner_cfg,
                          theta_max_rad=CFG.theta_max_rad, cfg=rule_cfg))
    assert abs(th) > 0.2  # the rule turns the region here
    assert float(obs26[25]) == pytest.approx(th / CFG.theta_max_rad, rel=1e-6)

    seen = []

    def advance(sim, n, v_ref, push, params):
        seen.append(params)
        return sim, ps.log

    monkeypatch.setattr(env.sim, "advance", advance)  # the two environments share the sim
    out_res = res.step(st.replace(pipeline_state=ps, obs=obs26), jnp.zeros(3))
    a_rule = jnp.asarray([0.0, 0.0, th / CFG.theta_max_rad])
    out_dir = env.step(st.replace(pipeline_state=ps, obs=obs25), a_rule)
    for k in ("f_hz", "r_ss", "theta_rad"):
        assert float(getattr(seen[0], k)) == pytest.approx(float(getattr(seen[1], k)), abs=1e-6)
    assert float(seen[0].theta_rad) == pytest.approx(th, abs=1e-6)
    assert float(out_res.reward) == pytest.approx(float(out_dir.reward), abs=1e-5)
    np.testing.assert_allclose(np.asarray(out_res.pipeline_state.prev_action), a_rule, atol=1e-7)
    np.testing.assert_allclose(np.asarray(res.applied_action(jnp.asarray([0.1, -0.2, 2.0]),
                                                             obs26)), [0.1, -0.2, 1.0])
    np.testing.assert_allclose(np.asarray(res.applied_action(jnp.asarray([0.1, -0.2, -0.3]),
                                                             obs26)),
                               [0.1, -0.2, np.clip(th / CFG.theta_max_rad - 0.3, -1, 1)],
                               atol=1e-6)
    # the closed loop of a policy trained so: its zero output applies the rule's action
    # (on the paper's base: the controller of this module's simulation)
    setup = config_lib.apply_overrides(config_lib.paper_base(), [
        'env.action_mode="rule_residual"', "rule.w_theta_m_per_rad=0.05"])
    stub = types.SimpleNamespace(setup=setup, env_cfg=setup.env, path="stub",
                                 sim_mode=env.sim.cfg.mode, act=lambda o: jnp.zeros(3, o.dtype))
    drv = PolicyDriver(env.sim, stub)
    c = PolicyCarry(sim=ps.sim, log=ps.log, prev_action=ps.prev_action,
                    started=jnp.ones((), bool))
    np.testing.assert_allclose(np.asarray(drv.action(c)), a_rule, atol=1e-6)
    # (the plain-MuJoCo loops act through the same method)
    np.testing.assert_allclose(np.asarray(drv.applied_action(obs26)), a_rule, atol=1e-6)
    with pytest.raises(ValueError, match="action_mode"):
        PushRecoveryConfig(action_mode="residual")
