"""The reactive controller wired with the distance-field builder that feeds it
(`AddReactiveController`)."""

import typing

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.control.controller import ReactiveController
from ramo_drake.control.obstacle_field import ObstacleFieldBuilder


def AddReactiveController(builder: DiagramBuilder, loaded: LoadedScenario, config=None,
                          known_points: typing.Optional[np.ndarray] = None
                          ) -> typing.Tuple[ReactiveController, ObstacleFieldBuilder]:
    """Adds a `ReactiveController` (of `config`, default the scenario's) and the
    `ObstacleFieldBuilder` that feeds its obstacle_field, holding the cell's
    `known_points` (3, M) beside the cloud. The caller connects the cloud to the
    builder, and the target (X_WO, target_type) and the task_command to both: the
    builder cuts out the target the controller is given."""
    config = config or loaded.scenario.controller
    controller = builder.AddSystem(ReactiveController(loaded, config))
    field = builder.AddSystem(ObstacleFieldBuilder(loaded.catalog, config, known_points))
    builder.Connect(field.obstacle_field_output, controller.obstacle_field_input)
    return controller, field
