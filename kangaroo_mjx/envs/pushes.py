"""Push schedules: forces on the torso, each for a fixed duration from its onset.

A robot carries up to ``max_pushes`` push slots (``Pushes``), each a force magnitude [N], a
direction in the robot's heading frame [deg] (``frames.push_direction_W``: 0 = forward, 90 =
left) and an onset [s]; a slot with zero force is unused. ``push_force_W`` sums the slots that
are on at a time (onset inclusive, onset + duration exclusive).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from kangaroo_mjx.frames import push_direction_W
from kangaroo_mjx.validation import check_range


@struct.dataclass
class Pushes:
    """Push schedule of one robot (leading batch axis under vmap).

    Attributes:
      force_N: [P] magnitudes [N] (0 = unused slot).
      dir_deg: [P] directions in the heading frame [deg] (0 forward, 90 left).
      t_onset_s: [P] onset times [s].
    """

    force_N: jax.Array
    dir_deg: jax.Array
    t_onset_s: jax.Array

    @classmethod
    def make(cls, pushes=(), max_pushes: int = 4, dtype=jnp.float32) -> Pushes:
        """From a list of ``(force_N, dir_deg, t_onset_s)``, padded to ``max_pushes`` slots.

        Raises:
          ValueError: for more than ``max_pushes`` pushes, a negative or non-finite force, or
            a negative or non-finite onset time.
        """
        pushes = list(pushes)
        if len(pushes) > max_pushes:
            raise ValueError(f"at most max_pushes={max_pushes} pushes, got {len(pushes)}")
        arr = np.zeros((max_pushes, 3))
        for i, p in enumerate(pushes):
            f, d, t = (float(x) for x in p)
            check_range(f"pushes[{i}].force_N", f, 0.0, 1e5, unit="N")
            check_range(f"pushes[{i}].dir_deg", d, -360.0, 360.0, unit="deg")
            check_range(f"pushes[{i}].t_onset_s", t, 0.0, 1e4, unit="s")
            arr[i] = (f, d, t)
        return cls(*(jnp.asarray(arr[:, k], dtype) for k in range(3)))


def push_force_W(pushes: Pushes, t_s, yaw_rad, duration_s: float):
    """[3] total push force at time ``t_s`` (onset inclusive, end exclusive) [N].

    Args:
      pushes: the robot's push schedule.
      t_s: [] time [s].
      yaw_rad: [] heading [rad].
      duration_s: duration of every push [s].
    """
    on = (t_s >= pushes.t_onset_s - 1e-9) & (t_s < pushes.t_onset_s + duration_s - 1e-9)
    u = push_direction_W(pushes.dir_deg, yaw_rad)
    return jnp.sum(jnp.where(on[:, None], pushes.force_N[:, None] * u, 0.0), axis=0)


PUSH_POINTS = ("torso_com", "pelvis", "com")


def push_wrench_W(f_push_W, point: str, torso_com_W, pelvis_W, com_W):
    """[6] the (force, torque) of ``xfrc_applied`` on the base body for a push ``f_push_W`` [3]
    [N] whose line of action passes through ``point``: the base body's own CoM
    (``"torso_com"``: no torque; the torso lumps most of the base's mass, 0.33 m above the
    whole-body CoM), the base frame's origin (``"pelvis"``, between the hip joints) or the
    whole-body CoM (``"com"``: no moment about it). MuJoCo applies ``xfrc_applied`` at the
    body's CoM, so a push through a point ``p`` adds the torque ``(p - torso_com) x f``.

    Args:
      f_push_W: [3] push force [N]; point: one of ``PUSH_POINTS``.
      torso_com_W, pelvis_W, com_W: [3] the base body's CoM, its frame origin, the whole-body
        CoM [m].
    """
    f = jnp.asarray(f_push_W)
    if point == "torso_com":  # static: the default graph has no torque
        return jnp.concatenate([f, jnp.zeros_like(f)])
    p = {"pelvis": pelvis_W, "com": com_W}[point]
    return jnp.concatenate([f, jnp.cross(jnp.asarray(p) - jnp.asarray(torso_com_W), f)])

