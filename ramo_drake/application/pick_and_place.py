"""The generic pick-and-place application around the station: the reactive pipeline
(perception, pose, controller), the suction gripper and the sequencer, wired
together; `pick_and_place_commander` is what `simulate` uses for a scenario whose
task is "pick_and_place".
"""

import typing

from pydrake.geometry import Meshcat
from pydrake.systems.framework import DiagramBuilder, OutputPort

from ramo_drake.application.pipeline import AddReactivePipeline, ReactiveSystems
from ramo_drake.application.sequencer import PickSequencer
from ramo_drake.cell.station import Station
from ramo_drake.cell.suction import AddSuctionGripper, SuctionGripper
from ramo_drake.config.scenario import LoadedScenario


class PickAndPlaceSystems(typing.NamedTuple):
    reactive: ReactiveSystems
    gripper: SuctionGripper
    sequencer: PickSequencer


def AddPickAndPlace(builder: DiagramBuilder, station: Station, loaded: LoadedScenario,
                    meshcat: typing.Optional[Meshcat] = None) -> PickAndPlaceSystems:
    """Adds and wires the application's systems; the caller connects the controller's
    robot_desired_state to the station."""
    diagram = station.diagram
    reactive = AddReactivePipeline(builder, station, loaded, meshcat, sequenced=True)
    gripper = AddSuctionGripper(builder, station.scene, loaded, loaded.scenario.suction,
                                body_poses=diagram.GetOutputPort("body_poses"),
                                applied_spatial_force=diagram.GetInputPort(
                                    "applied_spatial_force"))
    controller, estimator = reactive.controller, reactive.pose_estimator
    sequencer = builder.AddSystem(PickSequencer(station.scene, loaded,
                                                loaded.scenario.sequencer,
                                                depart_spin=controller.depart_spin))
    builder.Connect(controller.status_output, sequencer.controller_status_input)
    builder.Connect(diagram.GetOutputPort("robot_state"), sequencer.robot_state_input)
    builder.Connect(diagram.GetOutputPort("body_poses"), sequencer.body_poses_input)
    builder.Connect(gripper.GetOutputPort("seal"), sequencer.seal_input)
    builder.Connect(gripper.GetOutputPort("held_object"), sequencer.held_object_input)
    builder.Connect(estimator.GetOutputPort("object_name"), sequencer.estimated_object_input)
    for port in reactive.control.task_command_inputs():
        builder.Connect(sequencer.task_command_output, port)
    builder.Connect(sequencer.drop_output, controller.drop_input)
    for port in reactive.control.avoided_grasps_inputs():
        builder.Connect(sequencer.avoided_grasps_output, port)
    builder.Connect(sequencer.target_object_output, estimator.GetInputPort("target_object"))
    builder.Connect(gripper.GetOutputPort("held_object"), estimator.GetInputPort("held_object"))
    builder.Connect(sequencer.suction_on_output, gripper.GetInputPort("suction_on"))
    source = reactive.point_cloud_source
    if source.HasInputPort("held_object"):  # cameras: the held item is not clutter
        builder.Connect(gripper.GetOutputPort("held_object"), source.GetInputPort("held_object"))
    return PickAndPlaceSystems(reactive=reactive, gripper=gripper, sequencer=sequencer)


def pick_and_place_commander(loaded: LoadedScenario):
    """A commander (see `ramo_drake.cell.simulation`) running the whole application."""

    def add(builder: DiagramBuilder, station: Station,
            meshcat: typing.Optional[Meshcat]) -> OutputPort:
        return AddPickAndPlace(builder, station, loaded, meshcat).reactive.controller \
            .desired_state_output

    return add
