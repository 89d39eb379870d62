"""Benchmarks that print numbers (JSON): what the per-tick paths cost on this machine.

Called by `ramo-drake bench NAME --json FILE`; never by tests (speed targets are
measured, not asserted).
"""

import time
import typing

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ramo_drake.scenario import LoadedScenario
from ramo_drake.scene import container_interior


def _percentiles(samples_s: typing.Sequence[float]) -> typing.Dict[str, float]:
    ms = 1e3 * np.asarray(samples_s)
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99))}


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


def benchmark_controller(loaded: LoadedScenario, n_points: int = 50_000,
                         ticks: int = 300) -> dict:
    """Median and p99 of one controller tick during an approach to a can, with a
    `n_points` cloud; the arm is taken to follow its command exactly."""
    from ramo_drake.controller import ReactiveController

    builder = DiagramBuilder()
    dut = builder.AddSystem(ReactiveController(loaded))
    # The arm follows its command exactly: the desired state is the measured state.
    builder.Connect(dut.desired_state_output, dut.robot_state_input)
    cloud = PointCloud(n_points)
    cloud.mutable_xyzs()[:] = bin_cloud(loaded, n_points)
    X_WI, _ = container_interior(loaded.scenario.workcell.bin)
    X_WO = X_WI @ RigidTransform(RollPitchYaw(np.pi / 2, 0, 0.3), [0.08, 0.0, 0.033])
    for port, value in [(dut.point_cloud_input, cloud), (dut.X_WO_input, X_WO),
                        (dut.target_type_input, "can"), (dut.task_command_input, "approach")]:
        source = builder.AddSystem(_Fixed(value))
        builder.Connect(source.get_output_port(), port)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = dut.GetMyContextFromRoot(simulator.get_context())
    period = dut.config.period
    samples, solves = [], []
    for i in range(1, ticks + 1):
        start = time.perf_counter()
        simulator.AdvanceTo(i * period)
        samples.append(time.perf_counter() - start)
        solves.append(dut.status_output.Eval(context).solve_time_s)
    task = dut.task("approach")
    status = dut.status_output.Eval(context)
    return {"tick_ms": _percentiles(samples[1:]), "points": n_points,
            "virtual_tools": len(dut.config.lookahead) * len(dut._tool_spheres),
            "arm_spheres": dut._kin.num_spheres, "qp_variables": task.nv + task.num_slacks,
            "qp_rows": task.num_rows,
            "solve_share": float(np.sum(solves[1:]) / np.sum(samples[1:])),
            "final_phase": status.phase, "final_s": status.s}
