"""The tick's rotations agree with Drake's AngleAxis and RotationMatrix."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RollPitchYaw, RotationMatrix

from ramo_drake.geometry.rotations import (log_rotation, rotations_along, skew, tool_rotation,
                                           tool_turn)


def _drake_tool_rotation(z, alpha, R_start: RotationMatrix) -> np.ndarray:
    """The definition: the smallest rotation of R_start's z axis onto z, then alpha about z."""
    z_start = R_start.col(2)
    axis = np.cross(z_start, z)
    sin, cos = np.linalg.norm(axis), z_start @ z
    if sin < 1e-12:
        align = RotationMatrix() if cos > 0 else RotationMatrix(AngleAxis(np.pi, R_start.col(0)))
    else:
        align = RotationMatrix(AngleAxis(np.arctan2(sin, cos), axis / sin))
    return RotationMatrix(AngleAxis(alpha, z)).multiply(align).multiply(R_start).matrix()


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(0)
    w, v = rng.normal(size=(5, 3)), rng.normal(size=3)
    np.testing.assert_allclose(skew(w) @ v, np.cross(w, v), atol=1e-15)


R_START = RotationMatrix(RollPitchYaw(3.0, 0.2, -0.4))


@pytest.mark.parametrize("z, alpha", [
    (_unit([0.1, 0.2, -0.97]), 0.3),
    (_unit([0.9, -0.3, 0.1]), -1.2),
    (R_START.col(2), 0.5),  # no turn needed
    (-R_START.col(2), 0.0),  # the half turn
    (_unit(-R_START.col(2) + [1e-7, 0.0, 0.0]), 0.0),  # nearly the half turn
    (_unit(-R_START.col(2) + [3e-5, 2e-5, 0.0]), 2.0),
])
def test_tool_rotation_matches_drake(z, alpha):
    R = tool_rotation(z, alpha, R_START.matrix())
    np.testing.assert_allclose(R, _drake_tool_rotation(z, alpha, R_START), atol=1e-9)
    np.testing.assert_allclose(R[:, 2], z, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_rotations_along_a_path_match_drake():
    a = np.array([0.4, -1.1, 0.7])
    s = np.array([0.0, 0.25, 0.6, 1.0])
    R = rotations_along(a, s, R_START.matrix())
    angle = np.linalg.norm(a)
    for s_i, R_i in zip(s, R):
        expected = RotationMatrix(AngleAxis(s_i * angle, a / angle)).multiply(R_START)
        np.testing.assert_allclose(R_i, expected.matrix(), atol=1e-12)
    np.testing.assert_allclose(log_rotation(R[-1] @ R_START.matrix().T), a, atol=1e-12)
    # No turn at all: R_start at every s.
    np.testing.assert_array_equal(rotations_along(np.zeros(3), s, R_START.matrix()),
                                  np.broadcast_to(R_START.matrix(), (4, 3, 3)))


@pytest.mark.parametrize("z, alpha", [
    (_unit([0.1, 0.2, -0.97]), 0.3),
    (_unit([0.9, -0.3, 0.1]), -2.9),
    (R_START.col(2), 0.0),  # no turn at all
    (-R_START.col(2), 1.0),
    (_unit(-R_START.col(2) + [3e-5, 2e-5, 0.0]), 2.0),
])
def test_the_turn_to_the_tool_rotation_is_its_logarithm(z, alpha):
    R_end, a = tool_turn(z, alpha, R_START.matrix())
    np.testing.assert_allclose(R_end, tool_rotation(z, alpha, R_START.matrix()), atol=0)
    np.testing.assert_allclose(a, log_rotation(R_end @ R_START.matrix().T), atol=1e-9)
    np.testing.assert_allclose(rotations_along(a, np.array([1.0]), R_START.matrix())[0], R_end,
                               atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.3, 2.0, np.pi - 1e-7, np.pi])
def test_log_rotation_matches_drake_up_to_the_half_turn(angle):
    rng = np.random.default_rng(1)
    for axis in [_unit(rng.normal(size=3)) for _ in range(4)] + [np.array([0.0, 0.0, 1.0])]:
        R = RotationMatrix(AngleAxis(angle, axis)).matrix()
        a = log_rotation(R)
        drake = RotationMatrix(R).ToAngleAxis()
        expected = drake.angle() * drake.axis()
        if angle == np.pi:  # a half turn about k is one about -k too
            expected = expected if expected @ a >= 0 else -expected
        np.testing.assert_allclose(a, expected, atol=1e-12)
        np.testing.assert_allclose(a, angle * axis if a @ axis >= 0 else -angle * axis,
                                   atol=1e-7 if angle > 3 else 1e-12)
