"""Virtual tools and their distances to the point cloud (paper Sec. IV, DESIGN §4.2 row 5).

The controller places virtual copies of the suction tool at poses ahead along the
evolving trajectory and keeps each at a safe distance from the sensed point cloud
through velocity-damper rows. A tool is modelled as a few spheres (`Sphere`,
`ramo_drake.geometry.tool.virtual_tool_spheres`), because the distance from a sphere
to a point set and its gradient with respect to the sphere's centre are exact, cheap
and smooth almost everywhere: d = |c - p*| - r and dd/dc = (c - p*)/|c - p*|, p* the
nearest point.

`CloudDistance` builds a k-d tree over the cloud once (the cloud changes at the
sensor's rate, the queries at the controller's), and answers all spheres of a tick in
one batch. The helpers below it select which points count as obstacles: the target
object's own points (`signed_distance.points_near_shape`) and the corridor of the last
straight motion (`points_in_approach_zone`) are typically excluded before building the
tree. A held item's clearance is its own signed distance's
(`signed_distance.shape_clearance`).
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pykdtree.kdtree import KDTree

from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.jit import kernel
from ramo_drake.geometry.signed_distance import as_points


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


def sphere_arrays(spheres: list[Sphere]) -> tuple[np.ndarray, np.ndarray]:
    """(centers (n, 3), radii (n,)) of a list of spheres, for batch transforms."""
    return (np.array([s.center for s in spheres]).reshape(-1, 3),
            np.array([s.radius for s in spheres], dtype=float))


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
        points = as_points(points_W, "CloudDistance points_W")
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
        centers, radii = _query_arrays(centers_W, radii)
        n = len(centers)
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
        centers, radii = _query_arrays(centers_W, radii)
        d, grad, nearest = self.near.query(centers, radii, max_distance)
        d_apart, grad_apart, nearest_apart = self.apart.query(
            centers, radii + self.separation, max_distance)
        apart = d_apart < d
        d[apart], grad[apart], nearest[apart] = (d_apart[apart], grad_apart[apart],
                                                 nearest_apart[apart])
        return d, grad, nearest


def _query_arrays(centers_W, radii) -> tuple[np.ndarray, np.ndarray]:
    """The centres (n, 3) and radii (n,) of a query as writable C-contiguous float
    arrays, whatever the caller had (views, read-only arrays, a scalar radius): the
    compiled kernels then have one specialisation, loaded when the controller is built;
    any other layout made them load or compile another inside a tick (13 ms from the
    cache, 1.3 s without: the first move home of a run, whose arm spheres' radii were
    read-only)."""
    centers = np.require(np.asarray(centers_W, dtype=float).reshape(-1, 3), float, ("C", "W"))
    n = len(centers)
    radii = np.asarray(radii, dtype=float)
    if radii.ndim == 0:
        radii = np.full(n, float(radii))
    if radii.shape != (n,):
        raise RamoInputError(f"CloudDistance.query radii: expected a scalar or {n} radii "
                             f"(one per centre), got shape {radii.shape}")
    return centers, np.require(radii, float, ("C", "W"))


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
    points = as_points(points_W, "exclude_points points_W")
    mask = np.asarray(keep_mask, dtype=bool).reshape(-1)
    if mask.shape != (len(points),):
        raise RamoInputError(
            f"exclude_points: keep_mask has {mask.shape[0]} entries for {len(points)} points")
    return points[mask]


def points_in_approach_zone(points_W: np.ndarray, p_W_grasp, n_W, radius: float,
                            length: float) -> np.ndarray:
    """Mask (N,) of the points in the solid cylinder of `radius` whose axis starts at the
    grasp point and runs `length` along the outward normal n_W: the corridor the tool
    sweeps in its last straight motion along -n."""
    points = as_points(points_W, "points_in_approach_zone points_W")
    n = np.asarray(n_W, dtype=float).reshape(3)
    norm = np.linalg.norm(n)
    if not (np.isfinite(norm) and norm > 1e-12):
        raise RamoInputError(f"points_in_approach_zone: n_W must be a nonzero vector, got {n_W}")
    n = n / norm
    rel = points - np.asarray(p_W_grasp, dtype=float).reshape(3)
    along = rel @ n
    radial_sq = np.einsum("ij,ij->i", rel, rel) - along**2
    return (along >= 0.0) & (along <= length) & (radial_sq <= radius**2)
