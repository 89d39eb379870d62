"""Exact signed distances to the shape primitives (negative inside), compiled: of points
to a catalog primitive or a Drake Box, Sphere, Cylinder or Capsule, their gradients, the
least over several posed shapes (the self-filter's test of a cloud against the cell,
the arm and the held item), and a primitive's clearance to a cloud (a held item's,
`shape_clearance`). Spheres cannot model a flat item, so these are the one model of
an item's surface that the controller, suction and perception share."""

from __future__ import annotations

import math
import typing

import numpy as np
from pydrake.geometry import Box as DrakeBox
from pydrake.geometry import Capsule as DrakeCapsule
from pydrake.geometry import Cylinder as DrakeCylinder
from pydrake.geometry import Sphere as DrakeSphere
from pydrake.math import RigidTransform

from ramo_drake.config.catalog import (BoxShape, CylinderShape, EnvelopeShape, ObjectShape,
                                       SphereShape)
from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.jit import kernel
from ramo_drake.geometry.shapes import extents


def as_points(points, what: str) -> np.ndarray:
    """`points` as a float (N, 3) array; refused naming `what` unless it is one."""
    array = np.asarray(points, dtype=float)
    if array.size == 0:
        return np.zeros((0, 3))
    if array.ndim != 2 or array.shape[1] != 3:
        raise RamoInputError(f"{what}: expected an (N, 3) array of points, got {array.shape}")
    return array


def pose_arrays(X_WO) -> tuple[np.ndarray, np.ndarray]:
    """(R_WO, p_WO) from a pydrake RigidTransform or a 4x4 homogeneous matrix."""
    if hasattr(X_WO, "rotation") and hasattr(X_WO, "translation"):
        return np.asarray(X_WO.rotation().matrix()), np.asarray(X_WO.translation())
    X = np.asarray(X_WO, dtype=float)
    if X.shape != (4, 4):
        raise RamoInputError(f"X_WO: expected a RigidTransform or a 4x4 matrix, got {X.shape}")
    return X[:3, :3], X[:3, 3]


def signed_distance_to_shape(points_O: np.ndarray, shape) -> np.ndarray:
    """Exact signed distance (N,) from points (N, 3) in the shape's frame to a catalog
    primitive or a Drake Box, Sphere, Cylinder or Capsule (negative inside). Box and
    envelope are boxes; the cylinder's and the capsule's axis is z."""
    p = np.ascontiguousarray(as_points(points_O, "signed_distance_to_shape points_O"))
    return _signed_distances(p, *_shape_code(shape))


def signed_distance_gradient(points_O: np.ndarray, shape: ObjectShape,
                             step: float = 1e-6) -> np.ndarray:
    """Gradient (N, 3) of `signed_distance_to_shape` at points (N, 3) in the object
    frame, by central differences (exact for the primitives' piecewise-linear and
    spherical fields away from their creases); 0 where the field is flat."""
    p = np.ascontiguousarray(as_points(points_O, "signed_distance_gradient points_O"))
    return _signed_distance_gradients(p, *_shape_code(shape), float(step))


def least_signed_distance(points_W: np.ndarray, shapes: typing.Sequence,
                          X_WG: typing.Sequence[RigidTransform]) -> np.ndarray:
    """The smallest signed distance (N,) of each point (3 x N, world) to any of the
    `shapes` (as `signed_distance_to_shape` takes them) posed at X_WG; +inf with no
    shapes. One compiled pass over the points: the cloud's hundreds of thousands of
    points are tested against the bin's walls, the arm's links and the held item at
    every refresh."""
    points = np.ascontiguousarray(np.asarray(points_W, dtype=float).reshape(3, -1))
    codes = [_shape_code(shape) for shape in shapes]
    kinds = np.array([kind for kind, _ in codes], dtype=np.int64)
    halves = np.array([half for _, half in codes], dtype=float).reshape(-1, 3)
    R_WG = np.array([X.rotation().matrix() for X in X_WG], dtype=float).reshape(-1, 3, 3)
    p_WG = np.array([X.translation() for X in X_WG], dtype=float).reshape(-1, 3)
    return _least_signed_distances(points, kinds, halves, R_WG, p_WG)


def points_near_shape(points_W: np.ndarray, X_WO, shape: ObjectShape,
                      margin: float) -> np.ndarray:
    """Mask (N,) of the points within `margin` of the primitive posed at X_WO (signed
    distance <= margin, so points inside count too): the object's own points, which
    must not repel the tool that is meant to touch it."""
    points = as_points(points_W, "points_near_shape points_W")
    R_WO, p_WO = pose_arrays(X_WO)
    points_O = (points - p_WO) @ R_WO  # rows: R_WO^T (p - p_WO)
    return signed_distance_to_shape(points_O, shape) <= margin


