"""The WBC QPs where the solve failed in a pushed robot (docs/results/wbc_replay/: 19 QPs of a
300 N push, saved in float32), solved again: PIQP solves every one, and the WBC's solver in
float64 applies torques within 0.05 Nm of PIQP's (its best iterate, ``WBC_SOLVER``)."""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kangaroo_mjx import qp_reference, wbc_jax
from kangaroo_mjx.controller import default_wbc_config
from kangaroo_mjx.robot import RobotInfo, load_model

SAVED = pathlib.Path(__file__).parents[1] / "docs/results/wbc_replay/baseline_300N_0deg_qps.npz"
N_ACT = 12  # the torque rows come first in A


def saved_qps(dtype):
    """The saved QPs as one ``wbc_jax.WBCQP`` with a leading [19] axis."""
    z = np.load(SAVED)
    return wbc_jax.WBCQP(*(jnp.asarray(z[k], dtype) for k in (
        "H", "g", "lb", "ub", "A", "l", "u", "A_eq", "b_eq", "G")))


def applied_torques(qp, x):
    """[12] the torques a solution ``x`` applies, from the QP alone: the torque rows are
    ``A_a x`` with ``l = -tau_max - h_a``, ``u = tau_max - h_a``, so ``tau = A_a x + h_a``,
    clipped to ``tau_max`` (as ``wbc_jax.joint_torques``)."""
    A, l, u = (np.asarray(a, float)[:N_ACT] for a in (qp.A, qp.l, qp.u))
    h_a, tau_max = -(l + u) / 2, (u - l) / 2
    return np.clip(A @ np.asarray(x, float) + h_a, -tau_max, tau_max)


def piqp_x(qp):
    """PIQP's solution of one saved QP (float64)."""
    args = [np.asarray(a, float) for a in (qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u,
                                           qp.A_eq, qp.b_eq)]
    return qp_reference.piqp_solve(*args)


@pytest.fixture(scope="module")
def qps64():
    return saved_qps(jnp.float64)


def test_the_saved_qps_are_solvable(qps64):
    assert qps64.H.shape == (19, 50, 50)
    for k in (0, 5, 13, 18):
        qp = jax.tree.map(lambda a, k=k: a[k], qps64)
        x = piqp_x(qp)  # raises unless PIQP reports it solved
        assert np.abs(np.asarray(qp.A_eq) @ x - np.asarray(qp.b_eq)).max() < 1e-5 * max(
            1.0, np.abs(np.asarray(qp.b_eq)).max())


def test_applied_torques_by_hand():
    qp = wbc_jax.WBCQP(*(None,) * 4, A=np.eye(N_ACT, 3), l=np.full(N_ACT, -5.0),
                       u=np.full(N_ACT, 3.0), A_eq=None, b_eq=None, G=None)
    # h_a = 1, tau_max = 4: tau = x + 1, clipped to +-4
    np.testing.assert_allclose(applied_torques(qp, [1.0, 5.0, -9.0])[:3], [2.0, 4.0, -4.0])


def test_float64_wbc_solve_applies_piqps_torques(qps64):
    """The WBC's solver settings in float64: where the interior point does not converge it
    applies its best iterate, whose torques are within 0.05 Nm of PIQP's on all 19 QPs."""
    cfg = default_wbc_config(RobotInfo.from_model(load_model()))
    solve = jax.jit(jax.vmap(lambda q: wbc_jax.solve_wbc_qp(cfg, q)))
    res = solve(qps64)
    dtau = []
    for k in range(19):
        qp = jax.tree.map(lambda a, k=k: a[k], qps64)
        dtau.append(np.abs(applied_torques(qp, res.x[k]) - applied_torques(qp, piqp_x(qp))).max())
    assert max(dtau) <= 0.05, dtau
