"""Point clouds of the bin for the reactive controller: from depth cameras, files or the
scene's CAD geometry, in the world frame, refreshed periodically.

Every source is a LeafSystem with the same two outputs: ``point_cloud_W`` (a Drake
`PointCloud`, xyz in the world frame W) and ``cloud_age`` (seconds since the cloud was
last refreshed). The controller only ever sees ``point_cloud_W``, so a simulated
camera, a recorded cloud and the sampled CAD model (the paper's simulation, §V-B)
are interchangeable. Sensor effects (depth noise, dropouts, bin walls not sensed, as
with the paper's Ensenso, Fig. 6) are off by default and set in `PerceptionConfig`.

The camera cloud is cut to a work volume (the bin and a margin above its rim),
thinned on a voxel grid, and cleaned of the robot and of the item it holds, tested
against their *current* collision geometry (analytic spheres, cylinders, boxes,
capsules, inflated by a margin) so the arm does not see itself as an obstacle.
"""

import dataclasses as dc
import os
import statistics
import time
import typing
from pathlib import Path

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import Box, Capsule, Cylinder, Sphere
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import (BasicVector, Context, DiagramBuilder, LeafSystem,
                                       State)
from pydrake.systems.sensors import CameraConfig

from ramo_drake.errors import RamoInputError

# Cameras, geometry, file: the kinds of point-cloud source.
SOURCES = ("cameras", "geometry", "file")


@dc.dataclass
class TimedCloudFile:
    """One cloud of a recorded sequence: shown from `time` until the next one's."""

    # Simulated time (s) from which this cloud is the current one.
    time: float = 0.0
    # A .pcd, .ply or .npy file (N x 3 or 3 x N xyz, world frame); a path relative to
    # the scenario file, or absolute.
    file: str = ""


@dc.dataclass
class PerceptionConfig:
    """Where the controller's point cloud comes from and what the sensor does to it.

    All sensor effects are off by default. Meant to be a field of `Scenario`.
    """

    # "cameras" (the scenario's depth cameras), "geometry" (the scene's surfaces
    # sampled, as from a CAD model) or "file" (`file` or `file_sequence`).
    source: str = "cameras"
    # Seconds between refreshes of the cloud (0.1 s: 10 Hz).
    refresh_period: float = 0.1
    # Edge of the voxel grid that thins the cloud (m); 0 keeps every point.
    voxel_size: float = 0.005
    # Keep only points in the work volume: the bin interior widened by
    # `work_volume_margin` on each side and reaching `height_above_rim` above the rim.
    crop_to_work_volume: bool = True
    work_volume_margin: float = 0.03
    height_above_rim: float = 0.3
    # Points closer than this to the robot's or the held item's collision geometry are
    # removed (m); cameras only.
    self_filter_margin: float = 0.01
    # Use every n-th pixel row and column of the depth images (1: all).
    pixel_stride: int = 1
    # Standard deviation of Gaussian depth noise (m) for cameras; of isotropic
    # position noise for the geometry source. 0 is noise-free.
    depth_noise_std: float = 0.0
    # Probability that a refresh yields nothing (the previous cloud is kept and its
    # age grows).
    dropout_probability: float = 0.0
    # Seed of the noise and dropouts; draws are derived from (seed, refresh index).
    seed: int = 0
    # False removes the points on the bin walls (within `wall_margin`), as the
    # paper's sensor did not see them.
    walls_sensed: bool = True
    wall_margin: float = 0.005
    # Spacing of the samples on the scene's surfaces for the geometry source (m).
    geometry_spacing: float = 0.005
    # The cloud file for the file source (static cloud), or...
    file: str = ""
    # ...a timed sequence of files, switching at their times (first time 0).
    file_sequence: typing.List[TimedCloudFile] = dc.field(default_factory=list)


def check_perception_config(config: PerceptionConfig, where: str = "perception") -> None:
    """Refuses a config that cannot work, naming the field."""
    if config.source not in SOURCES:
        raise RamoInputError(
            f"{where}.source: unknown source '{config.source}'; expected one of {list(SOURCES)}")
    for field in ("refresh_period", "geometry_spacing"):
        value = getattr(config, field)
        if not (np.isfinite(value) and value > 0):
            raise RamoInputError(f"{where}.{field}: expected a positive number, got {value}")
    for field in ("voxel_size", "work_volume_margin", "height_above_rim", "self_filter_margin",
                  "depth_noise_std", "wall_margin"):
        value = getattr(config, field)
        if not (np.isfinite(value) and value >= 0):
            raise RamoInputError(f"{where}.{field}: expected 0 or more, got {value}")
    if not 0 <= config.dropout_probability < 1:
        raise RamoInputError(f"{where}.dropout_probability: expected a probability in [0, 1), "
                             f"got {config.dropout_probability}")
    if config.pixel_stride < 1:
        raise RamoInputError(f"{where}.pixel_stride: expected 1 or more, got {config.pixel_stride}")
    if config.source == "file":
        if bool(config.file) == bool(config.file_sequence):
            raise RamoInputError(
                f"{where}: the file source needs exactly one of `file` or `file_sequence`")
        times = [entry.time for entry in config.file_sequence]
        if times and (times[0] != 0 or any(b <= a for a, b in zip(times, times[1:]))):
            raise RamoInputError(f"{where}.file_sequence: times must start at 0 and increase, "
                                 f"got {times}")


