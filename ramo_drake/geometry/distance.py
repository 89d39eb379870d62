"""Virtual tools and their distances to the point cloud (paper Sec. IV, DESIGN §4.2 row 5).

The controller places virtual copies of the suction tool at poses ahead along the
evolving trajectory and keeps each at a safe distance from the sensed point cloud
through velocity-damper rows. A tool is modelled as a few spheres (`Sphere`,
`ramo_drake.geometry.tool.virtual_tool_spheres`), because the distance from a sphere to a point set and its
gradient with respect to the sphere's centre are exact, cheap and smooth almost
everywhere: d = |c - p*| - r and dd/dc = (c - p*)/|c - p*|, p* the nearest point.

`CloudDistance` builds a k-d tree over the cloud once (the cloud changes at the
sensor's rate, the queries at the controller's), and answers all spheres of a tick in
one batch. The helpers below it select which points count as obstacles: the target
object's own points (`points_near_shape`) and the corridor of the last straight motion
(`points_in_approach_zone`) are typically excluded before building the tree.
"""

from __future__ import annotations

import dataclasses as dc
import math
import typing

import numpy as np
from pydrake.geometry import Box as DrakeBox
from pydrake.geometry import Capsule as DrakeCapsule
from pydrake.geometry import Cylinder as DrakeCylinder
from pydrake.geometry import Sphere as DrakeSphere
from pydrake.math import RigidTransform
from pykdtree.kdtree import KDTree

from ramo_drake.config.catalog import (BoxShape, CylinderShape, EnvelopeShape, ObjectShape,
                                       SphereShape)
from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.jit import kernel
from ramo_drake.geometry.shapes import extents


@dc.dataclass(frozen=True)
class Sphere:
    """A sphere of a virtual tool: centre (3,) in the tool's frame, radius in m."""

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        center = np.array(self.center, dtype=float).reshape(3)
        center.setflags(write=False)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", float(self.radius))


def cover_cylinder(radius: float, z0: float, z1: float, count: int) -> list[Sphere]:
    """`count` equal spheres on the z axis that together contain the solid cylinder of
    `radius` between z0 and z1: each holds a slab of length L = (z1 - z0)/count, so its
    radius is hypot(radius, L/2)."""
    length = (z1 - z0) / count
    r = float(np.hypot(radius, length / 2))
    return [Sphere(np.array([0.0, 0.0, z0 + (i + 0.5) * length]), r) for i in range(count)]


