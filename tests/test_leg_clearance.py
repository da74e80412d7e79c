"""The WBC's leg-clearance rows (wbc_jax.leg_clearance_rows, robot.DynamicsModel's leg
capsules) against MuJoCo's own geometry, finite differences, scipy and PIQP."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.optimize import minimize

from kangaroo_mjx import qp_jax
from kangaroo_mjx import wbc_jax as wbc
from kangaroo_mjx.controller import WalkingController, default_wbc_config
from kangaroo_mjx.qp_reference import piqp_solve, rel_err
from kangaroo_mjx.robot import SIDES, DynamicsModel, load_model


@pytest.fixture(scope="module")
def rig():
    m = load_model()
    dm = DynamicsModel(m, leg_capsules=True)
    return m, dm, jax.jit(dm.__call__)


def _legs_in(m, roll_rad, seed, qvel_scale=0.5):
    """The keyframe with both hips rolled inward by ``roll_rad`` (the legs closer together),
    joints and velocities perturbed."""
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[7:] += rng.normal(0, 0.05, 12)
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        d.qpos[m.joint(f"leg_{side}_hip_roll").qposadr[0]] += sgn * roll_rad
    d.qvel[:] = rng.normal(0, qvel_scale, m.nv)
    mujoco.mj_forward(m, d)
    return d


def _gaps(m, dm, qpos):
    """[9] surface gaps [m] of the (left, right) capsule pairs from MuJoCo's mj_geomDistance."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    ids = dm.info.leg_geom_ids
    return np.array([mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a in ids["left"]
                     for b in ids["right"]])


def test_segment_closest_points_against_scipy():
    rng = np.random.default_rng(3)
    f = jax.jit(wbc.segment_closest_points)
    cases = [rng.normal(0, 1, (4, 3)) for _ in range(40)]
    p0 = rng.normal(0, 1, 3)
    d = rng.normal(0, 1, 3)
    cases.append(np.stack([p0, p0 + d, p0 + [0.3, 0, 0], p0 + [0.3, 0, 0] + 2 * d]))  # parallel
    cases.append(np.stack([p0, p0 + d, p0 + 3 * d, p0 + 4 * d]))  # collinear, apart
    for p0, p1, q0, q1 in cases:
        s, t = (float(v) for v in f(*(jnp.asarray(x) for x in (p0, p1, q0, q1))))
        assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0

        def dist(st, p0=p0, p1=p1, q0=q0, q1=q1):
            return np.linalg.norm(p0 + st[0] * (p1 - p0) - q0 - st[1] * (q1 - q0))

        best = min(minimize(dist, x0, bounds=[(0, 1), (0, 1)], method="L-BFGS-B").fun
                   for x0 in ((0.5, 0.5), (0, 0), (0, 1), (1, 0), (1, 1)))
        assert dist((s, t)) <= best + 1e-7


@pytest.mark.parametrize("seed", [0, 1])
def test_leg_capsules_match_mujoco(rig, seed):
    m, dm, f = rig
    d = _legs_in(m, 0.1, seed)
    q = f(jnp.asarray(d.qpos), jnp.asarray(d.qvel))

    def ends_and_jacs(dd):
        p, J = np.zeros((2, 3, 2, 3)), np.zeros((2, 3, 2, 3, m.nv))
        for i, s in enumerate(SIDES):
            for j, g in enumerate(dm.info.leg_geom_ids[s]):
                ax = dd.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1]
                for e, sgn in enumerate((-1.0, 1.0)):
                    p[i, j, e] = dd.geom_xpos[g] + sgn * ax
                    mujoco.mj_jac(m, dd, J[i, j, e], None, p[i, j, e], m.geom_bodyid[g])
        return p, J

    p, J = ends_and_jacs(d)
    np.testing.assert_allclose(q.p_leg_W, p, atol=1e-12)
    np.testing.assert_allclose(q.J_leg, J, atol=1e-12)
    np.testing.assert_allclose(q.r_leg_m, [[m.geom_size[g, 0] for g in dm.info.leg_geom_ids[s]]
                                           for s in SIDES])

    # Jdot qd against a central finite difference of the point Jacobians along qvel
    def J_at(qpos):
        dd = mujoco.MjData(m)
        dd.qpos[:] = qpos
        mujoco.mj_kinematics(m, dd)
        mujoco.mj_comPos(m, dd)
        return ends_and_jacs(dd)[1]

    eps = 1e-6
    qp, qm = d.qpos.copy(), d.qpos.copy()
    mujoco.mj_integratePos(m, qp, d.qvel, eps)
    mujoco.mj_integratePos(m, qm, d.qvel, -eps)
    fd = (J_at(qp) - J_at(qm)) / (2 * eps) @ d.qvel
    np.testing.assert_allclose(q.dJqd_leg, fd, atol=1e-7)


