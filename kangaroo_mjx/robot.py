"""Robot model: the Kangaroo scene, names resolved once, and dynamics quantities for the WBC.

``load_model()`` compiles ``assets/kangaroo/scene.xml``; ``RobotInfo`` holds every id the rest
of the package needs (joints, actuators, sole sites, collision geoms), looked up by name once,
so no module uses magic indices, and the model's figures that the planner and the WBC are built
from (sole half-sizes, the CoM height of the stance keyframe, gravity, the timestep, effort
limits, the posture), read from the model once: they are written nowhere else
(``controller.default_planner_config`` and ``default_wbc_config`` build the configs from
them).

``DynamicsModel`` computes ``DynamicsQuantities`` (mass matrix, bias forces, sole/CoM/base
Jacobians and their Jdot qd; on request the end points of the leg-vs-leg collision capsules
with their point Jacobians, for the WBC's leg-clearance rows) with MJX from (qpos, qvel); plain
MuJoCo data goes through the same code, so the whole-body controller sees the same quantities
on both engines. Jdot qd is each point's (or body's) acceleration at zero joint
acceleration, from the bodies' bias accelerations (MuJoCo's ``cdof_dot`` summed over each
body's dofs, the recursion of its ``rne`` without gravity): for a point p on body b, ``a_b +
alpha_b x (p - c) + omega_b x v_p`` (``mj_objectAcceleration``'s transform, c the tree's
centre of mass the spatial quantities refer to), checked against finite differences of the
Jacobians in tests/test_robot.py and tests/test_leg_clearance.py.
"""

from __future__ import annotations

import contextlib
import math
import pathlib
import sys
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

# mujoco-mjx 3.17 prints "Failed to import warp ..." to stdout when its optional Warp backend is
# missing; that would corrupt machine-read stdout (the simulate CLI's --json), so it goes to
# stderr. Imported here first: every package module that uses MJX imports this one (brax
# imports MJX too: a module that imports brax before this one lets the message reach stdout).
with contextlib.redirect_stdout(sys.stderr):
    from mujoco import mjx

ASSET_DIR = pathlib.Path(__file__).resolve().parent.parent / "assets" / "kangaroo"
SCENE_XML = ASSET_DIR / "scene.xml"
ROBOT_XML = ASSET_DIR / "kangaroo.xml"

LEG_JOINTS = ("hip_yaw", "hip_pitch", "hip_roll", "length", "ankle_pitch", "ankle_roll")
SIDES = ("left", "right")


