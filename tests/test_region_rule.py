"""region_rule: the capture-region rule against a direct geometric reference (the distance of a
point to the turned rectangle's four edges, in the world of the heading frame), its theta = 0
case, and its errors."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from kangaroo_mjx import config
from kangaroo_mjx.envs.push_recovery import OBS_NAMES
from kangaroo_mjx.planner_jax import PlannerConfig
from kangaroo_mjx.region_rule import CaptureRegionRule, RegionRuleConfig, rule_theta, theta_grid_deg

I = {n: i for i, n in enumerate(OBS_NAMES)}
PC = PlannerConfig()
FREE = RegionRuleConfig(path_clear_x_m=0.0)  # no path keep-out: the plain geometric rule


def _obs(swing_left, in_ss, T_rem, com_xy, v_xy):
    o = np.zeros(len(OBS_NAMES))
    o[I["swing_left"]] = 1.0 if swing_left else -1.0
    o[I["in_ss"]] = 1.0 if in_ss else -1.0
    o[I["T_rem_s"]] = T_rem
    o[I["com_x_H"]], o[I["com_y_H"]] = com_xy
    o[I["v_base_x_H"]], o[I["v_base_y_H"]] = v_xy
    return o


def _random_obs(rng, n, *, com_y, toward_swing, v_max):
    """[n, 25] observations: random swing foot and phase, T_rem in [0, 0.3] s, CoM x in
    [-0.05, 0.15] m and y in ``com_y`` (signed toward the swing foot's side if
    ``toward_swing``), base velocity in [-v_max, v_max]^2 m/s."""
    obs = []
    for _ in range(n):
        left = bool(rng.integers(2))
        sign = (1.0 if left else -1.0) if toward_swing else 1.0
        obs.append(_obs(left, bool(rng.integers(2)), rng.uniform(0, 0.3),
                        (rng.uniform(-0.05, 0.15), sign * rng.uniform(*com_y)),
                        rng.uniform(-v_max, v_max, 2)))
    return np.stack(obs)


def _capture_point(o):
    """The DCM at the phase's end by integrating the pendulum's DCM ODE dxi/dt = xi / b
    (relative to the stance foot) with small explicit steps."""
    b = math.sqrt(PC.com_height_m / PC.gravity_mps2)
    xi = np.array([o[I["com_x_H"]] + b * o[I["v_base_x_H"]],
                   o[I["com_y_H"]] + b * o[I["v_base_y_H"]]])
    T = o[I["T_rem_s"]] + (0.0 if o[I["in_ss"]] > 0 else PC.r_ss_nom / PC.f_nom_hz)
    n = 20000
    for _ in range(n):
        xi = xi + (T / n) * xi / b
    return xi


def _turned_corners(theta, left):
    """The corners (counter-clockwise) of the rectangle of footstep offsets turned by theta."""
    y0, y1 = (PC.step_y_in_m, PC.step_y_out_m) if left else (-PC.step_y_out_m, -PC.step_y_in_m)
    c = np.array([[PC.step_x_min_m, y0], [PC.step_x_max_m, y0], [PC.step_x_max_m, y1],
                  [PC.step_x_min_m, y1]])
    R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    return c @ R.T


def _nearest_on_turned_box(p, theta, left):
    """The point of the turned rectangle nearest p (p itself inside), from its four edges."""
    c = _turned_corners(theta, left)
    inside, best, q = True, np.inf, None
    for k in range(4):
        a, e = c[k], c[(k + 1) % 4]
        t = np.clip(np.dot(p - a, e - a) / np.dot(e - a, e - a), 0.0, 1.0)
        cand = a + t * (e - a)
        if np.linalg.norm(p - cand) < best:
            best, q = np.linalg.norm(p - cand), cand
        inside &= (e - a)[0] * (p - a)[1] - (e - a)[1] * (p - a)[0] >= 0
    return np.asarray(p) if inside else q


def _dist_to_turned_box(p, theta, left):
    """Distance of p to the rectangle of footstep offsets turned by theta (0 inside)."""
    return float(np.linalg.norm(np.asarray(p) - _nearest_on_turned_box(p, theta, left)))


def test_capture_point_inside_the_region_keeps_theta_zero():
    # left swing, CoM just ahead and to the left of the right stance foot, walking pace
    o = _obs(True, True, 0.1, (0.05, 0.12), (0.3, 0.1))
    cp = _capture_point(o)
    assert _dist_to_turned_box(cp, 0.0, True) == 0.0, cp
    th = float(rule_theta(jnp.asarray(o), planner_cfg=PC, theta_max_rad=math.pi / 2,
                          cfg=FREE))
    assert th == 0.0


def test_rule_equals_the_grid_minimum_of_the_geometric_reference(seed=0):
    rng = np.random.default_rng(seed)
    cfg = RegionRuleConfig(path_clear_x_m=0.0, n_angles=25, w_theta_m_per_rad=0.1)
    grid = np.linspace(-math.pi / 2, math.pi / 2, cfg.n_angles)
    # the CoM toward the swing foot's side
    obs = _random_obs(rng, 40, com_y=(0.1, 0.3), toward_swing=True, v_max=0.6)
    th = np.asarray(rule_theta(jnp.asarray(obs), planner_cfg=PC, theta_max_rad=math.pi / 2,
                               cfg=cfg))
    turned = 0
    for o, t in zip(obs, th, strict=True):
        cp = _capture_point(o)
        left = o[I["swing_left"]] > 0
        cost = np.array([_dist_to_turned_box(cp, g, left) + cfg.w_theta_m_per_rad * abs(g)
                         for g in grid])
        # the rule's angle is a minimiser of the reference cost (ties within 1e-6 m)
        assert cost[np.argmin(np.abs(grid - t))] <= cost.min() + 1e-6, (o, t, grid[cost.argmin()])
        turned += t != 0.0
    assert 0 < turned < len(obs)  # the draws cover both cases


def test_a_push_toward_the_stance_side_turns_the_region_across():
    # left swing (right foot in stance), the DCM heading to the right of the stance foot
    o = _obs(True, True, 0.2, (0.05, -0.05), (0.3, -0.6))
    th = float(rule_theta(jnp.asarray(o), planner_cfg=PC, theta_max_rad=math.pi / 2,
                          cfg=FREE))
    assert th < -math.radians(30)
    assert _dist_to_turned_box(_capture_point(o), th, True) < _dist_to_turned_box(
        _capture_point(o), 0.0, True) - 0.1
    # mirrored: right swing, DCM heading left
    o2 = _obs(False, True, 0.2, (0.05, 0.05), (0.3, 0.6))
    th2 = float(rule_theta(jnp.asarray(o2), planner_cfg=PC, theta_max_rad=math.pi / 2,
                           cfg=FREE))
    assert th2 == pytest.approx(-th)


def test_act_keeps_f_and_r_nominal_and_scales_theta():
    assert CaptureRegionRule(config.resolve("learn")).cfg == RegionRuleConfig()
    # the plain rule (its default path keep-out would leave out a swing from the stance foot)
    rule = CaptureRegionRule(config.resolve("learn", overrides=["rule.path_clear_x_m=0"]))
    assert rule.cfg == FREE
    o = np.stack([_obs(True, True, 0.2, (0.05, -0.05), (0.3, -0.6)),
                  _obs(True, True, 0.1, (0.05, 0.12), (0.3, 0.1))])
    a = np.asarray(rule.act(jnp.asarray(o)))
    assert a.shape == (2, 3)
    assert np.all(a[:, :2] == 0.0)
    assert -1.0 <= a[0, 2] < -1 / 3 and a[1, 2] == 0.0
    assert rule.sim_mode == "parametrised_qp"


@pytest.mark.parametrize("kw, msg", [(dict(n_angles=24), "odd"), (dict(n_angles=1), "n_angles"),
                                     (dict(w_theta_m_per_rad=0.0), "w_theta_m_per_rad"),
                                     (dict(margin_m=0.5), "margin_m"),
                                     (dict(theta_limit_rad=2.0), "theta_limit_rad"),
                                     (dict(keep_out_x_m=-0.1), "keep_out_x_m"),
                                     (dict(keep_out_y_m=0.9), "keep_out_y_m"),
                                     (dict(hold_T_rem_s=-0.1), "hold_T_rem_s"),
                                     (dict(path_clear_x_m=-0.1), "path_clear_x_m"),
                                     (dict(path_clear_y_m=0.0), "path_clear_y_m")])
def test_bad_settings_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        RegionRuleConfig(**kw)


def test_theta_limit_caps_the_turn_and_stays_on_the_reference_minimum():
    o = _obs(True, True, 0.25, (0.0, -0.05), (0.2, -0.9))  # the DCM far across: a full turn
    full = float(rule_theta(jnp.asarray(o), planner_cfg=PC, theta_max_rad=math.pi / 2,
                            cfg=FREE))
    cfg = RegionRuleConfig(path_clear_x_m=0.0, theta_limit_rad=math.radians(60))
    capped = float(rule_theta(jnp.asarray(o), planner_cfg=PC, theta_max_rad=math.pi / 2,
                              cfg=cfg))
    assert full < -math.radians(60) and capped == pytest.approx(-math.radians(60), abs=1e-6)
    grid = np.radians(theta_grid_deg(cfg))
    cp = _capture_point(o)
    cost = [_dist_to_turned_box(cp, g, True) + cfg.w_theta_m_per_rad * abs(g) for g in grid]
    assert grid[int(np.argmin(cost))] == pytest.approx(capped, abs=1e-6)


def test_keep_out_leaves_out_turns_whose_target_crosses_close_to_the_stance_foot(seed=0):
    """With a keep-out, the rule's angle minimises the reference cost over theta = 0 and the
    turns whose nearest box point lies outside |x| < keep_out_x, s y < keep_out_y; the draws
    include states where the keep-out changes the angle."""
    rng = np.random.default_rng(seed)
    cfg = RegionRuleConfig(path_clear_x_m=0.0, keep_out_x_m=0.3, keep_out_y_m=0.15)
    grid = np.linspace(-math.pi / 2, math.pi / 2, cfg.n_angles)
    obs = _random_obs(rng, 60, com_y=(-0.2, 0.2), toward_swing=False, v_max=0.8)
    kw = dict(planner_cfg=PC, theta_max_rad=math.pi / 2)
    th = np.asarray(rule_theta(jnp.asarray(obs), cfg=cfg, **kw))
    free = np.asarray(rule_theta(jnp.asarray(obs), cfg=FREE, **kw))
    for o, t in zip(obs, th, strict=True):
        cp = _capture_point(o)
        left = o[I["swing_left"]] > 0
        s = 1.0 if left else -1.0
        cost = []
        for g in grid:
            q = _nearest_on_turned_box(cp, g, left)
            kept_out = abs(q[0]) < 0.3 and s * q[1] < 0.15 and g != 0.0
            cost.append(np.inf if kept_out else _dist_to_turned_box(cp, g, left)
                        + cfg.w_theta_m_per_rad * abs(g))
        cost = np.array(cost)
        assert cost[np.argmin(np.abs(grid - t))] <= cost.min() + 1e-6, (o, t, grid[cost.argmin()])
    assert np.any(th != free) and np.any(th != 0.0)
    # no cross-over at all with a keep-out longer than the region
    no_x = RegionRuleConfig(path_clear_x_m=0.0, keep_out_x_m=1.0)
    none = np.asarray(rule_theta(jnp.asarray(obs), cfg=no_x, **kw))
    for o, t in zip(obs, none, strict=True):
        left = o[I["swing_left"]] > 0
        q = _nearest_on_turned_box(_capture_point(o), t, left)
        assert t == 0.0 or (1.0 if left else -1.0) * q[1] >= 0.15 - 1e-9


def test_hold_keeps_the_previous_theta_late_in_a_single_support():
    """With hold_T_rem_s, a single support with less time left keeps prev_theta (scaled by
    theta_max, capped by theta_limit); earlier, and in double support, the rule chooses."""
    cfg = RegionRuleConfig(path_clear_x_m=0.0, hold_T_rem_s=0.3, theta_limit_rad=math.radians(60))
    kw = dict(planner_cfg=PC, theta_max_rad=math.pi / 2)
    late = _obs(True, True, 0.2, (0.05, -0.05), (0.3, -0.6))  # would turn across
    unheld = RegionRuleConfig(path_clear_x_m=0.0, theta_limit_rad=math.radians(60))
    free = float(rule_theta(jnp.asarray(late), cfg=unheld, **kw))
    assert free < -math.radians(30)
    for prev, want in ((0.0, 0.0), (0.25, math.pi / 8), (-0.9, -math.radians(60))):
        o = late.copy()
        o[I["prev_theta"]] = prev
        assert float(rule_theta(jnp.asarray(o), cfg=cfg, **kw)) == pytest.approx(want, abs=1e-6)
        early = o.copy()
        early[I["T_rem_s"]] = 0.35
        ds = o.copy()
        ds[I["in_ss"]] = -1.0
        for other in (early, ds):
            ref = float(rule_theta(jnp.asarray(other), cfg=unheld, **kw))
            assert float(rule_theta(jnp.asarray(other), cfg=cfg, **kw)) == pytest.approx(ref)


def test_segment_crosses_box_against_dense_sampling():
    """segment_crosses_box against points sampled densely along each segment, including
    segments parallel to an axis and segments with an end inside the rectangle."""
    from kangaroo_mjx.region_rule import segment_crosses_box

    rng = np.random.default_rng(3)
    p0 = rng.uniform(-0.5, 0.5, (3000, 2))
    p1 = rng.uniform(-0.5, 0.5, (3000, 2))
    p1[:300, 0] = p0[:300, 0]  # vertical
    p1[300:600, 1] = p0[300:600, 1]  # horizontal
    p0[600:700] = rng.uniform(-0.05, 0.05, (100, 2))  # starting inside
    got = np.asarray(segment_crosses_box(jnp.asarray(p0), jnp.asarray(p1), 0.23, 0.09))
    t = np.linspace(0.0, 1.0, 20001)[None, :, None]
    pts = p0[:, None] + t * (p1 - p0)[:, None]
    ref = ((np.abs(pts[..., 0]) < 0.23) & (np.abs(pts[..., 1]) < 0.09)).any(1)
    assert 0.2 < ref.mean() < 0.8 and ref[600:700].all()
    np.testing.assert_array_equal(got, ref)


def test_path_keep_out_leaves_out_turns_whose_straight_swing_crosses_the_stance_foot(seed=0):
    """With a path keep-out the rule's angle minimises the reference cost over theta = 0 and
    the turns whose nearest box point the swing sole reaches on a straight segment that stays
    out of |x| < path_clear_x, |y| < path_clear_y (checked by sampling the segment); the draws
    include states where it changes the angle and states where it still crosses."""
    rng = np.random.default_rng(seed)
    cfg = RegionRuleConfig(path_clear_x_m=0.23, path_clear_y_m=0.09)
    grid = np.linspace(-math.pi / 2, math.pi / 2, cfg.n_angles)
    obs = _random_obs(rng, 80, com_y=(-0.2, 0.2), toward_swing=False, v_max=0.8)
    for o in obs:  # the swing sole on its own side, behind or ahead of the stance foot
        s = o[I["swing_left"]]
        o[I["swing_x_H"]] = rng.uniform(-0.45, 0.45)
        o[I["swing_y_H"]] = s * rng.uniform(0.1, 0.35)
    kw = dict(planner_cfg=PC, theta_max_rad=math.pi / 2)
    th = np.asarray(rule_theta(jnp.asarray(obs), cfg=cfg, **kw))
    free = np.asarray(rule_theta(jnp.asarray(obs), cfg=FREE, **kw))
    ts = np.linspace(0.0, 1.0, 4001)[:, None]
    for o, t in zip(obs, th, strict=True):
        cp = _capture_point(o)
        left = o[I["swing_left"]] > 0
        sw = np.array([o[I["swing_x_H"]], o[I["swing_y_H"]]])
        cost = []
        for g in grid:
            q = _nearest_on_turned_box(cp, g, left)
            pts = sw + ts * (q - sw)
            hit = bool(((np.abs(pts[:, 0]) < 0.23) & (np.abs(pts[:, 1]) < 0.09)).any())
            cost.append(np.inf if hit and g != 0.0 else _dist_to_turned_box(cp, g, left)
                        + cfg.w_theta_m_per_rad * abs(g))
        cost = np.array(cost)
        assert cost[np.argmin(np.abs(grid - t))] <= cost.min() + 1e-6, (o, t, grid[cost.argmin()])
    changed = th != free
    assert np.any(changed)
    crossing = [o for o, t in zip(obs, th, strict=True)
                if t != 0.0 and (1.0 if o[I["swing_left"]] > 0 else -1.0) * _nearest_on_turned_box(
                    _capture_point(o), t, o[I["swing_left"]] > 0)[1] < 0.0]
    assert crossing, "no kept turn across the stance foot among the draws"
