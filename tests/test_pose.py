"""The pose vocabulary (measurement.pose) against independent constructions."""

import cv2
import numpy as np
import pytest

from measurement.errors import InvalidInput
from measurement.pose import Pose, rotation_angle_deg, skew

RNG = np.random.default_rng(5)


def random_pose() -> Pose:
    R = cv2.Rodrigues(RNG.normal(size=3))[0]
    return Pose(R, RNG.normal(scale=100, size=3))


def test_skew_is_the_cross_product() -> None:
    v, w = RNG.normal(size=(2, 7, 3))
    assert np.allclose(skew(v) @ w[..., None], np.cross(v, w)[..., None])
    assert np.allclose(skew(v[0]) @ w[0], np.cross(v[0], w[0]))


def test_inverse_and_compose_undo_each_other() -> None:
    a_b, b_c = random_pose(), random_pose()
    x_c = RNG.normal(scale=50, size=(5, 3))
    assert np.allclose(a_b.compose(b_c).apply(x_c), a_b.apply(b_c.apply(x_c)))
    assert np.allclose(a_b.inverse().apply(a_b.apply(x_c)), x_c)
    # a camera's centre maps to its own origin
    assert np.allclose(a_b.apply(a_b.centre), 0)


def test_essential_matrix_satisfies_the_epipolar_constraint() -> None:
    cam2_cam1 = random_pose()
    x1 = RNG.normal(size=(20, 3)) + np.array([0, 0, 10])  # points in camera 1, in front
    x2 = cam2_cam1.apply(x1)
    n1, n2 = x1 / x1[:, 2:], x2 / x2[:, 2:]
    assert np.allclose(np.einsum("ni,ij,nj->n", n2, cam2_cam1.essential(), n1), 0, atol=1e-9)


def test_a_pose_is_read_only_and_checked() -> None:
    R = cv2.Rodrigues(np.array([0.1, 0.2, 0.3]))[0]
    pose = Pose(R, np.zeros(3))
    with pytest.raises(ValueError):
        pose.R[0, 0] = 2.0
    R[0, 0] = 0.5  # the caller's array is its own, still writable, and not the pose's
    assert pose.R[0, 0] != 0.5
    with pytest.raises(InvalidInput, match="proper rotation"):
        Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(InvalidInput, match="3x3 rotation"):
        Pose(np.eye(2), np.zeros(3))


def test_a_rotations_angle() -> None:
    R = cv2.Rodrigues(np.array([0.0, 0.0, np.radians(30.0)]))[0]
    assert rotation_angle_deg(R) == pytest.approx(30.0)
    assert rotation_angle_deg(np.eye(3)) == 0.0 and rotation_angle_deg(
        -np.eye(3) * [1, 1, -1]
    ) == pytest.approx(180.0)
