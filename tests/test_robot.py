"""robot.DynamicsModel (MJX code path, its own forward computations and those read from MJX's
forward stages) against plain MuJoCo's own functions."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from kangaroo_mjx.robot import SIDES, DynamicsModel, load_model


@pytest.fixture(scope="module", params=["own", "forward_data"])
def setup(request):
    """(model, DynamicsModel, jitted (qpos, qvel) -> quantities): the model's own forward
    computations (``__call__``), or read from MJX's ``fwd_position`` and ``fwd_velocity`` as
    the simulator's shared step does (``from_forward_data``)."""
    m = load_model()
    dm = DynamicsModel(m)
    if request.param == "own":
        return m, dm, jax.jit(dm.__call__)
    mx = mjx.put_model(m)

    def from_forward(qpos, qvel):
        d = mjx.make_data(mx).replace(qpos=qpos, qvel=qvel)
        return dm.from_forward_data(mjx.fwd_velocity(mx, mjx.fwd_position(mx, d)))

    return m, dm, jax.jit(from_forward)


def perturbed_data(m, seed):
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[7:] += rng.normal(0, 0.08, 12)
    d.qpos[3:7] += rng.normal(0, 0.05, 4)
    d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
    d.qvel[:] = rng.normal(0, 0.6, m.nv)
    mujoco.mj_forward(m, d)
    return d


@pytest.mark.parametrize("seed", [0, 1])
def test_quantities_match_mujoco(setup, seed):
    m, dm, f = setup
    d = perturbed_data(m, seed)
    q = f(jnp.asarray(d.qpos), jnp.asarray(d.qvel))
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, M, d.qM) if hasattr(d, "qM") else mujoco.mj_fullM(m, d, M)
    np.testing.assert_allclose(q.M, M, atol=1e-10)
    np.testing.assert_allclose(q.h, d.qfrc_bias, atol=1e-9)
    jc = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, d, jc, dm.info.base_body_id)
    np.testing.assert_allclose(q.J_com, jc, atol=1e-12)
    np.testing.assert_allclose(q.com_W, d.subtree_com[dm.info.base_body_id], atol=1e-12)
    jb = np.zeros((3, m.nv))
    mujoco.mj_jacBody(m, d, None, jb, dm.info.base_body_id)
    np.testing.assert_allclose(q.J_base_ang, jb, atol=1e-12)
    for i, s in enumerate(SIDES):
        sid = dm.info.sole_site_ids[s]
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        np.testing.assert_allclose(q.J_sole[i], np.vstack([jp, jr]), atol=1e-12)
        np.testing.assert_allclose(q.p_sole_W[i], d.site_xpos[sid], atol=1e-12)

        # Jdot qd against a central finite difference along qvel (mj_integratePos)
        def J_at(qpos, sid=sid):
            dd = mujoco.MjData(m)
            dd.qpos[:] = qpos
            mujoco.mj_kinematics(m, dd)
            mujoco.mj_comPos(m, dd)
            a, b = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, dd, a, b, sid)
            return np.vstack([a, b])

        eps = 1e-6
        qp, qm = d.qpos.copy(), d.qpos.copy()
        mujoco.mj_integratePos(m, qp, d.qvel, eps)
        mujoco.mj_integratePos(m, qm, d.qvel, -eps)
        fd = (J_at(qp) - J_at(qm)) / (2 * eps) @ d.qvel
        np.testing.assert_allclose(q.dJqd_sole[i], fd, atol=1e-7)

    # the CoM's and the base's Jdot qd the same way
    def com_base_jacs(qpos):
        dd = mujoco.MjData(m)
        dd.qpos[:] = qpos
        mujoco.mj_kinematics(m, dd)
        mujoco.mj_comPos(m, dd)
        a, b = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSubtreeCom(m, dd, a, dm.info.base_body_id)
        mujoco.mj_jacBody(m, dd, None, b, dm.info.base_body_id)
        return a, b

    eps = 1e-6
    qp, qm = d.qpos.copy(), d.qpos.copy()
    mujoco.mj_integratePos(m, qp, d.qvel, eps)
    mujoco.mj_integratePos(m, qm, d.qvel, -eps)
    (cp, bp), (cm, bm) = com_base_jacs(qp), com_base_jacs(qm)
    np.testing.assert_allclose(q.dJqd_com, (cp - cm) / (2 * eps) @ d.qvel, atol=1e-7)
    np.testing.assert_allclose(q.dJqd_base_ang, (bp - bm) / (2 * eps) @ d.qvel, atol=1e-7)
