"""Assets: the Kangaroo model compiles cleanly, has the stated figures, and steps in MJX."""

import mujoco
import numpy as np
import pytest

from kangaroo_mjx.robot import LEG_JOINTS, SIDES, RobotInfo, load_model

RANGES = {  # assets/kangaroo/README.md, from ../shared/reference/pal_kangaroo/FACTS.md
    "hip_pitch": (-0.742, 0.663), "hip_roll": (-0.471, 0.471), "length": (0.132, 0.714),
    "ankle_pitch": (-0.742, 0.663), "ankle_roll": (-0.471, 0.471),
}
EFFORT = {"hip_yaw": 80, "hip_pitch": 230, "hip_roll": 139, "length": 1100,
          "ankle_pitch": 140, "ankle_roll": 82}


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def info(model):
    return RobotInfo.from_model(model)


def test_compiles_without_warnings(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    for _ in range(200):
        mujoco.mj_step(model, d)
    assert all(w.number == 0 for w in d.warning), [w.number for w in d.warning]


def test_mass_and_size(model, info):
    assert abs(info.total_mass_kg - 40.0) <= 0.5
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, info.stance_key_id)
    mujoco.mj_forward(model, d)
    top = max(d.geom_xpos[g, 2] + model.geom_rbound[g] * 0 + _half_height(model, g)
              for g in range(model.ngeom) if model.geom_bodyid[g] == info.base_body_id)
    assert 1.40 <= top <= 1.50, top
    for s in SIDES:
        g = info.foot_geom_ids[s]
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        np.testing.assert_allclose(2 * model.geom_size[g, :2], [0.21, 0.09], atol=1e-9)
    assert model.opt.timestep == pytest.approx(0.001)


def test_robot_info_figures(model, info):
    """RobotInfo's figures against the paper's feet (21 cm x 9 cm), the CoM of the keyframe
    computed here from the bodies' masses and CoMs, the model's gravity, and the effort limits
    and posture read by joint name."""
    assert 2 * info.foot_half_length_m == pytest.approx(0.21)
    assert 2 * info.foot_half_width_m == pytest.approx(0.09)
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, info.stance_key_id)
    mujoco.mj_forward(model, d)
    com = (model.body_mass[1:, None] * d.xipos[1:]).sum(0) / model.body_mass[1:].sum()
    sole_z = np.mean([d.site_xpos[info.sole_site_ids[s], 2] for s in SIDES])
    assert info.com_height_m == pytest.approx(com[2] - sole_z, abs=1e-9)
    assert 0.8 <= info.com_height_m <= 0.86
    assert info.gravity_mps2 == pytest.approx(9.81) and info.timestep_s == pytest.approx(0.001)
    for k, (s, j) in enumerate((s, j) for s in SIDES for j in LEG_JOINTS):
        assert info.tau_max[k] == pytest.approx(EFFORT[j])
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"leg_{s}_{j}")
        assert info.q_posture[k] == model.key_qpos[info.stance_key_id][model.jnt_qposadr[jid]]


def _half_height(model, g):
    t = model.geom_type[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return model.geom_size[g, 2]
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return model.geom_size[g, 1] + model.geom_size[g, 0]
    return 0.0


def test_joints_ranges_limits(model, info):
    assert model.nu == 12 and model.nv == 18 and model.nq == 19
    for s in SIDES:
        for j in LEG_JOINTS:
            jid = info.joint_ids[f"{s}_{j}"]
            want = "slide" if j == "length" else "hinge"
            assert model.jnt_type[jid] == getattr(mujoco.mjtJoint, f"mjJNT_{want.upper()}")
            lo, hi = model.jnt_range[jid]
            if j == "hip_yaw":
                exp = (-0.262, 0.698) if s == "left" else (-0.698, 0.262)
            else:
                exp = RANGES[j]
            assert (lo, hi) == pytest.approx(exp, abs=1e-9), (s, j)
    for k, aid in enumerate(info.actuator_ids):
        j = LEG_JOINTS[k % 6]
        assert model.actuator_ctrlrange[aid].tolist() == pytest.approx([-EFFORT[j], EFFORT[j]])
        assert model.actuator_gainprm[aid, 0] == 1.0  # plain torque / force motor
        assert model.actuator_biastype[aid] == mujoco.mjtBias.mjBIAS_NONE


def test_keyframe_soles_on_floor(model, info):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, info.stance_key_id)
    mujoco.mj_forward(model, d)
    for s in SIDES:
        assert abs(d.site_xpos[info.sole_site_ids[s], 2]) <= 1e-3
        # feet flat: sole z axis vertical
        assert d.site_xmat[info.sole_site_ids[s]].reshape(3, 3)[2, 2] == pytest.approx(1.0)


def test_contact_filter(model, info):
    """Feet touch the floor, legs touch each other, a leg never touches itself or the torso."""
    def collide(g1, g2):
        c1, a1 = model.geom_contype[g1], model.geom_conaffinity[g1]
        c2, a2 = model.geom_contype[g2], model.geom_conaffinity[g2]
        return bool((c1 & a2) or (c2 & a1))

    floor = info.floor_geom_id
    L, R = info.leg_geom_ids["left"], info.leg_geom_ids["right"]
    for s in SIDES:
        assert collide(info.foot_geom_ids[s], floor)
    assert all(collide(a, b) for a in L for b in R)
    assert not any(collide(a, b) for a in L for b in L)
    assert not any(collide(a, b) for a in R for b in R)
    assert not collide(info.foot_geom_ids["left"], info.foot_geom_ids["right"])
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "torso_col")
    assert collide(torso, floor) and not any(collide(torso, g) for g in L + R)


@pytest.fixture(scope="module")
def mjx_rollout(model, info):
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    mx = mjx.put_model(model)
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, info.stance_key_id)
    dx = mjx.put_data(model, d)

    @jax.jit
    def roll(dx):
        # one step outside the scan fixes the carry's integer dtypes (int64 under x64)
        dx = mjx.step(mx, dx)

        def body(dx, _):
            dx = mjx.step(mx, dx)
            return dx, dx.qpos
        _, qs = jax.lax.scan(body, dx, None, length=99)
        return jnp.concatenate([dx.qpos[None], qs], 0)

    return np.asarray(roll(dx))


def test_mjx_steps_without_nan(mjx_rollout):
    assert np.all(np.isfinite(mjx_rollout))


def test_mjx_matches_mujoco(model, info, mjx_rollout):
    """Zero torques from the stance keyframe: the robot sinks onto its feet and sags; plain
    MuJoCo and MJX agree over the first 100 steps (0.1 s) within 1e-4 m / rad."""
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, info.stance_key_id)
    qs = []
    for _ in range(100):
        mujoco.mj_step(model, d)
        qs.append(d.qpos.copy())
    qs = np.array(qs)
    assert np.max(np.abs(qs[:, 2] - qs[0, 2])) > 1e-3  # the test sees real motion
    np.testing.assert_allclose(mjx_rollout, qs, atol=1e-4)