def load_model(path: str | pathlib.Path = SCENE_XML) -> mujoco.MjModel:
    """Compile an MJCF file (default: the Kangaroo scene) into an ``MjModel``.

    Raises:
      FileNotFoundError: if ``path`` does not exist.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file not found: {path}")
    return mujoco.MjModel.from_xml_path(str(path))


@dataclass(frozen=True)
class RobotInfo:
    """Ids and static figures of the Kangaroo model, resolved from names once.

    Attributes:
      joint_ids: {"left_hip_yaw": id, ...} actuated joints.
      qpos_adr, dof_adr: [12] qpos / dof addresses of the actuated joints (left leg, right leg).
      actuator_ids: [12] actuator ids in the same order.
      sole_site_ids: {"left": id, "right": id}.
      foot_geom_ids: {"left": id, "right": id} sole boxes (floor contacts).
      leg_geom_ids: {"left": (...), "right": (...)} leg-vs-leg collision geoms.
      floor_geom_id: id of the floor plane.
      base_body_id: id of the floating base.
      imu_site_id: id of the base/IMU site.
      total_mass_kg: total mass [kg].
      stance_key_id: id of the nominal stance keyframe.
      foot_half_length_m, foot_half_width_m: half-sizes of the sole boxes (x, y) [m].
      com_height_m: CoM height above the soles in the stance keyframe [m].
      gravity_mps2: magnitude of the model's gravity (along -z) [m/s^2].
      timestep_s: the model's physics timestep [s].
      tau_max: [12] effort limits of the actuators, in actuator order [Nm, N].
      q_posture: [12] actuated joint positions of the stance keyframe [rad, m].
      hip_height_m: the hip pitch / roll axes' height above the soles in the stance keyframe [m].
      ankle_height_m: the ankle joints' height above the soles [m].
      hip_to_knee_m: [2] the fixed (lateral, down) offset [m] from the hip axes to where the
        leg-length slide starts; the ankle lies ``leg length`` further down.
      leg_length_range_m: [2] the leg-length joint's range [m].
      sole_lateral_m: the soles' lateral offset from the base's centre in the keyframe [m].
      hip_roll_max_rad: the hip roll's range, symmetric [rad].
      leg_capsule_radius_m: [3] radii of the thigh, shank and ankle-cap collision capsules [m].
    """

    joint_ids: dict
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    sole_site_ids: dict
    foot_geom_ids: dict
    leg_geom_ids: dict
    floor_geom_id: int
    base_body_id: int
    imu_site_id: int
    total_mass_kg: float
    stance_key_id: int
    foot_half_length_m: float
    foot_half_width_m: float
    com_height_m: float
    gravity_mps2: float
    timestep_s: float
    tau_max: np.ndarray
    q_posture: np.ndarray
    hip_height_m: float
    ankle_height_m: float
    hip_to_knee_m: tuple
    leg_length_range_m: tuple
    sole_lateral_m: float
    hip_roll_max_rad: float
    leg_capsule_radius_m: tuple

    @classmethod
    def from_model(cls, m: mujoco.MjModel) -> RobotInfo:
        def oid(kind, name):
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise KeyError(f"model has no {kind.name.lower()} named {name!r}")
            return i

        J = mujoco.mjtObj.mjOBJ_JOINT
        joint_ids = {f"{s}_{j}": oid(J, f"leg_{s}_{j}") for s in SIDES for j in LEG_JOINTS}
        order = [joint_ids[f"{s}_{j}"] for s in SIDES for j in LEG_JOINTS]
        acts = [oid(mujoco.mjtObj.mjOBJ_ACTUATOR, f"leg_{s}_{j}") for s in SIDES
                for j in LEG_JOINTS]
        G = mujoco.mjtObj.mjOBJ_GEOM
        base = oid(mujoco.mjtObj.mjOBJ_BODY, "base")
        feet = {s: oid(G, f"leg_{s}_foot_col") for s in SIDES}
        soles = {s: oid(mujoco.mjtObj.mjOBJ_SITE, f"leg_{s}_sole") for s in SIDES}
        key = oid(mujoco.mjtObj.mjOBJ_KEY, "stance")
        half = {tuple(np.round(m.geom_size[feet[s], :2], 12)) for s in SIDES}
        if len(half) != 1 or any(m.geom_type[feet[s]] != mujoco.mjtGeom.mjGEOM_BOX
                                 for s in SIDES):
            raise ValueError(f"the sole geoms must be boxes of one size, got half-sizes {half}")
        (half_l, half_w), = half
        # the stance keyframe: CoM height above the soles
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, key)
        mujoco.mj_forward(m, d)
        sole_z = np.mean([d.site_xpos[soles[s], 2] for s in SIDES])
        gravity = np.asarray(m.opt.gravity, float)
        if not (gravity[2] < 0.0 and np.allclose(gravity[:2], 0.0)):
            raise ValueError(f"the model's gravity must point along -z, got {gravity}")
        qpos_adr = np.array([m.jnt_qposadr[j] for j in order])
        # the left leg's geometry (the right one mirrors it): hip axes, slide, ankle
        hip = joint_ids["left_hip_pitch"]
        slide = joint_ids["left_length"]
        ankle = joint_ids["left_ankle_pitch"]
        if m.jnt_type[slide] != mujoco.mjtJoint.mjJNT_SLIDE:
            raise ValueError("the leg-length joint must be a slide")
        hip_W = d.xanchor[hip]
        ankle_W = d.xanchor[ankle]
        L0 = float(d.qpos[m.jnt_qposadr[slide]])  # the keyframe's leg length
        knee_W = ankle_W + np.array([0.0, 0.0, L0])  # the slide runs along -z in the keyframe
        roll = joint_ids["left_hip_roll"]
        leg_geoms = tuple(oid(G, f"leg_left_{g}") for g in ("thigh_col", "shank_col", "foot_cap"))
        return cls(
            joint_ids=joint_ids,
            qpos_adr=qpos_adr,
            dof_adr=np.array([m.jnt_dofadr[j] for j in order]),
            actuator_ids=np.array(acts),
            sole_site_ids=soles,
            foot_geom_ids=feet,
            leg_geom_ids={s: tuple(oid(G, f"leg_{s}_{g}") for g in
                                   ("thigh_col", "shank_col", "foot_cap")) for s in SIDES},
            floor_geom_id=oid(G, "floor") if mujoco.mj_name2id(m, G, "floor") >= 0 else -1,
            base_body_id=base,
            imu_site_id=oid(mujoco.mjtObj.mjOBJ_SITE, "imu"),
            total_mass_kg=float(m.body_subtreemass[base]),
            stance_key_id=key,
            foot_half_length_m=float(half_l),
            foot_half_width_m=float(half_w),
            com_height_m=float(d.subtree_com[base, 2] - sole_z),
            gravity_mps2=float(-gravity[2]),
            timestep_s=float(m.opt.timestep),
            tau_max=np.asarray(m.actuator_ctrlrange[np.array(acts), 1], float),
            q_posture=np.asarray(m.key_qpos[key][qpos_adr], float),
            hip_height_m=float(hip_W[2] - sole_z),
            ankle_height_m=float(ankle_W[2] - sole_z),
            hip_to_knee_m=(float(knee_W[1] - hip_W[1]), float(hip_W[2] - knee_W[2])),
            leg_length_range_m=tuple(float(x) for x in m.jnt_range[slide]),
            sole_lateral_m=float(d.site_xpos[soles["left"], 1] - d.xpos[base, 1]),
            hip_roll_max_rad=float(min(-m.jnt_range[roll, 0], m.jnt_range[roll, 1])),
            leg_capsule_radius_m=tuple(float(m.geom_size[g, 0]) for g in leg_geoms),
        )


def _segment_distance(p0, p1, q0, q1, n: int = 201) -> float:
    """Smallest distance between the segments p0-p1 and q0-q1 [m], by dense sampling of the
    first and the exact closest point on the second (numpy; a derivation, not a hot path)."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    P = p0 + s * (p1 - p0)
    d = q1 - q0
    t = np.clip(((P - q0) @ d) / (d @ d), 0.0, 1.0)[:, None]
    return float(np.min(np.linalg.norm(P - (q0 + t * d), axis=1)))


