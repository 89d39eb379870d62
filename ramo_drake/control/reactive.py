"""The reactive controller wired with the systems that feed it (`AddReactiveController`):
the trajectory generator that hands it the learned motion models and the
distance-field builder that hands it the cloud's distance field."""

import typing

import numpy as np
from pydrake.systems.framework import DiagramBuilder, InputPort

from ramo_drake.config.scenario import LoadedScenario, container_interior
from ramo_drake.control.controller import ReactiveController
from ramo_drake.control.obstacle_field import BinWalls, ObstacleFieldBuilder
from ramo_drake.control.trajectory_generator import TrajectoryGenerator


class ReactiveControl(typing.NamedTuple):
    """The systems `AddReactiveController` added (or, with a `SensePlanActController`
    in place of the reactive one, `planning.sense_plan_act.AddSensePlanActController`:
    the ports are the same)."""

    controller: ReactiveController
    obstacle_field: ObstacleFieldBuilder
    generator: TrajectoryGenerator

    def task_command_inputs(self) -> typing.Tuple[InputPort, ...]:
        """The ports the task command goes to: the generator's, the controller's and
        the distance-field builder's."""
        return (self.generator.task_command_input, self.controller.task_command_input,
                self.obstacle_field.task_command_input)

    def target_inputs(self) -> typing.Tuple[typing.Tuple[InputPort, InputPort], ...]:
        """The (X_WO, target_type) ports the target goes to: the controller's and the
        distance-field builder's (which cuts out the target the controller is given)."""
        return ((self.controller.X_WO_input, self.controller.target_type_input),
                (self.obstacle_field.X_WO_input, self.obstacle_field.target_type_input))


def AddReactiveController(builder: DiagramBuilder, loaded: LoadedScenario, config=None,
                          known_points: typing.Optional[np.ndarray] = None,
                          controller_type=ReactiveController) -> ReactiveControl:
    """Adds a `ReactiveController` (of `config`, default the scenario's), the
    `TrajectoryGenerator` whose models it follows and the `ObstacleFieldBuilder` that
    feeds its obstacle_field, holding the cell's `known_points` (3, M) beside the cloud,
    keeping the bin's walls next to a target and its separation from what is above the
    bin's rim.
    The caller connects the cloud to the builder, the target to the controller and the
    builder (`ReactiveControl.target_inputs`) and the task command to all three
    (`ReactiveControl.task_command_inputs`). `controller_type` is the controller's
    class, constructed as `ReactiveController` is (the sense-plan-act baseline's has
    the same ports)."""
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
    return ReactiveControl(controller, field, generator)
