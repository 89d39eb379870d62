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
    about `z`.

    The smallest rotation, from u = z_start x z and c = z_start . z, is
    I + [u]x + [u]x^2 / (1 + c); for c < 0, 1 / (1 + c) is taken as (1 - c) / |u|^2,
    which stays exact as z nears -z_start. At z = -z_start (no unique smallest
    rotation) it is the half turn about R_start's x axis."""
    z_start = R_start[:, 2]
    u = np.array([z_start[1] * z[2] - z_start[2] * z[1],
                  z_start[2] * z[0] - z_start[0] * z[2],
                  z_start[0] * z[1] - z_start[1] * z[0]])
    sin2, cos = float(u @ u), float(z_start @ z)
    if cos >= 0.0:
        U = skew(u)
        align = _EYE + U + (U @ U) / (1.0 + cos)
    elif sin2 > 1e-18:
        U = skew(u)
        align = _EYE + U + (U @ U) * ((1.0 - cos) / sin2)
    else:
        x = R_start[:, 0]
        align = 2.0 * np.outer(x, x) - _EYE
    Z = skew(z)
    spin = _EYE + math.sin(alpha) * Z + (1.0 - math.cos(alpha)) * (Z @ Z)
    return spin @ align @ R_start
