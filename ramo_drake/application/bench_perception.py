"""`ramo-drake bench perception` and `bench pose_estimation`: the cost of making the
cloud (from the cameras and from the scene's geometry, at the controller's refresh
rate) and of estimating the items' poses, with their error against the plant.

Benchmarks print numbers (JSON); tests never call them (speed is measured, not
asserted). `ramo_drake.application.bench_controller` holds the controller's.
"""

import dataclasses as dc
import statistics
import time
import typing

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ramo_drake.application.statistics import percentiles_ms
from ramo_drake.cell.simulation import settle
from ramo_drake.cell.station import build_station
from ramo_drake.config.perception import PerceptionConfig
from ramo_drake.config.scenario import LoadedScenario, load_scenario
from ramo_drake.geometry.sampling import surface_samples
from ramo_drake.geometry.shapes import drake_shape
from ramo_drake.perception.cameras import snapshot_cameras
from ramo_drake.perception.pose_estimation import ObjectPoseEstimator
from ramo_drake.perception.pose_tracking import orthonormal, refine_pose
from ramo_drake.perception.primitive_fit import (fit_primitive, rotation_error_deg,
                                                 thinned_by_camera, visible_fraction)
from ramo_drake.perception.sources import AddPointCloudSource

# ---------------------------------------------------------------------------------------
# Benchmark.

def benchmark_perception(loaded=None, *, repeats: int = 30,
                         config: typing.Optional[PerceptionConfig] = None) -> dict:
    """Times the camera source's refresh on the scenario's depth cameras (default: the
    default scenario, two 640 x 480 cameras, arm at home, items at their drop poses).

    ``update_ms`` excludes rendering: the depth images are rendered beforehand and the
    refresh does deprojection, merge, crop, voxel grid and self-filter.
    ``update_with_render_ms`` includes rendering (VTK, on this machine's CPU) of every
    camera: the arm moves slightly before each sample so the images are new.
    """
    config = config if config is not None else PerceptionConfig()
    from pydrake.systems.primitives import ConstantVectorSource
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





