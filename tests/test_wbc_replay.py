"""The WBC QPs where the solve failed in a pushed robot (docs/results/wbc_replay/: 19 QPs of a
300 N push, saved in float32), solved again: PIQP solves every one; the WBC's solver in
float64 applies torques within 0.05 Nm of PIQP's (``WBC_SOLVER``), and so does it in float32,
where its polishing passes solve all 19 and the interior point alone solves none."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import wbc_replay
from kangaroo_mjx import wbc_jax
from kangaroo_mjx.controller import default_wbc_config
from kangaroo_mjx.robot import RobotInfo, load_model


def saved_qps(dtype):
    """The saved QPs as one ``wbc_jax.WBCQP`` with a leading [19] axis."""
    return wbc_replay.load_qps(wbc_replay.SAVED, dtype)


def piqp_x(qp):
    """PIQP's solution of one saved QP (float64; ``experiments.wbc_replay.piqp_x``)."""
    return wbc_replay.piqp_x({f: getattr(qp, f) for f in wbc_replay.FIELDS})


def applied_torques(qp, x):
    """[12] the torques a solution ``x`` applies (``experiments.wbc_replay.applied_torques``)."""
    return wbc_replay.applied_torques({k: getattr(qp, k) for k in ("A", "l", "u")}, x)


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
    n = wbc_replay.N_ACT
    qp = wbc_jax.WBCQP(*(None,) * 4, A=np.eye(n, 3), l=np.full(n, -5.0), u=np.full(n, 3.0),
                       A_eq=None, b_eq=None, G=None)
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


def test_float32_wbc_solve_applies_piqps_torques():
    """float32 through the benchmark script: the WBC's solver (12 interior-point iterations,
    then up to 8 polishing passes) solves all 19 and applies PIQP's torques within 0.05 Nm;
    the interior point alone, even with 40 iterations, solves none of them (its best iterates
    lie up to 33 Nm from PIQP's torques)."""
    rows = wbc_replay.replay(wbc_replay.SAVED, [
        ("default", []), ("ip40", ["wbc.solver.polish=0", "wbc.solver.max_iter=40"])],
        ["float32"])
    default, ip40 = rows
    assert default["n"] == 19 and default["solved"] == 19, default
    assert default["dtau_max_Nm"] <= 0.05, default
    assert ip40["solved"] == 0 and ip40["dtau_max_Nm"] > 1.0, ip40


def test_replay_script_refuses_a_missing_file(tmp_path):
    with pytest.raises(SystemExit) as e:
        wbc_replay.main(["--qps", str(tmp_path / "none.npz"), "--out", str(tmp_path / "o.json")])
    assert e.value.code == 2


@pytest.mark.parametrize("passes,min_warm", [(2, 8), (8, 19)])
def test_float32_warm_start_applies_piqps_torques(qps64, passes, min_warm):
    """The warm start (``qp_jax``'s ``active0``) in float32 from the active rows of the float64
    solve of the same QP. These are the hard QPs, where the interior point alone solves none:
    the default 2 passes solve 11 of them (the others start cold and are solved as before), 8
    passes all 19; every solve applies PIQP's torques within 0.05 Nm."""
    cfg = default_wbc_config(RobotInfo.from_model(load_model()))
    act = jax.jit(jax.vmap(lambda q: wbc_jax.solve_wbc_qp(cfg, q).active))(qps64)
    cfg = dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver, warm_passes=passes))
    qps32 = saved_qps(jnp.float32)
    res = jax.jit(jax.vmap(lambda q, a: wbc_jax.solve_wbc_qp(cfg, q, a)))(qps32, act)
    warm = np.asarray(res.warm)
    assert warm.sum() >= min_warm, warm
    np.testing.assert_array_equal(np.asarray(res.iterations)[warm], 0)
    assert int(np.sum(np.asarray(res.status) == 0)) == 19
    dtau = []
    for k in range(19):
        qp = jax.tree.map(lambda a, k=k: a[k], qps64)
        dtau.append(np.abs(applied_torques(qp, np.asarray(res.x[k], np.float64))
                           - applied_torques(qp, piqp_x(qp))).max())
    assert max(dtau) <= 0.05, dtau
