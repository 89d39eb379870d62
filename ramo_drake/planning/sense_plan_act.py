"""`SensePlanActController`: the baseline the reactive controller is measured against
(`controller.kind: sense_plan_act`), with the same ports, so that the same cell,
perception, sequencer and suction run it.

Each motion is planned once, from the cloud and the target pose at its start, and
executed open loop: the approach by `plan_approach` (the same grasp choice, then the
pre-grasp by inverse kinematics and an RRTConnect path timed by Toppra); then the
same straight contact motion as the reactive controller's (`StraightMotions`); the
depart after the same straight retreat by `plan_depart` to the drop point; the move
home by a path to the home configuration. A plan that fails is planned once more (the
planner's random numbers go on), then the arm stops with the reason on ``status``
(`fault` "no_clear_grasp" or "out_of_reach" for what the sequencer puts aside,
"no_plan" for a path it could not find). The arm waits at rest for as long as the
planning took on this machine, so the planning time is part of the cycle time, as
it is in a cell. The measured state is held to the command as the reactive
controller holds it: a blocked arm stops.
"""

import time
import typing

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem, State

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.control.controller import COMMANDS
from ramo_drake.control.depart_plan import DepartSpin
from ramo_drake.control.inputs import ControllerInputs, tick_safely
from ramo_drake.control.memory import (ControllerFault, ControllerMemory, ControllerStatus,
                                       holding, replaced)
from ramo_drake.control.reach import ReachCheck
from ramo_drake.control.reactive import AddReactiveController, ReactiveControl
from ramo_drake.control.straight_motions import StraightMotions
from ramo_drake.control.trajectory_generator import MOTIONS, MotionState
from ramo_drake.geometry.rotations import tool_rotation
from ramo_drake.geometry.tool import virtual_tool_spheres
from ramo_drake.learning.motion_model import MotionModel
from ramo_drake.planning.approach_plan import plan_approach
from ramo_drake.planning.clearance import ArmClearance, HeldItem
from ramo_drake.planning.depart_path import plan_depart
from ramo_drake.planning.joint_path import plan_joint_path, seed_planner
from ramo_drake.planning.timing import acceleration_limits, time_path

# The fault code of each kind of planning failure (the first words of its problem).
FAULT_OF_PROBLEM = {"no clear grasp": "no_clear_grasp", "out of reach": "out_of_reach"}


# The arm is home when every joint is this close to it (rad): a homing from there
# (after an approach put aside before it moved) has no path to plan or time.
AT_HOME = 1e-6


