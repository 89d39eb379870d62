"""What the reactive controller reads: its input ports, declared on it, and how a tick
reads and checks them (`ControllerInputs`). The motions read their inputs through it,
only those they need and when they need them: a depart never checks the target's
type, a tick that waits for its field reads nothing more."""

import math
import time
import typing

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Context, LeafSystem

from ramo_drake.config.catalog import ObjectCatalog, ObjectType
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.grasp_chooser import GraspDecision, field_serves_approach
from ramo_drake.control.memory import ControllerFault, ControllerMemory, replaced, stopped
from ramo_drake.control.obstacle_field import ObstacleField
from ramo_drake.geometry.distance import CloudDistance
from ramo_drake.learning.motion_model import MotionModel


class ControllerInputs:
    """The controller's input ports (declared on `system`) and the checked reads of
    them; `models` are the motion models the programs were made for, `catalog` the
    item types a target may be."""

    def __init__(self, system: LeafSystem, catalog: ObjectCatalog, config: ControllerConfig,
                 models: typing.Mapping[str, MotionModel], nq: int):
        self._catalog = catalog
        self._config = config
        self._models = models
        self._nq = nq
        self.robot_state_input = system.DeclareVectorInputPort("robot_state", 2 * nq)
        self.obstacle_field_input = system.DeclareAbstractInputPort(
            "obstacle_field", Value(ObstacleField()))
        self.X_WO_input = system.DeclareAbstractInputPort("X_WO", Value(RigidTransform()))
        self.target_type_input = system.DeclareAbstractInputPort("target_type", Value(""))
        self.task_command_input = system.DeclareAbstractInputPort("task_command",
                                                                  Value("hold"))
        self.drop_input = system.DeclareVectorInputPort("drop_W", 3)
        self.avoided_grasps_input = system.DeclareAbstractInputPort(
            "avoided_grasps", AbstractValue.Make(()))
        self.grasp_decision_input = system.DeclareAbstractInputPort(
            "grasp_decision", Value(GraspDecision()))
        self.motion_model_input = system.DeclareAbstractInputPort(
            "motion_model", AbstractValue.Make(models["approach"]))

    def measured_q(self, context: Context) -> np.ndarray:
        """The arm's measured joint positions (robot_state), read every tick."""
        return self.robot_state_input.Eval(context)[:self._nq]

    def kinematics_q(self, context: Context, memory: ControllerMemory) -> np.ndarray:
        """Where the rows take the arm's kinematics (`ControllerConfig.kinematics_at`):
        at the command (default; the measured state is bounded against it by
        `check_following`) or at the measured state (the loop closed on the arm as it
        is). The command integrates from the command either way: a smooth set-point
        for the joints' servos."""
        if self._config.kinematics_at == "measured":
            return self.measured_q(context)
        return memory.q

    def held_item(self, context: Context, X_WT: RigidTransform
                   ) -> typing.Tuple[str, RigidTransform]:
        """The type of the item on the cup ("" for none) and its pose on the cup."""
        held_type = self.target_type_input.Eval(context)
        if not held_type:
            return "", RigidTransform()
        _, X_WO = self.target(context)
        return held_type, X_WT.inverse() @ X_WO

    def model(self, context: Context, motion: str) -> MotionModel:
        """The motion model on the ``motion_model`` input, for `motion`'s program."""
        if not self.motion_model_input.HasValue(context):
            raise ControllerFault("the motion_model input is not connected: a TrajectoryGenerator "
                         "hands the controller the model of each motion")
        model = self.motion_model_input.Eval(context)
        expected = self._models[motion].n_components
        if model.n_components != expected:
            raise ControllerFault(f"the {motion} model on the motion_model input has "
                         f"{model.n_components} latent variables; the {motion} program "
                         f"was made for {expected}")
        return model

    def avoided_grasps(self, context: Context) -> tuple:
        """The (surface name, features) of grasps of the target not to aim at again
        (`grasp_choice`): none when the port is not connected."""
        if not self.avoided_grasps_input.HasValue(context):
            return ()
        return tuple(self.avoided_grasps_input.Eval(context))

    def target(self, context: Context) -> typing.Tuple[ObjectType, RigidTransform]:
        type_name = self.target_type_input.Eval(context)
        X_WO = self.X_WO_input.Eval(context)
        return self.check_target(type_name, X_WO), X_WO

    def followed(self, memory: ControllerMemory, X_WO: RigidTransform) -> RigidTransform:
        """The target pose this tick's rows use: the estimate X_WO, approached from the
        one followed last tick at no more than `max_target_speed` and
        `max_target_turn_rate_deg`. A jump of the estimate (an item pushed, a pose
        re-fitted) then re-conditions chi and the grasp over several ticks, at speeds
        the arm can follow, instead of moving f(s, chi) away from the tool at once."""
        previous = memory.X_WO_followed
        if previous is None:
            return X_WO
        c = self._config
        p0, p1 = previous.translation(), X_WO.translation()
        distance = float(np.linalg.norm(p1 - p0))
        step = c.max_target_speed * c.period
        p = p1 if distance <= step else p0 + (p1 - p0) * (step / distance)
        turn = (X_WO.rotation() @ previous.rotation().inverse()).ToAngleAxis()
        max_turn = np.radians(c.max_target_turn_rate_deg) * c.period
        if turn.angle() <= max_turn:
            R = X_WO.rotation()
        else:
            R = RotationMatrix(AngleAxis(max_turn, turn.axis())) @ previous.rotation()
        return RigidTransform(R, p)

    def check_target(self, type_name: str, X_WO: RigidTransform) -> ObjectType:
        if type_name not in self._catalog.types:
            raise ControllerFault(f"unknown object type '{type_name}'; expected one of "
                         f"{sorted(self._catalog.types)}")
        if not np.all(np.isfinite(X_WO.GetAsMatrix34())):
            raise ControllerFault("target pose X_WO is not finite")
        return self._catalog.types[type_name]

    def margin(self, departing: bool) -> float:
        """How far about the target its points are cut from the field: departing, what
        touches the held item (what it lay on, what lies on it) goes with it."""
        return self._config.held_item_margin if departing else self._config.target_margin

    def field_ready(self, context: Context) -> bool:
        """Whether the obstacle field is the one a new approach to the current target
        needs (its type, near its pose), or one that says why there is none."""
        return field_serves_approach(self.obstacle_field_input.Eval(context),
                                     self.target_type_input.Eval(context),
                                     self.X_WO_input.Eval(context), self._config)

    def grasp_decision(self, context: Context) -> typing.Optional[GraspDecision]:
        """The `GraspChooser`'s decision for the approach being started; None where no
        chooser is connected (the controller chooses in its tick)."""
        if not self.grasp_decision_input.HasValue(context):
            return None
        return self.grasp_decision_input.Eval(context)

    def grasp_ready(self, context: Context) -> bool:
        """Whether a new approach may start: its grasp is chosen (by the chooser, for
        the current target's type; or in the tick, without one), or it is to stop on
        its own reading of the inputs (a field that says why there is none, a target
        of an unknown type or a pose that is not finite)."""
        decision = self.grasp_decision(context)
        if decision is None or self.obstacle_field_input.Eval(context).problem:
            return True
        target_type = self.target_type_input.Eval(context)
        if target_type not in self._catalog.types or not np.all(
                np.isfinite(self.X_WO_input.Eval(context).GetAsMatrix34())):
            return True
        return decision.ready and decision.target_type == target_type

    def field(self, context: Context, departing: bool) -> typing.Optional[CloudDistance]:
        """The distance field for this tick's rows; None while the builder has not yet
        cut out what this motion needs (a new target's or the held item's field comes a
        tick after the command). A cloud that cannot be used stops the arm."""
        field: ObstacleField = self.obstacle_field_input.Eval(context)
        if field.builds == 0:
            return None
        if field.problem:
            raise ControllerFault(field.problem)
        if not field.serves(self.target_type_input.Eval(context), self.margin(departing),
                            departing):
            return None
        return field.distance

    def check_following(self, context: Context, memory: ControllerMemory) -> None:
        """Stops the arm when a joint is farther from its command than it may be at its
        speed (`joint_off_command`): something the cloud does not show holds it."""
        if memory.phase in ("idle", "stopped"):
            return
        x = self.robot_state_input.Eval(context)
        off = joint_off_command(memory.q, x[:self._nq], x[self._nq:],
                                math.radians(self._config.max_joint_deviation_deg),
                                self._config.joint_lag_time)
        if off is not None:
            joint, deviation = off
            raise ControllerFault(f"the arm does not follow its command: joint {joint + 1} is "
                                  f"{math.degrees(deviation):.1f} deg from it "
                                  f"(blocked?)", code="blocked")


