"""controller and swing: the swing trajectory's formulas, the step-parameter schedule, and
walking at 0.3 m/s in plain MuJoCo."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from kangaroo_mjx import planner_jax, wbc_jax
from kangaroo_mjx.controller import (
    WALKING_GAIT,
    ControllerConfig,
    StepParams,
    StepSchedule,
    WalkingController,
    default_planner_config,
    default_wbc_config,
)
from kangaroo_mjx.robot import RobotInfo, load_model
from kangaroo_mjx.swing import swing_reference, swing_replan


def test_swing_reference_endpoints_and_derivatives():
    p0, p1, T, apex = jnp.array([0.0, 0.1]), jnp.array([0.2, -0.05]), 0.5, 0.06
    p, v, a = swing_reference(p0, p1, 0.0, T, apex)
    np.testing.assert_allclose(p, [0.0, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    p, v, _ = swing_reference(p0, p1, T, T, apex)
    np.testing.assert_allclose(p, [0.2, -0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    assert float(swing_reference(p0, p1, T / 2, T, apex)[0][2]) == pytest.approx(apex)
    # velocity and acceleration are the time derivatives (central differences)
    h = 1e-6
    for t in (0.1, 0.27, 0.4):
        pp, vp, _ = swing_reference(p0, p1, t + h, T, apex)
        pm, vm, _ = swing_reference(p0, p1, t - h, T, apex)
        _, v, a = swing_reference(p0, p1, t, T, apex)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-4)


def test_swing_replan_is_the_quintic_of_its_boundary_conditions():
    """One re-planned tick against the quintic solved by numpy from its six boundary
    conditions (measured position, velocity and last acceleration; the target at rest), and
    ticks tracked exactly land on the target at the end with no speed; the cap bounds the
    acceleration."""
    p, v, a0, p1 = np.array([0.0, 0.1]), np.array([0.8, -0.2]), np.array([3.0, 1.0]), \
        np.array([0.35, -0.05])
    T, dt = 0.3, 0.001
    A = np.array([[T**k if k >= 0 else 0 for k in range(6)],
                  [k * T**(k - 1) if k >= 1 else 0 for k in range(6)],
                  [k * (k - 1) * T**(k - 2) if k >= 2 else 0 for k in range(6)]], float)
    rows = np.vstack([[[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0]], A])
    for ax in range(2):
        c = np.linalg.solve(rows, [p[ax], v[ax], a0[ax], p1[ax], 0.0, 0.0])
        acc_dt = sum(k * (k - 1) * c[k] * dt**(k - 2) for k in range(2, 6))
        _, _, a = swing_replan(jnp.asarray(p), jnp.asarray(v), jnp.asarray(a0),
                               jnp.asarray(p1), T, dt, 1e4)
        assert float(a[ax]) == pytest.approx(acc_dt, rel=1e-9)
    step = jax.jit(lambda p, v, a, T: swing_replan(p, v, a, jnp.asarray(p1), T, dt, 1e4))
    x, xd, xa = jnp.asarray(p), jnp.asarray(v), jnp.asarray(a0)
    for k in range(int(round(T / dt))):
        x, xd, xa = step(x, xd, xa, T - k * dt)
    np.testing.assert_allclose(np.asarray(x), p1, atol=1e-5)
    np.testing.assert_allclose(np.asarray(xd), 0.0, atol=1e-3)
    _, _, a = swing_replan(jnp.asarray(p), jnp.asarray(v), jnp.asarray(a0), jnp.asarray(p1),
                           0.05, dt, 20.0)
    assert float(jnp.linalg.norm(a)) == pytest.approx(20.0, rel=1e-9)


def _walk(m, ctl, v_ref, n_ticks):
    """``n_ticks`` of walking in plain MuJoCo from the stance keyframe, asserting no fall.
    Returns (the jitted step, the final controller state, the final MjData, the base
    positions [n_ticks, 3])."""
    step = jax.jit(lambda s, q, v: ctl.step(s, q, v, v_ref))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, ctl.info.stance_key_id)
    state = ctl.init(jnp.asarray(d.qpos), jnp.asarray(d.qvel))
    x = []
    for _ in range(n_ticks):
        state, tau, _ = step(state, jnp.asarray(d.qpos), jnp.asarray(d.qvel))
        d.ctrl[ctl.info.actuator_ids] = np.asarray(tau)
        mujoco.mj_step(m, d)
        x.append(d.qpos[:3].copy())
        assert d.qpos[2] > 0.85, "fell"
    return step, state, d, np.array(x)


@pytest.mark.slow
def test_walks_forward_in_plain_mujoco():
    """2 s of walking at 0.3 m/s in plain MuJoCo from the stance keyframe: no fall, and the
    base advances at the reference speed (within 20 %) over the last 1.25 s (two steps)."""
    m = load_model()
    _, _, _, x = _walk(m, WalkingController(m), jnp.array([0.3, 0.0]), 2000)
    speed = (x[-1, 0] - x[749, 0]) / 1.25
    assert abs(speed - 0.3) <= 0.06, speed


def _walking_state():
    """(controller, v_ref, jitted baseline step, controller state, MjData) after 0.3 s of
    walking in plain MuJoCo: the first single support (0.05 to 0.39 s)."""
    m = load_model()
    ctl = WalkingController(m)
    v_ref = jnp.array([0.3, 0.0])
    step, state, d, _ = _walk(m, ctl, v_ref, 300)
    assert bool(state.planner.in_ss)
    return ctl, v_ref, step, state, d


def test_wbc_targets_are_the_inputs_of_step():
    """On a walking state, ``wbc_targets`` gives the WBC exactly the inputs of ``step``:
    solving them reproduces step's torques."""
    ctl, v_ref, step, state, d = _walking_state()
    q, qd = jnp.asarray(d.qpos), jnp.asarray(d.qvel)
    _, tau_step, _ = step(state, q, qd)
    solve = jax.jit(lambda s, q, v: wbc_jax.solve_wbc(ctl.wbc_cfg, *ctl.wbc_targets(s, q, v, v_ref),
                                                ctl.tau_max))
    out = solve(state, q, qd)
    assert int(out.status) == 0
    np.testing.assert_allclose(np.asarray(out.tau), np.asarray(tau_step), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="params"):
        ctl.wbc_targets(state, q, qd, v_ref, mode="parametrised")


