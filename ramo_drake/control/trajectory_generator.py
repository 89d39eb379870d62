"""`TrajectoryGenerator`: the PPCA trajectory generator of the diagram, between the
sequencer and the reactive controller.

It owns the learned motion models (the approach's and the depart's, the files
`ControllerConfig.approach_model` and `depart_model` name), hands the controller the
model of the motion the sequencer commands, and predicts, for drawing, the trajectory
f(s, chi) the controller follows. The controller conditions that model on its
motion's constraints (an approach's end on the target's augmented surface, a depart's
start at the pick-up point and end at the drop point) and adapts chi every tick, as
variables of its program (paper Sec. III): chi is the controller's state, and comes
back to the generator on the controller's ``motion`` output.
"""

import dataclasses as dc
import typing

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.systems.framework import Context, LeafSystem

from ramo_drake.config.controller import ControllerConfig
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.learning.motion_model import MotionModel

# The motions a model is learned for.
MOTIONS = ("approach", "depart")
# How many values of s the drawn trajectory samples over [0, 1].
DRAWN_SAMPLES = 50


@dc.dataclass(frozen=True)
class MotionState:
    """The controller's motion as the generator predicts it: its phase (a motion of
    `MOTIONS` while one runs) and its latent variables chi."""

    phase: str = "idle"
    chi: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))


def motion_of_command(command: str) -> str:
    """The learned motion a task command runs or prepares: a depart's for "depart", an
    approach's for every other (the next motion the sequence will learn from)."""
    return "depart" if command == "depart" else "approach"


class TrajectoryGenerator(LeafSystem):
    """The learned motion models, the one of the commanded motion on a port, and the
    controller's predicted trajectory.

    .. pydrake_system::

        name: trajectory_generator
        input_ports:
        - task_command
        - motion
        output_ports:
        - motion_model
        - trajectory_W

    ``task_command`` (str) is the controller's; ``motion_model`` (a `MotionModel`) is
    the model of `motion_of_command` of it, for the controller's ``motion_model``.
    ``motion`` (a `MotionState`) is the controller's output of that name;
    ``trajectory_W`` (3, 50) samples f(s, chi) of its model over s in [0, 1] while a
    learned motion runs, and is empty otherwise. Stateless: both outputs are functions
    of the inputs.
    """

    def __init__(self, loaded: LoadedScenario, config: typing.Optional[ControllerConfig] = None):
        config = config if config is not None else loaded.scenario.controller
        super().__init__()
        self.set_name("trajectory_generator")
        self._models = {
            motion: MotionModel.load(loaded.resolve(getattr(config, f"{motion}_model"),
                                                    f"controller.{motion}_model"))
            for motion in MOTIONS}
        self.task_command_input = self.DeclareAbstractInputPort("task_command", Value("hold"))
        self.motion_input = self.DeclareAbstractInputPort("motion", Value(MotionState()))
        self.motion_model_output = self.DeclareAbstractOutputPort(
            "motion_model", lambda: AbstractValue.Make(self._models["approach"]),
            self._calc_motion_model,
            {self.input_port_ticket(self.task_command_input.get_index())})
        self.trajectory_output = self.DeclareAbstractOutputPort(
            "trajectory_W", lambda: Value(np.zeros((3, 0))), self._calc_trajectory,
            {self.input_port_ticket(self.motion_input.get_index())})

    @property
    def models(self) -> typing.Dict[str, MotionModel]:
        """The learned model of each motion of `MOTIONS`."""
        return dict(self._models)

    def _calc_motion_model(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._models[motion_of_command(self.task_command_input.Eval(context))])

    def _calc_trajectory(self, context: Context, value: AbstractValue) -> None:
        motion: MotionState = self.motion_input.Eval(context)
        if motion.phase not in self._models or motion.chi.size == 0:
            # No learned motion (the sense-plan-act baseline's motions are planned).
            value.set_value(np.zeros((3, 0)))
            return
        value.set_value(self._models[motion.phase].evaluate(
            np.linspace(0, 1, DRAWN_SAMPLES), motion.chi).T)