def step_region(info: RobotInfo, *, leg_margin_m: float = 0.05, side_gap_m: float = 0.03,
                cross_fore_aft_m: float = 0.30) -> dict:
    """The footstep region that the legs reach, derived from the model's leg (``RobotInfo``).

    The region bounds footstep k's offset from its predecessor, in the predecessor's heading
    frame (``planner_jax.PlannerConfig``'s ``step_*`` fields; ``y`` toward the stepping foot's
    own side). With the hips at their stance height, an ankle reaches a horizontal distance
    ``rho = sqrt(d_max^2 - (h_hip - h_ankle)^2)`` from the point below its hip, ``d_max`` the
    hip-ankle distance at the leg-length joint's upper limit less ``leg_margin_m`` (kept for
    the CoM height control). With the pelvis anywhere between the feet, the two feet's
    separation then lies in the disc of radius ``2 rho`` about the nominal stance's ``(0, 2
    w)`` (``w`` the soles' lateral offset): the region is the box inscribed in it whose inner
    side keeps the soles ``side_gap_m`` apart side by side (``y_in = sole width + gap``) and
    whose outer side lies as far beyond ``2 w`` (``y_out = 4 w - y_in``), so ``x_max = -x_min
    = sqrt((2 rho)^2 - (2 w - y_in)^2)``. The hip roll's range reaches farther sideways than
    the leg length does on the Kangaroo (``h tan(roll_max)`` against ``rho``); the smaller of
    the two is used.

    A region turned by theta (a cross-over step) may put the foot across the stance foot's
    line. ``step_cross_max_m`` is how far: the largest crossing at which, for a step
    ``cross_fore_aft_m`` ahead (the fore-and-aft separation a crossing swing needs to pass the
    stance foot, ``region_rule``'s path keep-out), the two legs' axes (hip to ankle, straight,
    the pelvis midway between the feet) stay the two thigh capsules' radii apart.

    Returns:
      dict of ``PlannerConfig`` fields, rounded to the millimetre: ``step_x_min_m``,
      ``step_x_max_m``, ``step_y_in_m``, ``step_y_out_m``, ``step_cross_max_m``.
    """
    o_y, o_z = info.hip_to_knee_m
    h = info.hip_height_m - info.ankle_height_m
    L_max = info.leg_length_range_m[1] - leg_margin_m
    d_max = math.hypot(o_y, o_z + L_max)
    if d_max <= h:
        raise ValueError(f"leg_margin_m = {leg_margin_m} leaves the leg shorter than the hip "
                         f"height ({d_max:.3f} <= {h:.3f} m)")
    rho = min(math.sqrt(d_max**2 - h**2), h * math.tan(info.hip_roll_max_rad))
    w = info.sole_lateral_m
    y_in = 2.0 * info.foot_half_width_m + side_gap_m
    x_max = math.sqrt(max((2.0 * rho) ** 2 - (2.0 * w - y_in) ** 2, 0.0))
    # cross-over: the left foot X ahead of the right (stance) foot, c across its line
    hip_y = w - o_y  # the hip axes' lateral offset from the pelvis centre
    need = info.leg_capsule_radius_m[0] * 2.0

    def clear(c):
        left_a = np.array([cross_fore_aft_m, -c, info.ankle_height_m])
        right_a = np.array([0.0, 0.0, info.ankle_height_m])
        mid = 0.5 * (left_a + right_a)
        left_h = np.array([mid[0], mid[1] + hip_y, info.hip_height_m])
        right_h = np.array([mid[0], mid[1] - hip_y, info.hip_height_m])
        return _segment_distance(left_h, left_a, right_h, right_a) >= need

    lo, hi = 0.0, 0.5
    if not clear(lo):
        cross = 0.0
    else:
        for _ in range(40):
            mid_c = 0.5 * (lo + hi)
            lo, hi = (mid_c, hi) if clear(mid_c) else (lo, mid_c)
        cross = lo
    out = dict(step_x_min_m=-x_max, step_x_max_m=x_max, step_y_in_m=y_in,
               step_y_out_m=4.0 * w - y_in, step_cross_max_m=cross)
    return {k: round(v, 3) for k, v in out.items()}


