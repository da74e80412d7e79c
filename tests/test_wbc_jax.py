"""wbc_jax on states captured from plain MuJoCo: dynamics, limits, PIQP, and standing (the
leg-clearance rows: tests/test_leg_clearance.py)."""

import dataclasses
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from kangaroo_mjx import qp_jax
from kangaroo_mjx import wbc_jax as wbc
from kangaroo_mjx.controller import default_wbc_config
from kangaroo_mjx.planner_jax import dcm_tracking_vrp
from kangaroo_mjx.qp_reference import piqp_solve, rel_err
from kangaroo_mjx.robot import SIDES, DynamicsModel, RobotInfo, load_model

INFO = RobotInfo.from_model(load_model())
CFG = default_wbc_config(INFO, leg_clear_m=None)  # the QP without the leg-clearance rows
K_XI = 3.0  # DCM tracking gain of the standing loop [1/s]


@pytest.fixture(scope="module")
def rig():
    m = load_model()
    dm = DynamicsModel(m)
    tau_max = jnp.asarray(dm.info.tau_max)
    q_post = jnp.asarray(dm.info.q_posture)

    @jax.jit
    def control(qpos, qvel, p_feet_W, in_contact):
        dyn = dm(qpos, qvel)
        b = CFG.b_s
        xi = dyn.com_W + b * dyn.com_vel_W
        xi_ref = jnp.concatenate([jnp.mean(p_feet_W[:, :2], 0), jnp.array([CFG.com_height_m])])
        v_cmd = dcm_tracking_vrp(xi, xi_ref, xi_ref, b, K_XI)  # VRP ref = DCM ref at rest
        tgt = wbc.WBCTargets(v_cmd_W=v_cmd, com_z_ref_m=jnp.asarray(CFG.com_height_m),
                           R_base_ref_W=jnp.eye(3), in_contact=in_contact,
                           p_swing_ref_W=p_feet_W + jnp.array([0.0, 0.0, 0.05]),
                           v_swing_ref_W=jnp.zeros((2, 3)), a_swing_ref_W=jnp.zeros((2, 3)),
                           q_posture=q_post)
        return wbc.solve_wbc(CFG, dyn, tgt, tau_max), wbc.build_wbc_qp(CFG, dyn, tgt, tau_max), dyn

    return m, dm, control, np.asarray(tau_max)


def feet(m, dm, d):
    return jnp.asarray(np.stack([d.site_xpos[dm.info.sole_site_ids[s]] for s in SIDES]))