# ---------------------------------------------------------------------------------------
# Point arrays and Drake point clouds.

def make_point_cloud(xyz_W: np.ndarray) -> PointCloud:
    """A Drake PointCloud (xyz only) holding the 3 x N array `xyz_W`."""
    xyz_W = np.asarray(xyz_W, dtype=np.float32).reshape(3, -1)
    cloud = PointCloud(xyz_W.shape[1], Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = xyz_W
    return cloud


def voxel_downsample(xyz: np.ndarray, voxel_size: float) -> np.ndarray:
    """One point per occupied cell of a grid of `voxel_size`: the first point (in input
    order) that falls in it; 3 x M in the input's dtype.

    A measured point is kept rather than the cell's centroid: it stays on the surface
    (a centroid cuts corners and edges) and the thinning is O(N) with a dense table of
    cells, several times faster than a centroid of hundreds of thousands of points.
    """
    xyz = np.asarray(xyz)
    if voxel_size <= 0 or xyz.shape[1] == 0:
        return xyz
    lower = xyz.min(axis=1)
    cell = ((xyz - lower[:, None]) * (1.0 / voxel_size)).astype(np.int64)
    dims = cell.max(axis=1) + 1
    if np.prod(dims.astype(float)) < 5e7:
        index = cell[0] + dims[0] * (cell[1] + dims[1] * cell[2])
        first = np.full(int(np.prod(dims)), -1, dtype=np.int64)
        # Written back to front, so the first point of each cell is the one that stays.
        first[index[::-1]] = np.arange(index.size - 1, -1, -1)
        return xyz[:, first[first >= 0]]
    _, keep = np.unique(cell, axis=1, return_index=True)
    return xyz[:, np.sort(keep)]


# ---------------------------------------------------------------------------------------
# Analytic solids: what the self-filter and the wall removal test points against.

@dc.dataclass(frozen=True)
class Solid:
    """A convex solid attached to a body: `shape` at X_BG in the frame of body `body`."""

    name: str
    body: int
    X_BG: RigidTransform
    shape: typing.Any  # pydrake.geometry Box, Sphere, Cylinder or Capsule


def signed_distance(p_G: np.ndarray, shape) -> np.ndarray:
    """Signed distance (m, negative inside) of the points `p_G` (3 x N, in the shape's
    frame G) to a Drake Box, Sphere, Cylinder (axis G-z) or Capsule (axis G-z)."""
    p = np.asarray(p_G, dtype=float)
    if isinstance(shape, Sphere):
        return np.linalg.norm(p, axis=0) - shape.radius()
    if isinstance(shape, Box):
        q = np.abs(p) - np.asarray(shape.size())[:, None] / 2
        return np.linalg.norm(np.maximum(q, 0), axis=0) + np.minimum(q.max(axis=0), 0)
    if isinstance(shape, Cylinder):
        q = np.stack([np.hypot(p[0], p[1]) - shape.radius(), np.abs(p[2]) - shape.length() / 2])
        return np.linalg.norm(np.maximum(q, 0), axis=0) + np.minimum(q.max(axis=0), 0)
    if isinstance(shape, Capsule):
        half = shape.length() / 2
        z = np.clip(p[2], -half, half)
        return np.linalg.norm(p - np.stack([np.zeros_like(z), np.zeros_like(z), z]),
                              axis=0) - shape.radius()
    raise ValueError(f"signed_distance: unsupported shape {shape}")


def bounding_radius(shape) -> float:
    """Radius of the smallest sphere about the shape's frame that holds a Drake Box,
    Sphere, Cylinder or Capsule."""
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Box):
        return float(np.linalg.norm(shape.size()) / 2)
    if isinstance(shape, Cylinder):
        return float(np.hypot(shape.radius(), shape.length() / 2))
    if isinstance(shape, Capsule):
        return shape.radius() + shape.length() / 2
    raise ValueError(f"bounding_radius: unsupported shape {shape}")


def distance_to_solids(p_W: np.ndarray, solids: typing.Sequence[Solid],
                       X_WB: typing.Sequence[RigidTransform]) -> np.ndarray:
    """Smallest signed distance of each point (3 x N, world) to any of `solids`, whose
    bodies are at the poses X_WB (indexed by body index); +inf with no solids."""
    p_W = np.asarray(p_W, dtype=float)
    best = np.full(p_W.shape[1], np.inf)
    for solid in solids:
        X_WG = X_WB[solid.body] @ solid.X_BG
        R_WG = X_WG.rotation().matrix()
        p_G = R_WG.T @ (p_W - X_WG.translation()[:, None])
        best = np.minimum(best, signed_distance(p_G, solid.shape))
    return best


def collision_solids(plant, scene_graph, bodies) -> typing.List[Solid]:
    """The collision geometries of `bodies` (Body objects) as analytic solids.

    A shape other than box, sphere, cylinder or capsule is refused: the filter would
    otherwise silently let the robot see itself.
    """
    inspector = scene_graph.model_inspector()
    solids = []
    for body in bodies:
        for geometry in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(geometry)
            if not isinstance(shape, (Box, Sphere, Cylinder, Capsule)):
                raise RamoInputError(
                    f"collision geometry '{inspector.GetName(geometry)}' of body "
                    f"'{body.name()}' is a {type(shape).__name__}; the point-cloud self-filter "
                    f"handles box, sphere, cylinder and capsule")
            solids.append(Solid(name=inspector.GetName(geometry), body=int(body.index()),
                                X_BG=inspector.GetPoseInFrame(geometry), shape=shape))
    return solids