def test_default_dynamics_have_no_capsules():
    m = load_model()
    q = DynamicsModel(m)(jnp.asarray(m.key_qpos[0]), jnp.zeros(m.nv))
    assert q.p_leg_W is None and q.J_leg is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rows_give_mujoco_gaps_and_their_rates(rig, seed):
    m, dm, f = rig
    d = _legs_in(m, 0.22, seed)
    q = f(jnp.asarray(d.qpos), jnp.asarray(d.qvel))
    cfg = default_wbc_config(dm.info, leg_clear_m=0.01, leg_clear_act_m=0.5)
    A, low, gap = wbc.leg_clearance_rows(cfg, q)
    ref = _gaps(m, dm, d.qpos)
    assert np.min(ref) < 0.05  # the pose brings some pair close
    np.testing.assert_allclose(gap, ref, atol=1e-9)
    eps = 1e-6
    qp, qm = d.qpos.copy(), d.qpos.copy()
    mujoco.mj_integratePos(m, qp, d.qvel, eps)
    mujoco.mj_integratePos(m, qm, d.qvel, -eps)
    rate = (_gaps(m, dm, qp) - _gaps(m, dm, qm)) / (2 * eps)
    np.testing.assert_allclose(np.asarray(A) @ d.qvel, rate, atol=1e-6)
    # the barrier's lower side by hand; rows off beyond the activation gap
    h, h_d = ref - 0.01, rate
    _, low_cut, _ = wbc.leg_clearance_rows(cfg.replace(leg_clear_act_m=float(np.median(ref))), q)
    on = ref < np.median(ref)
    assert np.all(np.isneginf(np.asarray(low_cut)[~on]))
    np.testing.assert_allclose(np.asarray(low_cut)[on], np.asarray(low)[on])
    # low = -kp h - kd min(h_d, 0) - n' Jdot qd; n' Jdot qd from a second difference of the
    # closest points, held fixed on their capsules, along qvel
    kp = cfg.kp_leg_clear
    drift = -kp * h - 2 * np.sqrt(kp) * np.minimum(h_d, 0.0) - np.asarray(low)
    ids = dm.info.leg_geom_ids
    pairs = [(a, b) for a in ids["left"] for b in ids["right"]]
    st = [wbc.segment_closest_points(*q.p_leg_W[0, i // 3], *q.p_leg_W[1, i % 3])
          for i in range(9)]

    def points(qpos):
        dd = mujoco.MjData(m)
        dd.qpos[:] = qpos
        mujoco.mj_kinematics(m, dd)
        out = []
        for (a, b), (s_, t_) in zip(pairs, st, strict=True):
            P, Q = (dd.geom_xpos[g] + dd.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1]
                    * (2 * float(u) - 1) for g, u in ((a, s_), (b, t_)))
            out.append((P, Q))
        return np.array(out)  # [9, 2, 3]

    eps2 = 1e-4
    qp2, qm2 = d.qpos.copy(), d.qpos.copy()
    mujoco.mj_integratePos(m, qp2, d.qvel, eps2)
    mujoco.mj_integratePos(m, qm2, d.qvel, -eps2)
    x0 = points(d.qpos)
    acc = (points(qp2) - 2 * x0 + points(qm2)) / eps2**2
    n = (x0[:, 1] - x0[:, 0]) / np.linalg.norm(x0[:, 1] - x0[:, 0], axis=1, keepdims=True)
    np.testing.assert_allclose(drift, np.sum(n * (acc[:, 1] - acc[:, 0]), 1), atol=1e-4)


def _qp_pair(dm, d, leg_clear_m):
    """The WBC QP with a swing right leg asked to move toward the left one, without and with
    the leg-clearance rows."""
    dyn = dm(jnp.asarray(d.qpos), jnp.asarray(d.qvel))
    p_left, p_right = np.asarray(dyn.p_sole_W)
    tgt = wbc.WBCTargets(
        v_cmd_W=jnp.asarray([*p_left[:2], 0.0]), com_z_ref_m=jnp.asarray(0.83),
        R_base_ref_W=jnp.eye(3), in_contact=jnp.asarray([True, False]),
        p_swing_ref_W=jnp.asarray([p_left, p_left + [0.0, 0.02, 0.05]]),  # onto the left foot
        v_swing_ref_W=jnp.zeros((2, 3)), a_swing_ref_W=jnp.zeros((2, 3)),
        q_posture=jnp.asarray(dm.info.q_posture))
    base = default_wbc_config(dm.info, leg_clear_m=None)
    tau_max = jnp.asarray(dm.info.tau_max)
    return [wbc.build_wbc_qp(c, dyn, tgt, tau_max) for c in
            (base, base.replace(leg_clear_m=leg_clear_m))], base, dyn


def test_qp_with_rows_matches_piqp_and_keeps_the_barrier(rig):
    m, dm, _ = rig
    d = _legs_in(m, 0.22, 0, qvel_scale=0.0)
    (qp0, qp1), cfg, dyn = _qp_pair(dm, d, 0.02)
    assert qp0.A.shape[0] == 12 and qp1.A.shape[0] == 21
    x = {}
    for k, qp in (("free", qp0), ("rows", qp1)):
        res = jax.jit(lambda qp: wbc.solve_wbc_qp(cfg, qp))(qp)
        assert int(res.status) == qp_jax.SOLVED
        x_ref = piqp_solve(*(np.asarray(a) for a in (qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l,
                                                     qp.u, qp.A_eq, qp.b_eq)))
        assert rel_err(res.x, x_ref) <= 1e-5
        x[k] = np.asarray(res.x)
    A, low = np.asarray(qp1.A[12:]), np.asarray(qp1.l[12:])
    on = np.isfinite(low)
    assert on.any()
    assert np.any((A @ x["free"] < low - 1e-3)[on])  # the swing task alone breaks a row ...
    assert np.all((A @ x["rows"] >= low - 1e-6)[on])  # ... which the rows hold


def test_controller_passes_the_clearance_to_the_wbc():
    """The WBC's leg clearance decides whether the dynamics carry the leg capsules; the
    default is on (0.02 m), None turns the rows off; bad values name the field."""
    m = load_model()
    ctl = WalkingController(m)
    assert ctl.wbc_cfg.leg_clear_m == 0.02 and ctl.dyn_model.leg_capsules
    off = WalkingController(m, wbc_cfg=default_wbc_config(ctl.info, leg_clear_m=None))
    assert not off.dyn_model.leg_capsules
    with pytest.raises(ValueError, match="leg_clear_m"):
        default_wbc_config(ctl.info, leg_clear_m=0.5)
    with pytest.raises(ValueError, match="leg_clear_act_m"):
        default_wbc_config(ctl.info, leg_clear_m=0.05, leg_clear_act_m=0.04)
    with pytest.raises(ValueError, match="leg_capsules=True"):
        dyn = DynamicsModel(m)(jnp.asarray(m.key_qpos[0]), jnp.zeros(m.nv))
        wbc.leg_clearance_rows(default_wbc_config(ctl.info, leg_clear_m=0.01), dyn)
