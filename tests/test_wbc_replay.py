"""tools.wbc_replay: its PIQP call against qp_reference's on random QPs, and the saved QPs of a
failing push solved again (PIQP solves them)."""

import pathlib
import types

import numpy as np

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
