"""Frame helpers (kangaroo_mjx/frames.py) against scipy's rotations."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kangaroo_mjx.frames import (
    heading_axes,
    push_direction_W,
    rot2d,
    skew,
    so3_log_vec,
    yaw_rotation_W,
)

YAWS_RAD = np.array([-3.0, -1.2, 0.0, 0.4, np.pi / 2, 2.9])


def test_yaw_rotation_against_scipy_scalar_and_batched():
    ref = Rotation.from_euler("z", YAWS_RAD[:, None]).as_matrix()  # [6, 3, 3]
    np.testing.assert_allclose(np.asarray(yaw_rotation_W(YAWS_RAD)), ref, atol=1e-6)
    for yaw, R in zip(YAWS_RAD, ref, strict=True):
        np.testing.assert_allclose(np.asarray(yaw_rotation_W(yaw)), R, atol=1e-6)
    # [2, 3] batch keeps its shape in front of the matrix axes.
    assert yaw_rotation_W(YAWS_RAD.reshape(2, 3)).shape == (2, 3, 3, 3)


def test_rot2d_is_the_planar_block_of_the_yaw_rotation():
    ref = Rotation.from_euler("z", YAWS_RAD[:, None]).as_matrix()[:, :2, :2]
    np.testing.assert_allclose(np.asarray(rot2d(YAWS_RAD)), ref, atol=1e-6)


def test_heading_axes_are_the_rotated_x_and_y_axes():
    R = Rotation.from_euler("z", YAWS_RAD[:, None])
    fwd_W, left_W = heading_axes(YAWS_RAD)
    np.testing.assert_allclose(np.asarray(fwd_W), R.apply([1.0, 0.0, 0.0])[:, :2], atol=1e-6)
    np.testing.assert_allclose(np.asarray(left_W), R.apply([0.0, 1.0, 0.0])[:, :2], atol=1e-6)


def test_push_direction_convention():
    # 0 deg forward, 90 deg left, 180 deg backward, 270 deg right, in the heading frame.
    dirs_deg = np.array([0.0, 90.0, 180.0, 270.0, -90.0, 45.0])
    yaw_rad = 0.7
    u_W = np.asarray(push_direction_W(dirs_deg, yaw_rad))
    R = Rotation.from_euler("z", yaw_rad)
    u_H = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, -1, 0],
                    [np.sqrt(0.5), np.sqrt(0.5), 0]])
    np.testing.assert_allclose(u_W, R.apply(u_H), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(u_W, axis=-1), 1.0, atol=1e-6)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(1)
    r, v = rng.standard_normal((2, 5, 3))
    np.testing.assert_allclose(np.einsum("bij,bj->bi", np.asarray(skew(r)), v), np.cross(r, v),
                               atol=1e-12)


def test_so3_log_against_scipy_including_near_pi():
    """Rotation vectors of random rotations, of small ones and of ones within 1e-7 rad of pi,
    against scipy's (the sign of an axis at exactly pi is free: compare the rotations)."""
    rng = np.random.default_rng(2)
    axes = rng.standard_normal((40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 10), rng.uniform(0, 1e-4, 10),
                             np.pi - rng.uniform(0, 1e-3, 10), np.pi - rng.uniform(0, 1e-7, 10)])
    for n, a in zip(axes, angles, strict=True):
        R = Rotation.from_rotvec(a * n).as_matrix()
        w = np.array(so3_log_vec(R))
        np.testing.assert_allclose(Rotation.from_rotvec(w).as_matrix(), R, atol=1e-6)
        assert np.linalg.norm(w) == pytest.approx(a, abs=1e-6)
        if a < np.pi - 1e-3:
            np.testing.assert_allclose(w, a * n, atol=1e-6)
    assert np.all(np.asarray(so3_log_vec(np.eye(3))) == 0.0)
