"""controller: swing-trajectory formulas, and walking at 0.3 m/s in plain MuJoCo."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from kangaroo_mjx import planner_jax
from kangaroo_mjx.controller import (
    WALKING_GAIT,
    ControllerConfig,
    WalkingController,
    crossing_fraction,
    crossing_lag,
    default_planner_config,
    default_wbc_config,
    pass_plan,
    swing_apex,
    swing_reference,
    swing_reference_around,
    swing_reference_lagged,
    swing_replan,
)
from kangaroo_mjx.robot import RobotInfo, load_model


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


def _replanned(ref, targets, taus, dt, v_max):
    """The re-planned reference tick by tick: [ticks, 3, 2]."""
    step = jax.jit(lambda r, p1, tau: swing_replan(r, p1, tau, dt, v_max))
    out = []
    for p1, tau in zip(targets, taus, strict=True):
        ref = step(ref, jnp.asarray(p1), jnp.asarray(tau))
        out.append(np.asarray(ref))
    return np.array(out)


def test_swing_replan_is_the_quintic_for_a_fixed_target_and_time():
    """Re-planned every tick toward a fixed target with the remaining time counting down, the
    reference is swing_reference's rest-to-rest quintic (its horizontal part)."""
    dt, T = 1e-3, 0.4
    p0, p1 = jnp.array([0.0, 0.1]), jnp.array([0.25, -0.05])
    n = int(round(T / dt))
    ref0 = jnp.zeros((3, 2)).at[0].set(p0)
    got = _replanned(ref0, [p1] * n, [T - k * dt for k in range(n)], dt, 10.0)
    for k in (0, 99, 200, 350, n - 1):
        p, v, a = swing_reference(p0, p1, (k + 1) * dt, T, 0.06)
        np.testing.assert_allclose(got[k, 0], p[:2], atol=1e-9)
        np.testing.assert_allclose(got[k, 1], v[:2], atol=1e-7)
        np.testing.assert_allclose(got[k, 2], a[:2], atol=1e-4)


def test_swing_replan_stays_continuous_and_caps_the_reach():
    dt = 1e-3
    p0 = jnp.array([0.0, 0.1])
    ref0 = jnp.zeros((3, 2)).at[0].set(p0)
    # the target jumps 0.15 m sideways and the swing is cut from 0.4 s to 0.3 s at 0.2 s:
    # the lift-off based reference jumps, the re-planned one moves on smoothly and lands on
    # the new target at rest
    n1, n2 = 200, 100
    targets = [jnp.array([0.25, 0.1])] * n1 + [jnp.array([0.25, -0.05])] * n2
    taus = [0.4 - k * dt for k in range(n1)] + [0.1 - k * dt for k in range(n2)]
    got = _replanned(ref0, targets, taus, dt, 10.0)
    step_sizes = np.linalg.norm(np.diff(got[:, 0], axis=0), axis=1)
    speeds = np.linalg.norm(got[:, 1], axis=1)
    assert (step_sizes <= 1.01 * np.maximum(speeds[1:], speeds[:-1]) * dt + 1e-9).all()
    np.testing.assert_allclose(got[-1, 0], [0.25, -0.05], atol=1e-6)
    np.testing.assert_allclose(got[-1, 1], 0.0, atol=1e-9)
    before = swing_reference(p0, targets[0], n1 * dt, 0.4, 0.06)[0][:2]
    after = swing_reference(p0, targets[-1], (n1 + 1) * dt, 0.3, 0.06)[0][:2]
    assert float(jnp.linalg.norm(after - before)) > 0.05  # the jump the re-planning avoids
    # a target 0.5 m away with 0.2 s left from rest, the peak speed capped at 2 m/s: the
    # reference never runs faster, lands at rest short of the target, and at least as far as
    # one rest-to-rest quintic at the cap (2 * 0.2 / 1.875 m; the reach is taken again from
    # each tick's position)
    n = 200
    got = _replanned(ref0, [jnp.array([0.5, 0.1])] * n, [0.2 - k * dt for k in range(n)], dt,
                     2.0)
    assert np.linalg.norm(got[:, 1], axis=1).max() <= 2.0 * (1 + 1e-6)
    np.testing.assert_allclose(got[-1, 1], 0.0, atol=1e-9)
    assert 2.0 * 0.2 / 1.875 <= got[-1, 0, 0] < 0.5
    np.testing.assert_allclose(got[-1, 0, 1], 0.1, atol=1e-12)


