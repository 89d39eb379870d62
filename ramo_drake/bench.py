"""Benchmarks that print numbers (JSON): what the per-tick paths cost on this machine.

Called by `ramo-drake bench NAME --json FILE`; never by tests (speed targets are
measured, not asserted).
"""

import subprocess
import sys
import time
import typing

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ramo_drake.errors import RamoInputError
from ramo_drake.scenario import LoadedScenario
from ramo_drake.scene import container_interior


def _percentiles(samples_s: typing.Sequence[float]) -> typing.Dict[str, float]:
    ms = 1e3 * np.asarray(samples_s)
    if len(ms) == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max())}


class _Fixed(LeafSystem):
    """An abstract value computed once and cached for good, as a sensor's output is
    between refreshes (a `ConstantValueSource` output is copied at every time step,
    50,000 points each tick, which is not what a controller pays in the cell)."""

    def __init__(self, value):
        super().__init__()
        self.DeclareAbstractOutputPort("value", lambda: AbstractValue.Make(value),
                                       lambda context, output: output.set_value(value),
                                       prerequisites_of_calc={self.nothing_ticket()})


def bin_cloud(loaded: LoadedScenario, n_points: int, seed: int = 0) -> np.ndarray:
    """(3, n) points on the bin's floor and walls, and a heap of clutter in one half."""
    rng = np.random.default_rng(seed)
    X_WI, half = container_interior(loaded.scenario.workcell.bin)
    n_wall, n_clutter = n_points // 2, n_points - n_points // 2
    u = rng.uniform(-1, 1, size=(3, n_wall)) * half[:, None]
    u[2] = rng.uniform(0, 2 * half[2], n_wall)
    face = rng.integers(5, size=n_wall)  # floor, +x, -x, +y, -y
    u[2, face == 0] = 0.0
    for f, (axis, sign) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1)], start=1):
        u[axis, face == f] = sign * half[axis]
    clutter = np.vstack([rng.uniform(-half[0], 0.0, n_clutter),
                         rng.uniform(-half[1], half[1], n_clutter),
                         rng.uniform(0.0, 0.08, n_clutter)])
    return X_WI.multiply(np.hstack([u, clutter]))


class _RefreshedCloud(LeafSystem):
    """The bench's cloud (`bin_cloud`), refreshed at `hz` (0: never) with its clutter
    moved by a few millimetres each time (`shift_std`, rigidly) and every point by
    `noise_std` (each on its own), as a resting pile seen by noisy cameras is: every
    refresh changes the distance field. `lead` (s) moves the refreshes earlier."""

    def __init__(self, points_W: np.ndarray, clutter: slice, hz: float, seed: int = 0,
                 shift_std: float = 0.003, noise_std: float = 0.0, lead: float = 0.0):
        super().__init__()
        self._points, self._clutter = points_W, clutter
        self._shift_std, self._noise_std = shift_std, noise_std
        self._rng = np.random.default_rng(seed)
        self._cloud = self.DeclareAbstractState(AbstractValue.Make(self._made(np.zeros(3))))
        self.DeclareStateOutputPort("point_cloud_W", self._cloud)
        if hz > 0:
            self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / hz, 1.0 / hz - lead,
                                                        self._refresh)

    def _made(self, shift: np.ndarray, noise_std: float = 0.0) -> PointCloud:
        cloud = PointCloud(self._points.shape[1])
        xyzs = self._points + (self._rng.normal(0.0, noise_std, self._points.shape)
                               if noise_std > 0 else 0.0)
        xyzs[:, self._clutter] += shift[:, None]
        cloud.mutable_xyzs()[:] = xyzs
        return cloud

    def _refresh(self, context, state) -> None:
        shift = self._rng.normal(0.0, self._shift_std, 3)
        state.get_mutable_abstract_state(self._cloud).set_value(
            self._made(shift, self._noise_std))