class SelfFilter:
    """Removes the points on the robot and on the item it holds, against the current
    poses of their collision geometry, inflated by `margin` (m)."""

    def __init__(self, scene, margin: float = 0.01):
        plant = scene.plant
        robot_bodies = [plant.get_body(index) for instance in (scene.robot, scene.tool)
                        for index in plant.GetBodyIndices(instance)]
        self.margin = margin
        self.robot_solids = collision_solids(plant, scene.scene_graph, robot_bodies)
        self.object_solids = {name: collision_solids(plant, scene.scene_graph, [body])
                              for name, body in scene.objects.items()}

    def keep(self, p_W: np.ndarray, X_WB: typing.Sequence[RigidTransform],
             held_object: str = "") -> np.ndarray:
        """Boolean mask of the points (3 x N) that are on neither robot nor held item."""
        solids = list(self.robot_solids)
        if held_object:
            if held_object not in self.object_solids:
                raise ValueError(f"held_object: unknown item '{held_object}'; expected one of "
                                 f"{sorted(self.object_solids)} or ''")
            solids += self.object_solids[held_object]
        keep = np.ones(p_W.shape[1], dtype=bool)
        if not solids or not p_W.shape[1]:
            return keep
        # Only points in the box around the solids' bounding spheres are tested.
        centres = np.stack([(X_WB[s.body] @ s.X_BG).translation() for s in solids], axis=1)
        radii = np.array([bounding_radius(s.shape) for s in solids]) + self.margin
        lower = (centres - radii).min(axis=1)
        upper = (centres + radii).max(axis=1)
        near = np.flatnonzero(np.all((p_W >= lower[:, None]) & (p_W <= upper[:, None]), axis=0))
        keep[near] = distance_to_solids(p_W[:, near], solids, X_WB) > self.margin
        return keep


# ---------------------------------------------------------------------------------------
# Surface samples of shapes: the geometry source and the pose estimator's models.

def surface_samples(shape, spacing: float) -> typing.Tuple[np.ndarray, np.ndarray]:
    """Points on the surface of a Drake Box, Sphere, Cylinder or Capsule, about
    `spacing` apart, and their outward unit normals, both 3 x N in the shape's frame.
    Deterministic (cell centres of a regular grid on each face)."""
    def centres(length):
        n = max(1, int(np.ceil(length / spacing)))
        return (np.arange(n) + 0.5) * length / n - length / 2

    def rings(radius, z, nz):  # a disc of the given radius at height z, normal nz
        points = [np.array([[0.0], [0.0], [z]])] if radius < spacing else []
        nr = max(1, int(round(radius / spacing)))
        for r in (np.arange(nr) + 0.5) * radius / nr if radius >= spacing else []:
            n = max(3, int(np.ceil(2 * np.pi * r / spacing)))
            a = np.arange(n) * 2 * np.pi / n
            points.append(np.stack([r * np.cos(a), r * np.sin(a), np.full(n, z)]))
        p = np.hstack(points)
        return p, np.tile([[0.0], [0.0], [nz]], p.shape[1])

    def side(radius, length):
        n = max(3, int(np.ceil(2 * np.pi * radius / spacing)))
        a = np.arange(n) * 2 * np.pi / n
        z = centres(length)
        A, Z = np.meshgrid(a, z)
        normal = np.stack([np.cos(A).ravel(), np.sin(A).ravel(), np.zeros(A.size)])
        return np.vstack([radius * normal[:2], Z.ravel()]), normal

    def sphere(radius, upper_only=None):
        n = max(8, int(np.ceil(4 * np.pi * radius**2 / spacing**2)))
        k = np.arange(n) + 0.5
        z = 1 - 2 * k / n
        a = np.pi * (1 + 5**0.5) * k
        r = np.sqrt(1 - z**2)
        normal = np.stack([r * np.cos(a), r * np.sin(a), z])
        if upper_only is not None:
            normal = normal[:, (normal[2] >= 0) == upper_only]
        return radius * normal, normal

    if isinstance(shape, Box):
        size = np.asarray(shape.size())
        points, normals = [], []
        for axis in range(3):
            u, v = [k for k in range(3) if k != axis]
            U, V = np.meshgrid(centres(size[u]), centres(size[v]))
            for sign in (-1, 1):
                p = np.zeros((3, U.size))
                p[u], p[v], p[axis] = U.ravel(), V.ravel(), sign * size[axis] / 2
                n = np.zeros_like(p)
                n[axis] = sign
                points.append(p)
                normals.append(n)
        return np.hstack(points), np.hstack(normals)
    if isinstance(shape, Sphere):
        return sphere(shape.radius())
    if isinstance(shape, Cylinder):
        r, h = shape.radius(), shape.length()
        parts = [side(r, h), rings(r, h / 2, 1.0), rings(r, -h / 2, -1.0)]
        return np.hstack([p for p, _ in parts]), np.hstack([n for _, n in parts])
    if isinstance(shape, Capsule):
        r, h = shape.radius(), shape.length()
        top, top_n = sphere(r, upper_only=True)
        bottom, bottom_n = sphere(r, upper_only=False)
        side_p, side_n = side(r, h)
        return (np.hstack([side_p, top + [[0], [0], [h / 2]], bottom - [[0], [0], [h / 2]]]),
                np.hstack([side_n, top_n, bottom_n]))
    raise ValueError(f"surface_samples: unsupported shape {shape}")