def test_lagged_swing_reference():
    """The lagged swing: lag 0 is the straight reference; with a lag the lateral (heading
    frame) motion has not started at s < lag and the forward one is done at s > 1 - lag; the
    endpoints, the apex and the derivatives (central differences) hold at any heading."""
    yaw = 0.7
    c, s = np.cos(yaw), np.sin(yaw)
    ex, ey = np.array([c, s]), np.array([-s, c])
    p0 = jnp.asarray(np.array([0.3, -0.2]) - 0.15 * ex + 0.2 * ey)
    p1 = jnp.asarray(np.array([0.3, -0.2]) + 0.25 * ex - 0.1 * ey)
    T, apex = 0.4, 0.06
    for t in (0.0, 0.05, 0.2, 0.33, T):
        for x, y in zip(swing_reference(p0, p1, t, T, apex),
                        swing_reference_lagged(p0, p1, t, T, apex, yaw, 0.0), strict=True):
            np.testing.assert_allclose(y, x, atol=1e-12)
    lag = 0.4
    p, v, _ = swing_reference_lagged(p0, p1, 0.0, T, apex, yaw, lag)
    np.testing.assert_allclose(p, [*p0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    p, v, _ = swing_reference_lagged(p0, p1, T, T, apex, yaw, lag)
    np.testing.assert_allclose(p, [*p1, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    assert float(swing_reference_lagged(p0, p1, T / 2, T, apex, yaw, lag)[0][2]) == (
        pytest.approx(apex))
    d = np.asarray(p1 - p0)
    for t in (0.05, 0.15):  # s < lag: no lateral motion yet
        p = np.asarray(swing_reference_lagged(p0, p1, t, T, apex, yaw, lag)[0][:2])
        assert abs((p - np.asarray(p0)) @ ey) < 1e-12
        assert (p - np.asarray(p0)) @ ex > 0.0
    p = np.asarray(swing_reference_lagged(p0, p1, 0.25, T, apex, yaw, lag)[0][:2])
    assert (p - np.asarray(p0)) @ ex == pytest.approx(d @ ex, abs=1e-12)  # forward done
    h = 1e-6
    for t in (0.1, 0.17, 0.27, 0.35):
        pp, vp, _ = swing_reference_lagged(p0, p1, t + h, T, apex, yaw, lag)
        pm, vm, _ = swing_reference_lagged(p0, p1, t - h, T, apex, yaw, lag)
        _, v, a = swing_reference_lagged(p0, p1, t, T, apex, yaw, lag)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=2e-4)


def test_crossing_lag_ramps_with_the_target_across_the_stance_foot():
    """0 for a target on the swing foot's side beyond clear, lag_max across it, linear
    between, mirrored for the two swing feet, in the heading frame."""
    yaw = -0.5
    ey = np.array([-np.sin(yaw), np.cos(yaw)])
    p_st = jnp.array([1.0, 2.0])
    kw = dict(lag_max=0.4, clear_m=0.15, ramp_m=0.05)
    for swing_left, sigma in ((True, 1.0), (False, -1.0)):
        for y, want in ((0.3, 0.0), (0.15, 0.0), (0.125, 0.2), (0.1, 0.4), (-0.2, 0.4)):
            p1 = p_st + jnp.asarray(sigma * y * ey + 0.2 * np.array([np.cos(yaw),
                                                                     np.sin(yaw)]))
            got = float(crossing_lag(p1, p_st, jnp.asarray(swing_left), yaw, **kw))
            assert got == pytest.approx(want, abs=1e-9), (swing_left, y)


def test_swing_apex_rises_for_a_target_or_lift_off_at_the_stance_foot():
    """The apex is swing_apex_m while both the lift-off point and the target are clear of the
    stance foot's line, swing_cross_apex_m when either is across it, linear in between
    (the less clear point counts), and swing_apex_m always when swing_cross_apex_m is None."""
    yaw = 0.4
    ex = np.array([np.cos(yaw), np.sin(yaw)])
    ey = np.array([-np.sin(yaw), np.cos(yaw)])
    p_st = np.array([0.2, -0.1])
    cfg = ControllerConfig(swing_apex_m=0.06, swing_cross_apex_m=0.14, swing_cross_clear_m=0.15,
                           swing_cross_ramp_m=0.05)
    for swing_left, sigma in ((True, 1.0), (False, -1.0)):
        def at(y, x=0.0, sigma=sigma):  # a point y to the swing side of the stance foot
            return jnp.asarray(p_st + sigma * y * ey + x * ex)

        def apex(p0, p1, cfg=cfg, swing_left=swing_left):
            return float(swing_apex(cfg, p0, p1, jnp.asarray(p_st), jnp.asarray(swing_left),
                                    yaw))

        clear, across, half = at(0.29, -0.25), at(-0.2, 0.2), at(0.125, 0.2)
        assert apex(clear, at(0.3, 0.25)) == pytest.approx(0.06)
        assert apex(clear, across) == pytest.approx(0.14)
        assert apex(across, at(0.3, 0.25)) == pytest.approx(0.14)  # the step back out
        assert apex(clear, half) == pytest.approx(0.10)
        assert apex(half, across) == pytest.approx(0.14)
        assert float(crossing_fraction(half, jnp.asarray(p_st), jnp.asarray(swing_left), yaw,
                                       0.15, 0.05)) == pytest.approx(0.5)
        off = ControllerConfig(swing_apex_m=0.06)
        assert apex(clear, across, cfg=off) == 0.06
    with pytest.raises(ValueError, match="swing_cross_apex_m"):
        ControllerConfig(swing_cross_apex_m=0.7)


def test_crossing_lag_is_zero_in_the_unrotated_region():
    """With the default settings neither the lag nor the path around touches a step of the
    unrotated region (the baseline's): every corner of footstep 1's box gives 0 (from a
    lift-off point on the swing foot's side), for either swing foot and any
    heading; the region turned by 90 deg toward the stance foot holds targets with the full
    lag."""
    pcfg = default_planner_config(RobotInfo.from_model(load_model()))
    cc = ControllerConfig()
    kw = dict(lag_max=0.4, clear_m=cc.swing_cross_clear_m, ramp_m=cc.swing_cross_ramp_m)
    p_st = jnp.array([0.4, -0.3])
    for swing_left in (True, False):
        lb, ub = planner_jax.region_bounds(pcfg, jnp.asarray(swing_left), jnp.float64)
        corners = [(x, y) for x in (lb[0, 0], ub[0, 0]) for y in (lb[0, 1], ub[0, 1])]
        for yaw in (0.0, 0.8, -2.0):
            c, s = np.cos(yaw), np.sin(yaw)
            R = np.array([[c, -s], [s, c]])
            sign = 1.0 if swing_left else -1.0
            p0 = p_st + jnp.asarray(R @ np.array([-0.25, sign * 0.29]))  # lift-off, own side
            for d in corners:
                p1 = p_st + jnp.asarray(R @ np.asarray(d, float))
                assert float(crossing_lag(p1, p_st, jnp.asarray(swing_left), yaw, **kw)) == 0.0
                assert float(pass_plan(p0, p1, p_st, jnp.asarray(swing_left), yaw, 0.26,
                                       kw["clear_m"], kw["ramp_m"])[1]) == 0.0
            # turned by 90 deg toward the stance foot: the far outer corner lies across it
            sign = 1.0 if swing_left else -1.0
            Rt = R @ np.array([[0.0, sign], [-sign, 0.0]])
            d = (float(ub[0, 0]), float(ub[0, 1] if swing_left else lb[0, 1]))
            p1 = p_st + jnp.asarray(Rt @ np.asarray(d))
            assert float(crossing_lag(p1, p_st, jnp.asarray(swing_left), yaw, **kw)) == (
                pytest.approx(0.4))


def test_swing_reference_around_endpoints_pass_point_and_derivatives():
    """The path around: window 1 is the straight reference; with window 0.5 it starts and ends
    at rest on the lift-off point and the target, reaches the pass point (heading frame, from
    the stance foot) when half its sideways motion is done and stays within 1 % of the way
    to it (1.2 %) while the middle 40 % of that motion happens; the derivatives are the time
    derivatives (central differences) at any heading."""
    yaw = -0.6
    c, s = np.cos(yaw), np.sin(yaw)
    ex, ey = np.array([c, s]), np.array([-s, c])
    p_st = np.array([0.4, 0.1])
    p0 = jnp.asarray(p_st - 0.25 * ex + 0.29 * ey)
    p1 = jnp.asarray(p_st + 0.10 * ex - 0.20 * ey)
    T, apex, x_pass = 0.3, 0.06, 0.26
    args = (yaw, x_pass, jnp.asarray(p_st))
    for t in (0.0, 0.04, 0.15, 0.22, T):
        for x, y in zip(swing_reference(p0, p1, t, T, apex),
                        swing_reference_around(p0, p1, t, T, apex, *args, 1.0), strict=True):
            np.testing.assert_allclose(y, x, atol=1e-12)
    w = 0.5
    p, v, _ = swing_reference_around(p0, p1, 0.0, T, apex, *args, w)
    np.testing.assert_allclose(p, [*p0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    p, v, _ = swing_reference_around(p0, p1, T, T, apex, *args, w)
    np.testing.assert_allclose(p, [*p1, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    p = np.asarray(swing_reference_around(p0, p1, T / 2, T, apex, *args, w)[0])
    assert (p[:2] - p_st) @ ex == pytest.approx(x_pass, abs=1e-12)
    assert (p[:2] - np.asarray(p0)) @ ey == pytest.approx(-0.49 / 2, abs=1e-12)
    assert p[2] == pytest.approx(apex)
    way = max(x_pass - (-0.25), x_pass - 0.10)
    for t in np.linspace(0.0, T, 301):
        q = np.asarray(swing_reference_around(p0, p1, t, T, apex, *args, w)[0][:2]) - p_st
        done = (0.29 - q @ ey) / 0.49  # fraction of the sideways motion
        if 0.3 <= done <= 0.7:
            assert abs(q @ ex - x_pass) <= 0.012 * way, t
    h = 1e-6
    for t in (0.03, 0.1, 0.16, 0.21, 0.27):
        pp, vp, _ = swing_reference_around(p0, p1, t + h, T, apex, *args, w)
        pm, vm, _ = swing_reference_around(p0, p1, t - h, T, apex, *args, w)
        _, v, a = swing_reference_around(p0, p1, t, T, apex, *args, w)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=5e-4)


def test_pass_plan_point_and_weight():
    """From a lift-off point clearly on one side the pass point lies on the target's side fore
    or aft, from one in line with the stance foot on its own side, at least pass_x from the
    stance foot; the weight is 1 for a swing from one side to the other or from or to a point
    in line, 0 with both points clearly on one side, for either swing foot at any heading."""
    yaw = 0.9
    ex = np.array([np.cos(yaw), np.sin(yaw)])
    ey = np.array([-np.sin(yaw), np.cos(yaw)])
    p_st = np.array([-0.3, 0.5])
    kw = dict(clear_m=0.15, ramp_m=0.05)
    for swing_left, sigma in ((True, 1.0), (False, -1.0)):
        def at(x, y, sigma=sigma):  # x ahead, y toward the swing foot's side [m]
            return jnp.asarray(p_st + x * ex + sigma * y * ey)

        def both(p0, p1, swing_left=swing_left):
            a = (p0, p1, jnp.asarray(p_st), jnp.asarray(swing_left), yaw)
            return tuple(float(v) for v in pass_plan(*a, 0.26, **kw))

        own, own_ahead = at(-0.25, 0.29), at(0.3, 0.3)
        assert both(own, at(0.10, -0.2)) == pytest.approx((0.26, 1.0))   # across, close ahead
        assert both(own, at(0.40, -0.2)) == pytest.approx((0.40, 1.0))   # across, far ahead
        assert both(own, at(-0.1, -0.2)) == pytest.approx((-0.26, 1.0))  # across, behind
        assert both(own, at(0.18, 0.0)) == pytest.approx((0.26, 1.0))    # in line, ahead
        assert both(at(0.35, -0.2), own) == pytest.approx((-0.26, 1.0))  # back out, from ahead
        # from in line behind: out sideways first, to either side
        assert both(at(-0.24, 0.02), own_ahead) == pytest.approx((-0.26, 1.0))
        assert both(at(-0.3, -0.05), at(0.3, -0.3)) == pytest.approx((-0.3, 1.0))
        assert both(own, own_ahead)[1] == 0.0
        assert both(at(-0.2, -0.2), at(0.3, -0.25))[1] == 0.0           # both across
        assert both(own, at(0.2, 0.125))[1] == pytest.approx(0.5)
        # half clear of the band: halfway between the two pass points (0.26 and -0.26)
        assert both(at(-0.25, 0.125), at(0.2, -0.3))[0] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="swing_pass_x_m"):
        ControllerConfig(swing_pass_x_m=0.0)
    with pytest.raises(ValueError, match="swing_pass_window"):
        ControllerConfig(swing_pass_window=0.1)


def _two_ankle_caps():
    """A MuJoCo model of two mocap ankle caps shaped as the Kangaroo's, along x, and the cap
    axis' height above the sole [m]."""
    m = load_model()
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "leg_left_foot_cap")
    r, half = (float(x) for x in m.geom_size[gid, :2])
    cap = (f'<geom type="capsule" size="{r} {half}" euler="0 90 0" '
           'contype="0" conaffinity="0"/>')
    xml = ('<mujoco><worldbody>'
           f'<body name="a" mocap="true">{cap}</body><body name="b" mocap="true">{cap}</body>'
           '</worldbody></mujoco>')
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    sole = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "leg_left_foot_col")
    z_cap = float(d.geom_xpos[gid, 2] - (d.geom_xpos[sole, 2] - m.geom_size[sole, 2]))
    mc = mujoco.MjModel.from_xml_string(xml)
    return mc, mujoco.MjData(mc), z_cap


def test_path_around_keeps_the_ankle_caps_apart_where_the_straight_path_does_not():
    """Two swings of a left foot past the stance foot at the origin: a cross-over step from
    0.25 m behind to 0.1 m ahead and 0.2 m across, and a swing from in line 0.24 m behind the
    stance foot (the caps 0.01 m apart end to end) to 0.3 m ahead and 0.3 m across. The ankle
    caps (capsules of the model's size, along the feet, the swing one carried at the swing
    reference's height) overlap on the straight and the lagged paths (MuJoCo's
    mj_geomDistance) and stay apart on the path around: more than 3 cm in the first swing, at
    least the gap they start with in the second."""
    mc, dc, z_cap = _two_ankle_caps()
    p_st, left = jnp.array([0.0, 0.0]), jnp.asarray(True)
    T, apex = 0.3, 0.06

    def closest(path):
        dmin = np.inf
        for t in np.linspace(0.0, T, 151):
            p = np.asarray(path(t)[0])
            dc.mocap_pos[0] = [0.0, 0.0, z_cap]
            dc.mocap_pos[1] = [p[0], p[1], p[2] + z_cap]
            mujoco.mj_forward(mc, dc)
            dmin = min(dmin, mujoco.mj_geomDistance(mc, dc, 0, 1, 1.0, None))
        return dmin

    for p0, p1, want in (((-0.25, 0.29), (0.10, -0.20), 0.03), ((-0.24, 0.0), (0.3, -0.3), 0.009)):
        p0, p1 = jnp.asarray(p0), jnp.asarray(p1)
        x_pass, weight = pass_plan(p0, p1, p_st, left, 0.0, 0.26, 0.15, 0.05)
        assert float(weight) == 1.0
        lag = crossing_lag(p1, p_st, left, 0.0, 0.4, 0.15, 0.05)
        straight = closest(lambda t, p0=p0, p1=p1: swing_reference(p0, p1, t, T, apex))
        lagged = closest(lambda t, p0=p0, p1=p1, lag=lag: swing_reference_lagged(
            p0, p1, t, T, apex, 0.0, lag))
        around = closest(lambda t, p0=p0, p1=p1, x_pass=x_pass: swing_reference_around(
            p0, p1, t, T, apex, 0.0, x_pass, p_st, 0.5))
        assert straight < 0.0 and lagged < 0.0, (straight, lagged)
        assert around > want, around


def _walk_2s(m, ctl, v_ref, on_tick=None):
    """2 s of walking in plain MuJoCo from the stance keyframe, asserting no fall and the
    base's mean forward speed over the last 1.25 s (two steps) within 20 % of 0.3 m/s;
    ``on_tick(state_before, state, info)`` after each tick. Returns (the jitted step, the
    final controller state, the final MjData)."""
    step = jax.jit(lambda s, q, v: ctl.step(s, q, v, v_ref))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, ctl.info.stance_key_id)
    state = ctl.init(jnp.asarray(d.qpos), jnp.asarray(d.qvel))
    x = []
    for _ in range(2000):
        before = state
        state, tau, info = step(state, jnp.asarray(d.qpos), jnp.asarray(d.qvel))
        if on_tick is not None:
            on_tick(before, state, info)
        d.ctrl[ctl.info.actuator_ids] = np.asarray(tau)
        mujoco.mj_step(m, d)
        x.append(d.qpos[:3].copy())
        assert d.qpos[2] > 0.85, "fell"
    x = np.array(x)
    speed = (x[-1, 0] - x[749, 0]) / 1.25
    print(f"mean forward speed over 0.75-2.0 s: {speed:.3f} m/s")
    assert abs(speed - 0.3) <= 0.06, speed
    return step, state, d


def test_walks_forward_in_plain_mujoco():
    """2 s of walking at 0.3 m/s in plain MuJoCo from the stance keyframe: no fall, and the
    base advances at the reference speed (within 20 %) over the last 1.25 s (two steps).
    At the end, ``wbc_targets`` gives the WBC exactly the inputs of ``step``: solving them
    reproduces step's torques."""
    from kangaroo_mjx import wbc_jax

    m = load_model()
    ctl = WalkingController(m)
    v_ref = jnp.array([0.3, 0.0])
    step, state, d = _walk_2s(m, ctl, v_ref)

    q, qd = jnp.asarray(d.qpos), jnp.asarray(d.qvel)
    _, tau_step, _ = step(state, q, qd)
    solve = jax.jit(lambda s, q, v: wbc_jax.solve_wbc(ctl.wbc_cfg, *ctl.wbc_targets(s, q, v, v_ref),
                                                ctl.tau_max))
    out = solve(state, q, qd)
    assert int(out.status) == 0
    np.testing.assert_allclose(np.asarray(out.tau), np.asarray(tau_step), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="params"):
        ctl.wbc_targets(state, q, qd, v_ref, mode="parametrised")

    # the modes on a pushed state (0.6 m/s added to the base's lateral velocity): with the
    # nominal step parameters, parametrised_qp is the baseline (its QP adapts the timing), and
    # parametrised pins the remaining time to the nominal one
    from kangaroo_mjx.controller import StepParams

    pcfg = ctl.planner_cfg
    nominal = StepParams(f_hz=jnp.asarray(pcfg.f_nom_hz), r_ss=jnp.asarray(pcfg.r_ss_nom),
                         theta_rad=jnp.asarray(0.0))
    qd_pushed = qd.at[1].add(0.6)

    @jax.jit
    def three(s, q, v):
        return [ctl.step(s, q, v, v_ref, mode=mode, params=None if mode == "baseline"
                         else nominal)[2].refs
                for mode in ("baseline", "parametrised_qp", "parametrised")]

    base, hybrid, paper = three(state, q, qd_pushed)
    assert float(jnp.linalg.norm(base.xi_step_W)) > 0.02
    for a, b in zip(jax.tree.leaves(base), jax.tree.leaves(hybrid), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert abs(float(base.T_rem_s) - float(base.T_rem_nom_s)) > 0.01
    np.testing.assert_allclose(float(paper.T_rem_s), float(paper.T_rem_nom_s), atol=1e-6)



def test_walks_with_the_replanned_swing_reference():
    """With ControllerConfig.swing_speed_max_mps and swing_reach_mps the controller walks at
    0.3 m/s in plain MuJoCo as with the defaults (no fall, the speed within 20 %); at every
    lift-off its swing reference starts at the lift-off point at rest; in single support the
    plan leaves the swing at least the time to reach the last planned footstep from the
    measured sole (1.875 d / v, up to T_ss_max)."""
    m = load_model()
    ctl = WalkingController(m, cfg=ControllerConfig(swing_speed_max_mps=2.0,
                                                    swing_reach_mps=1.5))
    pcfg = ctl.planner_cfg
    count = dict(liftoffs=0, bound_met=0)
    speeds = []

    def check(before, state, info):
        ps = before.planner
        if bool(ps.in_ss):
            p_sw = np.asarray(info.p_sole_W)[0 if bool(ps.swing_left) else 1, :2]
            need = 1.875 * np.linalg.norm(np.asarray(ps.footsteps_W[0]) - p_sw) / 1.5
            need = min(need, pcfg.T_ss_max_s - float(ps.t_phase_s))
            assert float(info.refs.T_rem_s) >= need - 1e-6
            count["bound_met"] += 1
        if bool(info.liftoff):
            count["liftoffs"] += 1
            np.testing.assert_allclose(np.asarray(state.swing_ref_W[0]),
                                       np.asarray(state.planner.p_trail_W), atol=1e-12)
            np.testing.assert_array_equal(np.asarray(state.swing_ref_W[1:]), 0.0)
        speeds.append(float(jnp.linalg.norm(state.swing_ref_W[1])))

    _walk_2s(m, ctl, jnp.array([0.3, 0.0]), check)
    assert count["liftoffs"] >= 2 and count["bound_met"] > 500
    assert 0.3 < max(speeds) <= 2.0 * 1.05  # the feet swing, and no faster than the cap
    with pytest.raises(ValueError, match="swing_reach_mps"):
        ControllerConfig(swing_reach_mps=-1.0)
    with pytest.raises(ValueError, match="swing_speed_max_mps"):
        ControllerConfig(swing_speed_max_mps=2.0, swing_pass_x_m=0.26)
    with pytest.raises(ValueError, match="swing_speed_max_mps"):
        ControllerConfig(swing_speed_max_mps=0.0)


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