def _busy_processes(count: int) -> typing.List[subprocess.Popen]:
    """`count` processes that keep a core busy each, until killed."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(count)]


def benchmark_controller(loaded: LoadedScenario, n_points: int = 50_000, ticks: int = 300,
                         cloud_refresh_hz: float = 10.0, load: int = 0,
                         sizes: typing.Sequence[int] = (10_000, 50_000, 200_000, 1_000_000),
                         scene: str = "free") -> dict:
    """Controller ticks during an approach to a can in a `n_points` cloud refreshed at
    `cloud_refresh_hz`, with `load` busy processes on the machine; then the same with
    a fixed cloud of each of `sizes` points. The arm follows its command exactly.
    With `scene` "binding", a ball of points stands where one of the arm's spheres
    passes in the free approach, so that the arm's dampers decide the motion for a
    share of the ticks; `binding` in the JSON gives that share, the QP's iterations
    and the tick times of those ticks apart (and no size sweep is run).

    The ticks are paced at the controller's period, as a cell's control loop is (it
    sleeps until its next deadline): the OS schedules a loop that never sleeps as a
    batch job, which is not what it does to a controller. `tick_ms` is the
    controller's own tick (`ControllerStatus.tick_time_s`), over every tick including
    those just after a refresh; `refresh_ms` is the distance field's build, done by
    the `ObstacleFieldBuilder` outside the tick."""
    if scene not in ("free", "binding"):
        raise RamoInputError(f"bench controller: scene {scene!r}: expected 'free' or 'binding'")
    obstacle = _ball_on_the_arm_path(loaded, n_points, ticks) if scene == "binding" else None
    busy = _busy_processes(load)
    try:
        result = _run_controller_bench(loaded, n_points, ticks, cloud_refresh_hz, obstacle)
        if scene == "free":
            result["by_points"] = {
                str(n): {k: v for k, v in _run_controller_bench(loaded, n, ticks // 2,
                                                                0.0).items()
                         if k in ("tick_ms", "refresh_ms", "final_s")}
                for n in sizes}
    finally:
        for process in busy:
            process.kill()
            process.wait()
    result["load"] = load
    result["scene"] = scene
    result.pop("q", None)
    return result


def _ball_on_the_arm_path(loaded: LoadedScenario, n_points: int, ticks: int) -> np.ndarray:
    """300 points on a 2 cm ball where the arm's sphere that moves farthest in the free
    approach is at half of it."""
    from ramo_drake.kinematics import RobotKinematics

    q = _run_controller_bench(loaded, n_points, ticks, 0.0)["q"]
    kin = RobotKinematics(loaded)
    centers = []
    for k in (len(q) // 4, len(q) // 2):
        kin.set_positions(q[k])
        centers.append(kin.sphere_kinematics()[0].copy())
    sphere = int(np.argmax(np.linalg.norm(centers[1] - centers[0], axis=1)))
    direction = np.random.default_rng(1).normal(size=(3, 300))
    return centers[1][sphere][:, None] + 0.01 * direction / np.linalg.norm(direction, axis=0)


def record_binding_ticks(loaded: LoadedScenario, n_points: int = 50_000, ticks: int = 300):
    """The QPs (`task.QPData`) of the ticks of the binding scene (`benchmark_controller`,
    a fixed cloud) where a hard row binds, and the number of velocity variables."""
    recorded, nv = [], []

    def record(dut, status):
        nv[:] = [dut.task("approach").nv]
        if status.binding_rows > 0:
            recorded.append(dut.task("approach").qp())

    obstacle = _ball_on_the_arm_path(loaded, n_points, ticks)
    _run_controller_bench(loaded, n_points, ticks, 0.0, obstacle, paced=False, on_tick=record)
    return recorded, nv[0]


def _run_controller_bench(loaded: LoadedScenario, n_points: int, ticks: int,
                          cloud_refresh_hz: float,
                          obstacle: typing.Optional[np.ndarray] = None,
                          on_tick=None, paced: bool = True,
                          shift_std: float = 0.003, noise_std: float = 0.0,
                          cloud_lead: float = 0.0) -> dict:
    from ramo_drake.reactive import AddReactiveController

    builder = DiagramBuilder()
    dut, field = AddReactiveController(builder, loaded)
    # The arm follows its command exactly: the desired state is the measured state.
    builder.Connect(dut.desired_state_output, dut.robot_state_input)
    points = bin_cloud(loaded, n_points)
    if obstacle is not None:
        points = np.hstack([points, obstacle])
    cloud = builder.AddSystem(_RefreshedCloud(points, slice(n_points // 2, n_points),
                                              cloud_refresh_hz, shift_std=shift_std,
                                              noise_std=noise_std, lead=cloud_lead))
    builder.Connect(cloud.get_output_port(), field.point_cloud_input)
    X_WI, _ = container_interior(loaded.scenario.workcell.bin)
    X_WO = X_WI @ RigidTransform(RollPitchYaw(np.pi / 2, 0, 0.3), [0.08, 0.0, 0.033])
    for value, ports in [(X_WO, (dut.X_WO_input, field.X_WO_input)),
                         ("can", (dut.target_type_input, field.target_type_input)),
                         ("approach", (dut.task_command_input, field.task_command_input))]:
        source = builder.AddSystem(_Fixed(value))
        for port in ports:
            builder.Connect(source.get_output_port(), port)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = dut.GetMyContextFromRoot(simulator.get_context())
    field_context = field.GetMyContextFromRoot(simulator.get_context())
    period = dut.config.period
    ticks_s, solves, builds, iterations, binding, q = [], [], [], [], [], []
    last_build = 0
    deadline = time.perf_counter()
    for i in range(1, ticks + 1):
        deadline += period
        simulator.AdvanceTo(i * period)
        status = dut.status_output.Eval(context)
        ticks_s.append(status.tick_time_s)
        solves.append(status.solve_time_s)
        iterations.append(status.qp_iterations)
        binding.append(status.binding_rows > 0)
        q.append(dut.desired_state_output.Eval(context)[:7].copy())
        if on_tick is not None:
            on_tick(dut, status)
        made = field.obstacle_field_output.Eval(field_context)
        if made.builds != last_build:
            builds.append(made.build_time_s)
            last_build = made.builds
        if paced:
            time.sleep(max(0.0, deadline - time.perf_counter()))
    task = dut.task("approach")
    status = dut.status_output.Eval(context)
    ticks_s, iterations, binding = (np.array(ticks_s[1:]), np.array(iterations[1:]),
                                    np.array(binding[1:]))

    def iteration_stats(chosen):
        its = iterations[chosen]
        return ({"mean": float(its.mean()), "p99": float(np.percentile(its, 99)),
                 "max": int(its.max())} if len(its) else None)

    return {"tick_ms": _percentiles(ticks_s), "refresh_ms": _percentiles(builds),
            "qp_iterations": iteration_stats(np.ones(len(ticks_s), dtype=bool)),
            "binding": {"share": float(binding.mean()),
                        "qp_iterations": iteration_stats(binding),
                        "tick_ms": _percentiles(ticks_s[binding]),
                        "tick_ms_other": _percentiles(ticks_s[~binding])},
            "refreshes": len(builds), "cloud_refresh_hz": cloud_refresh_hz,
            "points": n_points, "threads": dut.threads,
            "virtual_tools": len(dut.config.lookahead) * len(dut._tool_spheres),
            "arm_spheres": dut._kin.num_spheres, "qp_variables": task.nv + task.num_slacks,
            "qp_rows": task.num_rows,
            "solve_share": float(np.sum(solves[1:]) / np.sum(ticks_s)),
            "final_phase": status.phase, "final_s": status.s, "q": q}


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

    from ramo_drake.objects import drake_shape
    from ramo_drake.perception import snapshot_cameras
    from ramo_drake.pose_estimation import (ObjectPoseEstimator, fit_primitive,
                                            rotation_error_deg, thinned_by_camera,
                                            visible_fraction)
    from ramo_drake.pose_tracking import refine_pose
    from ramo_drake.simulation import settle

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
            "refresh_ms": _percentiles(refresh_s),
            "track_ms_per_item": _percentiles(track_s),
            "fit_ms_per_item": _percentiles(fit_s),
            "gauss_newton_ms_per_item": _percentiles(refine_s),
            "icp_ms_per_item": _percentiles(icp_s),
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

    from ramo_drake.perception import surface_samples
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
    from ramo_drake.pose_tracking import orthonormal
    T = np.asarray(result.transformation)
    return RigidTransform(RotationMatrix(orthonormal(T[:3, :3])), T[:3, 3]).inverse()