# ---------------------------------------------------------------------------------------
# The work volume and the bin's walls.

@dc.dataclass(frozen=True)
class WorkVolume:
    """An axis-aligned box [lower, upper] in the frame V posed at X_WV."""

    X_WV: RigidTransform
    lower: np.ndarray
    upper: np.ndarray

    def contains(self, p_W: np.ndarray) -> np.ndarray:
        """Mask of the points (3 x N, world) inside the volume."""
        X_VW = self.X_WV.inverse()
        p_V = X_VW.rotation().matrix() @ np.asarray(p_W) + X_VW.translation()[:, None]
        return np.all((p_V >= self.lower[:, None]) & (p_V <= self.upper[:, None]), axis=0)


def work_volume(loaded, config: PerceptionConfig) -> WorkVolume:
    """The bin interior, widened by the margin on each side, from halfway down its floor
    slab (excluding the cell floor outside) to `height_above_rim` above its rim."""
    from ramo_drake.scene import container_interior
    container = loaded.scenario.workcell.bin
    X_WI, half = container_interior(container)
    margin = config.work_volume_margin
    lower = np.array([-half[0] - margin, -half[1] - margin, -container.floor_thickness / 2])
    upper = np.array([half[0] + margin, half[1] + margin, 2 * half[2] + config.height_above_rim])
    return WorkVolume(X_WV=X_WI, lower=lower, upper=upper)


def bin_wall_solids(scene) -> typing.List[Solid]:
    """The bin's wall slabs (not its floor), as solids of the bin body."""
    plant = scene.plant
    bin_body = plant.GetBodyByName("bin")
    return [solid for solid in collision_solids(plant, scene.scene_graph, [bin_body])
            if "wall" in solid.name]


def _fixed_body_poses(plant) -> typing.List[RigidTransform]:
    context = plant.CreateDefaultContext()
    return [plant.EvalBodyPoseInWorld(context, plant.get_body(index))
            for index in _all_body_indices(plant)]


def _all_body_indices(plant):
    from pydrake.multibody.tree import BodyIndex
    return [BodyIndex(i) for i in range(plant.num_bodies())]


class _CloudPostProcess:
    """Crop to the work volume, remove the walls, thin on the voxel grid."""

    def __init__(self, config: PerceptionConfig, volume: typing.Optional[WorkVolume],
                 walls: typing.Sequence[Solid], wall_poses):
        self.config = config
        self.volume = volume if config.crop_to_work_volume else None
        self.walls = [] if config.walls_sensed else list(walls)
        self.wall_poses = wall_poses

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        if self.volume is not None and xyz.shape[1]:
            xyz = xyz[:, self.volume.contains(xyz)]
        if self.walls and xyz.shape[1]:
            xyz = xyz[:, distance_to_solids(xyz, self.walls, self.wall_poses)
                      > self.config.wall_margin]
        return voxel_downsample(xyz, self.config.voxel_size)


# ---------------------------------------------------------------------------------------
# The sources.

class _RefreshedCloudSource(LeafSystem):
    """A source whose cloud is measured by a periodic unrestricted update and kept in
    abstract state; the outputs read the state. `measure(context, rng)` returns the
    new cloud (3 x N points in world); each subclass passes its own.

    State: abstract [the cloud]; discrete [refresh time, number of refresh ticks].
    """

    def __init__(self, config: PerceptionConfig,
                 measure: typing.Callable[[Context, np.random.Generator], np.ndarray]):
        super().__init__()
        self._config = config
        self._measure = measure
        self._cloud_index = self.DeclareAbstractState(Value(make_point_cloud(np.zeros((3, 0)))))
        # [time of the last good refresh, refresh ticks so far]; -inf: never refreshed.
        self._timing_index = self.DeclareDiscreteState([-np.inf, 0.0])
        self.point_cloud_W_output = self.DeclareStateOutputPort("point_cloud_W",
                                                                self._cloud_index)
        self.cloud_age_output = self.DeclareVectorOutputPort(
            "cloud_age", 1, self._calc_cloud_age, {self.time_ticket(),
                                                    self.discrete_state_ticket(self._timing_index)})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._refresh)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.refresh_period, config.refresh_period,
                                                    self._refresh)

    def _rng(self, tick: int) -> np.random.Generator:
        """The random draws of refresh number `tick`: a function of (seed, tick) only."""
        return np.random.default_rng([self._config.seed, tick])

    def _refresh(self, context: Context, state: State) -> None:
        refresh_time, ticks = context.get_discrete_state(self._timing_index).value()
        tick = int(ticks)
        rng = self._rng(tick)
        timing = state.get_mutable_discrete_state(self._timing_index)
        if rng.uniform() < self._config.dropout_probability:
            timing.set_value([refresh_time, tick + 1])
            return
        xyz = self._measure(context, rng)
        state.get_mutable_abstract_state(self._cloud_index).set_value(make_point_cloud(xyz))
        timing.set_value([context.get_time(), tick + 1])

    def _calc_cloud_age(self, context: Context, output: BasicVector) -> None:
        refresh_time = context.get_discrete_state(self._timing_index).value()[0]
        output.SetFromVector([context.get_time() - refresh_time])