def benchmark_pose_estimation(loaded: LoadedScenario, *, refreshes: int = 30,
                              noise_levels: typing.Sequence[float] = (0.0, 0.002, 0.005)
                              ) -> dict:
    """Times the pose estimator (mode "fit") on the scenario's settled clutter seen by its
    depth+label cameras, and measures its error against the plant's poses, at each
    depth noise level (m).

    ``refresh_ms``: one whole refresh (segmenting both images, every seen item
    tracked); ``track_ms_per_item``: following one item from its last pose
    (Gauss-Newton and its quality); ``fit_ms_per_item``: fitting one from scratch (once
    per item, or when it is lost). The alternative to the Gauss-Newton step, open3d's
    point-to-plane ICP from the same start on the same points against the primitive's
    surface samples (made beforehand, not timed): ``icp_ms_per_item`` against
    ``gauss_newton_ms_per_item`` (the step alone, without the quality), and the
    ``*_error_after_*`` of both from a start 5 mm and 3 degrees off the plant's pose. Errors are over every item and refresh after each
    item's first fit (the partly hidden ones included), modulo the primitives'
    symmetries.
    """
    import dataclasses as dc


    loaded = settle(loaded)
    snapshot = snapshot_cameras(loaded)
    scene = snapshot.station.scene
    cameras = [c for c in loaded.scenario.cameras if c.depth and c.label]
    config = dc.replace(loaded.scenario.pose_estimation, mode="fit")
    out = {"items": len(scene.objects), "cameras": len(cameras), "refreshes": refreshes,
           "by_depth_noise_m": {}}
    for noise in noise_levels:
        perception = dc.replace(loaded.scenario.perception, depth_noise_std=noise,
                                dropout_probability=0.0)
        noisy = dc.replace(loaded, scenario=dc.replace(loaded.scenario, perception=perception))
        dut = ObjectPoseEstimator(scene, noisy, cameras, config)
        context = dut.CreateDefaultContext()
        for camera, depth, label in zip(cameras, dut.depth_image_inputs,
                                        dut.label_image_inputs):
            depth.FixValue(context, snapshot.depth_images[camera.name])
            label.FixValue(context, snapshot.label_images[camera.name])
        dut.body_poses_input.FixValue(context, snapshot.body_poses)
        simulator = Simulator(dut, context)
        simulator.Initialize()
        simulator.AdvanceTo(len(scene.objects) * config.period + 1e-9)  # all fitted once
        refresh_s, track_s, fit_s, position_mm, rotation_deg = [], [], [], [], []
        for _ in range(refreshes):
            start = time.perf_counter()
            simulator.AdvanceTo(context.get_time() + config.period)
            refresh_s.append(time.perf_counter() - start)
            for name, tracked in dut.tracked_poses(context).items():
                X_true = snapshot.body_poses[int(scene.objects[name].index())]
                shape = loaded.catalog.types[scene.object_types[name]].shape
                position_mm.append(1e3 * np.linalg.norm(tracked.X_WO.translation()
                                                        - X_true.translation()))
                rotation_deg.append(rotation_error_deg(shape, tracked.X_WO.rotation(),
                                                       X_true.rotation()))
        rng = np.random.default_rng(0)
        icp_s, refine_s, refine_errors, icp_errors = [], [], [], []
        for observation in dut.observe(context, rng):
            tracked = dut.tracked_poses(context).get(observation.name)
            if tracked is None:
                continue
            points, camera_p = thinned_by_camera(observation.points_W, observation.camera,
                                                 dut._cameras, config.voxel_size)
            stride = int(np.ceil(points.shape[1] / config.max_tracking_points))
            shape_G = drake_shape(observation.shape)
            for _ in range(5):
                start = time.perf_counter()
                refined = refine_pose(points[:, ::stride], camera_p[:, ::stride], shape_G,
                                      tracked.X_WO, inlier_tolerance=config.inlier_tolerance)
                visible_fraction(refined.X_WO, observation.shape, points, dut._cameras,
                                 config.coverage_tolerance)
                track_s.append(time.perf_counter() - start)
            X_true = snapshot.body_poses[int(scene.objects[observation.name].index())]
            X_start = RigidTransform(RollPitchYaw(np.radians([2.0, -1.5, 1.5])),
                                     [0.003, -0.003, 0.0025]) @ X_true
            few, few_camera = points[:, ::stride], camera_p[:, ::stride]
            model = _surface_cloud(shape_G)
            for _ in range(5):
                start = time.perf_counter()
                refined = refine_pose(few, few_camera, shape_G, X_start,
                                      inlier_tolerance=config.inlier_tolerance).X_WO
                refine_s.append(time.perf_counter() - start)
                start = time.perf_counter()
                X_icp = _icp(few, model, X_start)
                icp_s.append(time.perf_counter() - start)
            for X, errors in ((refined, refine_errors), (X_icp, icp_errors)):
                errors.append(1e3 * np.linalg.norm(X.translation() - X_true.translation()))
            start = time.perf_counter()
            fit_primitive(observation.points_W, observation.camera, observation.shape,
                          dut._cameras, voxel_size=config.voxel_size,
                          inlier_tolerance=config.inlier_tolerance,
                          coverage_tolerance=config.coverage_tolerance)
            fit_s.append(time.perf_counter() - start)
        out["by_depth_noise_m"][f"{noise:g}"] = {
            "refresh_ms": percentiles_ms(refresh_s),
            "track_ms_per_item": percentiles_ms(track_s),
            "fit_ms_per_item": percentiles_ms(fit_s),
            "gauss_newton_ms_per_item": percentiles_ms(refine_s),
            "icp_ms_per_item": percentiles_ms(icp_s),
            "position_error_after_gauss_newton_mm": float(np.median(refine_errors)),
            "position_error_after_icp_mm": float(np.median(icp_errors)),
            "position_error_mm": {"median": float(np.median(position_mm)),
                                  "p95": float(np.percentile(position_mm, 95)),
                                  "max": float(np.max(position_mm))},
            "rotation_error_deg": {"median": float(np.median(rotation_deg)),
                                   "p95": float(np.percentile(rotation_deg, 95)),
                                   "max": float(np.max(rotation_deg))},
        }
    return out


def _surface_cloud(shape_G):
    """open3d's cloud of the primitive's surface samples with their normals."""
    import open3d as o3d

    p, n = surface_samples(shape_G, 0.003)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p.T))
    cloud.normals = o3d.utility.Vector3dVector(n.T)
    return cloud


def _icp(points_W: np.ndarray, model, X_WO: RigidTransform) -> RigidTransform:
    """open3d's point-to-plane ICP of the points onto the primitive's samples, from
    X_WO (10 iterations, correspondences within 1.5 cm, as `refine_pose`'s gate)."""
    import open3d as o3d
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_W.T))
    result = o3d.pipelines.registration.registration_icp(
        source, model, 0.015, X_WO.inverse().GetAsMatrix4(),
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=10))
    T = np.asarray(result.transformation)
    return RigidTransform(RotationMatrix(orthonormal(T[:3, :3])), T[:3, 3]).inverse()
