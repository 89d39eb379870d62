"""Running a station in time: simulate, settle clutter into a snapshot, save a replay."""

import copy
import dataclasses as dc
import typing
from pathlib import Path

from pydrake.common.schema import Transform
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context

from ramo_drake.scenario import LoadedScenario, ObjectInstance
from ramo_drake.station import Station, build_station
from ramo_drake.files import write_text_atomically


@dc.dataclass
class SimulationRun:
    """A station and the simulator that advanced it."""

    station: Station
    simulator: Simulator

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


def simulate(loaded: LoadedScenario, duration: float, *, meshcat: typing.Optional[Meshcat] = None,
             realtime: bool = False) -> SimulationRun:
    """Builds the station and advances it by `duration` simulated seconds.

    With `realtime`, the scenario's target real-time rate applies (for watching it
    live); otherwise it runs as fast as it can. With a `meshcat`, the run is recorded
    there for `write_replay`.
    """
    station = build_station(loaded, meshcat)
    simulator = Simulator(station.diagram)
    config = copy.copy(loaded.scenario.simulator_config)
    if not realtime:
        config.target_realtime_rate = 0.0
    ApplySimulatorConfig(config, simulator)
    simulator.Initialize()
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=realtime)
    simulator.AdvanceTo(config.start_time + duration)
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return SimulationRun(station=station, simulator=simulator)


def settle(loaded: LoadedScenario) -> LoadedScenario:
    """The scenario with its clutter dropped and come to rest: a snapshot.

    Every item (explicit or random) is listed in `objects` at its pose after the
    clutter's `settle_time`, and `clutter` is removed, so that loading the snapshot
    starts from the same rest state. The input is not modified.
    """
    clutter = loaded.scenario.clutter
    run = simulate(loaded, clutter.settle_time if clutter is not None else 0.0)
    types = run.station.scene.object_types
    objects = [ObjectInstance(name=name, type=types[name], X_WO=Transform(X_WO))
               for name, X_WO in run.object_poses().items()]
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, objects=objects,
                                                  clutter=None))


def write_replay(meshcat: Meshcat, path: Path) -> None:
    """Saves Meshcat's published recording as one self-contained HTML file."""
    write_text_atomically(Path(path), meshcat.StaticHtml())
