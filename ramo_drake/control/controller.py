"""`ReactiveController`: the learned motion adapted on-line, one QP per tick (eTaSL style).

Each tick solves for the velocities v = [qdot, sdot, chidot, fdot, alphadot]: joint
rates, path speed, rates of the latent variables of the motion model
f(s, chi) = W(s) chi + b(s), rates of the grasp-surface features (for a can's side:
theta, h) and of the cup's spin alpha about its axis. The rows (DESIGN.md section 4.2):

1. the tool tracks f(s, chi); its orientation tracks R(s), the axis-angle
   interpolation from the start orientation (s = 0) to the one fixed by the surface
   normal at the grasp point and alpha (s = 1);
2. the trajectory's end f(1, chi) lies on the augmented surface P(f) + m n(f);
3. the features stay within the grasp limits, near the preferred point at low weight;
4. chi stays within its prior (|chi_j| <= c) with a weak pull to 0;
5. virtual tools placed at (f(s_i, chi), R(s_i)) ahead of s, and spheres on the arm,
   keep their clearance to the point cloud (velocity dampers);
6. joint position and velocity limits; sdot pulled to a nominal speed, s <= 1.

The program is compiled once per motion model (`ramo_drake.control.task`); per tick only its
coefficients change. Phases: ``approach`` -> ``contact`` (straight along -n onto the
surface) -> ``at_grasp``; ``depart`` runs the same rows with the depart model and
f(0, chi) pinned to the pick-up position instead of row 2, ending at ``departed``;
``place`` lowers the held item into the box (``placed``), and the move
home after it starts with a ``rise`` back up.
``stopped`` holds the arm after a fault, with the reason on the status port: no
exception leaves a tick and no NaN leaves the controller.
"""

import typing

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.cell.scene import container_interior
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.control.depart_plan import DepartSpin
from ramo_drake.control.homing import HomingMotion
from ramo_drake.control.inputs import ControllerInputs, tick_safely
from ramo_drake.control.learned_motion import LearnedMotions
from ramo_drake.control.memory import (ControllerFault, ControllerMemory, ControllerStatus,
                                       holding, replaced)
from ramo_drake.control.obstacle_field import build_obstacle_field
from ramo_drake.control.straight_motions import StraightMotions
from ramo_drake.control.task import CompiledTask
from ramo_drake.control.threads import pin_to_one_thread
from ramo_drake.control.trajectory_generator import MOTIONS, MotionState
from ramo_drake.geometry.distance import Sphere
from ramo_drake.geometry.rotations import tool_rotation
from ramo_drake.geometry.tool import virtual_tool_spheres
from ramo_drake.learning.motion_model import MotionModel

COMMANDS = ("hold", "approach", "depart", "place", "home")


