"""planner_jax: closed forms against numerical integration, QPs against PIQP, and behaviour."""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kangaroo_mjx import planner_jax as P
from kangaroo_mjx import qp_jax
from kangaroo_mjx.frames import rot2d
from kangaroo_mjx.qp_reference import piqp_solve, rel_err

CFG = P.PlannerConfig()
B = CFG.b_s
V_REF = np.array([0.3, 0.0])
RTOL = 1e-10


def integrate_dcm(xi0, v_of_t, t_end, t_start=0.0):
    """Integrate xi_dot = (xi - v(t)) / b with scipy (forward or backward in time)."""
    sol = solve_ivp(lambda t, x: (x - v_of_t(t)) / B, (t_start, t_end), np.asarray(xi0, float),
                    rtol=RTOL, atol=1e-12, method="DOP853")
    return sol.y[:, -1]


def integrate_waypoints(v_W, T_s, xi1):
    """Integrate through consecutive phases with a linearly interpolated VRP."""
    xi = np.asarray(xi1, float)
    out = [xi]
    for i, T in enumerate(np.asarray(T_s)):
        v0, vT = np.asarray(v_W[i]), np.asarray(v_W[i + 1])
        xi = integrate_dcm(xi, lambda t, v0=v0, vT=vT, T=T: v0 + (vT - v0) * t / T, T)
        out.append(xi)
    return np.array(out)


# ---------------------------------------------------------------------------- shared jit
tick = jax.jit(functools.partial(P.plan_tick, CFG), static_argnames=("adapt_timing",))
problem = jax.jit(functools.partial(P.step_problem, CFG), static_argnames=("adapt_timing",))
solve = jax.jit(functools.partial(qp_jax.solve_box_qp, **dataclasses.asdict(CFG.solver)))


@pytest.fixture(scope="module")
def walking_states():
    """Planner states along 2 s of ideal walking at 0.3 m/s (DCM = reference), float64."""
    s = P.init_state(CFG, [0.02, 0.1469], [0.02, -0.1469], dtype=jnp.float64)
    _, refs = tick(s, jnp.zeros(2), V_REF)
    xi = refs.xi1_des_W
    states, xis = [], []
    for k in range(2000):
        if k % 50 == 0:
            states.append(s)
            xis.append(xi)
        s, refs = tick(s, xi, V_REF)
        xi = refs.xi_ref_W[:2]
    return states, xis


def pick(walking_states, in_ss, swing_left=None, min_t=0.0):
    for s, xi in zip(*walking_states, strict=True):
        if bool(s.in_ss) == in_ss and float(s.t_phase_s) >= min_t and (
                swing_left is None or bool(s.swing_left) == swing_left):
            return s, xi
    raise AssertionError("no such state")


# ---------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("T", [0.08, 0.5, 1.2])
def test_phase_coefficients_vs_ode(T):
    v0, vT, xi0 = np.array([0.1, -0.2]), np.array([0.35, 0.12]), np.array([0.2, 0.05])
    for t in (0.0, 0.3 * T, T):
        a, be, g = (float(c) for c in P.phase_coefficients(t, T, B))
        assert a + be + g == pytest.approx(1.0, abs=1e-12)
        ref = integrate_dcm(xi0, lambda s: v0 + (vT - v0) * s / T, t) if t > 0 else xi0
        np.testing.assert_allclose(a * v0 + be * vT + g * xi0, ref, rtol=RTOL, atol=1e-11)


@pytest.mark.parametrize("T", [0.1, 0.6])
def test_backward_coefficients_vs_ode(T):
    v0, vT, xiT = np.array([0.0, 0.15]), np.array([0.2, -0.15]), np.array([0.3, -0.1])
    a, c, e = (float(x) for x in P.backward_coefficients(T, B))
    assert min(a, c, e) >= 0.0 and a + c + e == pytest.approx(1.0, abs=1e-12)
    ref = integrate_dcm(xiT, lambda s: v0 + (vT - v0) * s / T, 0.0, t_start=T)
    np.testing.assert_allclose(a * v0 + c * vT + e * xiT, ref, rtol=RTOL, atol=1e-11)