class CameraRays:
    """Deprojection of one depth camera fixed in the world: the world ray through every
    pixel, so that a depth image becomes points with one multiply-add.

    Drake's depth images hold the depth z along the camera's optical axis (not the
    range); pixels too near or too far hold 0 or +inf and are dropped. With a work
    volume, the depth interval in which each pixel's ray is inside it is computed once
    (slab test), so cropping costs two comparisons per pixel and points outside the
    volume are never formed.
    """

    def __init__(self, camera: CameraConfig, stride: int = 1,
                 volume: typing.Optional[WorkVolume] = None, where: str = "cameras"):
        base = camera.X_PB.base_frame
        if base not in (None, "", "world", "WorldBody"):
            raise RamoInputError(
                f"{where}: camera '{camera.name}': X_PB.base_frame '{base}': the point cloud "
                f"needs cameras fixed in the world")
        _, depth_camera = camera.MakeCameras()
        core = depth_camera.core()
        intrinsics = core.intrinsics()
        self.name = camera.name
        self.width, self.height = intrinsics.width(), intrinsics.height()
        self.X_WC = camera.X_PB.GetDeterministicValue() @ core.sensor_pose_in_camera_body()
        self.stride = stride
        v, u = np.mgrid[0:self.height:stride, 0:self.width:stride]
        rays_C = np.stack([(u.ravel() - intrinsics.center_x()) / intrinsics.focal_x(),
                           (v.ravel() - intrinsics.center_y()) / intrinsics.focal_y(),
                           np.ones(u.size)])
        rays_W = self.X_WC.rotation().matrix() @ rays_C
        self.rays_W = rays_W.astype(np.float32)
        self.p_WC = self.X_WC.translation().astype(np.float32)
        self.intrinsics = intrinsics
        z_near = depth_camera.depth_range().min_depth()
        z_far = depth_camera.depth_range().max_depth()
        self.z_in = np.full(u.size, z_near)
        self.z_out = np.full(u.size, z_far)
        if volume is not None:
            X_VW = volume.X_WV.inverse()
            o_V = X_VW @ self.X_WC.translation()
            d_V = X_VW.rotation().matrix() @ rays_W
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (volume.lower[:, None] - o_V[:, None]) / d_V
                t2 = (volume.upper[:, None] - o_V[:, None]) / d_V
            t_in = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(axis=0)
            t_out = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=0)
            self.z_in = np.maximum(self.z_in, t_in)
            self.z_out = np.minimum(self.z_out, t_out)
        self.z_in = self.z_in.astype(np.float32)
        self.z_out = self.z_out.astype(np.float32)

    def depth_values(self, depth_image) -> np.ndarray:
        """The (strided) depth values of a Drake ImageDepth32F, flattened like the rays."""
        data = np.asarray(depth_image.data)[::self.stride, ::self.stride, 0]
        return data.reshape(-1)

    def points_W(self, z: np.ndarray) -> typing.Tuple[np.ndarray, np.ndarray]:
        """World points (3 x M, float32) of the depths `z` (flattened) that are in range
        and in the volume, and the indices of the pixels they come from."""
        z = np.asarray(z, dtype=np.float32)
        index = np.flatnonzero((z >= self.z_in) & (z <= self.z_out))
        return self.p_WC[:, None] + self.rays_W.take(index, axis=1) * z.take(index), index


class CameraPointCloudSource(_RefreshedCloudSource):
    """The cloud seen by fixed depth cameras: deprojected, merged, cropped, thinned and
    cleaned of the robot and the held item.

    .. pydrake_system::

        name: camera_point_cloud_source
        input_ports:
        - <camera name>_depth_image (one per camera)
        - body_poses
        - held_object
        output_ports:
        - point_cloud_W
        - cloud_age

    ``held_object`` is the name of the item on the suction cup, or "" (an unconnected
    port counts as ""). ``body_poses`` is the plant's output of that name.
    """

    def __init__(self, cameras: typing.Sequence[CameraConfig], scene, loaded,
                 config: PerceptionConfig = PerceptionConfig()):
        super().__init__(config, self._measure_now)
        check_perception_config(config)
        if not cameras:
            raise RamoInputError(f"{loaded.source}: cameras: the camera point-cloud source "
                                 f"needs at least one depth camera")
        volume = work_volume(loaded, config) if config.crop_to_work_volume else None
        self._rays = [CameraRays(camera, config.pixel_stride, volume, f"{loaded.source}: cameras")
                      for camera in cameras]
        self.depth_image_inputs = []
        from pydrake.systems.sensors import ImageDepth32F
        for camera, rays in zip(cameras, self._rays):
            if not camera.depth:
                raise RamoInputError(f"{loaded.source}: cameras: '{camera.name}' has "
                                     f"depth: false; the point cloud needs depth images")
            self.depth_image_inputs.append(self.DeclareAbstractInputPort(
                f"{camera.name}_depth_image", Value(ImageDepth32F(rays.width, rays.height))))
        plant = scene.plant
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", Value([RigidTransform()] * plant.num_bodies()))
        self.held_object_input = self.DeclareAbstractInputPort("held_object", Value(""))
        self.self_filter = SelfFilter(scene, config.self_filter_margin)
        # Cropping is done by the rays.
        self._post = _CloudPostProcess(dc.replace(config, crop_to_work_volume=False), None,
                                       bin_wall_solids(scene), _fixed_body_poses(plant))

    def _measure_now(self, context: Context, rng: np.random.Generator) -> np.ndarray:
        clouds = []
        for rays, port in zip(self._rays, self.depth_image_inputs):
            z = rays.depth_values(port.Eval(context))
            if self._config.depth_noise_std > 0:
                z = z + rng.normal(0.0, self._config.depth_noise_std, z.shape).astype(np.float32)
            clouds.append(rays.points_W(z)[0])
        xyz = self._post(np.hstack(clouds))
        held = self.held_object_input.Eval(context) if self.held_object_input.HasValue(
            context) else ""
        X_WB = self.body_poses_input.Eval(context)
        return xyz[:, self.self_filter.keep(xyz, X_WB, held)]


