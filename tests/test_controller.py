"""controller: swing-trajectory formulas, and walking at 0.3 m/s in plain MuJoCo."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from kangaroo_mjx.controller import WalkingController, swing_reference
from kangaroo_mjx.robot import load_model


def test_swing_reference_endpoints_and_derivatives():
    p0, p1, T, apex = jnp.array([0.0, 0.1]), jnp.array([0.2, -0.05]), 0.5, 0.06
    p, v, a = swing_reference(p0, p1, 0.0, T, apex)
    np.testing.assert_allclose(p, [0.0, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    p, v, _ = swing_reference(p0, p1, T, T, apex)
    np.testing.assert_allclose(p, [0.2, -0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    assert float(swing_reference(p0, p1, T / 2, T, apex)[0][2]) == pytest.approx(apex)
    # velocity and acceleration are the time derivatives (central differences)
    h = 1e-6
    for t in (0.1, 0.27, 0.4):
        pp, vp, _ = swing_reference(p0, p1, t + h, T, apex)
        pm, vm, _ = swing_reference(p0, p1, t - h, T, apex)
        _, v, a = swing_reference(p0, p1, t, T, apex)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-4)


def test_walks_forward_in_plain_mujoco():
    """2 s of walking at 0.3 m/s in plain MuJoCo from the stance keyframe: no fall, and the
    base advances at the reference speed (within 20 %) over the last 1.25 s (two steps).
    At the end, ``wbc_targets`` gives the WBC exactly the inputs of ``step``: solving them
    reproduces step's torques."""
    from kangaroo_mjx import wbc_jax as W

    m = load_model()
    ctl = WalkingController(m)
    v_ref = jnp.array([0.3, 0.0])
    step = jax.jit(lambda s, q, v: ctl.step(s, q, v, v_ref)[:2])
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, ctl.info.stance_key_id)
    state = ctl.init(jnp.asarray(d.qpos), jnp.asarray(d.qvel))
    x = []
    for _ in range(2000):
        state, tau = step(state, jnp.asarray(d.qpos), jnp.asarray(d.qvel))
        d.ctrl[ctl.info.actuator_ids] = np.asarray(tau)
        mujoco.mj_step(m, d)
        x.append(d.qpos[:3].copy())
        assert d.qpos[2] > 0.85, "fell"
    x = np.array(x)
    speed = (x[-1, 0] - x[749, 0]) / 1.25
    print(f"mean forward speed over 0.75-2.0 s: {speed:.3f} m/s")
    assert abs(speed - 0.3) <= 0.06, speed

    q, qd = jnp.asarray(d.qpos), jnp.asarray(d.qvel)
    _, tau_step = step(state, q, qd)
    solve = jax.jit(lambda s, q, v: W.solve_wbc(ctl.wbc_cfg, *ctl.wbc_targets(s, q, v, v_ref),
                                                ctl.tau_max))
    out = solve(state, q, qd)
    assert int(out.status) == 0
    np.testing.assert_allclose(np.asarray(out.tau), np.asarray(tau_step), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="params"):
        ctl.wbc_targets(state, q, qd, v_ref, mode="parametrised")

