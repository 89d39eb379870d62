"""Which grasp an approach aims at, chosen outside the control tick (`GraspChooser`).

The choice (`grasp_choice.choose_clear_grasp`) places the tool at a few dozen
candidate grasps against the distance field and asks inverse kinematics about up to
six of them: 5 to 30 ms for most approaches, up to 0.4 s for an item deep in a pile.
Made in the tick that starts the approach, it made the runs' slowest ticks (seeds 300
to 399, two runs sharing the cores: the median run's slowest tick 19 ms, the slowest
194 ms; chosen here, 4.6 ms and 26 ms). So, like
the distance field (`obstacle_field`), it is made by a system of its own, in its own
update event, and handed to the controller on a port: the tick only reads it, and a
deployment runs it beside the control loop, as the field is built beside it.

In the Simulator the chooser's event runs in the same step as the tick, so it costs
one tick of latency (the approach starts the tick after the choice, as it starts the
tick after its field) and no simulated time: `GraspDecision.choice_time_s` says what
it cost in wall time, and the run report shows it apart from the tick times.

`GraspPicker` is the choice itself, as both the chooser and a controller without one
connected (which chooses in its tick) make it.
"""

import dataclasses as dc
import math
import time
import typing

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, LeafSystem, State

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.catalog import ObjectCatalog, ObjectType
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.control.grasp_choice import GraspChoice, Reach, choose_clear_grasp, refusal
from ramo_drake.control.obstacle_field import ObstacleField
from ramo_drake.control.reach import ReachCheck
from ramo_drake.geometry.distance import CloudDistance, sphere_arrays
from ramo_drake.geometry.primitives import grasp_surfaces
from ramo_drake.geometry.tool import virtual_tool_spheres


class GraspPicker:
    """The grasp an approach from the arm's configuration q should aim at."""

    def __init__(self, kin: RobotKinematics, config: ControllerConfig):
        self._kin = kin
        self._config = config
        self._reach = ReachCheck(kin, config.joint_limit_margin_deg)
        self._tool_centers_T, self._tool_radii = sphere_arrays(virtual_tool_spheres(kin.tool))

    def choose(self, field: CloudDistance, object_type: ObjectType, X_WO: RigidTransform,
               q_tool: np.ndarray, q_seed: np.ndarray,
               avoid: typing.Sequence = ()) -> typing.Tuple[GraspChoice, str]:
        """The choice, and why it is refused ("" if it is not), for a target of
        `object_type` at X_WO, the tool where the arm at `q_tool` holds it, inverse
        kinematics from `q_seed`, the grasps to `avoid` last (`grasp_choice`)."""
        c = self._config
        self._kin.set_positions(q_tool)
        X_WT = self._kin.tool_pose()
        # The learned approaches enter the bin vertically: the grasp starts on a
        # surface facing up, at its top (a ball's cone of grasp directions points up),
        # where the tool is clear of the bin and the clutter (`grasp_choice`).
        up_O = X_WO.rotation().inverse().multiply(np.array([0.0, 0.0, 1.0]))
        surfaces = grasp_surfaces(object_type.shape, self._kin.tool.cup_diameter,
                                  sphere_direction_O=up_O)
        choice = choose_clear_grasp(
            surfaces, X_WO, X_WO.translation() + np.array([0.0, 0.0, 1.0]), field,
            self._tool_centers_T, self._tool_radii, margin=c.approach_margin,
            pre_grasp_clearance=c.tool_clearance, grasp_clearance=c.grasp_clearance,
            R_start=X_WT.rotation().matrix(), max_distance=c.damper_influence_distance,
            reach=lambda p_pre, p_grasp, axis: self._arm_at(field, q_seed, p_pre, p_grasp,
                                                            axis),
            arm_clearance=c.min_grasp_arm_clearance, avoid=avoid)
        return choice, refusal(choice, c.min_grasp_clearance, c.min_grasp_arm_clearance)

    def _arm_at(self, field: CloudDistance, q_seed: np.ndarray, p_pre: np.ndarray,
                p_grasp: np.ndarray, axis: np.ndarray) -> typing.Optional[Reach]:
        """The arm at a candidate grasp (`grasp_choice.Reach`), by inverse kinematics
        from q_seed: its links' clearance at the pre-grasp and the grasp, and whether
        it reaches the top of the depart's straight lift from the pre-grasp
        (`depart_lift_max` above it), where it lifts. A grasp the arm takes with its
        elbow folded to the limit is one it cannot lift from: the lift, then the
        learned depart, stood at joint 4's limit with a leaning envelope on the cup."""
        c = self._config
        solved = self._reach.configurations([(p_pre, axis), (p_grasp, axis)], q_seed)
        if solved is None:
            return None
        arm = self._reach.arm_clearance(field, solved, c.min_grasp_arm_clearance)
        if not (c.retreat_before_depart and c.depart_lift_max > 0.0):
            return Reach(arm)
        top = p_pre + np.array([0.0, 0.0, c.depart_lift_max])
        return Reach(arm, self._reach.configurations([(top, axis)], solved[0]) is not None)