def captured_states(m, n=4, seed=0):
    """Stance keyframe settled on the floor, then perturbed joints and velocities."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        for _ in range(3):
            mujoco.mj_step(m, d)
        d.qpos[7:] += rng.normal(0, 0.03, 12)
        d.qvel[:] = rng.normal(0, 0.3, m.nv)
        mujoco.mj_forward(m, d)
        out.append(d)
    return out


@pytest.mark.parametrize("contact", [(True, True), (True, False)])
def test_wbc_dynamics_limits_and_piqp(rig, contact):
    m, dm, control, tau_max = rig
    for d in captured_states(m):
        out, qp, dyn = control(jnp.asarray(d.qpos), jnp.asarray(d.qvel), feet(m, dm, d),
                               jnp.asarray(contact))
        assert int(out.status) == qp_jax.SOLVED
        # floating-base dynamics (and the actuated rows through tau): M qdd + h = S'tau + G rho
        gen = np.asarray(qp.G) @ np.asarray(out.rho)
        S_tau = np.concatenate([np.zeros(6), np.asarray(out.tau)])
        resid = np.asarray(dyn.M) @ np.asarray(out.qdd) + np.asarray(dyn.h) - S_tau - gen
        assert np.max(np.abs(resid)) <= 1e-8
        # torque limits, unilateral generators, friction pyramid, no force on a swing foot
        assert np.all(np.abs(np.asarray(out.tau)) <= tau_max + 1e-8)
        assert np.min(np.asarray(out.rho)) >= -1e-9
        for f in range(2):
            R = np.asarray(dyn.R_sole_W[f])
            f_S = R.T @ np.asarray(out.f_sole_W[f])
            if contact[f]:
                assert f_S[2] >= 0.0
                assert abs(f_S[0]) <= CFG.mu * f_S[2] + 1e-8
                assert abs(f_S[1]) <= CFG.mu * f_S[2] + 1e-8
            else:
                np.testing.assert_allclose(f_S, 0.0, atol=1e-12)
        # PIQP on the same QP (float64)
        x = np.concatenate([np.asarray(out.qdd), np.asarray(out.rho)])
        x_ref = piqp_solve(qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u, qp.A_eq, qp.b_eq)
        assert rel_err(x, x_ref) <= 1e-5


def test_standing_with_a_push_in_plain_mujoco(rig):
    """0.7 s of standing in plain MuJoCo with the WBC and DCM feedback, a 40 N lateral push
    for 0.1 s: no fall, the CoM comes back over the feet."""
    m, dm, control, _ = rig
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)  # site positions of the keyframe
    p_feet = feet(m, dm, d)
    both = jnp.asarray([True, True])
    center = np.asarray(jnp.mean(p_feet[:, :2], 0))
    dev = []
    for k in range(700):
        d.xfrc_applied[dm.info.base_body_id, :3] = [0.0, 40.0, 0.0] if 100 <= k < 200 else 0.0
        out, _, dyn = control(jnp.asarray(d.qpos), jnp.asarray(d.qvel), p_feet, both)
        d.ctrl[dm.info.actuator_ids] = np.asarray(out.tau)
        mujoco.mj_step(m, d)
        dev.append(np.linalg.norm(np.asarray(dyn.com_W[:2]) - center))
    assert max(dev[150:250]) > 0.005  # the push did move the robot
    assert dev[-1] < 0.03
    assert d.qpos[2] > 0.9


def test_config_errors_name_the_argument():
    with pytest.raises(ValueError, match="mu"):
        CFG.replace(mu=0.0)
    with pytest.raises(ValueError, match="w_rho"):
        CFG.replace(w_rho=0.0)
    with pytest.raises(ValueError, match="loop must be one of"):
        CFG.replace(solver=dataclasses.replace(CFG.solver, loop="forever"))
    with pytest.raises(ValueError, match="matmul_precision must be one of"):
        CFG.replace(solver=dataclasses.replace(CFG.solver, matmul_precision="fast"))
    with pytest.raises(ValueError, match="start must be one of"):
        CFG.replace(solver=dataclasses.replace(CFG.solver, start="warm"))
    with pytest.raises(ValueError, match="unroll_max_n"):
        CFG.replace(solver=dataclasses.replace(CFG.solver, unroll_max_n=-1))
    with pytest.raises(ValueError, match="dense_head is set by the WBC"):
        CFG.replace(solver=dataclasses.replace(CFG.solver, dense_head=4))
    with pytest.raises(ValueError, match="solver must be a qp_jax.SolverOptions"):
        CFG.replace(solver={"max_iter": 3})
    # the model's figures have no defaults: a config without them names them
    with pytest.raises(ValueError, match="foot_half_length_m.*default_wbc_config"):
        wbc.WBCConfig()


# float32 (the GPU path) on the captured states against PIQP (measured errors in
# docs/benchmarks.md, section "Whole-body controller accuracy")
def test_wbc_float32_matches_piqp(rig):
    m, dm, control, _ = rig
    solve = jax.jit(lambda q: wbc.solve_wbc_qp(CFG, q))
    worst = 0.0
    for contact in [(True, True), (True, False)]:
        for d in captured_states(m, n=3, seed=1):
            _, qp, _ = control(jnp.asarray(d.qpos), jnp.asarray(d.qvel), feet(m, dm, d),
                               jnp.asarray(contact))
            args = [np.asarray(a) for a in (qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u,
                                           qp.A_eq, qp.b_eq)]
            res = solve(jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), qp))
            assert res.x.dtype == jnp.float32 and int(res.status) == qp_jax.SOLVED
            worst = max(worst, rel_err(res.x, piqp_solve(*args)))
    assert worst <= 3e-3, worst


def test_wbc_lsq_start_same_solution_fewer_iterations(rig):
    """The WBC's default start ("lsq") against the bounds start, float32, on captured states:
    both reach PIQP's solution, the lsq start in fewer iterations over all of them."""
    m, dm, control, _ = rig
    solve = {s: jax.jit(lambda q, s=s: wbc.solve_wbc_qp(
        CFG.replace(solver=dataclasses.replace(CFG.solver, start=s)), q)) for s in qp_jax.STARTS}
    iters = {s: [] for s in qp_jax.STARTS}
    for contact in [(True, True), (True, False)]:
        for d in captured_states(m, n=4, seed=3):
            _, qp, _ = control(jnp.asarray(d.qpos), jnp.asarray(d.qvel), feet(m, dm, d),
                               jnp.asarray(contact))
            x_ref = piqp_solve(*(np.asarray(a) for a in (qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l,
                                                       qp.u, qp.A_eq, qp.b_eq)))
            qp32 = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), qp)
            for s in qp_jax.STARTS:
                res = solve[s](qp32)
                assert int(res.status) == qp_jax.SOLVED
                assert rel_err(res.x, x_ref) <= 3e-3
                iters[s].append(int(res.iterations))
    assert CFG.solver.start == "lsq"
    assert sum(iters["lsq"]) < sum(iters["bounds"]), iters


def test_joint_torques_by_hand():
    nv = 8  # 6 base + 2 actuated
    dyn = types.SimpleNamespace(M=jnp.eye(nv) * 2.0, h=jnp.arange(nv, dtype=jnp.float32))
    G = jnp.ones((nv, 3))
    x = jnp.concatenate([jnp.ones(nv), jnp.array([1.0, 2.0, 3.0])])
    tau = wbc.joint_torques(dyn, G, x, jnp.array([100.0, 3.0]))
    # 2 * 1 + h - (1 + 2 + 3) = h - 4 for joints 6, 7: 2 and 3 (the second clipped at 3)
    np.testing.assert_allclose(tau, [2.0, 3.0])
