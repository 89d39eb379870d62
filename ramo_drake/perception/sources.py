"""Point clouds of the bin for the reactive controller: from depth cameras, files or the
scene's CAD geometry, in the world frame, refreshed periodically.

Every source is a LeafSystem with the same two outputs: ``point_cloud_W`` (a Drake
`PointCloud`, xyz in the world frame W) and ``cloud_age`` (seconds since the cloud was
last refreshed). The controller only ever sees ``point_cloud_W``, so a simulated
camera, a recorded cloud and the sampled CAD model (the paper's simulation, §V-B)
are interchangeable. Sensor effects (depth noise, dropouts, bin walls not sensed, as
with the paper's Ensenso, Fig. 6) are off by default and set in `PerceptionConfig`.

The camera cloud is cut to a work volume (the bin and a margin above its rim),
thinned on a voxel grid, and cleaned of the robot and of the item it holds
(`ramo_drake.perception.self_filter`) so the arm does not see itself as an obstacle.
"""

import dataclasses as dc
import typing
from pathlib import Path

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem, State
from pydrake.systems.sensors import CameraConfig

from ramo_drake.cell.station import build_station
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.perception import PerceptionConfig, check_perception_config
from ramo_drake.geometry.sampling import surface_samples
from ramo_drake.perception.cloud_files import load_cloud_file
from ramo_drake.perception.self_filter import (SelfFilter, Solid, WorkVolume, bin_wall_solids,
                                               collision_solids, distance_to_solids,
                                               fixed_body_poses, work_volume)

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
                 config: typing.Optional[PerceptionConfig] = None):
        config = config if config is not None else PerceptionConfig()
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
                                       bin_wall_solids(scene), fixed_body_poses(plant))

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
    `body_poses` at each refresh so that moving items move in the cloud, and the
    intruder of a scenario's `Intrusion` event. The robot is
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

    def __init__(self, scene, loaded, config: typing.Optional[PerceptionConfig] = None):
        config = config if config is not None else PerceptionConfig()
        super().__init__(config, self._measure_now)
        check_perception_config(config)
        plant = scene.plant
        bin_body = plant.GetBodyByName("bin")
        solids = collision_solids(plant, scene.scene_graph, [bin_body])
        static = list(solids)
        if not config.walls_sensed:
            solids = [solid for solid in solids if "wall" not in solid.name]
        # The items, and a scenario's intruder (a hand reaching in is seen like them).
        moving = list(scene.objects.values()) + (
            [scene.intruder] if scene.intruder is not None else [])
        for body in moving:
            solids += collision_solids(plant, scene.scene_graph, [body])
        fixed_poses = fixed_body_poses(plant)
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
                 config: typing.Optional[PerceptionConfig] = None,
                 volume: typing.Optional[WorkVolume] = None, where: str = ""):
        config = config if config is not None else PerceptionConfig()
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
                        config: typing.Optional[PerceptionConfig] = None) -> LeafSystem:
    """Adds the source that `config.source` names, named "point_cloud_source", wired to
    the station's exported ports (depth images, body poses). A camera or geometry
    source's ``held_object`` input is left for the caller to connect (unconnected:
    nothing held).
    """
    config = config if config is not None else PerceptionConfig()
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