@dc.dataclass(frozen=True)
class GraspDecision:
    """The chooser's answer for the approach in progress: none yet (`ready` False), or
    the grasp chosen for a target of `target_type` and why it is refused ("" if it is
    not), with the wall time it took; `count` numbers the choices made so far."""

    ready: bool = False
    target_type: str = ""
    choice: typing.Optional[GraspChoice] = None
    problem: str = ""
    choice_time_s: float = 0.0
    count: int = 0


class GraspChooser(LeafSystem):
    """Chooses the grasp of each approach once, as it is commanded, outside the tick.

    .. pydrake_system::

        name: GraspChooser
        input_ports:
        - task_command
        - target_type
        - X_WO
        - obstacle_field
        - robot_state (optional)
        - commanded_state
        - avoided_grasps (optional)
        output_ports:
        - grasp_decision

    At each controller period: while ``task_command`` is "approach" and no grasp has
    been chosen for the target of ``target_type`` at ``X_WO`` since the command came,
    it is chosen as soon as ``obstacle_field`` (an `ObstacleFieldBuilder`'s) cuts out
    that target near that pose; any other command forgets the choice, so the next
    approach is chosen afresh. The tool's pose is taken where the controller's rows
    take it (``commanded_state``, or ``robot_state`` where the controller's
    `kinematics_at` is "measured"), inverse kinematics starts from the command, and
    ``avoided_grasps`` (optional; the sequencer's) come last. ``grasp_decision`` is
    the `GraspDecision`, for the controller's ``grasp_decision`` input.
    """

    def __init__(self, loaded: LoadedScenario, config: ControllerConfig):
        super().__init__()
        self.set_name("grasp_chooser")
        self._config = config
        self._catalog: ObjectCatalog = loaded.catalog
        kin = RobotKinematics(loaded)
        self._nq = nq = kin.plant.num_positions()
        self._picker = GraspPicker(kin, config)
        self.task_command_input = self.DeclareAbstractInputPort("task_command", Value("hold"))
        self.target_type_input = self.DeclareAbstractInputPort("target_type", Value(""))
        self.X_WO_input = self.DeclareAbstractInputPort("X_WO", Value(RigidTransform()))
        self.obstacle_field_input = self.DeclareAbstractInputPort(
            "obstacle_field", Value(ObstacleField()))
        self.robot_state_input = self.DeclareVectorInputPort("robot_state", 2 * nq)
        self.commanded_state_input = self.DeclareVectorInputPort("commanded_state", 2 * nq)
        self.avoided_grasps_input = self.DeclareAbstractInputPort(
            "avoided_grasps", AbstractValue.Make(()))
        self._decision = self.DeclareAbstractState(Value(GraspDecision()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._update)
        self.grasp_decision_output = self.DeclareStateOutputPort("grasp_decision",
                                                                 self._decision)

    def _update(self, context: Context, state: State) -> None:
        decision: GraspDecision = context.get_abstract_state(self._decision).get_value()
        if self.task_command_input.Eval(context) != "approach":
            if decision.ready:  # the approach is over: the next one is chosen afresh
                state.get_mutable_abstract_state(self._decision).set_value(
                    GraspDecision(count=decision.count))
            return
        target_type = self.target_type_input.Eval(context)
        if decision.ready and decision.target_type == target_type:
            return  # chosen for this approach
        if target_type not in self._catalog.types:
            return  # no target yet (the controller waits for one)
        X_WO = self.X_WO_input.Eval(context)
        field: ObstacleField = self.obstacle_field_input.Eval(context)
        if not field_serves_approach(field, target_type, X_WO, self._config):
            return  # the target's field comes a tick after it
        if field.problem or not np.all(np.isfinite(X_WO.GetAsMatrix34())):
            return  # the controller stops on what it reads itself
        start = time.perf_counter()
        commanded = self.commanded_state_input.Eval(context)[:self._nq]
        measured = (self._config.kinematics_at == "measured"
                    and self.robot_state_input.HasValue(context))
        q_tool = self.robot_state_input.Eval(context)[:self._nq] if measured else commanded
        avoid = (tuple(self.avoided_grasps_input.Eval(context))
                 if self.avoided_grasps_input.HasValue(context) else ())
        choice, problem = self._picker.choose(field.distance, self._catalog.types[target_type],
                                              X_WO, q_tool, commanded, avoid)
        state.get_mutable_abstract_state(self._decision).set_value(GraspDecision(
            ready=True, target_type=target_type, choice=choice, problem=problem,
            choice_time_s=time.perf_counter() - start, count=decision.count + 1))


# An approach starts on a field whose target is this near the estimate (m, rotation
# matrix entry, about 2 degrees): an item that still slides (up to 0.3 m/s) moves by
# more than the field's own tolerance in the tick the field lags.
START_TOLERANCE = (3e-3, math.sin(math.radians(2.0)))


def field_serves_approach(field: ObstacleField, target_type: str, X_WO: RigidTransform,
                          config: ControllerConfig) -> bool:
    """Whether `field` is the one a new approach to a target of `target_type` at X_WO
    needs (that target cut out, near that pose), or one that says why there is none."""
    if field.builds == 0:
        return False
    return field.problem != "" or (
        field.serves(target_type, config.target_margin, False)
        and field.near(X_WO.GetAsMatrix4(), START_TOLERANCE))