# ----------------------------------------------------------------------------------------------
# dynamics quantities for the whole-body controller, one code path for MJX and plain MuJoCo
# ----------------------------------------------------------------------------------------------


@struct.dataclass
class DynamicsQuantities:
    """Everything the whole-body controller needs, in the world frame (nv = 18).

    Attributes:
      M: [nv, nv] joint-space inertia (armature included).
      h: [nv] bias forces (Coriolis, centrifugal, gravity) = MuJoCo's qfrc_bias.
      qvel: [nv] generalised velocity (free joint: world linear, body-frame angular).
      q_act: [12], qd_act: [12] actuated joint positions / velocities (left leg, right leg).
      com_W: [3] whole-body CoM [m]; com_vel_W: [3] [m/s].
      J_com: [3, nv] CoM Jacobian; dJqd_com: [3] its Jdot qd [m/s^2].
      p_sole_W: [2, 3] sole centres (left, right) [m]; R_sole_W: [2, 3, 3] sole orientations.
      J_sole: [2, 6, nv] sole Jacobians (rows: linear xyz, angular xyz, world frame).
      dJqd_sole: [2, 6] their Jdot qd.
      v_sole_W: [2, 6] sole twists (linear, angular).
      R_base_W: [3, 3] base orientation; w_base_W: [3] base angular velocity [rad/s].
      J_base_ang: [3, nv] base angular Jacobian (world); dJqd_base_ang: [3].
      p_leg_W: [2 sides, 3 capsules, 2 ends, 3] end points of the leg collision capsules'
        axes (left, right; thigh, shank, ankle cap: ``RobotInfo.leg_geom_ids``) [m], or None
        (``DynamicsModel(leg_capsules=False)``, the default).
      J_leg: [2, 3, 2, 3, nv] their point Jacobians (world, linear); dJqd_leg: [2, 3, 2, 3]
        their Jdot qd [m/s^2]; r_leg_m: [2, 3] the capsules' radii [m]; None with ``p_leg_W``.
    """

    M: jax.Array
    h: jax.Array
    qvel: jax.Array
    q_act: jax.Array
    qd_act: jax.Array
    com_W: jax.Array
    com_vel_W: jax.Array
    J_com: jax.Array
    dJqd_com: jax.Array
    p_sole_W: jax.Array
    R_sole_W: jax.Array
    J_sole: jax.Array
    dJqd_sole: jax.Array
    v_sole_W: jax.Array
    R_base_W: jax.Array
    w_base_W: jax.Array
    J_base_ang: jax.Array
    dJqd_base_ang: jax.Array
    p_leg_W: jax.Array | None = None
    J_leg: jax.Array | None = None
    dJqd_leg: jax.Array | None = None
    r_leg_m: jax.Array | None = None