class ReactiveController(LeafSystem):
    """Reactive approach and depart motions to an item seen in a point cloud.

    .. pydrake_system::

        name: reactive_controller
        input_ports:
        - robot_state
        - obstacle_field
        - X_WO
        - target_type
        - task_command
        - motion_model
        - drop_W (optional)
        - avoided_grasps (optional)
        - grasp_decision (optional)
        output_ports:
        - robot_desired_state
        - X_WT_target
        - motion
        - virtual_tools_W
        - grasp_surface
        - status

    ``obstacle_field`` (an `ObstacleField`, from an `ObstacleFieldBuilder` fed the
    point cloud, the target and the command this controller gets) is the cloud's
    distance field without the target's own points: the tick only queries it, and
    waits a tick for a new target's. ``X_WO`` (RigidTransform) and ``target_type``
    (str, a catalog type name) name the item to pick; ``task_command`` (str) is
    "hold", "approach", "depart", "place" (from the depart's end level to over
    ``drop_W``, then down to it, where the held item is let go) or "home" (back to
    the home configuration, the arm kept clear of the cloud; after a place, straight
    up first), and a new command starts that motion. ``robot_state`` is
    read every tick: a joint farther from its command than
    `ControllerConfig.max_joint_deviation_deg` (plus `joint_lag_time` times its measured
    speed)
    stops the arm. ``drop_W`` (3-vector,
    optional) is where a depart is to end, within the spread of the depart
    demonstrations' drop points (the sequencer spreads items over the box);
    unconnected, a depart ends where its model's mean does. ``avoided_grasps``
    (optional; a tuple of (surface name, features)) are grasps of the target an
    approach is to aim at again only where no other is clear (`grasp_choice`: the
    sequencer's, where a motion of it failed). ``grasp_decision`` (optional; a
    `GraspDecision`, from a `GraspChooser`) is the grasp the approach aims at, chosen
    outside the tick: a new approach waits for it (the avoided grasps then go to the
    chooser); unconnected, the tick that starts the approach chooses it. ``motion_model`` (a
    `MotionModel`) is the learned model of the commanded motion, from a
    `TrajectoryGenerator`; the controller conditions it on the motion's constraints
    and adapts its latent variables chi every tick.
    ``robot_desired_state`` goes to the station's PD joints. ``X_WT_target`` is the
    grasp pose (lip on the surface, cup along -n); ``motion`` (a `MotionState`: the
    phase and chi) is what the generator predicts the trajectory f(s, chi) from, for
    drawing; ``virtual_tools_W`` lists the virtual tools as (X_WT, spheres);
    ``grasp_surface`` is the target's allowable surface in use (a `GraspSurface`, in
    the target's frame, or None); ``status`` is a `ControllerStatus`. Until the pose
    estimator names a target (``target_type`` ""), an approach waits.
    """

    def __init__(self, loaded: LoadedScenario, models: typing.Mapping[str, MotionModel],
                 config: typing.Optional[ControllerConfig] = None):
        """`models` are the motion models (of each motion of `MOTIONS`, a
        `TrajectoryGenerator`'s) that its programs are sized for and warmed up with,
        and that the depart's spin is planned along; each tick uses the model on the
        ``motion_model`` input, which must have as many latent variables."""
        config = config if config is not None else ControllerConfig()
        missing = [motion for motion in MOTIONS if motion not in models]
        if missing:
            raise RamoInputError(f"ReactiveController models: no model of {missing}; expected "
                                 f"one of each motion of {list(MOTIONS)}")
        super().__init__()
        self.set_name("reactive_controller")
        self._config = config
        # The tick's libraries run on one thread each (`ramo_drake.control.threads`).
        self._threads = pin_to_one_thread()
        self._kin = RobotKinematics(loaded)
        self._nq = nq = self._kin.plant.num_positions()
        self._catalog = loaded.catalog
        self._models = {motion: models[motion] for motion in MOTIONS}
        self._tool_spheres: typing.List[Sphere] = virtual_tool_spheres(self._kin.tool)
        self._inputs = inputs = ControllerInputs(self, loaded.catalog, config, self._models, nq)
        self.robot_state_input = inputs.robot_state_input
        self.obstacle_field_input = inputs.obstacle_field_input
        self.X_WO_input = inputs.X_WO_input
        self.target_type_input = inputs.target_type_input
        self.task_command_input = inputs.task_command_input
        self.drop_input = inputs.drop_input
        self.avoided_grasps_input = inputs.avoided_grasps_input
        self.grasp_decision_input = inputs.grasp_decision_input
        self.motion_model_input = inputs.motion_model_input
        # The motions, each with its program, built once.
        self._learned = LearnedMotions(self._kin, inputs, config, loaded.catalog, self._models,
                                       self._tool_spheres)
        self._straight = StraightMotions(
            self._kin, inputs, config, loaded.catalog,
            lambda context, memory, held: self._learned.start(context, memory, "depart",
                                                              held=held))
        self._homing = HomingMotion(self._kin, inputs, config)
        self._memory = self.DeclareAbstractState(
            Value(ControllerMemory(phase="idle", q=self._kin.home_q.copy(), qdot=np.zeros(nq))))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._tick)
        memory_ticket = {self.abstract_state_ticket(self._memory)}
        self.desired_state_output = self.DeclareVectorOutputPort(
            "robot_desired_state", 2 * nq, self._calc_desired_state, memory_ticket)
        self.X_WT_target_output = self.DeclareAbstractOutputPort(
            "X_WT_target", lambda: Value(RigidTransform()), self._calc_X_WT_target)
        self.motion_output = self.DeclareAbstractOutputPort(
            "motion", lambda: Value(MotionState()), self._calc_motion, memory_ticket)
        self.virtual_tools_output = self.DeclareAbstractOutputPort(
            "virtual_tools_W", lambda: Value([]), self._calc_virtual_tools)
        self.grasp_surface_output = self.DeclareAbstractOutputPort(
            "grasp_surface", lambda: AbstractValue.Make(object()), self._calc_grasp_surface,
            memory_ticket)
        self.status_output = self.DeclareAbstractOutputPort(
            "status", lambda: Value(ControllerStatus()), self._calc_status, memory_ticket)
        self._warm_up(loaded)

    @property
    def config(self) -> ControllerConfig:
        return self._config

    @property
    def threads(self) -> typing.Dict[str, int]:
        """The thread count of each OpenMP and BLAS pool, as the controller set them."""
        return dict(self._threads)

    @property
    def depart_spin(self) -> DepartSpin:
        """How a depart spins the cup about its axis, for the arm's last joint."""
        return self._learned.depart_spin

    def task(self, motion: str) -> CompiledTask:
        """The compiled program of a motion ("approach" or "depart"), for inspection."""
        return self._learned.task(motion)

    @property
    def tool_spheres(self) -> typing.List[Sphere]:
        """The virtual tool's spheres in the tool frame T, made from the tool model's
        cylinders (`ramo_drake.geometry.tool.virtual_tool_spheres`)."""
        return list(self._tool_spheres)

    def _warm_up(self, loaded: LoadedScenario) -> None:
        """Two ticks of an approach and two of a depart (its retreat, then its learned
        motion), on a context of its own, to an item on the bin's floor: they load the
        tick's compiled kernels (`ramo_drake.geometry.jit`, about 0.1 s in a new process), which
        the first real tick would otherwise wait for. Nothing of them stays but the
        kernels: their state is in that context, and the programs start the first real
        tick from x = 0, as before any."""
        X_WI, half = container_interior(loaded.scenario.workcell.bin)
        u, v = np.meshgrid(np.linspace(-half[0], half[0], 12), np.linspace(-half[1], half[1], 8))
        cloud = X_WI.multiply(np.vstack([u.ravel(), v.ravel(), np.zeros(u.size)]))
        context = self.CreateDefaultContext()
        self.robot_state_input.FixValue(context, np.concatenate([self._kin.home_q,
                                                                 np.zeros(self._nq)]))
        X_WO = X_WI @ RigidTransform([0.0, 0.0, 0.05])
        target_type = sorted(self._catalog.types)[0]
        self.X_WO_input.FixValue(context, X_WO)
        self.target_type_input.FixValue(context, target_type)
        memory = ControllerMemory(phase="idle", q=self._kin.home_q.copy(), qdot=np.zeros(self._nq))
        try:
            for command in ("approach", "approach", "depart", "depart"):
                departing = command == "depart"
                self.obstacle_field_input.FixValue(context, build_obstacle_field(
                    cloud, self._catalog, target_type, X_WO.GetAsMatrix4(),
                    self._inputs.margin(departing), departing))
                self.task_command_input.FixValue(context, command)
                self.motion_model_input.FixValue(context, self._models[command])
                memory = self._step(context, memory)
            if memory.phase == "retreat":
                memory = self._learned.start(context, memory, "depart",
                                             held=(memory.held_type, memory.X_TO))
                for _ in range(2):
                    memory = self._step(context, memory)
        except Exception:  # noqa: BLE001 -- a cell this item does not suit: the first
            pass  # real ticks load the rest, and report what went wrong on `status`


    # ------------------------------------------------------------------ events

    def _initialize(self, context: Context, state: State) -> None:
        q = np.array(self.robot_state_input.Eval(context)[:self._nq])
        state.get_mutable_abstract_state(self._memory).set_value(
            ControllerMemory(phase="idle", q=q, qdot=np.zeros(self._nq)))

    def _tick(self, context: Context, state: State) -> None:
        memory: ControllerMemory = context.get_abstract_state(self._memory).get_value()
        state.get_mutable_abstract_state(self._memory).set_value(
            tick_safely(self._inputs, context, memory, self._step))

    def _step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        command = self.task_command_input.Eval(context)
        if command not in COMMANDS:
            raise ControllerFault(f"unknown task command '{command}'; expected one of {COMMANDS}")
        if command != memory.command:  # a new command starts its motion
            if command == "approach" and self.target_type_input.Eval(context) == "":
                return holding(memory, "waiting", "waiting for a target")
            if command == "approach" and not self._inputs.field_ready(context):
                return holding(memory, "waiting", "waiting for the target's distance field")
            if command == "approach" and not self._inputs.grasp_ready(context):
                return holding(memory, "waiting", "waiting for the grasp choice")
            memory = replaced(memory, command=command)
            if command == "hold":
                return holding(memory, "hold", "holding")
            if command == "home" and memory.phase in ("place", "placed"):
                return self._straight.start_rise(context, memory)  # out of the box first
            if command == "home":
                return self._start_home(context, memory)
            if command == "place":
                return self._straight.start_place(context, memory)
            if command == "depart" and self._config.retreat_before_depart:
                return self._straight.start_retreat(context, memory)
            memory = self._learned.start(context, memory, command)
        if memory.phase == "retreat":
            return self._straight.retreat_step(context, memory)
        if memory.phase == "place":
            return self._straight.place_step(context, memory)
        if memory.phase == "rise":
            memory = self._straight.rise_step(context, memory)
            return self._start_home(context, memory) if memory.phase == "risen" else memory
        if memory.phase == "homing":
            return self._homing.step(context, memory)
        if memory.phase in ("stopped", "hold", "idle", "waiting", "at_grasp", "departed",
                            "placed", "home"):
            return holding(memory, memory.phase, memory.status.message)
        if memory.phase == "contact":
            return self._straight.contact_step(context, memory)
        return self._learned.step(context, memory)

    def _start_home(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """The move home, from where the arm is: after an approach the watchdog gave
        up, the command may be pressed into what stopped it (a wall the cloud cut with
        the target), and moving on from there would press harder."""
        return holding(replaced(memory, q=self._inputs.measured_q(context), warm_start=None,
                                tick=0, events={}), "homing", "")

    # ------------------------------------------------------------------ outputs

    def _memory_of(self, context: Context) -> ControllerMemory:
        return context.get_abstract_state(self._memory).get_value()

    def _calc_desired_state(self, context: Context, output: BasicVector) -> None:
        memory = self._memory_of(context)
        output.SetFromVector(np.concatenate([memory.q, memory.qdot]))

    def _calc_grasp_surface(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._memory_of(context).surface)

    def _calc_status(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._memory_of(context).status)

    def _calc_X_WT_target(self, context: Context, value: AbstractValue) -> None:
        memory = self._memory_of(context)
        X = RigidTransform()
        if memory.surface is not None and memory.phase in ("approach", "contact", "at_grasp"):
            try:
                _, X_WO = self._inputs.target(context)
                if memory.X_WO_followed is not None:
                    X_WO = memory.X_WO_followed
                surface = memory.surface
                n_W = X_WO.rotation().matrix() @ surface.normal(memory.features)
                R = tool_rotation(-n_W, memory.alpha, memory.R_start)
                X = RigidTransform(RotationMatrix(R), X_WO.multiply(surface.point(memory.features)))
            except ControllerFault:
                pass
        value.set_value(X)

    def _calc_motion(self, context: Context, value: AbstractValue) -> None:
        memory = self._memory_of(context)
        value.set_value(MotionState(phase=memory.phase, chi=memory.chi))

    def _calc_virtual_tools(self, context: Context, value: AbstractValue) -> None:
        memory = self._memory_of(context)
        if memory.phase not in MOTIONS or not self.motion_model_input.HasValue(context):
            value.set_value([])
            return
        _, a, _, _ = self._learned.end_orientation(memory, self.X_WO_input.Eval(context))
        _, poses = self._learned.virtual_tools(memory, self.motion_model_input.Eval(context), a)
        value.set_value([(X, self._tool_spheres) for X in poses])
