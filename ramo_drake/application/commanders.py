"""The whole application as one Diagram (`MakeRamoStation`), and the commander
that a scenario's task calls for (`commander_for`)."""
import typing

from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram

from ramo_drake.application.pick_and_place import pick_and_place_commander
from ramo_drake.application.pipeline import reactive_commander
from ramo_drake.cell.simulation import Commander, build_simulation, hold_home
from ramo_drake.cell.station import checked_scenario
from ramo_drake.config.scenario import LoadedScenario, Scenario


def commander_for(loaded: LoadedScenario) -> Commander:
    """The commander the scenario's `task.command` asks for: hold, one reactive
    approach, or the pick-and-place application."""
    command = loaded.scenario.task.command
    if command == "approach":
        return reactive_commander(loaded)
    if command == "pick_and_place":
        return pick_and_place_commander(loaded)
    return hold_home


def MakeRamoStation(scenario: typing.Union[Scenario, LoadedScenario],
                    meshcat: typing.Optional[Meshcat] = None) -> Diagram:
    """The whole cell of `scenario` as one Diagram (named "ramo_simulation"): the
    hardware station (`build_station`) and what its `task.command` needs around it;
    for pick_and_place that is perception, pose estimation, the reactive controller,
    the suction gripper and the sequencer. With a `meshcat`, it draws there."""
    loaded = checked_scenario(scenario)
    return build_simulation(loaded, meshcat=meshcat, commander=commander_for(loaded)).diagram
