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
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem

from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.perception import PerceptionConfig, check_perception_config
from ramo_drake.geometry.sampling import surface_samples
from ramo_drake.perception.cameras import CameraPointCloudSource
from ramo_drake.perception.cloud_files import load_cloud_file
from ramo_drake.perception.cloud_source import (CloudPostProcess, RefreshedCloudSource,
                                                make_point_cloud)
from ramo_drake.perception.self_filter import (WorkVolume, bin_wall_solids, collision_solids,
                                               distance_to_solids, fixed_body_poses,
                                               work_volume)


class GeometryPointCloudSource(RefreshedCloudSource):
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
        self._post = CloudPostProcess(config, work_volume(loaded, config),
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
        post = CloudPostProcess(dc.replace(config, walls_sensed=True), volume, [], [])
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