def joint_off_command(q_command: np.ndarray, q_measured: np.ndarray,
                      qdot_measured: np.ndarray, bound: float, lag_time: float
                      ) -> typing.Optional[typing.Tuple[int, float]]:
    """The joint farthest beyond its allowance, and its deviation from the command
    (rad), if any is. A joint may be `bound` plus `lag_time` times its measured speed
    from its command: a moving PD joint trails a command that speeds up and overshoots
    one that slows down. A joint held still gets no allowance, however fast its
    command goes on."""
    deviation = np.abs(q_command - q_measured)
    excess = deviation - (bound + lag_time * np.abs(qdot_measured))
    joint = int(np.argmax(excess))
    return (joint, float(deviation[joint])) if excess[joint] > 0.0 else None


def tick_safely(inputs: ControllerInputs, context: Context, memory: ControllerMemory,
                step: typing.Callable[[Context, ControllerMemory], ControllerMemory]
                ) -> ControllerMemory:
    """A controller's tick: the measured state checked against the command, then
    `step`; a fault stops the arm with its reason (a blocked arm where it is, not where
    it was sent), and no exception leaves the tick. The tick's wall time goes on the
    status."""
    start = time.perf_counter()
    try:
        inputs.check_following(context, memory)
        new = step(context, memory)
    except ControllerFault as fault:
        if fault.code == "blocked":  # stop where the arm is, not where it was sent
            memory = replaced(memory, q=inputs.measured_q(context))
        new = stopped(memory, str(fault), fault=fault.code)
    except Exception as error:  # noqa: BLE001 -- the arm stops; the loop goes on
        new = stopped(memory, f"internal error: {type(error).__name__}: {error}")
    return replaced(new, status=replaced(new.status, tick_time_s=time.perf_counter() - start))
