"""The rotations a controller tick needs, as plain arrays: cross-product matrices, the
axis-angle vector of a rotation, rotations along an axis-angle path, and the tool's
orientation from the surface normal.

Each tick builds a handful of 3 x 3 rotations. Rodrigues' formula on numpy arrays
gives them in a few vectorised operations, where chains of Drake `AngleAxis` and
`RotationMatrix` objects cost a Python-to-C++ call each; `tests/test_rotations.py`
checks them against Drake's. Only the logarithm, whose robust form near a half turn
is subtle, is left to Drake.
"""

import math
import typing

import numpy as np
from pydrake.math import RotationMatrix

# [w]x = w @ _SKEW reshaped to (3, 3): K_ij = -sum_k eps_ijk w_k (Levi-Civita eps).
_SKEW = np.array([[0, 0, 0, 0, 0, -1, 0, 1, 0],
                  [0, 0, 1, 0, 0, 0, -1, 0, 0],
                  [0, -1, 0, 1, 0, 0, 0, 0, 0]], dtype=float)
_EYE = np.eye(3)
_EYE.setflags(write=False)


def skew(w: np.ndarray) -> np.ndarray:
    """The matrices [w]x (..., 3, 3) of the cross products w x (.), for w (..., 3)."""
    w = np.asarray(w, dtype=float)
    return (w @ _SKEW).reshape(w.shape[:-1] + (3, 3))


def log_rotation(R: np.ndarray) -> np.ndarray:
    """The axis-angle vector (3,) of a rotation matrix (Drake's, robust at a half turn)."""
    angle_axis = RotationMatrix(R).ToAngleAxis()
    return angle_axis.angle() * angle_axis.axis()


def rotations_along(a: np.ndarray, s: np.ndarray, R_start: np.ndarray) -> np.ndarray:
    """exp(s_i [a]x) R_start (n, 3, 3) for the values s (n,): the rotations at s_i along
    the path that turns R_start by the axis-angle vector a (3,) at s = 1.

    With a = t k (k a unit vector): exp(s t [k]x) = I + sin(s t) K + (1 - cos(s t)) K^2."""
    s = np.asarray(s, dtype=float)
    angle = math.sqrt(float(a @ a))
    if angle < 1e-12:
        return np.broadcast_to(R_start, s.shape + (3, 3)).copy()
    K = skew(a / angle)
    t = (s * angle)[:, None, None]
    return (_EYE + np.sin(t) * K + (1.0 - np.cos(t)) * (K @ K)) @ R_start


def tool_rotation(z: np.ndarray, alpha: float, R_start: np.ndarray) -> np.ndarray:
    """The tool orientation (3, 3) with its z axis along the unit vector `z`: R_start
    turned by the smallest rotation that takes its z axis to `z`, then spun by `alpha`
    about `z` (see `tool_turn`)."""
    return tool_turn(z, alpha, R_start)[0]


def tool_turn(z: np.ndarray, alpha: float, R_start: np.ndarray
              ) -> typing.Tuple[np.ndarray, np.ndarray]:
    """`tool_rotation` R_end, and the axis-angle vector a = log(R_end R_start^T) of the
    turn from R_start to it (the path R(s) = exp(s [a]x) R_start).

    The turn is a product of unit quaternions, in plain floats: the smallest rotation
    of z_start onto z, from u = z_start x z and c = z_start . z, is
    (sqrt((1 + c) / 2), u / sqrt(2 (1 + c))), with 1 + c taken as |u|^2 / (1 - c) for
    c < 0, which stays exact as z nears -z_start; at z = -z_start (no unique smallest
    rotation) it is the half turn about R_start's x axis. The spin is
    (cos(alpha / 2), sin(alpha / 2) z)."""
    zs = R_start[:, 2].tolist()
    zx, zy, zz = z.tolist()
    ux, uy, uz = zs[1] * zz - zs[2] * zy, zs[2] * zx - zs[0] * zz, zs[0] * zy - zs[1] * zx
    sin2, cos = ux * ux + uy * uy + uz * uz, zs[0] * zx + zs[1] * zy + zs[2] * zz
    if cos >= 0.0 or sin2 > 1e-18:
        one_plus_cos = 1.0 + cos if cos >= 0.0 else sin2 / (1.0 - cos)
        scale = 1.0 / math.sqrt(2.0 * one_plus_cos)
        w, x, y, k = math.sqrt(0.5 * one_plus_cos), ux * scale, uy * scale, uz * scale
    else:  # the half turn about R_start's x axis
        w, (x, y, k) = 0.0, R_start[:, 0].tolist()
    # (cs, ss z) (w, v) = (cs w - ss z.v, cs v + w ss z + ss z x v)
    cs, ss = math.cos(0.5 * alpha), math.sin(0.5 * alpha)
    w, x, y, k = (cs * w - ss * (zx * x + zy * y + zz * k),
                  cs * x + ss * (w * zx + zy * k - zz * y),
                  cs * y + ss * (w * zy + zz * x - zx * k),
                  cs * k + ss * (w * zz + zx * y - zy * x))
    if w < 0.0:  # the same rotation, by the shorter way
        w, x, y, k = -w, -x, -y, -k
    turn = np.array([[1 - 2 * (y * y + k * k), 2 * (x * y - w * k), 2 * (x * k + w * y)],
                     [2 * (x * y + w * k), 1 - 2 * (x * x + k * k), 2 * (y * k - w * x)],
                     [2 * (x * k - w * y), 2 * (y * k + w * x), 1 - 2 * (x * x + y * y)]])
    norm = math.sqrt(x * x + y * y + k * k)
    angle = 2.0 * math.atan2(norm, w)
    a = np.array([x, y, k]) * (angle / norm) if norm > 0.0 else np.zeros(3)
    return turn @ R_start, a