class GeometryPointCloudSource(_RefreshedCloudSource):
    """The scene's surfaces sampled, as a cloud from a CAD model (paper §V-B): the bin
    (floor and, unless `walls_sensed` is False, walls) and every item, re-posed from
    `body_poses` at each refresh so that moving items move in the cloud. The robot is
    not included at all, nor the item named by ``held_object`` (the one on the suction
    cup, as the camera source's self-filter removes it; unconnected: nothing held).

    .. pydrake_system::

        name: geometry_point_cloud_source
        input_ports:
        - body_poses
        - held_object (optional)
        output_ports:
        - point_cloud_W
        - cloud_age
    """

    def __init__(self, scene, loaded, config: PerceptionConfig = PerceptionConfig()):
        super().__init__(config, self._measure_now)
        check_perception_config(config)
        plant = scene.plant
        bin_body = plant.GetBodyByName("bin")
        solids = collision_solids(plant, scene.scene_graph, [bin_body])
        static = list(solids)
        if not config.walls_sensed:
            solids = [solid for solid in solids if "wall" not in solid.name]
        for body in scene.objects.values():
            solids += collision_solids(plant, scene.scene_graph, [body])
        fixed_poses = _fixed_body_poses(plant)
        # Per body: samples in the body frame (bin samples hidden inside another slab of
        # the bin are dropped).
        samples: typing.Dict[int, typing.List[np.ndarray]] = {}
        for solid in solids:
            p_G, _ = surface_samples(solid.shape, config.geometry_spacing)
            p_B = solid.X_BG.rotation().matrix() @ p_G + solid.X_BG.translation()[:, None]
            if solid.body == int(bin_body.index()):
                others = [s for s in static if s.name != solid.name]
                X_WB = fixed_poses[solid.body]
                p_W = X_WB.rotation().matrix() @ p_B + X_WB.translation()[:, None]
                p_B = p_B[:, distance_to_solids(p_W, others, fixed_poses) > -1e-6]
            samples.setdefault(solid.body, []).append(p_B)
        self._samples = {body: np.hstack(parts) for body, parts in samples.items()}
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", Value([RigidTransform()] * plant.num_bodies()))
        self.held_object_input = self.DeclareAbstractInputPort("held_object", Value(""))
        self._object_bodies = {name: int(body.index()) for name, body in scene.objects.items()}
        # Bin samples near the walls (the floor slab's edges under them) go as well.
        self._post = _CloudPostProcess(config, work_volume(loaded, config),
                                       bin_wall_solids(scene), fixed_poses)

    def _measure_now(self, context: Context, rng: np.random.Generator) -> np.ndarray:
        X_WB = self.body_poses_input.Eval(context)
        held = self.held_object_input.Eval(context) if self.held_object_input.HasValue(
            context) else ""
        held_body = self._object_bodies.get(held)
        parts = []
        for body, p_B in self._samples.items():
            if body == held_body:
                continue
            X = X_WB[body]
            parts.append(X.rotation().matrix() @ p_B + X.translation()[:, None])
        xyz = np.hstack(parts) if parts else np.zeros((3, 0))
        if self._config.depth_noise_std > 0:
            xyz = xyz + rng.normal(0.0, self._config.depth_noise_std, xyz.shape)
        return self._post(xyz)


# ---------------------------------------------------------------------------------------
# Files.

CLOUD_SUFFIXES = (".pcd", ".ply", ".npy")


