"""Point clouds from fixed depth cameras: each camera's rays, computed once
(`CameraRays`), turn a depth image into world points; `CameraPointCloudSource` merges
the cameras' points, crops, thins and cleans them of the robot and the held item; a
still of the station's cameras (`snapshot_cameras`) serves offline processing, tests
and the perception benchmark."""

import dataclasses as dc
import typing

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context
from pydrake.systems.sensors import CameraConfig, ImageDepth32F

from ramo_drake.cell.station import build_station
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.perception import PerceptionConfig, check_perception_config
from ramo_drake.perception.cloud_source import CloudPostProcess, RefreshedCloudSource
from ramo_drake.perception.self_filter import (SelfFilter, WorkVolume, bin_wall_solids,
                                               fixed_body_poses, work_volume)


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


class CameraPointCloudSource(RefreshedCloudSource):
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
        self._post = CloudPostProcess(dc.replace(config, crop_to_work_volume=False), None,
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