@pytest.mark.slow
def test_modes_agree_where_they_must_on_a_pushed_state():
    """On a walking state with a push added, the controller modes agree where they must
    (below); five controller steps in one program (a long compile)."""
    ctl, v_ref, _, state, d = _walking_state()
    q, qd = jnp.asarray(d.qpos), jnp.asarray(d.qvel)
    # the modes on a pushed state (0.8 m/s forward and 0.6 m/s to the left added to the base's
    # velocity): with the nominal step parameters, parametrised_qp is the baseline (its QP
    # adapts the timing), and parametrised pins the remaining time to the nominal one; a
    # schedule outside its window is the nominal parameters, inside it its own
    pcfg = ctl.planner_cfg
    nominal = StepParams(f_hz=jnp.asarray(pcfg.f_nom_hz), r_ss=jnp.asarray(pcfg.r_ss_nom),
                         theta_rad=jnp.asarray(0.0))
    qd_pushed = qd.at[0].add(0.8).at[1].add(0.6)

    t = float(state.t_s)
    sched_on = StepSchedule(f_hz=jnp.asarray(2.2), r_ss=jnp.asarray(0.7),
                            theta_rad=jnp.asarray(0.5), t_start_s=jnp.asarray(t - 0.1),
                            t_end_s=jnp.asarray(t + 0.1))
    sched_off = sched_on.replace(t_start_s=jnp.asarray(t + 0.1), t_end_s=jnp.asarray(t + 0.2))

    @jax.jit
    def runs(s, q, v):
        out = [ctl.step(s, q, v, v_ref, mode=mode, params=None if mode == "baseline"
                        else nominal)[2] for mode in ("baseline", "parametrised_qp",
                                                      "parametrised")]
        s_step = s.replace(xi_step_W=jnp.asarray([0.05, 0.0], s.xi_step_W.dtype))  # eta = 1
        return out + [ctl.step(s, q, v, v_ref, mode="parametrised_qp", params=sched_off)[2],
                      ctl.step(s_step, q, v, v_ref, mode="parametrised_qp", params=sched_on)[2]]

    infos = runs(state, q, qd_pushed)
    base, hybrid, paper, off = (i.refs for i in infos[:4])
    assert float(jnp.linalg.norm(base.xi_step_W)) > 0.02
    for a, b in zip(jax.tree.leaves(base), jax.tree.leaves(hybrid), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert abs(float(base.T_rem_s) - float(base.T_rem_nom_s)) > 0.01
    np.testing.assert_allclose(float(paper.T_rem_s), float(paper.T_rem_nom_s), atol=1e-6)
    for a, b in zip(jax.tree.leaves(hybrid), jax.tree.leaves(off), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    on = infos[4]  # inside the window, with eta = 1: the schedule's own parameters
    assert float(on.eta) == 1.0
    np.testing.assert_allclose([float(on.f_hz), float(on.r_ss), float(on.theta_rad)],
                               [2.2, 0.7, 0.5], rtol=1e-6)



def test_configs_take_the_models_figures():
    """The planner and the WBC are built from the model's figures (robot.RobotInfo), and the
    planner library's own defaults agree with them (within 1 mm, 0.1 %), so they cannot
    drift apart."""
    m = load_model()
    info = RobotInfo.from_model(m)
    pc, wc = default_planner_config(info), default_wbc_config(info)
    assert pc.com_height_m == info.com_height_m == wc.com_height_m
    assert pc.gravity_mps2 == info.gravity_mps2 == wc.gravity_mps2 == -m.opt.gravity[2]
    assert pc.dt_s == info.timestep_s == m.opt.timestep
    for cfg in (pc, wc):
        assert (cfg.foot_half_length_m, cfg.foot_half_width_m) == (
            info.foot_half_length_m, info.foot_half_width_m)
    assert pc.lateral_line_gain == WALKING_GAIT["lateral_line_gain"]
    assert default_planner_config(info, K_xi=2.0).K_xi == 2.0
    bare = planner_jax.PlannerConfig()
    assert abs(bare.com_height_m - info.com_height_m) <= 1e-3
    assert bare.gravity_mps2 == pytest.approx(info.gravity_mps2, rel=1e-3)
    assert abs(bare.foot_half_length_m - info.foot_half_length_m) <= 1e-3
    assert abs(bare.foot_half_width_m - info.foot_half_width_m) <= 1e-3
    ctl = WalkingController(m)
    assert ctl.planner_cfg == pc and ctl.wbc_cfg == wc
    assert ctl.com_height_ref_m == info.com_height_m
    assert ctl.dyn_model.leg_capsules == (wc.leg_clear_m is not None)
    with pytest.raises(ValueError, match="swing_apex_m"):
        ControllerConfig(swing_apex_m=-0.1)
    with pytest.raises(ValueError, match="com_height_ref_m"):
        ControllerConfig(com_height_ref_m=3.0)