def load_cloud_file(path: typing.Union[str, os.PathLike], where: str = "") -> np.ndarray:
    """The xyz points (3 x N) of a .pcd, .ply (open3d) or .npy (N x 3 or 3 x N) file.

    Missing, unreadable, wrong-shape, empty and NaN-only files are refused with a
    RamoInputError naming the file; non-finite points among good ones are dropped.
    """
    path = Path(path)
    label = f"{where}: " if where else ""
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise RamoInputError(f"{label}{path}: unknown point-cloud format '{suffix}'; "
                             f"expected one of {list(CLOUD_SUFFIXES)}")
    if not path.is_file():
        raise RamoInputError(f"{label}{path}: point-cloud file not found")
    if suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise RamoInputError(f"{label}{path}: cannot read as .npy: {e}") from None
        if data.ndim != 2 or 3 not in data.shape or not np.issubdtype(data.dtype, np.number):
            raise RamoInputError(f"{label}{path}: expected an N x 3 array of xyz in m, got "
                                 f"shape {data.shape} of {data.dtype}")
        xyz = data.T if data.shape[1] == 3 else data
    else:
        import open3d as o3d
        cloud = o3d.io.read_point_cloud(str(path), format=suffix[1:], remove_nan_points=False,
                                        remove_infinite_points=False)
        xyz = np.asarray(cloud.points).T
        if xyz.size == 0:
            raise RamoInputError(f"{label}{path}: the point cloud is empty (no points could "
                                 f"be read as {suffix})")
    xyz = np.asarray(xyz, dtype=float).reshape(3, -1)
    if xyz.shape[1] == 0:
        raise RamoInputError(f"{label}{path}: the point cloud is empty")
    finite = np.all(np.isfinite(xyz), axis=0)
    if not finite.any():
        raise RamoInputError(f"{label}{path}: no finite points (all {xyz.shape[1]} are NaN or inf)")
    return xyz[:, finite]


def save_cloud_file(path: typing.Union[str, os.PathLike], xyz: np.ndarray,
                    overwrite: bool = False) -> Path:
    """Writes the 3 x N points as .pcd/.ply (open3d, binary) or .npy (N x 3), all or
    nothing (a temporary file renamed into place)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise RamoInputError(f"{path}: unknown point-cloud format '{suffix}'; "
                             f"expected one of {list(CLOUD_SUFFIXES)}")
    if path.exists() and not overwrite:
        raise RamoInputError(f"{path}: exists already; choose another name or remove it")
    if not path.parent.is_dir():
        raise RamoInputError(f"{path}: directory {path.parent} does not exist")
    xyz = np.asarray(xyz, dtype=float)
    if xyz.ndim != 2 or 3 not in xyz.shape:
        raise RamoInputError(f"{path}: expected points as a 3 x N or N x 3 array, got shape "
                             f"{xyz.shape}")
    if xyz.shape[0] != 3:
        xyz = xyz.T
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{suffix}")
    try:
        if suffix == ".npy":
            np.save(tmp, xyz.T)
        else:
            import open3d as o3d
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.T))
            if not o3d.io.write_point_cloud(str(tmp), cloud, write_ascii=False):
                raise RamoInputError(f"{path}: open3d could not write the cloud")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


class FilePointCloudSource(LeafSystem):
    """A recorded cloud: one static file, or a timed sequence switching at its times.

    The files are read, checked, cropped and thinned once, when the system is built;
    ``cloud_age`` is the time since the current file became current.

    .. pydrake_system::

        name: file_point_cloud_source
        output_ports:
        - point_cloud_W
        - cloud_age
    """

    def __init__(self, files: typing.Sequence[typing.Tuple[float, typing.Union[str, Path]]],
                 config: PerceptionConfig = PerceptionConfig(),
                 volume: typing.Optional[WorkVolume] = None, where: str = ""):
        super().__init__()
        if not files:
            raise RamoInputError(f"{where or 'perception'}: no point-cloud file given")
        post = _CloudPostProcess(dc.replace(config, walls_sensed=True), volume, [], [])
        self._times = np.array([float(t) for t, _ in files])
        self._clouds = []
        for _, path in files:
            xyz = post(load_cloud_file(path, where))
            self._clouds.append(make_point_cloud(xyz))
        self.point_cloud_W_output = self.DeclareAbstractOutputPort(
            "point_cloud_W", lambda: Value(make_point_cloud(np.zeros((3, 0)))),
            self._calc_cloud, {self.time_ticket()})
        self.cloud_age_output = self.DeclareVectorOutputPort(
            "cloud_age", 1, self._calc_cloud_age, {self.time_ticket()})

    def _current(self, t: float) -> int:
        return max(0, int(np.searchsorted(self._times, t, side="right")) - 1)

    def _calc_cloud(self, context: Context, output) -> None:
        output.set_value(self._clouds[self._current(context.get_time())])

    def _calc_cloud_age(self, context: Context, output: BasicVector) -> None:
        t = context.get_time()
        output.SetFromVector([t - self._times[self._current(t)]])


# ---------------------------------------------------------------------------------------
# Wiring.

def AddPointCloudSource(builder: DiagramBuilder, station, loaded,
                        config: PerceptionConfig = PerceptionConfig()) -> LeafSystem:
    """Adds the source that `config.source` names, named "point_cloud_source", wired to
    the station's exported ports (depth images, body poses). A camera or geometry
    source's ``held_object`` input is left for the caller to connect (unconnected:
    nothing held).
    """
    where = f"{loaded.source}: perception"
    check_perception_config(config, where)
    diagram = station.diagram
    if config.source == "cameras":
        cameras = [camera for camera in loaded.scenario.cameras if camera.depth]
        source = CameraPointCloudSource(cameras, station.scene, loaded, config)
        builder.AddNamedSystem("point_cloud_source", source)
        for camera, port in zip(cameras, source.depth_image_inputs):
            builder.Connect(diagram.GetOutputPort(f"{camera.name}_depth_image"), port)
        builder.Connect(diagram.GetOutputPort("body_poses"), source.body_poses_input)
        return source
    if config.source == "geometry":
        source = GeometryPointCloudSource(station.scene, loaded, config)
        builder.AddNamedSystem("point_cloud_source", source)
        builder.Connect(diagram.GetOutputPort("body_poses"), source.body_poses_input)
        return source
    if config.file:
        entries = [(0.0, config.file)]
        fields = [f"{where}.file"]
    else:
        entries = [(entry.time, entry.file) for entry in config.file_sequence]
        fields = [f"{where}.file_sequence[{i}]" for i in range(len(entries))]
    for i, (t, name) in enumerate(entries):
        path = Path(name) if Path(name).is_absolute() else loaded.base_dir / name
        load_cloud_file(path, fields[i])  # refuse early, naming the field
        entries[i] = (t, path)
    volume = work_volume(loaded, config) if config.crop_to_work_volume else None
    source = FilePointCloudSource(entries, config, volume, where)
    return builder.AddNamedSystem("point_cloud_source", source)


# ---------------------------------------------------------------------------------------
# A still of the station's sensors, for offline processing, tests and the benchmark.

@dc.dataclass
class CameraSnapshot:
    """The station's outputs at its default state (items at their scenario poses), with
    the arm at `robot_q`: what the perception systems' inputs would receive."""

    station: typing.Any
    # Per camera name: the depth image (ImageDepth32F) and label image (ImageLabel16I).
    depth_images: typing.Dict[str, typing.Any]
    label_images: typing.Dict[str, typing.Any]
    # The plant's body poses X_WB, indexed by body index.
    body_poses: typing.List[RigidTransform]


