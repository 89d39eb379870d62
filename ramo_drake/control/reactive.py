"""The reactive controller wired with the systems that feed it (`AddReactiveController`):
the trajectory generator that hands it the learned motion models, the distance-field
builder that hands it the cloud's distance field and the grasp chooser that hands it
each approach's grasp."""

import typing

import numpy as np
from pydrake.systems.framework import DiagramBuilder, InputPort

from ramo_drake.config.scenario import LoadedScenario, container_interior
from ramo_drake.control.controller import ReactiveController
from ramo_drake.control.grasp_chooser import GraspChooser
from ramo_drake.control.obstacle_field import BinWalls, ObstacleFieldBuilder
from ramo_drake.control.trajectory_generator import TrajectoryGenerator


class ReactiveControl(typing.NamedTuple):
    """The systems `AddReactiveController` added (or, with a `SensePlanActController`
    in place of the reactive one, `planning.sense_plan_act.AddSensePlanActController`:
    the ports are the same, and there is no chooser, the baseline's grasp being part
    of its plan)."""

    controller: ReactiveController
    obstacle_field: ObstacleFieldBuilder
    generator: TrajectoryGenerator
    chooser: typing.Optional[GraspChooser] = None

    def _with_chooser(self, name: str) -> typing.Tuple[InputPort, ...]:
        """The controller's input port `name`, and the chooser's of that name."""
        ports = (self.controller.GetInputPort(name),)
        if self.chooser is not None:
            ports += (self.chooser.GetInputPort(name),)
        return ports

    def task_command_inputs(self) -> typing.Tuple[InputPort, ...]:
        """The ports the task command goes to: the generator's, the controller's, the
        distance-field builder's and the chooser's."""
        return ((self.generator.task_command_input, self.obstacle_field.task_command_input)
                + self._with_chooser("task_command"))

    def target_inputs(self) -> typing.Tuple[typing.Tuple[InputPort, InputPort], ...]:
        """The (X_WO, target_type) ports the target goes to: the controller's, the
        distance-field builder's (which cuts out the target the controller is given)
        and the chooser's."""
        X_WO, types = self._with_chooser("X_WO"), self._with_chooser("target_type")
        return tuple(zip(X_WO, types)) + ((self.obstacle_field.X_WO_input,
                                           self.obstacle_field.target_type_input),)

    def robot_state_inputs(self) -> typing.Tuple[InputPort, ...]:
        """The ports the arm's measured state goes to: the controller's and the
        chooser's."""
        return self._with_chooser("robot_state")

    def avoided_grasps_inputs(self) -> typing.Tuple[InputPort, ...]:
        """The ports the grasps to avoid go to (optional): the controller's (the
        baseline's plan uses them) and the chooser's."""
        return self._with_chooser("avoided_grasps")


def AddReactiveController(builder: DiagramBuilder, loaded: LoadedScenario, config=None,
                          known_points: typing.Optional[np.ndarray] = None,
                          controller_type=ReactiveController,
                          grasp_chooser: bool = True) -> ReactiveControl:
    """Adds a `ReactiveController` (of `config`, default the scenario's), the
    `TrajectoryGenerator` whose models it follows and the `ObstacleFieldBuilder` that
    feeds its obstacle_field, holding the cell's `known_points` (3, M) beside the cloud,
    keeping the bin's walls next to a target and its separation from what is above the
    bin's rim.
    With `grasp_chooser`, a `GraspChooser` chooses each approach's grasp outside the
    controller's tick, from the builder's field and the controller's command.
    The caller connects the cloud to the builder, and the target, the task command,
    the arm's measured state and (optional) the grasps to avoid to the ports
    `ReactiveControl` lists for each. `controller_type` is the controller's class,
    constructed as `ReactiveController` is (the sense-plan-act baseline's has the same
    ports)."""
    config = config or loaded.scenario.controller
    generator = builder.AddSystem(TrajectoryGenerator(loaded, config))
    controller = builder.AddSystem(controller_type(loaded, generator.models, config))
    X_WI, half = container_interior(loaded.scenario.workcell.bin)
    rim_z = float((X_WI @ np.array([0.0, 0.0, 2 * half[2]]))[2])
    walls = BinWalls(X_WI.GetAsMatrix4(), half, loaded.scenario.perception.wall_margin)
    field = builder.AddSystem(ObstacleFieldBuilder(loaded.catalog, config, known_points,
                                                   rim_z, walls))
    builder.Connect(generator.motion_model_output, controller.motion_model_input)
    builder.Connect(controller.motion_output, generator.motion_input)
    builder.Connect(field.obstacle_field_output, controller.obstacle_field_input)
    chooser = None
    if grasp_chooser:
        chooser = builder.AddSystem(GraspChooser(loaded, config))
        builder.Connect(field.obstacle_field_output, chooser.obstacle_field_input)
        builder.Connect(controller.desired_state_output, chooser.commanded_state_input)
        builder.Connect(chooser.grasp_decision_output, controller.grasp_decision_input)
    return ReactiveControl(controller, field, generator, chooser)