class SensePlanActController(LeafSystem):
    """Planned approach, depart and homing motions, executed open loop.

    .. pydrake_system::

        name: sense_plan_act_controller
        input_ports:
        - robot_state
        - obstacle_field
        - X_WO
        - target_type
        - task_command
        - motion_model
        - drop_W (optional)
        - avoided_grasps (optional)
        output_ports:
        - robot_desired_state
        - X_WT_target
        - motion
        - virtual_tools_W
        - grasp_surface
        - status

    The ports are the `ReactiveController`'s (see there); ``motion_model`` is not
    used, ``virtual_tools_W`` is empty (nothing is predicted), and ``status.s`` is
    the share of the planned trajectory's time executed (0 while planning).
    """

    def __init__(self, loaded: LoadedScenario, models: typing.Mapping[str, MotionModel],
                 config: typing.Optional[ControllerConfig] = None):
        config = config if config is not None else ControllerConfig()
        super().__init__()
        self.set_name("sense_plan_act_controller")
        self._config = config
        self._kin = kin = RobotKinematics(loaded)
        self._nq = nq = kin.plant.num_positions()
        self._tool_spheres = virtual_tool_spheres(kin.tool)
        self._reach = ReachCheck(kin, config.joint_limit_margin_deg)
        # The scene's seed seeds the planner (once per process: `seed_planner`), so a
        # run plans the same paths every time.
        clutter = loaded.scenario.clutter
        seed_planner(clutter.seed if clutter is not None else 0)
        self._inputs = inputs = ControllerInputs(self, loaded.catalog, config,
                                                 {m: models[m] for m in MOTIONS}, nq)
        for name in ("robot_state", "obstacle_field", "X_WO", "target_type", "task_command",
                     "drop", "avoided_grasps", "motion_model"):
            setattr(self, f"{name}_input", getattr(inputs, f"{name}_input"))
        self._straight = StraightMotions(kin, inputs, config, loaded.catalog, self._start_depart)
        self._a_max = acceleration_limits(kin.plant)
        self._memory = self.DeclareAbstractState(
            Value(ControllerMemory(phase="idle", q=kin.home_q.copy(), qdot=np.zeros(nq))))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._tick)
        memory = {self.abstract_state_ticket(self._memory)}
        self.desired_state_output = self.DeclareVectorOutputPort(
            "robot_desired_state", 2 * nq, self._calc_desired_state, memory)
        self.X_WT_target_output = self.DeclareAbstractOutputPort(
            "X_WT_target", lambda: Value(RigidTransform()), self._calc_X_WT_target)
        self.motion_output = self.DeclareAbstractOutputPort(
            "motion", lambda: Value(MotionState()), self._calc_motion, memory)
        self.virtual_tools_output = self.DeclareAbstractOutputPort(
            "virtual_tools_W", lambda: Value([]), lambda context, value: value.set_value([]))
        self.grasp_surface_output = self.DeclareAbstractOutputPort(
            "grasp_surface", lambda: AbstractValue.Make(object()),
            lambda context, value: value.set_value(self._memory_of(context).surface), memory)
        self.status_output = self.DeclareAbstractOutputPort(
            "status", lambda: Value(ControllerStatus()),
            lambda context, value: value.set_value(self._memory_of(context).status), memory)

    @property
    def config(self) -> ControllerConfig:
        return self._config

    @property
    def depart_spin(self) -> DepartSpin:
        """No spin: the drop pose's inverse kinematics takes the cup's spin it finds."""
        return DepartSpin(0.0, 0.0)

    # ------------------------------------------------------------------ events

    def _initialize(self, context: Context, state: State) -> None:
        q = np.array(self._inputs.measured_q(context))
        state.get_mutable_abstract_state(self._memory).set_value(
            ControllerMemory(phase="idle", q=q, qdot=np.zeros(self._nq)))

    def _tick(self, context: Context, state: State) -> None:
        state.get_mutable_abstract_state(self._memory).set_value(
            tick_safely(self._inputs, context, self._memory_of(context), self._step))

    def _step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        command = self._inputs.task_command_input.Eval(context)
        if command not in COMMANDS:
            raise ControllerFault(f"unknown task command '{command}'; expected one of "
                                  f"{COMMANDS}")
        if command != memory.command:
            if command == "approach" and self._inputs.target_type_input.Eval(context) == "":
                return holding(memory, "waiting", "waiting for a target")
            if command == "approach" and not self._inputs.field_ready(context):
                return holding(memory, "waiting", "waiting for the target's distance field")
            memory = replaced(memory, command=command, qdot=np.zeros(self._nq))
            if command == "hold":
                return holding(memory, "hold", "holding")
            if command == "approach":
                return self._start_approach(context, memory)
            if command == "depart":
                return self._straight.start_retreat(context, memory)
            if command == "place":
                return self._straight.start_place(context, memory)
            if memory.phase in ("place", "placed"):  # out of the box first
                return self._straight.start_rise(context, memory)
            return self._start_home(context, memory)
        if memory.phase == "retreat":
            return self._straight.retreat_step(context, memory)
        if memory.phase == "place":
            return self._straight.place_step(context, memory)
        if memory.phase == "rise":
            memory = self._straight.rise_step(context, memory)
            return self._start_home(context, memory) if memory.phase == "risen" else memory
        if memory.phase == "contact":
            return self._straight.contact_step(context, memory)
        if memory.phase in ("approach", "depart", "homing"):
            return self._execute(context, memory)
        return holding(memory, memory.phase, memory.status.message)

    # ------------------------------------------------------------------ planning

    def _planned(self, plan_once: typing.Callable[[], typing.Any]):
        """A plan, planned once more where the first fails; its problem raised as the
        fault that stops the arm where both fail."""
        plan = plan_once()
        planning_s, checks = plan.planning_s, _checks(plan)
        if not plan.ok:
            plan = plan_once()
            planning_s, checks = planning_s + plan.planning_s, checks + _checks(plan)
        if not plan.ok:
            code = FAULT_OF_PROBLEM.get(plan.problem.split(":")[0], "no_plan")
            raise ControllerFault(f"no plan: {plan.problem}", code=code)
        return plan, (planning_s, checks)

    def _start_approach(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        object_type, X_WO = self._inputs.target(context)
        field = self._inputs.field(context, False)
        if field is None:
            return holding(memory, "waiting", "waiting for the target's distance field")
        plan, planning = self._planned(lambda: plan_approach(
            self._kin, self._reach, self._config, field, self._tool_spheres, object_type,
            X_WO, memory.q, max_checks=self._config.planning_max_checks,
            avoid=self._inputs.avoided_grasps(context)))
        surface = plan.grasp_surface
        self._kin.set_positions(memory.q)
        return self._executing(context, memory, "approach", plan.trajectory, planning,
                               surface=surface, features=np.array(plan.features),
                               preferred=np.array(plan.features), alpha=0.0,
                               R_start=self._kin.tool_pose().rotation().matrix(),
                               X_WO_followed=X_WO, held_type="")

    def _start_depart(self, context: Context, memory: ControllerMemory,
                      held: typing.Tuple[str, RigidTransform]) -> ControllerMemory:
        """After the retreat: the depart planned to the drop point."""
        field = self._inputs.field(context, True)
        if field is None:  # the held item's field comes next tick
            return replaced(memory, qdot=np.zeros(self._nq))
        if not self._inputs.drop_input.HasValue(context):
            raise ControllerFault("the sense-plan-act depart needs a drop point (drop_W)")
        p_drop = np.array(self._inputs.drop_input.Eval(context), dtype=float)
        held_type, X_TO = held
        item = None
        if held_type:
            item = HeldItem(shape=self._inputs.check_target(held_type, RigidTransform()).shape,
                            X_TO=X_TO, margin=self._config.tool_clearance,
                            contact_lift=self._config.planning_held_contact_lift)
        plan, planning = self._planned(lambda: plan_depart(
            self._kin, self._reach, self._config, field, item, memory.q, p_drop,
            max_checks=self._config.planning_max_checks))
        return self._executing(context, memory, "depart", plan.trajectory, planning,
                               held_type=held_type, X_TO=X_TO, surface=None, p_drop=p_drop)

    def _start_home(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        field = self._inputs.field(context, False)
        if field is None:
            return holding(replaced(memory, command=""), "homing",
                           "waiting for the distance field")
        # From where the arm is, as the reactive controller's homing starts.
        memory = replaced(memory, q=np.array(self._inputs.measured_q(context)))
        if np.max(np.abs(memory.q - self._kin.home_q)) < AT_HOME:  # nothing to plan
            return replaced(memory, phase="home", qdot=np.zeros(self._nq), s=1.0, plan=None,
                            status=ControllerStatus(phase="home", s=1.0))
        clearance = ArmClearance(self._kin, field, self._config.robot_clearance)
        start = time.perf_counter()
        path = plan_joint_path(memory.q, self._kin.home_q, clearance.valid, self._kin.q_lower,
                               self._kin.q_upper, max_checks=self._config.planning_max_checks,
                               step=self._config.planning_range)
        if not path.ok:
            raise ControllerFault(f"the arm cannot get home clear of the point cloud: "
                                  f"{path.problem}", code="blocked")
        trajectory = time_path(path.path, self._kin.plant, self._kin.v_upper, self._a_max)
        return self._executing(context, memory, "homing", trajectory,
                               (time.perf_counter() - start, path.checks))

    def _executing(self, context: Context, memory: ControllerMemory, phase: str, trajectory,
                   planning: typing.Tuple[float, int], **changes) -> ControllerMemory:
        """The memory of a planned motion that starts once its planning time has passed:
        its validity checks times `planning_check_cost` (a time that does not depend on
        how busy this machine is; the wall time is in the message)."""
        wall_s, checks = planning
        charged = checks * self._config.planning_check_cost
        t = context.get_time()
        status = ControllerStatus(
            phase=phase, planning=charged > 0, planning_time_s=charged,
            message=f"planned with {checks} validity checks: {1e3 * charged:.0f} ms charged, "
                    f"{1e3 * wall_s:.0f} ms here")
        return replaced(memory, phase=phase, s=0.0, tick=0, events={"planned": t},
                        plan=trajectory, plan_start=t + charged, qdot=np.zeros(self._nq),
                        status=status, **changes)

    # ------------------------------------------------------------------ execution

    def _execute(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """One tick of the planned trajectory, open loop: its q and qdot at the time
        since it started; at its end the next phase."""
        trajectory = memory.plan
        tau = context.get_time() - memory.plan_start
        duration = trajectory.end_time() - trajectory.start_time()
        if tau < 0:  # still planning
            return replaced(memory, qdot=np.zeros(self._nq), tick=memory.tick + 1)
        if memory.status.planning:
            memory = replaced(memory, status=replaced(memory.status, planning=False))
        if tau >= duration:
            q = trajectory.value(trajectory.end_time()).ravel()
            done = {"approach": "contact", "depart": "departed", "homing": "home"}[memory.phase]
            events = {**memory.events, "end_reached": context.get_time()}
            status = replaced(memory.status, phase=done, s=1.0, message="",
                              events=tuple(sorted(events.items())))
            return replaced(memory, phase=done, q=q, qdot=np.zeros(self._nq), s=1.0,
                            events=events, status=status, plan=None, tick=memory.tick + 1)
        t = trajectory.start_time() + tau
        q = trajectory.value(t).ravel()
        qdot = trajectory.EvalDerivative(t, 1).ravel()
        s = tau / duration
        return replaced(memory, q=q, qdot=qdot, s=s, tick=memory.tick + 1,
                        status=replaced(memory.status, phase=memory.phase, s=s))

    # ------------------------------------------------------------------ outputs

    def _memory_of(self, context: Context) -> ControllerMemory:
        return context.get_abstract_state(self._memory).get_value()

    def _calc_desired_state(self, context: Context, output: BasicVector) -> None:
        memory = self._memory_of(context)
        output.SetFromVector(np.concatenate([memory.q, memory.qdot]))

    def _calc_motion(self, context: Context, value: AbstractValue) -> None:
        value.set_value(MotionState(phase=self._memory_of(context).phase))

    def _calc_X_WT_target(self, context: Context, value: AbstractValue) -> None:
        memory = self._memory_of(context)
        X = RigidTransform()
        if memory.surface is not None and memory.X_WO_followed is not None:
            X_WO = memory.X_WO_followed
            n_W = X_WO.rotation().matrix() @ memory.surface.normal(memory.features)
            R = tool_rotation(-n_W, memory.alpha, memory.R_start)
            X = RigidTransform(RotationMatrix(R),
                               X_WO.multiply(memory.surface.point(memory.features)))
        value.set_value(X)


def _checks(plan) -> int:
    """The validity checks a plan made (0 where it failed before its path search)."""
    return plan.path.checks if plan.path is not None else 0


def AddSensePlanActController(builder: DiagramBuilder, loaded: LoadedScenario, config=None,
                              known_points: typing.Optional[np.ndarray] = None
                              ) -> ReactiveControl:
    """Adds a `SensePlanActController` wired as `AddReactiveController` wires the
    reactive one (the generator only keeps the ports alike: nothing is learned)."""
    return AddReactiveController(builder, loaded, config, known_points,
                                 controller_type=SensePlanActController, grasp_chooser=False)