def shape_seeds(shape: ObjectShape, spacing: float = 0.04) -> np.ndarray:
    """(m, 3) points filling the primitive's bounding box on a grid no coarser than
    `spacing`, in the object frame: where to look for the cloud points nearest to it."""
    size = extents(shape)
    counts = np.maximum(1, np.ceil(size / spacing).astype(int))
    axes = [(np.arange(n) + 0.5) / n * L - L / 2 for n, L in zip(counts, size)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def shape_clearance(field, R_WO: np.ndarray, p_WO: np.ndarray,
                    shape: ObjectShape, seeds_O: np.ndarray, k: int = 16,
                    max_distance: float = np.inf):
    """Exact clearance of a primitive, at each of P poses, to the cloud.

    Spheres cannot model a flat item (an envelope's would reach into the floor it lies
    on), so a held item keeps its clearance with its own signed distance: the `k` cloud
    points nearest to each seed (`shape_seeds`) are the candidates, the smallest signed
    distance among them is the clearance.

    Args:
        R_WO: (P, 3, 3) orientations; p_WO: (P, 3) positions of the primitive.
        max_distance: points farther than this from every seed are no candidates; a
            pose without any answers d = +inf (its item is then farther from the cloud
            than max_distance less the seeds' spacing). A k-d tree search far from
            the cloud visits many of its cells, and a damper that far out is inactive.
    Returns:
        d: (P,) clearances (+inf for an empty cloud).
        grad: (P, 3) d(d)/d(p_WO) in world (0 where there is no point).
    """
    R_WO = np.ascontiguousarray(R_WO, dtype=float).reshape(-1, 3, 3)
    p_WO = np.ascontiguousarray(p_WO, dtype=float).reshape(-1, 3)
    poses = len(p_WO)
    kind, parameters = _shape_code(shape)
    if field.num_points == 0 or poses == 0:
        return np.full(poses, np.inf), np.zeros((poses, 3))
    seeds_W = p_WO[:, None, :] + seeds_O @ R_WO.transpose(0, 2, 1)  # (P, m, 3)
    near = field.nearest_indices(seeds_W.reshape(-1, 3), k, max_distance).reshape(poses, -1)
    return _shape_clearances(field.points, near, R_WO, p_WO, kind, parameters)


# How the compiled signed distances know a primitive: a code and its half-sizes.
_SPHERE, _CYLINDER, _BOX, _CAPSULE = 0, 1, 2, 3


def _shape_code(shape) -> tuple[int, np.ndarray]:
    """(code, half-sizes (3,)) of a catalog primitive or a Drake Box, Sphere, Cylinder
    or Capsule: a sphere's radius; a cylinder's or a capsule's radius and half length
    (axis z); a box's (or an envelope's) half edges along x, y, z."""
    if isinstance(shape, SphereShape):
        return _SPHERE, np.array([shape.diameter / 2, 0.0, 0.0])
    if isinstance(shape, CylinderShape):
        return _CYLINDER, np.array([shape.diameter / 2, shape.height / 2, 0.0])
    if isinstance(shape, BoxShape):
        return _BOX, np.asarray(shape.size, dtype=float) / 2
    if isinstance(shape, EnvelopeShape):
        return _BOX, np.array([shape.length, shape.width, shape.thickness]) / 2
    if isinstance(shape, DrakeSphere):
        return _SPHERE, np.array([shape.radius(), 0.0, 0.0])
    if isinstance(shape, DrakeCylinder):
        return _CYLINDER, np.array([shape.radius(), shape.length() / 2, 0.0])
    if isinstance(shape, DrakeBox):
        return _BOX, np.asarray(shape.size(), dtype=float) / 2
    if isinstance(shape, DrakeCapsule):
        return _CAPSULE, np.array([shape.radius(), shape.length() / 2, 0.0])
    raise RamoInputError(f"signed distance: unsupported shape {shape!r}; expected a "
                         f"catalog primitive or a Drake Box, Sphere, Cylinder or Capsule")


@kernel
def _signed_distance(kind: int, half: np.ndarray, x: float, y: float, z: float) -> float:
    """The exact signed distance of the point (x, y, z) in the primitive's frame to it
    (negative inside): |p| - r for a sphere, the distance to the axis segment less
    r for a capsule; for a cylinder and a box, with q the point's excess over the
    half-sizes along each of their axes, |max(q, 0)| + min(max_i q_i, 0)."""
    if kind == _SPHERE:
        return math.sqrt(x * x + y * y + z * z) - half[0]
    if kind == _CAPSULE:
        dz = z - min(max(z, -half[1]), half[1])
        return math.sqrt(x * x + y * y + dz * dz) - half[0]
    if kind == _CYLINDER:
        q0, q1, q2 = math.sqrt(x * x + y * y) - half[0], abs(z) - half[1], -np.inf
    else:
        q0, q1, q2 = abs(x) - half[0], abs(y) - half[1], abs(z) - half[2]
    o0, o1, o2 = max(q0, 0.0), max(q1, 0.0), max(q2, 0.0)
    return math.sqrt(o0 * o0 + o1 * o1 + o2 * o2) + min(max(q0, q1, q2), 0.0)


@kernel
def _signed_distances(points: np.ndarray, kind: int, half: np.ndarray) -> np.ndarray:
    d = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        d[i] = _signed_distance(kind, half, points[i, 0], points[i, 1], points[i, 2])
    return d


@kernel
def _signed_distance_gradient(kind: int, half: np.ndarray, x: float, y: float, z: float,
                              step: float) -> tuple[float, float, float]:
    """The gradient of `_signed_distance` at (x, y, z), by central differences of
    `step` (exact for the primitives' piecewise-linear and spherical fields away from
    their creases)."""
    return ((_signed_distance(kind, half, x + step, y, z)
             - _signed_distance(kind, half, x - step, y, z)) / (2 * step),
            (_signed_distance(kind, half, x, y + step, z)
             - _signed_distance(kind, half, x, y - step, z)) / (2 * step),
            (_signed_distance(kind, half, x, y, z + step)
             - _signed_distance(kind, half, x, y, z - step)) / (2 * step))


@kernel
def _signed_distance_gradients(points: np.ndarray, kind: int, half: np.ndarray,
                               step: float) -> np.ndarray:
    grad = np.empty((points.shape[0], 3))
    for i in range(points.shape[0]):
        grad[i, 0], grad[i, 1], grad[i, 2] = _signed_distance_gradient(
            kind, half, points[i, 0], points[i, 1], points[i, 2], step)
    return grad


@kernel
def _least_signed_distances(points: np.ndarray, kinds: np.ndarray, halves: np.ndarray,
                            R_WG: np.ndarray, p_WG: np.ndarray) -> np.ndarray:
    n = points.shape[1]
    best = np.full(n, np.inf)
    for g in range(kinds.shape[0]):
        R, p, half, kind = R_WG[g], p_WG[g], halves[g], kinds[g]
        for i in range(n):
            dx, dy, dz = points[0, i] - p[0], points[1, i] - p[1], points[2, i] - p[2]
            x = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz  # R^T (point - p)
            y = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
            z = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
            value = _signed_distance(kind, half, x, y, z)
            if value < best[i]:
                best[i] = value
    return best


@kernel
def _shape_clearances(points: np.ndarray, near: np.ndarray, R_WO: np.ndarray,
                      p_WO: np.ndarray, kind: int, half: np.ndarray, step: float = 1e-6):
    """`shape_clearance` from its candidates near (P, c), indices into points (an
    index past the end: none): per pose, the least signed distance of the candidates
    in the primitive's frame, and its gradient with respect to p_WO in world, by
    central differences of `step` (moving the item by dp moves a point by -dp)."""
    poses = near.shape[0]
    d, grad = np.full(poses, np.inf), np.zeros((poses, 3))
    for pose in range(poses):
        R, p = R_WO[pose], p_WO[pose]
        wx = wy = wz = 0.0
        for c in range(near.shape[1]):
            index = near[pose, c]
            if index >= points.shape[0]:
                continue
            dx, dy, dz = (points[index, 0] - p[0], points[index, 1] - p[1],
                          points[index, 2] - p[2])
            x = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz  # R^T (point - p)
            y = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
            z = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
            value = _signed_distance(kind, half, x, y, z)
            if value < d[pose]:
                d[pose], wx, wy, wz = value, x, y, z
        if d[pose] == np.inf:
            continue
        gx, gy, gz = _signed_distance_gradient(kind, half, wx, wy, wz, step)
        for i in range(3):
            grad[pose, i] = -(R[i, 0] * gx + R[i, 1] * gy + R[i, 2] * gz)
    return d, grad
