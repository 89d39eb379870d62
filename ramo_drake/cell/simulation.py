"""Running the station in time: a commander drives the arm, the simulator advances,
and the run can be recorded (Meshcat replay, tool trajectory as a demonstration).

The top-level Diagram ("ramo_simulation") is the station plus a *commander*: a
function that adds the systems commanding the arm and returns the output port that
feeds the station's `robot_desired_state`. The default commander holds the home
configuration; teleoperation, the reactive controller and the whole pick-and-place
application are other commanders (`ramo_drake.application.commanders` chooses the
one a scenario's task asks for).
"""

import dataclasses as dc
import typing
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink

from ramo_drake.cell.guard import PlantGuard
from ramo_drake.cell.station import Station, build_station
from ramo_drake.config.files import write_text_atomically
from ramo_drake.config.scenario import LoadedScenario, ObjectInstance
from ramo_drake.learning.demonstrations import Demonstration

# Adds systems to the builder that command the arm; returns the desired-state port.
Commander = typing.Callable[[DiagramBuilder, Station, typing.Optional[Meshcat]], OutputPort]


def hold_home(builder: DiagramBuilder, station: Station, meshcat=None) -> OutputPort:
    """The commander that holds the arm at its home configuration."""
    scene = station.scene
    home = np.concatenate([scene.home_q, np.zeros(len(scene.home_q))])
    return builder.AddNamedSystem("robot_command", ConstantVectorSource(home)).get_output_port()


@dc.dataclass
class SimulationRun:
    """A built simulation: the diagram, the station in it, and its simulator."""

    diagram: Diagram
    station: Station
    simulator: Simulator
    # The simulator's monitor: stops a run whose plant diverges.
    guard: PlantGuard
    # Logs X_WT when the run records the tool trajectory.
    tool_log: typing.Optional[VectorLogSink] = None

    def advance_to(self, t: float) -> None:
        """Advances the simulator to time t; raises `guard.SimulationDiverged` (with
        what was seen) if the plant's simulation diverges on the way."""
        self.guard.advance_to(self.simulator, t)

    @property
    def plant_context(self) -> Context:
        return self.station.scene.plant.GetMyContextFromRoot(self.simulator.get_context())

    def object_poses(self) -> typing.Dict[str, RigidTransform]:
        """Pose X_WO of every item now, by name."""
        context = self.plant_context
        return {name: body.EvalPoseInWorld(context)
                for name, body in self.station.scene.objects.items()}

    def tool_pose(self) -> RigidTransform:
        """Pose X_WT of the tool frame now."""
        return self.station.scene.tool_frame.CalcPoseInWorld(self.plant_context)

    def recorded_demonstration(self, source: str = "recorded from simulation") -> Demonstration:
        """The tool trajectory logged so far, as a demonstration (with orientation)."""
        if self.tool_log is None:
            raise ValueError("this run was built without record_tool_period")
        log = self.tool_log.FindLog(self.simulator.get_context())
        t, X = log.sample_times(), log.data()
        return Demonstration(t=t, p_WT=X[:3].T, quat_WT=X[3:].T, source=source)


def build_simulation(loaded: LoadedScenario, *, meshcat: typing.Optional[Meshcat] = None,
                     commander: Commander = hold_home,
                     record_tool_period: typing.Optional[float] = None) -> SimulationRun:
    """The station with `commander` driving it, in a Simulator configured by the
    scenario (not yet advanced). With `record_tool_period`, X_WT is logged that often."""
    builder = DiagramBuilder()
    station = build_station(loaded, meshcat)
    builder.AddSystem(station.diagram)
    builder.Connect(commander(builder, station, meshcat),
                    station.diagram.GetInputPort("robot_desired_state"))
    tool_log = None
    if record_tool_period is not None:
        tool_log = LogVectorOutput(station.diagram.GetOutputPort("X_WT"), builder,
                                   record_tool_period)
        tool_log.set_name("tool_trajectory_log")
    diagram = builder.Build()
    diagram.set_name("ramo_simulation")
    simulator = Simulator(diagram)
    ApplySimulatorConfig(loaded.scenario.simulator_config, simulator)
    guard = PlantGuard(loaded, station.scene)
    guard.install(simulator)
    return SimulationRun(diagram=diagram, station=station, simulator=simulator, guard=guard,
                         tool_log=tool_log)


def simulate(loaded: LoadedScenario, duration: float, *, meshcat: typing.Optional[Meshcat] = None,
             realtime: bool = False, commander: Commander = hold_home,
             record_tool_period: typing.Optional[float] = None) -> SimulationRun:
    """Builds the simulation and advances it by `duration` simulated seconds.

    With `realtime`, the scenario's target real-time rate applies (for watching it
    live); otherwise it runs as fast as it can. With a `meshcat`, the run is recorded
    there for `write_replay`. Raises `guard.SimulationDiverged` if the plant diverges.
    """
    run = build_simulation(loaded, meshcat=meshcat, commander=commander,
                           record_tool_period=record_tool_period)
    if not realtime:
        run.simulator.set_target_realtime_rate(0.0)
    run.simulator.Initialize()
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=realtime)
    try:
        run.advance_to(run.simulator.get_context().get_time() + duration)
    finally:
        if meshcat is not None:
            meshcat.StopRecording()
            meshcat.PublishRecording()
    return run


def settle(loaded: LoadedScenario, duration: typing.Optional[float] = None) -> LoadedScenario:
    """The scenario with its items come to rest: a snapshot.

    Every item (explicit or random) is listed in `objects` at its pose after
    `duration` (default: the clutter's `settle_time`, or 0 without clutter), and
    `clutter` is removed, so that loading the snapshot starts from the same rest
    state. The arm holds its home configuration meanwhile. The input is not modified.
    """
    clutter = loaded.scenario.clutter
    if duration is None:
        duration = clutter.settle_time if clutter is not None else 0.0
    run = simulate(loaded, duration)
    types = run.station.scene.object_types
    objects = [ObjectInstance(name=name, type=types[name], X_WO=Transform(X_WO))
               for name, X_WO in run.object_poses().items()]
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, objects=objects,
                                                  clutter=None))


def write_replay(meshcat: Meshcat, path: Path) -> None:
    """Saves Meshcat's published recording as one self-contained HTML file."""
    write_text_atomically(Path(path), meshcat.StaticHtml())
