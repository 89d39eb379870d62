"""The rotations a controller tick needs, as plain arrays: cross-product matrices, the
axis-angle vector of a rotation, rotations along an axis-angle path, and the tool's
orientation from the surface normal.

Each tick builds a handful of 3 x 3 rotations. Drake's `AngleAxis` and
`RotationMatrix` would cost a Python-to-C++ call per operation and numpy a dispatch
per operation on nine numbers, so they are compiled kernels (`ramo_drake.geometry.jit`) on
float64 arrays; `tests/test_rotations.py` checks them against Drake's.
"""

import math

import numpy as np

from ramo_drake.geometry.jit import kernel

# [w]x = w @ _SKEW reshaped to (3, 3): K_ij = -sum_k eps_ijk w_k (Levi-Civita eps).
_SKEW = np.array([[0, 0, 0, 0, 0, -1, 0, 1, 0],
                  [0, 0, 1, 0, 0, 0, -1, 0, 0],
                  [0, -1, 0, 1, 0, 0, 0, 0, 0]], dtype=float)


def skew(w: np.ndarray) -> np.ndarray:
    """The matrices [w]x (..., 3, 3) of the cross products w x (.), for w (..., 3)."""
    w = np.asarray(w, dtype=float)
    return (w @ _SKEW).reshape(w.shape[:-1] + (3, 3))


@kernel
def log_rotation(R: np.ndarray) -> np.ndarray:
    """The axis-angle vector (3,) of a rotation matrix (3, 3).

    Through its unit quaternion (w, v), taken by Shepperd's method from the largest
    of |w|, |v_x|, |v_y|, |v_z| so that it stays exact at and near a half turn; then
    with w >= 0 (the shorter way) the angle is 2 atan2(|v|, w) about v / |v|."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t >= R[0, 0] and t >= R[1, 1] and t >= R[2, 2]:
        r = math.sqrt(1.0 + t)
        w, f = 0.5 * r, 0.5 / r
        x, y, z = (R[2, 1] - R[1, 2]) * f, (R[0, 2] - R[2, 0]) * f, (R[1, 0] - R[0, 1]) * f
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        r = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        x, f = 0.5 * r, 0.5 / r
        w, y, z = (R[2, 1] - R[1, 2]) * f, (R[0, 1] + R[1, 0]) * f, (R[0, 2] + R[2, 0]) * f
    elif R[1, 1] >= R[2, 2]:
        r = math.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        y, f = 0.5 * r, 0.5 / r
        w, x, z = (R[0, 2] - R[2, 0]) * f, (R[0, 1] + R[1, 0]) * f, (R[1, 2] + R[2, 1]) * f
    else:
        r = math.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        z, f = 0.5 * r, 0.5 / r
        w, x, y = (R[1, 0] - R[0, 1]) * f, (R[0, 2] + R[2, 0]) * f, (R[1, 2] + R[2, 1]) * f
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(x * x + y * y + z * z)
    a = np.zeros(3)
    if norm > 0.0:
        scale = 2.0 * math.atan2(norm, w) / norm
        a[0], a[1], a[2] = x * scale, y * scale, z * scale
    return a


@kernel
def rotations_along(a: np.ndarray, s: np.ndarray, R_start: np.ndarray) -> np.ndarray:
    """exp(s_i [a]x) R_start (n, 3, 3) for the values s (n,): the rotations at s_i along
    the path that turns R_start by the axis-angle vector a (3,) at s = 1.

    With a = t k (k a unit vector): exp(s t [k]x) = I + sin(s t) K + (1 - cos(s t)) K^2."""
    out = np.empty((s.shape[0], 3, 3))
    angle = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if angle < 1e-12:
        for i in range(s.shape[0]):
            out[i] = R_start
        return out
    kx, ky, kz = a[0] / angle, a[1] / angle, a[2] / angle
    K = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    K2 = K @ K
    turn = np.empty((3, 3))
    for i in range(s.shape[0]):
        sin, one_minus_cos = math.sin(s[i] * angle), 1.0 - math.cos(s[i] * angle)
        for r in range(3):
            for c in range(3):
                turn[r, c] = (1.0 if r == c else 0.0) + sin * K[r, c] + one_minus_cos * K2[r, c]
        out[i] = turn @ R_start
    return out


def tool_rotation(z: np.ndarray, alpha: float, R_start: np.ndarray) -> np.ndarray:
    """The tool orientation (3, 3) with its z axis along the unit vector `z`: R_start
    turned by the smallest rotation that takes its z axis to `z`, then spun by `alpha`
    about `z` (see `tool_turn`)."""
    return tool_turn(z, alpha, R_start)[0]


@kernel
def tool_turn(z: np.ndarray, alpha: float, R_start: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """`tool_rotation` R_end, and the axis-angle vector a = log(R_end R_start^T) of the
    turn from R_start to it (the path R(s) = exp(s [a]x) R_start).

    The turn is a product of unit quaternions: the smallest rotation of z_start onto
    z, from u = z_start x z and c = z_start . z, is
    (sqrt((1 + c) / 2), u / sqrt(2 (1 + c))), with 1 + c taken as |u|^2 / (1 - c) for
    c < 0, which stays exact as z nears -z_start; at z = -z_start (no unique smallest
    rotation) it is the half turn about R_start's x axis. The spin is
    (cos(alpha / 2), sin(alpha / 2) z)."""
    zs0, zs1, zs2 = R_start[0, 2], R_start[1, 2], R_start[2, 2]
    zx, zy, zz = z[0], z[1], z[2]
    ux, uy, uz = zs1 * zz - zs2 * zy, zs2 * zx - zs0 * zz, zs0 * zy - zs1 * zx
    sin2, cos = ux * ux + uy * uy + uz * uz, zs0 * zx + zs1 * zy + zs2 * zz
    if cos >= 0.0 or sin2 > 1e-18:
        one_plus_cos = 1.0 + cos if cos >= 0.0 else sin2 / (1.0 - cos)
        scale = 1.0 / math.sqrt(2.0 * one_plus_cos)
        w, x, y, k = math.sqrt(0.5 * one_plus_cos), ux * scale, uy * scale, uz * scale
    else:  # the half turn about R_start's x axis
        w, x, y, k = 0.0, R_start[0, 0], R_start[1, 0], R_start[2, 0]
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
    a = np.zeros(3)
    if norm > 0.0:
        angle = 2.0 * math.atan2(norm, w)
        a[0], a[1], a[2] = x * angle / norm, y * angle / norm, k * angle / norm
    return turn @ np.ascontiguousarray(R_start), a
