"""The reactive pipeline as a commander of the station: point cloud -> target pose ->
reactive controller -> the arm's desired state, with Meshcat drawing.

`reactive_commander(loaded)` is what `simulate` uses when the scenario's task is an
approach (see `ramo_drake.cell.simulation` for commanders).
"""

import typing

from pydrake.common.value import AbstractValue, Value
from pydrake.geometry import Meshcat
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import ConstantValueSource

from ramo_drake.cell.events import MotionPhase
from ramo_drake.cell.station import Station
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.control.controller import ReactiveController
from ramo_drake.control.memory import ControllerStatus
from ramo_drake.control.obstacle_field import ObstacleFieldBuilder
from ramo_drake.control.reactive import AddReactiveController, ReactiveControl
from ramo_drake.perception.cell_model import known_wall_points
from ramo_drake.perception.pose_estimation import ObjectPoseEstimator
from ramo_drake.perception.sources import AddPointCloudSource
from ramo_drake.planning.sense_plan_act import AddSensePlanActController
from ramo_drake.visualization.clouds import AddPointCloudVisualizer
from ramo_drake.visualization.controller import ControllerVisualizer


class ReactiveSystems(typing.NamedTuple):
    """The systems a reactive commander added, for tests and reports."""

    point_cloud_source: object
    pose_estimator: ObjectPoseEstimator
    control: ReactiveControl

    @property
    def controller(self) -> ReactiveController:
        return self.control.controller

    @property
    def obstacle_field(self) -> ObstacleFieldBuilder:
        return self.control.obstacle_field


# The names the controller of either kind has in a diagram.
CONTROLLER_NAMES = ("reactive_controller", "sense_plan_act_controller")


def controller_in(diagram):
    """The controller (`ReactiveController` or `SensePlanActController`) of a diagram
    built with `AddReactivePipeline`."""
    for name in CONTROLLER_NAMES:
        if diagram.HasSubsystemNamed(name):
            return diagram.GetSubsystemByName(name)
    raise RamoInputError(f"the diagram has no controller (a system named one of "
                         f"{CONTROLLER_NAMES})")


def AddReactivePipeline(builder: DiagramBuilder, station: Station, loaded: LoadedScenario,
                        meshcat: typing.Optional[Meshcat] = None,
                        command: typing.Optional[str] = None,
                        sequenced: bool = False) -> ReactiveSystems:
    """Adds perception, pose estimation and the reactive controller for the scenario's
    task, wired to the station's outputs. A constant `command` (default: the
    scenario's task.command) feeds the controller's task_command and the scenario's
    task.target the estimator's target_object, unless `sequenced`: then the caller
    connects both (a sequencer). The caller connects robot_desired_state."""
    scenario = loaded.scenario
    scene = station.scene
    diagram = station.diagram
    target = scenario.task.target
    if target and target not in scene.objects:
        raise RamoInputError(f"{loaded.source}: task.target: no item named '{target}'; the "
                             f"items are {sorted(scene.objects)}")
    source = AddPointCloudSource(builder, station, loaded, scenario.perception)

    cameras = [c for c in scenario.cameras if c.depth and c.label]
    if scenario.pose_estimation.mode == "ground_truth":
        cameras = []
    estimator = builder.AddNamedSystem(
        "object_pose_estimator", ObjectPoseEstimator(scene, loaded, cameras,
                                                     scenario.pose_estimation))
    for camera, depth, label in zip(cameras, estimator.depth_image_inputs,
                                    estimator.label_image_inputs):
        builder.Connect(diagram.GetOutputPort(f"{camera.name}_depth_image"), depth)
        builder.Connect(diagram.GetOutputPort(f"{camera.name}_label_image"), label)
    builder.Connect(diagram.GetOutputPort("body_poses"), estimator.GetInputPort("body_poses"))
    if not sequenced:
        _constant(builder, "target_object", target, estimator.GetInputPort("target_object"))

    known_points = None
    if scenario.controller.known_walls and not scenario.perception.walls_sensed:
        known_points = known_wall_points(scene, loaded, scenario.perception)
    add_control = (AddSensePlanActController if scenario.controller.kind == "sense_plan_act"
                   else AddReactiveController)
    control = add_control(builder, loaded, scenario.controller, known_points)
    controller, field = control.controller, control.obstacle_field
    for port in control.robot_state_inputs():
        builder.Connect(diagram.GetOutputPort("robot_state"), port)
    builder.Connect(source.GetOutputPort("point_cloud_W"), field.point_cloud_input)
    for X_WO, target_type in control.target_inputs():
        builder.Connect(estimator.GetOutputPort("X_WO"), X_WO)
        builder.Connect(estimator.GetOutputPort("type_name"), target_type)
    if not sequenced:
        task_command = _constant(builder, "task_command", command or scenario.task.command)
        for port in control.task_command_inputs():
            builder.Connect(task_command, port)

    if diagram.HasInputPort("motion_phase"):  # the scenario's events follow the arm
        phase = builder.AddNamedSystem("motion_phase", MotionPhaseOfStatus())
        builder.Connect(controller.status_output, phase.controller_status_input)
        builder.Connect(estimator.GetOutputPort("object_name"), phase.target_object_input)
        builder.Connect(phase.motion_phase_output, diagram.GetInputPort("motion_phase"))
    if meshcat is not None:
        AddPointCloudVisualizer(builder, source, meshcat)
        drawing = builder.AddSystem(ControllerVisualizer(meshcat, controller))
        builder.Connect(control.generator.trajectory_output, drawing.trajectory_input)
        for name in ("virtual_tools_W", "grasp_surface", "status"):
            builder.Connect(controller.GetOutputPort(name), drawing.GetInputPort(name))
        builder.Connect(estimator.GetOutputPort("X_WO"), drawing.GetInputPort("X_WO"))
    return ReactiveSystems(point_cloud_source=source, pose_estimator=estimator,
                           control=control)


class MotionPhaseOfStatus(LeafSystem):
    """The arm's motion as the station's scripted events see it (`MotionPhase`): the
    controller's phase and path variable, and the item the pose estimator follows
    (the target).

    .. pydrake_system::

        name: motion_phase
        input_ports:
        - controller_status
        - target_object
        output_ports:
        - motion_phase
    """

    def __init__(self):
        super().__init__()
        self.controller_status_input = self.DeclareAbstractInputPort(
            "controller_status", Value(ControllerStatus()))
        self.target_object_input = self.DeclareAbstractInputPort("target_object", Value(""))
        self.motion_phase_output = self.DeclareAbstractOutputPort(
            "motion_phase", lambda: Value(MotionPhase()), self._calc)

    def _calc(self, context, output) -> None:
        status = self.controller_status_input.Eval(context)
        output.set_value(MotionPhase(motion=status.phase, s=status.s,
                                     target=self.target_object_input.Eval(context)))


def reactive_commander(loaded: LoadedScenario, command: typing.Optional[str] = None):
    """A commander (see `ramo_drake.cell.simulation`) running the reactive pipeline."""

    def add(builder: DiagramBuilder, station: Station,
            meshcat: typing.Optional[Meshcat]) -> OutputPort:
        systems = AddReactivePipeline(builder, station, loaded, meshcat, command)
        return systems.controller.desired_state_output

    return add


def _constant(builder: DiagramBuilder, name: str, value: str, port=None) -> OutputPort:
    source = builder.AddNamedSystem(name, ConstantValueSource(AbstractValue.Make(value)))
    if port is not None:
        builder.Connect(source.get_output_port(), port)
    return source.get_output_port()