def test_single_support_gamma_form_and_step_time():
    p, xi1 = np.array([0.1, 0.15]), np.array([0.18, 0.05])
    T = 0.37
    gamma = math.exp(T / B)
    xi2 = (1 - gamma) * p + gamma * xi1
    np.testing.assert_allclose(xi2, integrate_dcm(xi1, lambda t: p, T), rtol=RTOL, atol=1e-11)
    assert B * math.log(gamma) == pytest.approx(T, rel=1e-14)


def test_ds_linear_coefficients_are_the_taylor_expansion():
    T0, h = 0.11, 1e-6
    (ac, bc, gc), (al, bl, gl) = P.ds_coefficients_linear(T0, B)
    exact = [np.array(P.phase_coefficients(T, T, B)) for T in (T0 - h, T0, T0 + h)]
    np.testing.assert_allclose([ac, bc, gc], exact[1], rtol=1e-12)
    np.testing.assert_allclose([al, bl, gl], (exact[2] - exact[0]) / (2 * h), rtol=1e-6)


def test_forward_recursion_vs_ode_and_backward_then_forward(walking_states):
    for in_ss in (True, False):
        s, _ = pick(walking_states, in_ss)
        nom = P.nominal_plan(CFG, s, V_REF, CFG.f_nom_hz, CFG.r_ss_nom, s.T_rem_s)
        fwd = np.asarray(P.forward_recursion(nom.v_W, nom.T_phases_s, nom.xi_W[0], B))
        # backward then forward returns the terminal DCM (and every waypoint)
        np.testing.assert_allclose(fwd[-1], nom.xi_end_W, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fwd, nom.xi_W, rtol=0, atol=1e-9)
        ode = integrate_waypoints(nom.v_W, nom.T_phases_s, nom.xi_W[0])
        np.testing.assert_allclose(fwd, ode, rtol=1e-8, atol=1e-8)


def test_recursion_weights_match_recursion():
    T = jnp.array([0.2, 0.125, 0.5, 0.125])
    v = jnp.array([[0.0, 0.1], [0.0, 0.1], [0.2, -0.1], [0.2, -0.1], [0.4, 0.1]])
    xi1 = jnp.array([0.05, 0.02])
    phi, psi = P.recursion_weights(T, B)
    np.testing.assert_allclose(phi * xi1 + psi @ v, P.forward_recursion(v, T, xi1, B)[-1],
                               atol=1e-12)


def test_paper_index_rule():
    S_ss, S_ds = P.selection_matrices(3)
    # current SS: v1 = v2 = p_stance, v3 = v4 = u1, ...
    assert S_ss.argmax(1).tolist() == [0, 0, 2, 2, 3, 3, 4, 4]
    # current DS: v1 = current VRP, v2 = v3 = p_stance, v4 = v5 = u1, ..., v8 = u3
    assert S_ds.argmax(1).tolist() == [0, 1, 1, 2, 2, 3, 3, 4]


def test_dcm_tracking_law_gives_exponential_error_decay():
    K = 4.0
    v_ref = lambda t: np.array([0.1 * t, 0.05])  # noqa: E731

    def rhs(t, y):
        xi, xi_ref = y[:2], y[2:]
        v = np.asarray(P.dcm_tracking_vrp(xi, xi_ref, v_ref(t), B, K))
        return np.concatenate([(xi - v) / B, (xi_ref - v_ref(t)) / B])

    y0 = np.array([0.12, 0.0, 0.1, 0.02])
    sol = solve_ivp(rhs, (0, 0.8), y0, rtol=RTOL, atol=1e-12, method="DOP853")
    err0 = y0[:2] - y0[2:]
    np.testing.assert_allclose(sol.y[:2, -1] - sol.y[2:, -1], err0 * math.exp(-K * 0.8),
                               rtol=1e-7, atol=1e-12)


