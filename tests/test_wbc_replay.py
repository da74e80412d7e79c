"""tools.wbc_replay: its PIQP call against qp_reference's on random QPs, and the saved QPs of a
failing push solved again (PIQP solves them; qp_jax's float64 variants against PIQP)."""

import pathlib
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kangaroo_mjx import qp_reference
from tools import wbc_replay

SAVED = pathlib.Path(__file__).parents[1] / "docs/results/wbc_replay/baseline_300N_0deg_qps.npz"


def test_piqp_call_matches_the_reference_with_infinite_sides():
    rng = np.random.default_rng(3)
    H, g, lb, ub, A, l, u, A_eq, b_eq = qp_reference.random_qp(rng, 12, 1e3, m=5, p=2)
    lb[0], u[1] = -1e20, 1e20  # qp_jax's stand-ins for infinite sides
    qp = types.SimpleNamespace(H=H, g=g, lb=lb, ub=ub, A=A, l=l, u=u, A_eq=A_eq, b_eq=b_eq)
    status, x = wbc_replay.piqp_status_and_x(qp)
    ref = qp_reference.piqp_solve(H, g, np.where(lb < -1e19, -np.inf, lb), ub, A, l,
                                  np.where(u > 1e19, np.inf, u), A_eq, b_eq)
    assert status == "PIQP_SOLVED"
    np.testing.assert_allclose(x, ref, atol=1e-6)
    assert lb[0] == -1e20  # the caller's arrays are left as they were


def test_saved_failing_qps_are_solvable():
    z = np.load(SAVED)
    assert z["H"].shape[0] == 19
    for k in (0, 5, 13):
        qp = types.SimpleNamespace(**{n: z[n][k] for n in z.files if n != "t_s"})
        status, x = wbc_replay.piqp_status_and_x(qp)
        assert status == "PIQP_SOLVED"
        assert np.abs(qp.A_eq.astype(float) @ x - qp.b_eq).max() < 1e-5 * max(
            1.0, np.abs(qp.b_eq).max())


def _float64_solves(variant):
    """(statuses, max |tau - tau_PIQP| [Nm] per QP) of the saved QPs solved in float64 (the
    test-wide x64) by the WBC's solver under ``variant``, one QP per solve."""
    from kangaroo_mjx import wbc_jax

    qps, t_s, base = wbc_replay._saved(SAVED, jnp.float64)
    cfg = wbc_replay.variant_config(base, variant)
    solve = jax.jit(lambda q: wbc_jax.solve_wbc_qp(cfg, q))
    status, dtau = [], []
    for k in range(t_s.size):
        q = jax.tree.map(lambda a, k=k: a[k], qps)
        _, x_ref = wbc_replay.piqp_status_and_x(jax.tree.map(np.asarray, q))
        r = solve(q)
        status.append(int(r.status))
        dtau.append(np.abs(wbc_replay.applied_torques(q, np.asarray(r.x))
                           - wbc_replay.applied_torques(q, x_ref)).max())
    return np.array(status), np.array(dtau)


@pytest.mark.parametrize("variant,n_solved,dtau_max", [
    # the last iterate: lost its way on most (13 of 19 on an AMD EPYC CPU, 14 on an Intel Xeon
    # with AVX-512: where the iterates break down depends on the float64 rounding)
    ("qp_keep_best=false", (4, 7), None),
    ("", None, 0.05),  # the defaults (keep_best): the best iterate, near PIQP's on every QP
    ("qp_scaling=ruiz,qp_gap_rel=true", (19, 19), 0.05),  # solved, all 19
])
def test_saved_qps_float64_variants_against_piqp(variant, n_solved, dtau_max):
    status, dtau = _float64_solves(variant)
    if n_solved is not None:
        assert n_solved[0] <= int((status == 0).sum()) <= n_solved[1]
    if dtau_max is not None:
        assert dtau.max() <= dtau_max, dtau
    if variant == "qp_keep_best=false":  # where it failed, the last iterate is far off
        assert dtau.max() > 10.0



def test_row_violation_by_hand():
    """The rows after the first 12: below the lower side, above the upper one, inside, and an
    infinite side (qp_jax's 1e20 stand-in too) that never counts."""
    A = np.zeros((16, 2))
    A[12:] = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -1.0]]
    l = np.concatenate([np.full(12, -1.0), [2.0, -np.inf, -1e20, 0.0]])
    u = np.concatenate([np.full(12, 1.0), [np.inf, 0.5, 1.0, 1e20]])
    qp = types.SimpleNamespace(A=A, l=l, u=u)
    np.testing.assert_allclose(wbc_replay.row_violation(qp, [0.5, 1.5]),
                               [1.5, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(wbc_replay.row_violation(qp, [3.0, 0.0]), [0.0, 0.0, 2.0, 0.0])
