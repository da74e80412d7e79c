"""Frames, axes and sign conventions, written once for the whole package.

- World frame ``W``: z up, gravity ``-z``; the floor is ``z = 0``. Suffix ``_W``.
- Heading frame ``H``: the world frame rotated by the walking heading ``yaw_rad`` about z;
  ``+x_H`` is forward, ``+y_H`` is the robot's left. Suffix ``_H``.
- Foot frame: the heading frame moved to the sole centre of a foot (feet are assumed to share
  the heading yaw in the planner).
- Push direction ``push_dir_deg``: the direction the force *points* in the heading frame,
  0 deg = forward, 90 deg = left, 180 deg = backward, 270 (= -90) deg = right.
- Angles in radians in code (``_rad``), degrees only at user-facing edges (``_deg``).
- Positions in metres (``_m`` or a frame suffix), times in seconds (``_s``), forces in newtons
  (``_N``), frequencies in hertz (``_hz``).
"""

from __future__ import annotations

import jax.numpy as jnp


def rot2d(angle_rad):
    """Planar rotation matrix.

    Args:
      angle_rad: [...] angle about +z [rad].

    Returns:
      [..., 2, 2] matrix R with R @ e_x = (cos, sin).
    """
    c, s = jnp.cos(angle_rad), jnp.sin(angle_rad)
    return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)


def yaw_rotation_W(yaw_rad):
    """Rotation about world z (the heading frame's orientation in the world frame).

    Args:
      yaw_rad: [...] heading [rad].

    Returns:
      [..., 3, 3] matrix R_WH, with R_WH @ v_H = v_W.
    """
    c, s = jnp.cos(yaw_rad), jnp.sin(yaw_rad)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1),
                      jnp.stack([z, z, o], -1)], -2)


def heading_axes(yaw_rad):
    """Forward and left unit vectors of the heading frame in the world frame.

    Args:
      yaw_rad: [...] heading [rad].

    Returns:
      (fwd_W [..., 2], left_W [..., 2]).
    """
    c, s = jnp.cos(yaw_rad), jnp.sin(yaw_rad)
    return jnp.stack([c, s], -1), jnp.stack([-s, c], -1)


def push_direction_W(push_dir_deg, yaw_rad=0.0):
    """Unit vector in the world frame of a push given in the heading frame.

    Args:
      push_dir_deg: [...] push direction in the heading frame [deg] (0 forward, 90 left).
      yaw_rad: [...] heading [rad].

    Returns:
      [..., 3] unit vector (z = 0).
    """
    a = jnp.deg2rad(push_dir_deg) + yaw_rad
    return jnp.stack([jnp.cos(a), jnp.sin(a), jnp.zeros_like(a)], -1)


def skew(r):
    """Cross-product matrix: ``skew(r) @ v = r x v``.

    Args:
      r: [..., 3] vector.

    Returns:
      [..., 3, 3] skew-symmetric matrix.
    """
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1),
                      jnp.stack([-y, x, o], -1)], -2)


def so3_log_vec(R):
    """Rotation vector (axis * angle, angle in [0, pi]) of a rotation matrix.

    ``R = exp(skew(w))`` for the returned ``w``. Away from pi the axis comes from the
    antisymmetric part, ``R - R' = 2 sin(angle) skew(n)``; near pi (where that part vanishes)
    from the symmetric part, ``R + R' = 2 cos(angle) I + 2 (1 - cos(angle)) n n'``, with the
    sign taken from the antisymmetric part. Both are masks, so the function is jit/vmap-able.

    Args:
      R: [3, 3] rotation matrix.

    Returns:
      [3] rotation vector [rad].
    """
    c = jnp.clip((jnp.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = jnp.arccos(c)
    v = jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = jnp.sin(angle)
    scale = jnp.where(s > 1e-6, angle / (2.0 * jnp.where(s > 1e-6, s, 1.0)), 0.5)
    w_general = scale * v
    # near pi: the axis from n n' = (R + R' - 2c I) / (2 (1 - c))
    nn = (0.5 * (R + R.T) - c * jnp.eye(3, dtype=R.dtype)) / jnp.maximum(1.0 - c, 1e-6)
    i = jnp.argmax(jnp.diag(nn))
    n = nn[:, i] / jnp.sqrt(jnp.maximum(nn[i, i], 1e-12))
    n = jnp.where(jnp.dot(n, v) < 0.0, -n, n)
    return jnp.where(c < -0.9, angle * n, w_general)