# ---------------------------------------------------------------------------- DS linearisation
def test_ds_linearisation_error_is_bounded(walking_states):
    """Over |T - T_lin| <= ds_lin_max_dev_s the linearised xi_2 stays within the Taylor
    remainder bound 1/2 dT^2 max|xi_2''|, and below 1 mm for the nominal gait."""
    s, xi = pick(walking_states, in_ss=False)
    v1, p = np.asarray(s.v1_W), np.asarray(s.p_stance_W)
    xi1 = np.asarray(xi) + np.array([0.03, -0.04])
    T_lin = float(s.T_rem_s)
    dT = CFG.ds_lin_max_dev_s

    def xi2(T):
        a, be, g = P.phase_coefficients(T, T, B)
        return a * v1 + be * p + g * xi1

    (ac, bc, gc), (al, bl, gl) = P.ds_coefficients_linear(T_lin, B)
    d2 = jax.jacfwd(jax.jacfwd(xi2))
    Ts = np.linspace(max(T_lin - dT, 1e-3), T_lin + dT, 41)
    curv = max(float(jnp.linalg.norm(d2(T))) for T in Ts)
    for T in Ts:
        lin = (ac + al * (T - T_lin)) * v1 + (bc + bl * (T - T_lin)) * p \
            + (gc + gl * (T - T_lin)) * xi1
        err = float(np.linalg.norm(np.asarray(xi2(T)) - lin))
        assert err <= 0.5 * (T - T_lin) ** 2 * curv + 1e-12
        assert err <= 1e-3


# ---------------------------------------------------------------------------- QP and plan
def situations(walking_states):
    out = []
    for in_ss in (True, False):
        for swing_left in (True, False):
            s, xi = pick(walking_states, in_ss, swing_left)
            for dxi in ([0.0, 0.0], [0.08, 0.12], [-0.05, -0.2], [0.2, 0.3]):
                for theta in (0.0, 0.7, -1.2):
                    out.append((s, jnp.asarray(xi) + jnp.asarray(dxi), theta))
    return out


def test_every_planner_qp_matches_piqp(walking_states):
    worst = 0.0
    for adapt in (True, False):
        for s, xi, theta in situations(walking_states):
            qp = problem(s, xi, V_REF, theta_rad=theta, adapt_timing=adapt).qp
            res = solve(qp.H, qp.g, qp.lb, qp.ub)
            assert int(res.status) == qp_jax.SOLVED
            worst = max(worst, rel_err(res.x, piqp_solve(qp.H, qp.g, qp.lb, qp.ub)))
    assert worst <= 1e-6, worst


