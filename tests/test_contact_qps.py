"""experiments.contact_qps' analysis of a WBC QP: the elastic problems against scipy's linear
programming, the classification on QPs of the WBC's shape, the sole loads by hand."""

import math
import types

import numpy as np
import pytest
from scipy.optimize import linprog

from experiments.contact_qps import N_TORQUE, classify_qp, min_violation, sole_loads
from kangaroo_mjx.qp_reference import random_structured_qp

NV, N_RHO, N_CLEAR = 18, 32, 9


def _qp(H, g, lb, ub, A, l, u, A_eq, b_eq, G=None):
    return types.SimpleNamespace(H=H, g=g, lb=lb, ub=ub, A=A, l=l, u=u, A_eq=A_eq, b_eq=b_eq,
                                 G=np.ones((NV, N_RHO)) if G is None else G)


def _linprog_violation(qp, relax):
    """The least total violation of the rows ``relax`` by scipy's HiGHS (the reference)."""
    A, l, u = qp.A, qp.l, qp.u
    n, k = A.shape[1], len(relax)
    held = np.setdiff1d(np.arange(A.shape[0]), relax)
    rows, rhs = [], []
    for i in held:  # l <= A x <= u as two <= rows, the infinite sides left out
        if np.isfinite(u[i]):
            rows.append(np.concatenate([A[i], np.zeros(k)]))
            rhs.append(u[i])
        if np.isfinite(l[i]):
            rows.append(np.concatenate([-A[i], np.zeros(k)]))
            rhs.append(-l[i])
    for j, i in enumerate(relax):  # l - s <= A x <= u + s
        e = np.zeros(k)
        e[j] = 1.0
        if np.isfinite(u[i]):
            rows.append(np.concatenate([A[i], -e]))
            rhs.append(u[i])
        if np.isfinite(l[i]):
            rows.append(np.concatenate([-A[i], -e]))
            rhs.append(-l[i])
    bounds = [(None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
              for a, b in zip(qp.lb, qp.ub, strict=True)] + [(0, None)] * k
    res = linprog(np.concatenate([np.zeros(n), np.ones(k)]), A_ub=np.array(rows), b_ub=rhs,
                  A_eq=np.concatenate([qp.A_eq, np.zeros((qp.A_eq.shape[0], k))], 1),
                  b_eq=qp.b_eq, bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return res.fun


def _wbc_shaped(seed, clear_low):
    """A random QP of the WBC's shape (18 free accelerations, 32 bounded coefficients, 12
    two-sided torque rows, 6 equality rows) with 9 one-sided rows ``a_i x >= clear_low_i``
    appended (-inf: off), as the leg-clearance rows are."""
    rng = np.random.default_rng(seed)
    H, g, lb, ub, A, l, u, A_eq, b_eq = random_structured_qp(rng, NV, N_RHO, 1e3, m=N_TORQUE,
                                                              p=6)
    A_c = np.concatenate([rng.standard_normal((N_CLEAR, NV)), np.zeros((N_CLEAR, N_RHO))], 1)
    return _qp(H, g, lb, ub, np.concatenate([A, A_c]), np.concatenate([l, clear_low]),
               np.concatenate([u, np.full(N_CLEAR, np.inf)]), A_eq, b_eq), rng


def _row_max(qp, row):
    """The largest value of general row ``row`` over the points that meet the torque rows,
    bounds and equalities (scipy), the clearance rows left out."""
    A = qp.A[:N_TORQUE]
    bounds = [(None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
              for a, b in zip(qp.lb, qp.ub, strict=True)]
    res = linprog(-qp.A[row], A_ub=np.concatenate([A, -A]),
                  b_ub=np.concatenate([qp.u[:N_TORQUE], -qp.l[:N_TORQUE]]), A_eq=qp.A_eq,
                  b_eq=qp.b_eq, bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return -res.fun


@pytest.mark.parametrize("seed", range(4))
def test_min_violation_matches_scipy(seed):
    low = np.full(N_CLEAR, -np.inf)
    qp, rng = _wbc_shaped(seed, low)
    # two clearance rows asking for more than the torque rows allow, one within reach
    big = [_row_max(qp, N_TORQUE + j) for j in range(3)]
    qp.l[N_TORQUE:N_TORQUE + 3] = [big[0] + 0.7, big[1] + 2.0, big[2] - 0.1]
    for relax in (np.arange(N_TORQUE, N_TORQUE + N_CLEAR), np.arange(N_TORQUE),
                  rng.choice(N_TORQUE + N_CLEAR, 6, replace=False)):
        status, s = min_violation(qp, relax)
        assert status == "PIQP_SOLVED"
        assert (s >= 0).all() and s.shape == relax.shape
        ref = _linprog_violation(qp, relax)
        assert s.sum() == pytest.approx(ref, rel=1e-4, abs=1e-5)
    # one row relaxed alone: its violation is how far its bound lies beyond its reach
    _, s = min_violation(_qp(**{**vars(qp), "l": np.concatenate(
        [qp.l[:N_TORQUE + 1], np.full(N_CLEAR - 1, -np.inf)])}), [N_TORQUE])
    assert s[0] == pytest.approx(0.7, rel=1e-4)


def test_classify_infeasible_and_solved():
    low = np.full(N_CLEAR, -np.inf)
    qp, _ = _wbc_shaped(7, low)
    top = _row_max(qp, N_TORQUE + 4)
    qp.l[N_TORQUE + 4] = top + 1.5  # out of the torque rows' reach: infeasible
    out = classify_qp(qp, 0.7, N_CLEAR)
    assert out["piqp"] == "PIQP_PRIMAL_INFEASIBLE"
    v = np.asarray(out["clear_violation"])
    assert v[4] == pytest.approx(1.5, rel=1e-4)
    assert np.delete(v, 4) == pytest.approx(0.0, abs=1e-6)
    e = np.asarray(out["torque_excess"])  # the torque rows relaxed instead: some must give
    assert (e >= 0).all() and e.sum() > 1e-3
    assert e.sum() == pytest.approx(_linprog_violation(qp, np.arange(N_TORQUE)), rel=1e-4)

    # within reach, above where the objective's optimum would put it: solved, that row active
    free = _qp(**{**vars(qp), "l": np.concatenate([qp.l[:N_TORQUE], low])})
    out_free = classify_qp(free, 0.7, N_CLEAR)
    assert out_free["piqp"] == "PIQP_SOLVED" and not any(out_free["clear_active"])
    from kangaroo_mjx.qp_reference import piqp_result

    _, x_free = piqp_result(free.H, free.g, free.lb, free.ub, free.A, free.l, free.u,
                            free.A_eq, free.b_eq, eps=None)
    r_free = free.A[N_TORQUE + 4] @ x_free
    assert r_free < top
    qp.l[N_TORQUE + 4] = 0.5 * (r_free + top)
    out = classify_qp(qp, 0.7, N_CLEAR)
    assert out["piqp"] == "PIQP_SOLVED"
    assert out["clear_active"] == [j == 4 for j in range(N_CLEAR)]
    # torque rows far wider than the solution needs: none at a limit; one limit moved just
    # inside the value the solution gives its row: that row, and only it, at its limit
    wide = _qp(**{**vars(free), "l": free.l * 1e3, "u": free.u * 1e3})
    out = classify_qp(wide, 0.7, N_CLEAR)
    assert out["piqp"] == "PIQP_SOLVED" and not any(out["at_limit"])
    _, x = piqp_result(wide.H, wide.g, wide.lb, wide.ub, wide.A, wide.l, wide.u, wide.A_eq,
                       wide.b_eq, eps=None)
    r = wide.A[3] @ x
    wide.u[3] = r - 0.01 * abs(r) if r > 0 else wide.u[3]
    wide.l[3] = r + 0.01 * abs(r) if r <= 0 else wide.l[3]
    assert classify_qp(wide, 0.7, N_CLEAR)["at_limit"] == [k == 3 for k in range(N_TORQUE)]


def test_sole_loads_by_hand():
    mu = 0.5
    G = np.ones((NV, N_RHO))
    G[:, 16:] = 0.0  # the right sole out of contact
    rho = np.zeros((2, 4, 4))
    rho[0, :, 0:2] = 10.0  # every corner of the left sole on the +x and -x edges: no net shear
    x = np.concatenate([np.zeros(NV), rho.ravel()])
    left, right = sole_loads(x, G, NV, mu)
    assert left == dict(loaded=True, unloaded_corners=0, friction_use=pytest.approx(0.0))
    assert right == dict(loaded=False, unloaded_corners=0, friction_use=0.0)
    rho[0] = 0.0
    rho[0, 0, 0] = rho[0, 1, 0] = 5.0  # the two front corners on the +x edge: the pyramid's
    # facet (f_x = mu f_z), the back corners unloaded
    x = np.concatenate([np.zeros(NV), rho.ravel()])
    left, _ = sole_loads(x, G, NV, mu)
    assert left["unloaded_corners"] == 2
    assert left["friction_use"] == pytest.approx(1.0)
    rho[0, 0, 2] = 10.0  # and one on the +y edge: (|f_x| + |f_y|) / (mu f_z) still 1
    left, _ = sole_loads(np.concatenate([np.zeros(NV), rho.ravel()]), G, NV, mu)
    assert left["friction_use"] == pytest.approx(1.0)
    # half the normal force without shear: use (mu 10 / s) / (mu 20 / s) = 0.5
    rho[0] = 0.0
    rho[0, 0, 0] = 10.0
    rho[0, 3, 0] = rho[0, 3, 1] = 5.0
    left, _ = sole_loads(np.concatenate([np.zeros(NV), rho.ravel()]), G, NV, mu)
    assert left["friction_use"] == pytest.approx(0.5)
    assert left["unloaded_corners"] == 2
    assert math.isfinite(left["friction_use"])


@pytest.mark.parametrize("gap,rate", [(0.05, -0.3), (0.05, -0.6), (0.05, -1.5), (0.05, -3.0),
                                      (0.15, -2.0), (0.015, -0.2), (0.05, 0.4)])
def test_barrier_min_gap_against_integration(gap, rate):
    """The closed form against scipy's integration of h_dd = -kp h - kd min(h_d, 0) up to the
    turn (h_d = 0), or far enough that the gap has settled."""
    from scipy.integrate import solve_ivp

    from experiments.contact_qps import barrier_min_gap

    clear, kp = 0.02, 400.0
    kd = 2.0 * math.sqrt(kp)

    def f(t, y):
        return [y[1], -kp * y[0] - kd * min(y[1], 0.0)]

    turn = lambda t, y: y[1]  # noqa: E731
    turn.terminal, turn.direction = True, 1.0
    sol = solve_ivp(f, (0.0, 2.0), [gap - clear, rate], events=turn, rtol=1e-10, atol=1e-12,
                    max_step=1e-3)
    ref = clear + (sol.y[0].min() if rate < 0 else gap - clear)
    assert barrier_min_gap(gap, rate, clear, kp) == pytest.approx(ref, abs=2e-6)


def test_approach_on_a_pair_closing_at_constant_speed():
    """One pair closing at 3 m/s from 0.2 m to 0 at 1 ms ticks, the others far apart."""
    from experiments.contact_qps import approach, barrier_min_gap

    t = np.arange(67) * 1e-3
    gaps = np.full((t.size, 9), 0.3)
    gaps[:, 5] = 0.2004 - 3.0 * t
    out = approach(gaps, 1e-3, 0.05, 0.02, 400.0)
    assert out["pair"] == 5
    # the gap came below 0.05 m at tick 51 (0.0474 m), 15 ticks before the last
    assert out["entry_before_s"] == pytest.approx(0.015, abs=1e-9)
    assert out["closing_mps"] == pytest.approx(3.0, rel=1e-6)
    assert out["barrier_min_gap_mm"] == pytest.approx(
        1000 * barrier_min_gap(0.0474, -3.0, 0.02, 400.0), abs=0.05)
    assert out["barrier_min_gap_mm"] < 0.0  # too fast for the barrier: it would cross
    assert out["hdd_realised_mps2"] == pytest.approx(0.0, abs=1e-6)
    assert out["hdd_required_mps2"] > 0.0
    # a pair below the band from the first tick on: no entry
    gaps[:, 5] = 0.04 - 0.1 * t
    assert approach(gaps, 1e-3, 0.05, 0.02, 400.0)["entry_before_s"] is None


def test_feet_at():
    from experiments.contact_qps import feet_at

    # single support on the right: the left foot swings at 2 m/s, its reference at 2.5 m/s
    out = feet_at(np.array([0.0, 1.0, 2.0, 0.01, 2.5, 0.0, 0.12]))
    assert out == dict(support="single", swing_mps=2.0, swing_ref_mps=2.5, stance_mps=0.01,
                       T_rem_s=0.12)
    out = feet_at(np.array([1.0, 1.0, 0.2, 0.05, 0.0, 0.0, 0.05]))
    assert out["support"] == "double" and out["swing_mps"] is None and out["stance_mps"] == 0.2
    assert feet_at(np.zeros(7))["stance_mps"] is None