def snapshot_cameras(loaded, robot_q: typing.Optional[np.ndarray] = None,
                     station=None) -> CameraSnapshot:
    """Renders every camera of the scenario once (no simulation: items where the
    scenario puts them). `station` (from `build_station(loaded)`) may be reused."""
    from ramo_drake.station import build_station
    station = station or build_station(loaded)
    context = station.diagram.CreateDefaultContext()
    scene = station.scene
    if robot_q is not None:
        plant_context = scene.plant.GetMyMutableContextFromRoot(context)
        scene.plant.SetPositions(plant_context, scene.robot, np.asarray(robot_q, dtype=float))
    depth, label = {}, {}
    for camera in loaded.scenario.cameras:
        if camera.depth:
            depth[camera.name] = station.diagram.GetOutputPort(
                f"{camera.name}_depth_image").Eval(context)
        if camera.label:
            label[camera.name] = station.diagram.GetOutputPort(
                f"{camera.name}_label_image").Eval(context)
    poses = list(station.diagram.GetOutputPort("body_poses").Eval(context))
    return CameraSnapshot(station=station, depth_images=depth, label_images=label,
                          body_poses=poses)


# ---------------------------------------------------------------------------------------
# Benchmark.

def benchmark_perception(loaded=None, *, repeats: int = 30,
                         config: PerceptionConfig = PerceptionConfig()) -> dict:
    """Times the camera source's refresh on the scenario's depth cameras (default: the
    default scenario, two 640 x 480 cameras, arm at home, items at their drop poses).

    ``update_ms`` excludes rendering: the depth images are rendered beforehand and the
    refresh does deprojection, merge, crop, voxel grid and self-filter.
    ``update_with_render_ms`` includes rendering (VTK, on this machine's CPU) of every
    camera: the arm moves slightly before each sample so the images are new.
    """
    from pydrake.systems.primitives import ConstantVectorSource
    from ramo_drake.scenario import load_scenario
    from ramo_drake.station import build_station
    loaded = loaded or load_scenario()
    station = build_station(loaded)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    home = np.concatenate([station.scene.home_q, np.zeros(len(station.scene.home_q))])
    command = builder.AddSystem(ConstantVectorSource(home))
    builder.Connect(command.get_output_port(),
                    station.diagram.GetInputPort("robot_desired_state"))
    source = AddPointCloudSource(builder, station, loaded, dc.replace(config, source="cameras"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = station.scene.plant
    plant_context = plant.GetMyContextFromRoot(context)
    source_context = source.GetMyContextFromRoot(context)
    scratch = source.CreateDefaultContext()  # the updates write into its state
    state = scratch.get_mutable_state()

    def timed(render: bool, k: int) -> float:
        if render:  # a new arm configuration makes the cameras render again
            plant.SetPositions(plant_context, station.scene.robot,
                               station.scene.home_q + 1e-4 * (k % 7 + 1))
        start = time.perf_counter()
        source._refresh(source_context, state)
        return 1e3 * (time.perf_counter() - start)

    with_render = [timed(True, k) for k in range(repeats + 2)][2:]  # after warm-up
    without = [timed(False, k) for k in range(repeats + 2)][2:]
    cameras = [camera for camera in loaded.scenario.cameras if camera.depth]
    stats = lambda ms: {"median": statistics.median(ms), "p99": float(np.percentile(ms, 99))}
    return {
        "update_ms": stats(without),
        "rendering_included": False,
        "update_with_render_ms": stats(with_render),
        "cameras": len(cameras),
        "image_size": [cameras[0].width, cameras[0].height] if cameras else [],
        "points_out": int(state.get_abstract_state(0).get_value().size()),
        "voxel_size": config.voxel_size,
        "repeats": repeats,
    }