class DynamicsModel:
    """Computes ``DynamicsQuantities`` from (qpos, qvel) with MJX.

    Plain MuJoCo data goes through the same code (``from_mujoco_data``), so the controller sees
    identical quantities on both engines. Static ids are resolved once at construction.

    Args:
      m: the model.
      leg_capsules: also compute the leg collision capsules' axis end points and their point
        Jacobians (``DynamicsQuantities.p_leg_W``, ``J_leg``, ``dJqd_leg``); off, the graph has
        none of it.
    """

    def __init__(self, m: mujoco.MjModel, leg_capsules: bool = False):
        self.info = RobotInfo.from_model(m)
        self.leg_capsules = bool(leg_capsules)
        leg = np.array([self.info.leg_geom_ids[s] for s in SIDES])  # [2, 3]
        if np.any(m.geom_type[leg] != mujoco.mjtGeom.mjGEOM_CAPSULE):
            raise ValueError("the leg collision geoms (RobotInfo.leg_geom_ids) must be capsules")
        self._leg_geoms = leg
        self._leg_bodies = m.geom_bodyid[leg]
        self._leg_half_len = jnp.asarray(m.geom_size[leg, 1])
        self.leg_radius_m = np.asarray(m.geom_size[leg, 0], float)  # [2, 3]
        self.mx = mjx.put_model(m)
        self._d0 = mjx.make_data(self.mx)
        self._sole_sites = np.array([self.info.sole_site_ids[s] for s in SIDES])
        self._sole_bodies = np.array([m.site_bodyid[i] for i in self._sole_sites])
        self._bodies = np.arange(1, m.nbody)
        self._masses = jnp.asarray(m.body_mass[1:])
        self._total_mass = float(np.sum(m.body_mass[1:]))
        self.nv = m.nv
        # static: the dofs that move each body (those of its ancestors and its own), and each
        # body's tree root, so that every point Jacobian is a few vectorised operations
        anc = np.zeros((m.nbody, m.nbody), bool)
        for b in range(m.nbody):
            a = b
            while a > 0:
                anc[b, a] = True
                a = m.body_parentid[a]
        self._dof_mask = anc[:, m.dof_bodyid].astype(np.float64)  # [nbody, nv]
        self._root = np.asarray(m.body_rootid)

    def _kin(self, qpos):
        d = self._d0.replace(qpos=qpos)
        d = mjx.kinematics(self.mx, d)
        d = mjx.com_pos(self.mx, d)
        return d

    def _point_jacs(self, d, points, bodies):
        """Point Jacobians of ``points`` [P, 3] fixed on ``bodies`` [P] (static ids) at
        kinematics data ``d`` (``cdof`` and ``subtree_com`` computed): (linear [P, 3, nv],
        angular [P, 3, nv]), world frame; MJX's ``jac`` for all points at once, the dof masks
        of the kinematic tree precomputed."""
        mask = jnp.asarray(self._dof_mask[bodies], points.dtype)[..., None]  # [P, nv, 1]
        off = points - d.subtree_com[self._root[bodies]]  # [P, 3]
        rot, lin = d.cdof[:, :3], d.cdof[:, 3:]  # [nv, 3] each
        jp = (lin[None] + jnp.cross(rot[None], off[:, None])) * mask
        jr = jnp.broadcast_to(rot[None], jp.shape) * mask
        return jp.swapaxes(1, 2), jr.swapaxes(1, 2)

    def _point_bias_acc(self, d, qvel, points, bodies):
        """(linear [P, 3], angular [P, 3]) acceleration of ``points`` [P, 3] fixed on
        ``bodies`` [P] at zero joint acceleration (Jdot qd), world frame, at data ``d`` with
        ``cvel`` and ``cdof_dot`` computed (``mjx.com_vel``)."""
        mask = jnp.asarray(self._dof_mask, qvel.dtype)  # [nbody, nv]
        acc = mask @ (d.cdof_dot * qvel[:, None])  # [nbody, 6]: each body's bias acceleration
        acc, vel = acc[bodies], d.cvel[bodies]  # [P, 6] (angular, linear), about c
        off = points - d.subtree_com[self._root[bodies]]
        v_p = vel[:, 3:] + jnp.cross(vel[:, :3], off)
        a_p = acc[:, 3:] + jnp.cross(acc[:, :3], off) + jnp.cross(vel[:, :3], v_p)
        return a_p, acc[:, :3]

    def _points(self, d):
        """(points [P, 3], their bodies [P] (static)): the soles, the bodies' CoMs, the base
        origin and, with ``leg_capsules``, the leg capsules' axis end points."""
        base = self.info.base_body_id
        pts = [d.site_xpos[self._sole_sites], d.xipos[self._bodies], d.xpos[base][None]]
        ids = [self._sole_bodies, self._bodies, np.array([base])]
        if self.leg_capsules:
            pts.append(self._leg_ends(d).reshape(-1, 3))
            ids.append(np.repeat(self._leg_bodies.reshape(-1), 2))  # two ends per capsule
        return jnp.concatenate(pts, 0), np.concatenate(ids)

    def _split(self, lin, ang):
        """Per-point rows [P, 3, ...] of ``_points`` -> (sole [2, 6, ...], CoM [3, ...], base
        angular [3, ...], leg ends [2, 3, 2, 3, ...] or None)."""
        nb = self._bodies.size
        sole = jnp.concatenate([lin[:2], ang[:2]], 1)
        com = jnp.einsum("b,b...->...", self._masses, lin[2:2 + nb]) / self._total_mass
        leg = lin[3 + nb:].reshape((2, 3, 2, 3) + lin.shape[2:]) if self.leg_capsules else None
        return sole, com, ang[2 + nb], leg

    def _leg_ends(self, d):
        """[2, 3, 2, 3] end points of the leg capsules' axes at kinematics data d [m]."""
        c = d.geom_xpos[self._leg_geoms]  # [2, 3, 3]
        ax = d.geom_xmat[self._leg_geoms].reshape(2, 3, 3, 3)[..., 2]  # the capsule's z axis
        h = (self._leg_half_len[..., None] * ax).astype(c.dtype)
        return jnp.stack([c - h, c + h], axis=2)

    def __call__(self, qpos, qvel) -> DynamicsQuantities:
        """Dynamics quantities at (qpos [nq], qvel [nv])."""
        d = self._kin(qpos).replace(qvel=qvel)
        d = mjx.com_vel(self.mx, d)
        d = mjx.crb(self.mx, d)
        d = mjx.rne(self.mx, d)
        return self.from_forward_data(d)

    def from_forward_data(self, d: mjx.Data) -> DynamicsQuantities:
        """The quantities at MJX data whose position and velocity stages are computed
        (``mjx.fwd_position`` and ``mjx.fwd_velocity``, as ``mjx.step`` does before it
        applies the controls): kinematics, ``cdof``, ``subtree_com``, ``cvel``, ``cdof_dot``,
        ``qM`` and ``qfrc_bias`` are read, nothing is computed again. Same values as
        ``self(d.qpos, d.qvel)`` for data of this model."""
        qpos, qvel = d.qpos, d.qvel
        pts, ids = self._points(d)
        jp, jr = self._point_jacs(d, pts, ids)
        J_sole, J_com, J_ba, J_leg = self._split(jp, jr)
        dJs, dJc, dJb, dJl = self._split(*self._point_bias_acc(d, qvel, pts, ids))
        leg = {}
        if self.leg_capsules:
            leg = dict(p_leg_W=pts[-12:].reshape(2, 3, 2, 3), J_leg=J_leg, dJqd_leg=dJl,
                       r_leg_m=jnp.asarray(self.leg_radius_m, qvel.dtype))
        M = mjx.full_m(self.mx, d)
        R_sole = d.site_xmat[self._sole_sites].reshape(2, 3, 3)
        return DynamicsQuantities(
            M=M, h=d.qfrc_bias, qvel=qvel, q_act=qpos[self.info.qpos_adr],
            qd_act=qvel[self.info.dof_adr], com_W=d.subtree_com[self.info.base_body_id],
            com_vel_W=J_com @ qvel, J_com=J_com, dJqd_com=dJc,
            p_sole_W=d.site_xpos[self._sole_sites], R_sole_W=R_sole, J_sole=J_sole,
            dJqd_sole=dJs, v_sole_W=J_sole @ qvel,
            R_base_W=d.xmat[self.info.base_body_id].reshape(3, 3), w_base_W=J_ba @ qvel,
            J_base_ang=J_ba, dJqd_base_ang=dJb, **leg)

    def from_mujoco_data(self, d: mujoco.MjData) -> DynamicsQuantities:
        """The same quantities from plain MuJoCo data (its qpos, qvel through this code)."""
        return self(jnp.asarray(d.qpos), jnp.asarray(d.qvel))