def shape_seeds(shape: ObjectShape, spacing: float = 0.04) -> np.ndarray:
    """(m, 3) points filling the primitive's bounding box on a grid no coarser than
    `spacing`, in the object frame: where to look for the cloud points nearest to it."""
    size = extents(shape)
    counts = np.maximum(1, np.ceil(size / spacing).astype(int))
    axes = [(np.arange(n) + 0.5) / n * L - L / 2 for n, L in zip(counts, size)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def shape_clearance(field: "CloudDistance", R_WO: np.ndarray, p_WO: np.ndarray,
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


def sphere_arrays(spheres: list[Sphere]) -> tuple[np.ndarray, np.ndarray]:
    """(centers (n, 3), radii (n,)) of a list of spheres, for batch transforms."""
    return (np.array([s.center for s in spheres]).reshape(-1, 3),
            np.array([s.radius for s in spheres], dtype=float))


def _as_points(points, what: str) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.size == 0:
        return np.zeros((0, 3))
    if array.ndim != 2 or array.shape[1] != 3:
        raise RamoInputError(f"{what}: expected an (N, 3) array of points, got {array.shape}")
    return array


class CloudDistance:
    """Nearest-point distances from spheres to a fixed point cloud (in world).

    Non-finite points are dropped. The k-d tree (pykdtree's) is built once in the
    constructor, and one call answers all the spheres of a tick. In the controller's
    tick it answered in half the time of open3d's `NearestNeighborSearch`, which the
    first versions used. The tree holds the points in single precision, which searches
    faster; it only picks the nearest point (a tie within 1e-7 m could go either way),
    and the distances are computed from the points in double precision. An empty cloud
    answers d = +inf, grad = 0.
    """

    def __init__(self, points_W: np.ndarray) -> None:
        points = _as_points(points_W, "CloudDistance points_W")
        points = points[np.all(np.isfinite(points), axis=1)]
        self._points = np.ascontiguousarray(points)
        self._points.setflags(write=False)
        # The cloud's bounding box: a lower bound of every distance to it, for free.
        self._lower = points.min(axis=0) if len(points) else np.full(3, np.inf)
        self._upper = points.max(axis=0) if len(points) else np.full(3, -np.inf)
        self._tree = KDTree(self._points.astype(np.float32)) if len(points) else None

    @property
    def num_points(self) -> int:
        return len(self._points)

    @property
    def points(self) -> np.ndarray:
        """The (finite) cloud points, (N, 3), read-only."""
        return self._points

    def nearest_indices(self, centers_W: np.ndarray, k: int = 1,
                        max_distance: float = np.inf) -> np.ndarray:
        """Indices (n, k) of the k nearest cloud points (all of them if fewer) to each
        of the finite centres (n, 3), nearest first; `num_points` where there is no
        further point within `max_distance`. The cloud must not be empty."""
        centers = np.ascontiguousarray(centers_W, dtype=np.float32).reshape(-1, 3)
        bound = None if max_distance == np.inf else float(max_distance)
        _, indices = self._tree.query(centers, k=min(k, self.num_points),
                                      distance_upper_bound=bound)
        return indices.reshape(len(centers), -1)

    def query(self, centers_W, radii, max_distance: float = np.inf
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed clearance of each sphere from the cloud.

        Args:
            centers_W: (n, 3) sphere centres in world.
            radii: (n,) sphere radii (or a scalar).
            max_distance: spheres farther than this from the cloud answer d = +inf,
                without a search where its bounding box shows it: a k-d tree query
                far from the cloud visits many of its cells, and a damper that far
                out is inactive anyway.

        Returns:
            d: (n,) distance from each sphere's surface to its nearest cloud point,
                negative when the point is inside the sphere (NaN for a non-finite
                centre, +inf for an empty cloud).
            grad: (n, 3) d(d)/d(center), the unit vector from the nearest point to the
                centre (0 where they coincide, for an empty cloud or a bad centre).
            nearest: (n, 3) the nearest cloud points (NaN where there is none).
        """
        centers = np.asarray(centers_W, dtype=float).reshape(-1, 3)
        n = len(centers)
        radii = np.asarray(radii, dtype=float)
        if radii.ndim == 0:
            radii = np.full(n, float(radii))
        if radii.shape != (n,):
            raise RamoInputError(f"CloudDistance.query radii: expected a scalar or {n} radii "
                                 f"(one per centre), got shape {radii.shape}")
        if self._tree is None or n == 0:
            return np.full(n, np.inf), np.zeros((n, 3)), np.full((n, 3), np.nan)
        searched, radius = _searched(centers, radii, self._lower, self._upper,
                                     float(max_distance))
        if len(searched) == 0:
            nearest_index = np.zeros(0, dtype=np.uint32)  # as the k-d tree answers
        else:
            nearest_index = self.nearest_indices(
                centers if len(searched) == n else centers[searched], 1,
                max_distance + radius)[:, 0]
        return _clearances(centers, radii, self._points, searched, nearest_index)


class SeparatedCloudDistance:
    """Two clouds queried as one (`CloudDistance.query`'s contract): the points of
    `near` as they are, and those of `apart` as if `separation` (m) nearer, so that a
    clearance kept to this field keeps `separation` more from `apart`'s points.

    As a set of points (`points`, `nearest_indices`, `num_points`: what `crowding`
    looks at around a grasp) it is `near`: the clutter a grasp point slides away from.
    """

    def __init__(self, near: CloudDistance, apart: CloudDistance, separation: float) -> None:
        self.near, self.apart, self.separation = near, apart, float(separation)

    @property
    def num_points(self) -> int:
        return self.near.num_points

    @property
    def points(self) -> np.ndarray:
        return self.near.points

    def nearest_indices(self, centers_W: np.ndarray, k: int = 1,
                        max_distance: float = np.inf) -> np.ndarray:
        return self.near.nearest_indices(centers_W, k, max_distance)

    def query(self, centers_W, radii, max_distance: float = np.inf
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        centers = np.asarray(centers_W, dtype=float).reshape(-1, 3)
        # A contiguous copy: a broadcast view would make the compiled kernels compile
        # again for its layout, in the tick (0.5 s).
        radii = np.array(np.broadcast_to(np.asarray(radii, dtype=float), (len(centers),)))
        d, grad, nearest = self.near.query(centers, radii, max_distance)
        d_apart, grad_apart, nearest_apart = self.apart.query(
            centers, radii + self.separation, max_distance)
        apart = d_apart < d
        d[apart], grad[apart], nearest[apart] = (d_apart[apart], grad_apart[apart],
                                                 nearest_apart[apart])
        return d, grad, nearest


@kernel
def _searched(centers: np.ndarray, radii: np.ndarray, lower: np.ndarray, upper: np.ndarray,
              max_distance: float) -> tuple[np.ndarray, float]:
    """Indices of the finite centres (n, 3) whose spheres may be within `max_distance`
    of the cloud, by the distance to its bounding box [lower, upper] (a lower bound of
    the distance to the cloud); and the largest radius among them."""
    searched = np.empty(centers.shape[0], dtype=np.intp)
    count, radius = 0, 0.0
    for i in range(centers.shape[0]):
        gap_squared = 0.0
        for k in range(3):
            gap = max(lower[k] - centers[i, k], centers[i, k] - upper[k], 0.0)
            gap_squared += gap * gap
        reach = max_distance + radii[i]
        if math.isfinite(centers[i, 0] + centers[i, 1] + centers[i, 2]) and (
                gap_squared <= reach * reach):
            searched[count] = i
            count += 1
            radius = max(radius, radii[i])
    return searched[:count], radius


@kernel
def _clearances(centers: np.ndarray, radii: np.ndarray, points: np.ndarray,
                searched: np.ndarray, nearest_index: np.ndarray):
    """`CloudDistance.query`'s answer, from the nearest points `nearest_index` of the
    centres `searched` (an index past the end: none near enough): d = |c - p| - r and grad = (c - p) / |c - p| (0 where they
    coincide) there; d = +inf, grad = 0, no nearest point at the other centres (NaN d
    at a non-finite one)."""
    n = centers.shape[0]
    d = np.full(n, np.inf)
    grad = np.zeros((n, 3))
    nearest = np.full((n, 3), np.nan)
    for i in range(n):
        if not math.isfinite(centers[i, 0] + centers[i, 1] + centers[i, 2]):
            d[i] = np.nan
    for a in range(searched.shape[0]):
        if nearest_index[a] >= points.shape[0]:  # no point within the search's bound
            continue
        i, p = searched[a], points[nearest_index[a]]
        dx, dy, dz = centers[i, 0] - p[0], centers[i, 1] - p[1], centers[i, 2] - p[2]
        distance = math.sqrt(dx * dx + dy * dy + dz * dz)
        d[i] = distance - radii[i]
        if distance > 0.0:
            grad[i, 0], grad[i, 1], grad[i, 2] = dx / distance, dy / distance, dz / distance
        nearest[i] = p
    return d, grad, nearest


def crowding(field: "CloudDistance", centers_W, reach, k: int = 96):
    """How crowded by cloud points the spheres' surroundings are, and which way is
    out: phi = sum over the k nearest points p of max(0, reach - |c - p|)^2, and its
    gradient (n, 3) with respect to the centre c.

    Unlike the distance to the single nearest point, whose gradient is vertical under
    a flat sheet of clutter, the crowding of a neighbourhood also falls towards the
    sheet's edge: it tells a grasp point under clutter which way to slide.
    """
    centers = np.asarray(centers_W, dtype=float).reshape(-1, 3)
    reach = np.broadcast_to(np.asarray(reach, dtype=float), (len(centers),))
    if field.num_points == 0 or len(centers) == 0:
        return np.zeros(len(centers)), np.zeros((len(centers), 3))
    neighbours = field.points[field.nearest_indices(centers, k)]  # (n, k, 3)
    delta = centers[:, None, :] - neighbours
    dist = np.linalg.norm(delta, axis=2)
    depth = np.maximum(reach[:, None] - dist, 0.0)
    phi = np.sum(depth**2, axis=1)
    grad = -2.0 * np.einsum("nk,nkj->nj", depth / np.maximum(dist, 1e-9), delta)
    return phi, grad


def exclude_points(points_W: np.ndarray, keep_mask: np.ndarray) -> np.ndarray:
    """The points where keep_mask is True (a copy), e.g. ``exclude_points(P,
    ~points_near_shape(P, X_WO, shape, m))``."""
    points = _as_points(points_W, "exclude_points points_W")
    mask = np.asarray(keep_mask, dtype=bool).reshape(-1)
    if mask.shape != (len(points),):
        raise RamoInputError(
            f"exclude_points: keep_mask has {mask.shape[0]} entries for {len(points)} points")
    return points[mask]


def signed_distance_to_shape(points_O: np.ndarray, shape) -> np.ndarray:
    """Exact signed distance (N,) from points (N, 3) in the shape's frame to a catalog
    primitive or a Drake Box, Sphere, Cylinder or Capsule (negative inside). Box and
    envelope are boxes; the cylinder's and the capsule's axis is z."""
    p = np.ascontiguousarray(_as_points(points_O, "signed_distance_to_shape points_O"))
    return _signed_distances(p, *_shape_code(shape))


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


def signed_distance_gradient(points_O: np.ndarray, shape: ObjectShape,
                             step: float = 1e-6) -> np.ndarray:
    """Gradient (N, 3) of `signed_distance_to_shape` at points (N, 3) in the object
    frame, by central differences (exact for the primitives' piecewise-linear and
    spherical fields away from their creases); 0 where the field is flat."""
    p = np.ascontiguousarray(_as_points(points_O, "signed_distance_gradient points_O"))
    return _signed_distance_gradients(p, *_shape_code(shape), float(step))


def pose_arrays(X_WO) -> tuple[np.ndarray, np.ndarray]:
    """(R_WO, p_WO) from a pydrake RigidTransform or a 4x4 homogeneous matrix."""
    if hasattr(X_WO, "rotation") and hasattr(X_WO, "translation"):
        return np.asarray(X_WO.rotation().matrix()), np.asarray(X_WO.translation())
    X = np.asarray(X_WO, dtype=float)
    if X.shape != (4, 4):
        raise RamoInputError(f"X_WO: expected a RigidTransform or a 4x4 matrix, got {X.shape}")
    return X[:3, :3], X[:3, 3]


def points_near_shape(points_W: np.ndarray, X_WO, shape: ObjectShape,
                      margin: float) -> np.ndarray:
    """Mask (N,) of the points within `margin` of the primitive posed at X_WO (signed
    distance <= margin, so points inside count too): the object's own points, which
    must not repel the tool that is meant to touch it."""
    points = _as_points(points_W, "points_near_shape points_W")
    R_WO, p_WO = pose_arrays(X_WO)
    points_O = (points - p_WO) @ R_WO  # rows: R_WO^T (p - p_WO)
    return signed_distance_to_shape(points_O, shape) <= margin


def points_in_approach_zone(points_W: np.ndarray, p_W_grasp, n_W, radius: float,
                            length: float) -> np.ndarray:
    """Mask (N,) of the points in the solid cylinder of `radius` whose axis starts at the
    grasp point and runs `length` along the outward normal n_W: the corridor the tool
    sweeps in its last straight motion along -n."""
    points = _as_points(points_W, "points_in_approach_zone points_W")
    n = np.asarray(n_W, dtype=float).reshape(3)
    norm = np.linalg.norm(n)
    if not (np.isfinite(norm) and norm > 1e-12):
        raise RamoInputError(f"points_in_approach_zone: n_W must be a nonzero vector, got {n_W}")
    n = n / norm
    rel = points - np.asarray(p_W_grasp, dtype=float).reshape(3)
    along = rel @ n
    radial_sq = np.einsum("ij,ij->i", rel, rel) - along**2
    return (along >= 0.0) & (along <= length) & (radial_sq <= radius**2)
