"""`ramo-drake bench controller`: what the controller's tick costs on this machine, on
a cloud refreshed as the application's is, with and without other load.

Called by `ramo-drake bench NAME --json FILE`; never by tests (speed targets are
measured, not asserted).
"""

import subprocess
import sys
import time
import typing

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ramo_drake.application.statistics import percentiles_ms
from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.cell.scene import container_interior
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.control.reactive import AddReactiveController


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
    builder = DiagramBuilder()
    control = AddReactiveController(builder, loaded)
    dut, field = control.controller, control.obstacle_field
    # The arm follows its command exactly: the desired state is the measured state.
    for port in control.robot_state_inputs():
        builder.Connect(dut.desired_state_output, port)
    points = bin_cloud(loaded, n_points)
    if obstacle is not None:
        points = np.hstack([points, obstacle])
    cloud = builder.AddSystem(_RefreshedCloud(points, slice(n_points // 2, n_points),
                                              cloud_refresh_hz, shift_std=shift_std,
                                              noise_std=noise_std, lead=cloud_lead))
    builder.Connect(cloud.get_output_port(), field.point_cloud_input)
    X_WI, _ = container_interior(loaded.scenario.workcell.bin)
    X_WO = X_WI @ RigidTransform(RollPitchYaw(np.pi / 2, 0, 0.3), [0.08, 0.0, 0.033])
    X_WO_ports, type_ports = zip(*control.target_inputs())
    for value, ports in [(X_WO, X_WO_ports), ("can", type_ports),
                         ("approach", control.task_command_inputs())]:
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

    return {"tick_ms": percentiles_ms(ticks_s), "refresh_ms": percentiles_ms(builds),
            "qp_iterations": iteration_stats(np.ones(len(ticks_s), dtype=bool)),
            "binding": {"share": float(binding.mean()),
                        "qp_iterations": iteration_stats(binding),
                        "tick_ms": percentiles_ms(ticks_s[binding]),
                        "tick_ms_other": percentiles_ms(ticks_s[~binding])},
            "refreshes": len(builds), "cloud_refresh_hz": cloud_refresh_hz,
            "points": n_points, "threads": dut.threads,
            "virtual_tools": len(dut.config.lookahead) * len(dut._tool_spheres),
            "arm_spheres": dut._kin.num_spheres, "qp_variables": task.nv + task.num_slacks,
            "qp_rows": task.num_rows,
            "solve_share": float(np.sum(solves[1:]) / np.sum(ticks_s)),
            "final_phase": status.phase, "final_s": status.s, "q": q}
