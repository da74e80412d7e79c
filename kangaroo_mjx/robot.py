"""Robot model loading: the Kangaroo scene as MuJoCo and MJX models, with names resolved once.

``load_model()`` compiles ``assets/kangaroo/scene.xml``; ``RobotInfo`` holds every id the rest
of the package needs (joints, actuators, sole sites, collision geoms), looked up by name once,
so no module uses magic indices.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import mujoco
import numpy as np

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
        return cls(
            joint_ids=joint_ids,
            qpos_adr=np.array([m.jnt_qposadr[j] for j in order]),
            dof_adr=np.array([m.jnt_dofadr[j] for j in order]),
            actuator_ids=np.array(acts),
            sole_site_ids={s: oid(mujoco.mjtObj.mjOBJ_SITE, f"leg_{s}_sole") for s in SIDES},
            foot_geom_ids={s: oid(G, f"leg_{s}_foot_col") for s in SIDES},
            leg_geom_ids={s: tuple(oid(G, f"leg_{s}_{g}") for g in
                                   ("thigh_col", "shank_col", "foot_cap")) for s in SIDES},
            floor_geom_id=oid(G, "floor") if mujoco.mj_name2id(m, G, "floor") >= 0 else -1,
            base_body_id=base,
            imu_site_id=oid(mujoco.mjtObj.mjOBJ_SITE, "imu"),
            total_mass_kg=float(m.body_subtreemass[base]),
            stance_key_id=oid(mujoco.mjtObj.mjOBJ_KEY, "stance"),
        )