def test_single_support_optimum_reaches_its_terminal_dcm(walking_states):
    """Integrate the DCM ODE along the optimised plan (T*, footsteps) from xi_1: it reaches the
    QP's terminal DCM, which is exact in single support."""
    s, xi = pick(walking_states, in_ss=True, min_t=0.1)
    xi_push = jnp.asarray(xi) + jnp.array([0.05, 0.15])
    _, refs = tick(s, xi_push, V_REF)
    assert float(jnp.linalg.norm(refs.xi_step_W)) > 0.05
    assert float(refs.T_rem_s) < float(refs.T_rem_nom_s) - 1e-3  # timing adapted
    prob = problem(s, xi_push, V_REF)
    res = solve(prob.qp.H, prob.qp.g, prob.qp.lb, prob.qp.ub)
    xi_n_qp = np.asarray(prob.qp.J @ res.x + prob.qp.r0)
    slots = jnp.concatenate([prob.nominal.slots_W[:2], refs.footsteps_W], 0)
    v_W = prob.nominal.selection @ slots
    T = prob.nominal.T_phases_s.at[0].set(refs.T_rem_s)
    ode = integrate_waypoints(v_W, T, refs.xi1_W)
    np.testing.assert_allclose(ode[-1], refs.xi_end_W, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(ode[-1], xi_n_qp, rtol=1e-8, atol=1e-7)


def test_vmap_equals_loop(walking_states):
    sits = situations(walking_states)[:12]
    states = jax.tree.map(lambda *a: jnp.stack(a), *[s for s, _, _ in sits])
    xis = jnp.stack([x for _, x, _ in sits])
    thetas = jnp.array([t for _, _, t in sits])
    vtick = jax.jit(jax.vmap(lambda s, x, th: P.plan_tick(CFG, s, x, V_REF, theta_rad=th)))
    bs, br = vtick(states, xis, thetas)
    for i, (s, x, th) in enumerate(sits):
        s1, r1 = tick(s, x, V_REF, theta_rad=th)
        for a, b_ in zip(jax.tree.leaves((s1, r1)), jax.tree.leaves((bs, br)), strict=True):
            np.testing.assert_allclose(np.asarray(b_[i]), np.asarray(a), rtol=1e-9, atol=1e-10)


def test_theta_zero_gives_baseline_region(walking_states):
    for s, xi, _ in situations(walking_states):
        qp0 = problem(s, xi, V_REF, theta_rad=0.0).qp
        # theta = 0: footstep 1's region frame is the heading frame, like every other step
        np.testing.assert_allclose(qp0.M[:2, :2], rot2d(s.yaw_rad), atol=1e-15)
        _, refs = tick(s, xi, V_REF, theta_rad=0.0)
        off_H = rot2d(s.yaw_rad).T @ (refs.footsteps_W[0] - s.p_stance_W)
        side = 1.0 if bool(s.swing_left) else -1.0
        assert CFG.step_y_in_m - 1e-9 <= side * float(off_H[1]) <= CFG.step_y_out_m + 1e-9
        assert CFG.step_x_min_m - 1e-9 <= float(off_H[0]) <= CFG.step_x_max_m + 1e-9


def test_lateral_push_with_rotated_region_gives_cross_over(walking_states):
    """Right foot swinging, DCM pushed far to the left: with theta = 0 the right foot stays
    right of the stance foot; with the region rotated toward the push it crosses the stance
    foot's sagittal line and the terminal DCM error shrinks."""
    s, xi = pick(walking_states, in_ss=True, swing_left=False, min_t=0.05)
    xi_push = jnp.asarray(xi) + jnp.array([0.0, 0.25])
    _, r0 = tick(s, xi_push, V_REF, theta_rad=0.0)
    _, r1 = tick(s, xi_push, V_REF, theta_rad=math.radians(70))
    y0 = float((rot2d(s.yaw_rad).T @ (r0.footsteps_W[0] - s.p_stance_W))[1])
    y1 = float((rot2d(s.yaw_rad).T @ (r1.footsteps_W[0] - s.p_stance_W))[1])
    assert y0 <= -CFG.step_y_in_m + 1e-9
    assert y1 > 0.0, y1  # crossed over to the left of the (left) stance foot
    e0 = float(jnp.linalg.norm(r0.xi_end_W - r0.xi_end_des_W))
    e1 = float(jnp.linalg.norm(r1.xi_end_W - r1.xi_end_des_W))
    assert e1 < e0


def test_cross_over_limit_row_holds_and_matches_piqp(walking_states):
    """``step_cross_max_m``: footstep 1 of a turned region lies at most that far across the
    stance foot's line; the QP with its row matches PIQP; with theta = 0 the row is inactive
    and the plan is the box QP's."""
    cfg = dataclasses.replace(CFG, step_cross_max_m=0.05)
    tick_c = jax.jit(functools.partial(P.plan_tick, cfg))
    s, xi = pick(walking_states, in_ss=True, swing_left=False, min_t=0.05)
    xi_push = jnp.asarray(xi) + jnp.array([0.0, 0.25])
    _, free = tick(s, xi_push, V_REF, theta_rad=math.radians(70))
    _, lim = tick_c(s, xi_push, V_REF, theta_rad=math.radians(70))

    def across(r):  # footstep 1's offset across the stance foot's line (right swing: +y)
        return float((rot2d(s.yaw_rad).T @ (r.footsteps_W[0] - s.p_stance_W))[1])

    assert across(free) > 0.05 + 1e-3  # without the row it crosses farther
    assert across(lim) <= 0.05 + 1e-6
    qp = P.step_problem(cfg, s, xi_push, V_REF, theta_rad=math.radians(70)).qp
    assert qp.A.shape == (1, qp.H.shape[0])
    res = qp_jax.solve_qp(qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u)
    assert int(res.status) == qp_jax.SOLVED
    ref = piqp_solve(qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u)
    assert rel_err(res.x, ref) <= 1e-6
    _, r0 = tick(s, xi_push, V_REF, theta_rad=0.0)
    _, r0c = tick_c(s, xi_push, V_REF, theta_rad=0.0)
    np.testing.assert_allclose(r0c.footsteps_W, r0.footsteps_W, atol=1e-7)
    with pytest.raises(ValueError, match="step_cross_max_m"):
        dataclasses.replace(CFG, step_cross_max_m=-0.1)


def test_timing_floors_follow_a_faster_cycle(walking_states):
    """The shortest phase follows a commanded faster cycle down to the floors: with nominal
    f and r the window is [T_ss_min, T_ss_max]; at twice the nominal frequency its lower end
    halves (within the floor), and never drops below the floor."""
    cfg = dataclasses.replace(CFG, T_ss_floor_s=0.15, T_ds_floor_s=0.02)
    s, _ = pick(walking_states, in_ss=True, min_t=0.0)
    t = float(s.t_phase_s)
    T_ss_nom = CFG.r_ss_nom / CFG.f_nom_hz
    lo, _, _ = P.timing_window(cfg, s, jnp.asarray(T_ss_nom), jnp.asarray(0.1))
    assert float(lo) == pytest.approx(max(CFG.T_ss_min_s - t, CFG.dt_s), abs=1e-12)
    lo, _, _ = P.timing_window(cfg, s, jnp.asarray(T_ss_nom / 1.5), jnp.asarray(0.1))
    assert float(lo) == pytest.approx(max(CFG.T_ss_min_s / 1.5 - t, CFG.dt_s), abs=1e-9)
    lo, _, _ = P.timing_window(cfg, s, jnp.asarray(T_ss_nom / 4.0), jnp.asarray(0.1))
    assert float(lo) == pytest.approx(max(0.15 - t, CFG.dt_s), abs=1e-9)
    # the default floors are the minima: a faster command does not shorten the baseline's
    lo, _, _ = P.timing_window(CFG, s, jnp.asarray(T_ss_nom / 2.0), jnp.asarray(0.1))
    assert float(lo) == pytest.approx(max(CFG.T_ss_min_s - t, CFG.dt_s), abs=1e-12)
    with pytest.raises(ValueError, match="T_ss_floor_s"):
        dataclasses.replace(CFG, T_ss_floor_s=0.3)


def test_small_error_is_left_to_the_ankle(walking_states):
    for in_ss in (True, False):
        s, xi = pick(walking_states, in_ss)
        _, r_ref = tick(s, xi, V_REF)
        _, r = tick(s, jnp.asarray(xi) + jnp.array([0.02, -0.015]), V_REF)
        np.testing.assert_array_equal(np.asarray(r.xi_step_W), 0.0)
        np.testing.assert_allclose(r.footsteps_W, r.footsteps_nom_W, atol=1e-7)
        np.testing.assert_allclose(r.footsteps_W, r_ref.footsteps_W, atol=1e-7)
        assert float(r.T_rem_s) == pytest.approx(float(r_ref.T_rem_s), abs=1e-7)
        np.testing.assert_allclose(r.xi_ankle_W, [0.02, -0.015], atol=1e-12)


def test_rl_mode_pins_timing_and_gating(walking_states):
    s, xi = pick(walking_states, in_ss=True, min_t=0.1)
    xi_push = jnp.asarray(xi) + jnp.array([0.05, 0.15])
    _, r = tick(s, xi_push, V_REF, f_hz=2.0, r_ss=0.7, adapt_timing=False)
    assert float(r.T_rem_s) == pytest.approx(0.7 / 2.0 - float(s.t_phase_s), abs=1e-9)
    f, rr, eta = P.gate_timing(CFG, 0.5, -0.1, jnp.zeros(2))
    assert (float(f), float(rr), float(eta)) == (CFG.f_nom_hz, CFG.r_ss_nom, 0.0)
    f, rr, eta = P.gate_timing(CFG, 0.5, -0.1, jnp.array([0.0, 0.01]))
    assert float(eta) == 1.0 and float(f) == pytest.approx(CFG.f_nom_hz + 0.5)


def test_walking_plan_advances_at_the_reference_speed(walking_states):
    states, _ = walking_states
    x = [float(s.p_stance_W[0]) for s in states]
    steps = np.diff(sorted(set(np.round(x, 9))))
    assert len(steps) >= 2
    # 5e-6 m: the landing point is planned on the last SS tick, where the timing optimum sits
    # exactly on its lower bound with a zero multiplier (a degenerate bound); the interior
    # point reaches ~3e-6 m there (measured), 1e-12 elsewhere.
    np.testing.assert_allclose(steps, 0.3 / CFG.f_nom_hz, atol=5e-6)


# ---------------------------------------------------------------------------- bad input
def test_invalid_parameters_raise_naming_the_argument(walking_states):
    s, xi = pick(walking_states, in_ss=True)
    with pytest.raises(ValueError, match="T must lie"):
        P.phase_coefficients(0.1, 0.0, B)
    with pytest.raises(ValueError, match="f_hz"):
        P.plan_tick(CFG, s, xi, V_REF, f_hz=0.0)
    with pytest.raises(ValueError, match="r_ss"):
        P.plan_tick(CFG, s, xi, V_REF, r_ss=1.0)
    with pytest.raises(ValueError, match="r_ss"):
        P.plan_tick(CFG, s, xi, V_REF, r_ss=0.0)
    with pytest.raises(ValueError, match="theta_rad"):
        P.plan_tick(CFG, s, xi, V_REF, theta_rad=math.radians(91))
    with pytest.raises(ValueError, match="f_nom_hz"):
        P.PlannerConfig(f_nom_hz=-1.0)
    with pytest.raises(ValueError, match="n_preview_steps"):
        P.PlannerConfig(n_preview_steps=0)
    with pytest.raises(ValueError, match="loop must be one of"):
        P.PlannerConfig(solver=qp_jax.SolverOptions(loop="forever"))
    with pytest.raises(ValueError, match="max_iter"):
        P.PlannerConfig(solver=qp_jax.SolverOptions(max_iter=0))


def test_failed_qp_falls_back_to_nominal_plan(walking_states):
    s, xi = pick(walking_states, in_ss=True)
    _, r = tick(s, jnp.array([jnp.nan, 0.0]), V_REF)
    assert int(r.qp_status) == qp_jax.NON_FINITE
    assert bool(jnp.all(jnp.isfinite(r.footsteps_W)))


def test_float32_path_matches_float64(walking_states):
    """The GPU precision: a float32 state gives float32 outputs, every QP converges, and the
    plan agrees with float64 to 1 mm / 1 ms."""
    worst_p, worst_T = 0.0, 0.0
    for s, xi, theta in situations(walking_states):
        s32 = jax.tree.map(lambda a: a.astype(jnp.float32) if a.dtype == jnp.float64 else a, s)
        _, r32 = tick(s32, jnp.asarray(xi, jnp.float32), jnp.asarray(V_REF, jnp.float32),
                      theta_rad=jnp.float32(theta))
        _, r64 = tick(s, xi, V_REF, theta_rad=theta)
        assert r32.footsteps_W.dtype == jnp.float32 and r32.xi_ref_W.dtype == jnp.float32
        assert int(r32.qp_status) == qp_jax.SOLVED
        worst_p = max(worst_p, float(jnp.max(jnp.abs(r32.footsteps_W - r64.footsteps_W))))
        worst_T = max(worst_T, abs(float(r32.T_rem_s) - float(r64.T_rem_s)))
    assert worst_p <= 1e-3 and worst_T <= 1e-3, (worst_p, worst_T)
