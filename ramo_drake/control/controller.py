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
f(0, chi) pinned to the pick-up position instead of row 2, ending at ``departed``.
``stopped`` holds the arm after a fault, with the reason on the status port: no
exception leaves a tick and no NaN leaves the controller.
"""

import math
import time
import typing

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.cell.scene import container_interior
from ramo_drake.config.catalog import ObjectType
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import ControllerConfig, LoadedScenario
from ramo_drake.control.damper_rows import arm_damper_rows, tool_damper_rows
from ramo_drake.control.depart_plan import (DEPART_END_AXIS, DepartSpin, SwingProgress,
                                            depart_end_turn, spun_down)
from ramo_drake.control.grasp_choice import choose_clear_grasp
from ramo_drake.control.memory import (END_OF_PATH, ControllerFault, ControllerMemory,
                                       ControllerStatus, holding, path_variable, replaced,
                                       stopped)
from ramo_drake.control.obstacle_field import ObstacleField, build_obstacle_field
from ramo_drake.control.reach import ReachCheck
from ramo_drake.control.task import CompiledTask, TaskSpec
from ramo_drake.control.threads import pin_to_one_thread
from ramo_drake.control.trajectory_generator import MOTIONS, MotionState
from ramo_drake.geometry.distance import (CloudDistance, Sphere, crowding, shape_clearance,
                                          shape_seeds, signed_distance_to_shape)
from ramo_drake.geometry.primitives import augmented_point, grasp_surfaces
from ramo_drake.geometry.rotations import (log_rotation, rotations_along, skew, tool_rotation,
                                           tool_turn)
from ramo_drake.geometry.tool import virtual_tool_spheres
from ramo_drake.learning.motion_model import MotionModel

COMMANDS = ("hold", "approach", "depart", "home")
# Crowding (m^2, see `distance.crowding`) of a few points a centimetre deep: the unit
# of the grasp-clearance rows.
CROWDING_SCALE = 0.03
# An approach starts on a field whose target is this near the estimate (m, rotation
# matrix entry, about 2 degrees): an item that still slides (up to 0.3 m/s) moves by
# more than the field's own tolerance in the tick the field lags.
START_TOLERANCE = (3e-3, math.sin(math.radians(2.0)))
# A move home held by the dampers this long without getting 0.5 deg closer stops (s).
HOMING_STALL_TIME = 2.0
# Where an arm's sphere comes this near its clearance to the cloud (m), the move home
# also lifts the tool at this speed (m/s), with this weight against the joint rows.
HOMING_LIFT_NEAR = 0.05
HOMING_LIFT_SPEED = 0.2
HOMING_LIFT_WEIGHT = 10.0
# An approach whose path speed has fallen below LIMIT_STALL_SDOT of what it would be
# (the nominal, or the path-end damper's bound near s = 1) while a joint is within
# LIMIT_STALL_MARGIN of its limit, for LIMIT_STALL_TIME, is aiming
# at a grasp the arm cannot take: it stops as out of reach, instead of standing
# there until the sequencer's watchdog (5 s) gives it up.
LIMIT_STALL_MARGIN = math.radians(1.0)
LIMIT_STALL_SDOT = 0.1
LIMIT_STALL_TIME = 0.5
VARIABLES = ("qdot", "sdot", "chidot", "fdot", "alphadot")
LIMIT_DAMPERS = ("feature_limits", "chi_limits", "joint_limits", "path_end")
_EYE2 = np.eye(2)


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
    "hold", "approach", "depart" or "home" (back to the home configuration, the arm
    kept clear of the cloud), and a new command starts that motion. ``robot_state`` is
    read every tick: a joint farther from its command than
    `ControllerConfig.max_joint_deviation_deg` stops the arm. ``drop_W`` (3-vector,
    optional) is where a depart is to end, within the spread of the depart
    demonstrations' drop points (the sequencer spreads items over the box);
    unconnected, a depart ends where its model's mean does. ``motion_model`` (a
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
        self._reach = ReachCheck(self._kin, config.joint_limit_margin_deg)
        self._nq = self._kin.plant.num_positions()
        self._catalog = loaded.catalog
        self._models = {motion: models[motion] for motion in MOTIONS}
        self._tool_spheres: typing.List[Sphere] = virtual_tool_spheres(self._kin.tool)
        self._tool_centers_T = np.array([sphere.center for sphere in self._tool_spheres])
        self._tool_radii = np.array([sphere.radius for sphere in self._tool_spheres])
        # Points on the cup's rim (lip) in the tool frame.
        angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        radius = self._kin.tool.cup_radius
        self._rim_T = np.vstack([radius * np.cos(angles), radius * np.sin(angles),
                                 np.zeros_like(angles)])
        # Where to look for the cloud points nearest to a held item, per catalog type.
        self._held_seeds = {name: shape_seeds(object_type.shape)
                            for name, object_type in self._catalog.types.items()}
        self._tasks = {name: self._compile(model, name)
                       for name, model in self._models.items()}
        self._home_task = self._compile_home()
        self._home_rows = {row: self._home_task.row(row)
                           for row in self._home_task.row_names()}
        self._slices = {name: {group: task.slice(group) for group in VARIABLES}
                        for name, task in self._tasks.items()}
        # Each tick writes its rows' numbers where the program keeps them.
        self._rows = {name: {row: task.row(row) for row in task.row_names()}
                      for name, task in self._tasks.items()}
        self._dampers = {name: {limits: task.limit_damper(limits) for limits in LIMIT_DAMPERS}
                         for name, task in self._tasks.items()}
        self._lookahead = np.asarray(config.lookahead, dtype=float)
        # The radii of the spheres a tick queries: those of n distinct virtual tools, the
        # arm's, and (approaching) the tool's at the grasp pose; and which distinct tool
        # each of the look-ahead values has (they repeat the last one where clamped at 1).
        tools = len(self._lookahead)
        self._query_radii = {
            (n, grasp): np.concatenate([np.tile(self._tool_radii, n), self._kin.sphere_radii]
                                       + ([self._tool_radii] if grasp else []))
            for n in range(1, tools + 1) for grasp in (False, True)}
        self._distinct_tool = {n: np.minimum(np.arange(tools), n - 1)
                               for n in range(1, tools + 1)}
        self._no_centers = np.zeros((0, 3))
        margin = np.radians(config.joint_limit_margin_deg)
        self._q_lower, self._q_upper = self._kin.q_lower + margin, self._kin.q_upper - margin
        self._depart_spin = DepartSpin.of(self._kin, self._models["depart"])
        self._swing = SwingProgress.of(self._kin, self._models["depart"])

        nq = self._nq
        self.robot_state_input = self.DeclareVectorInputPort("robot_state", 2 * nq)
        self.obstacle_field_input = self.DeclareAbstractInputPort(
            "obstacle_field", Value(ObstacleField()))
        self.X_WO_input = self.DeclareAbstractInputPort("X_WO", Value(RigidTransform()))
        self.target_type_input = self.DeclareAbstractInputPort("target_type", Value(""))
        self.task_command_input = self.DeclareAbstractInputPort("task_command", Value("hold"))
        self.drop_input = self.DeclareVectorInputPort("drop_W", 3)
        self.motion_model_input = self.DeclareAbstractInputPort(
            "motion_model", AbstractValue.Make(self._models["approach"]))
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
        return self._depart_spin

    def task(self, motion: str) -> CompiledTask:
        """The compiled program of a motion ("approach" or "depart"), for inspection."""
        return self._tasks[motion]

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
                    self._margin(departing), departing))
                self.task_command_input.FixValue(context, command)
                self.motion_model_input.FixValue(context, self._models[command])
                memory = self._step(context, memory)
            if memory.phase == "retreat":
                memory = self._start(context, memory, "depart",
                                     held=(memory.held_type, memory.X_TO))
                for _ in range(2):
                    memory = self._step(context, memory)
        except Exception:  # noqa: BLE001 -- a cell this item does not suit: the first
            pass  # real ticks load the rest, and report what went wrong on `status`

    # ------------------------------------------------------------------ the program

    def _compile(self, model: MotionModel, motion: str) -> CompiledTask:
        """The program of a motion. Each row group names the variables its Jacobian
        depends on (the QP's sparsity); the rows whose Jacobian is constant (limits,
        prior, path speed) get it here once, and per tick only their values."""
        c = self._config
        k = model.n_components
        nq = self._nq
        spec = TaskSpec({"qdot": nq, "sdot": 1, "chidot": k, "fdot": 2, "alphadot": 1})
        spec.add_soft_equality("position", 3, c.tracking_weight, c.tracking_gain,
                               columns=("qdot", "sdot", "chidot"))
        spec.add_soft_equality("orientation", 3, c.orientation_weight, c.tracking_gain,
                               columns=("qdot", "sdot", "fdot", "alphadot"))
        spec.add_soft_equality("endpoint", 3, c.endpoint_weight, c.endpoint_gain,
                               columns=("chidot", "fdot"))
        spec.add_soft_equality("preferred", 2, c.preferred_weight, 1.0, columns=("fdot",))
        spec.add_soft_equality("prior", k, c.prior_weight, 1.0, columns=("chidot",))
        spec.add_soft_equality("speed", 1, c.speed_weight, 1.0, columns=("sdot",))
        spec.add_limit_damper("feature_limits", "fdot", c.limit_gain)
        spec.add_limit_damper("chi_limits", "chidot", c.limit_gain)
        spec.add_limit_damper("joint_limits", "qdot", c.limit_gain)
        spec.add_limit_damper("path_end", "sdot", c.limit_gain)
        # Virtual tools are predictions: a soft damper, which also pushes the predicted
        # path out of clutter that appears on it. The arm's own clearance is hard.
        spec.add_soft_inequality("tool_clearance", len(c.lookahead) * len(self._tool_spheres),
                                 c.virtual_tool_weight, c.damper_gain,
                                 columns=("sdot", "chidot"))
        if motion == "depart":  # its end at the drop point, the item on the cup clear
            spec.add_soft_equality("drop", 3, c.drop_weight, c.endpoint_gain,
                                   columns=("chidot",))
            spec.add_soft_inequality("held_clearance", len(c.lookahead),
                                     c.held_item_weight, c.damper_gain,
                                     columns=("sdot", "chidot"))
        spec.add_hard_inequality("robot_clearance", self._kin.num_spheres, c.damper_gain,
                                 columns=("qdot",))
        # The tool at the grasp pose itself (lip on the surface) must be clear of the
        # clutter: its crowding is pulled to zero, sliding the grasp point out from
        # under clutter.
        spec.add_soft_equality("grasp_clearance", len(self._tool_spheres),
                               c.grasp_clearance_weight, c.damper_gain, columns=("fdot",))
        spec.add_monitor("end_reached", 1.0, "below")
        # The features move only while approaching.
        feature_speed = 2.0 if motion == "approach" else 0.0
        spec.set_variable_limits("qdot", -self._kin.v_upper, self._kin.v_upper)
        spec.set_variable_limits("sdot", [0.0], [3 * c.nominal_sdot])
        spec.set_variable_limits("fdot", [-feature_speed] * 2, [feature_speed] * 2)
        spec.set_variable_limits("alphadot", [-feature_speed], [feature_speed])
        task = spec.compile(solver=c.qp_solver)

        def constant_rows(name: str, group: str, blocks) -> None:
            J = np.zeros((sum(len(b) for b in blocks), task.nv))
            J[:, task.slice(group)] = np.vstack(blocks)
            task.set_row(name, J, np.zeros(len(J)))

        constant_rows("prior", "chidot", [np.eye(k)])
        constant_rows("speed", "sdot", [[[1.0]]])
        return task

    def _compile_home(self) -> CompiledTask:
        """The program of the move home: the joints towards the home configuration at
        half their speed limits (a soft row), the arm's spheres clear of the cloud
        (hard dampers, as in the approach) and the joint limits."""
        c = self._config
        nq = self._nq
        spec = TaskSpec({"qdot": nq})
        spec.add_soft_equality("homing", nq, 1.0, 1.0, columns=("qdot",))
        # Up, where the arm's spheres come near the cloud: over what is in the way.
        spec.add_soft_equality("lift", 1, HOMING_LIFT_WEIGHT, 1.0, columns=("qdot",))
        spec.add_hard_inequality("robot_clearance", self._kin.num_spheres, c.damper_gain,
                                 columns=("qdot",))
        spec.add_limit_damper("joint_limits", "qdot", c.limit_gain)
        spec.set_variable_limits("qdot", -self._kin.v_upper, self._kin.v_upper)
        task = spec.compile(solver=c.qp_solver)
        task.set_row("homing", np.eye(nq), np.zeros(nq))
        return task

    # ------------------------------------------------------------------ events

    def _initialize(self, context: Context, state: State) -> None:
        q = np.array(self.robot_state_input.Eval(context)[:self._nq])
        state.get_mutable_abstract_state(self._memory).set_value(
            ControllerMemory(phase="idle", q=q, qdot=np.zeros(self._nq)))

    def _tick(self, context: Context, state: State) -> None:
        start = time.perf_counter()
        memory: ControllerMemory = context.get_abstract_state(self._memory).get_value()
        try:
            self._check_following(context, memory)
            new = self._step(context, memory)
        except ControllerFault as fault:
            if fault.code == "blocked":  # stop where the arm is, not where it was sent
                memory = replaced(memory, q=self._measured_q(context))
            new = stopped(memory, str(fault), fault=fault.code)
        except Exception as error:  # noqa: BLE001 -- the arm stops; the loop goes on
            new = stopped(memory, f"internal error: {type(error).__name__}: {error}")
        new = replaced(new, status=replaced(new.status,
                                              tick_time_s=time.perf_counter() - start))
        state.get_mutable_abstract_state(self._memory).set_value(new)

    def _measured_q(self, context: Context) -> np.ndarray:
        """The arm's measured joint positions (robot_state), read every tick."""
        return self.robot_state_input.Eval(context)[:self._nq]

    def _kinematics_q(self, context: Context, memory: ControllerMemory) -> np.ndarray:
        """Where the rows take the arm's kinematics (`ControllerConfig.kinematics_at`):
        at the command (default; the measured state is bounded against it by
        `_check_following`) or at the measured state (the loop closed on the arm as it
        is). The command integrates from the command either way: a smooth set-point
        for the joints' servos."""
        if self._config.kinematics_at == "measured":
            return self._measured_q(context)
        return memory.q

    def _check_following(self, context: Context, memory: ControllerMemory) -> None:
        """Stops the arm when a joint is farther from its command than
        `max_joint_deviation_deg`: something the cloud does not show holds it."""
        if memory.phase in ("idle", "stopped"):
            return
        deviation = np.abs(memory.q - self._measured_q(context))
        joint = int(np.argmax(deviation))
        if deviation[joint] > math.radians(self._config.max_joint_deviation_deg):
            raise ControllerFault(f"the arm does not follow its command: joint {joint + 1} is "
                         f"{math.degrees(deviation[joint]):.1f} deg from it (blocked?)",
                         code="blocked")

    def _step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        command = self.task_command_input.Eval(context)
        if command not in COMMANDS:
            raise ControllerFault(f"unknown task command '{command}'; expected one of {COMMANDS}")
        if command != memory.command:  # a new command starts its motion
            if command == "approach" and self.target_type_input.Eval(context) == "":
                return holding(memory, "waiting", "waiting for a target")
            if command == "approach" and not self._field_ready(context):
                return holding(memory, "waiting", "waiting for the target's distance field")
            memory = replaced(memory, command=command)
            if command == "hold":
                return holding(memory, "hold", "holding")
            if command == "home":
                return holding(replaced(memory, warm_start=None, tick=0, events={}),
                                "homing", "")
            if command == "depart" and self._config.retreat_before_depart:
                return self._start_retreat(context, memory)
            memory = self._start(context, memory, command)
        if memory.phase == "retreat":
            return self._retreat_step(context, memory)
        if memory.phase == "homing":
            return self._home_step(context, memory)
        if memory.phase in ("stopped", "hold", "idle", "waiting", "at_grasp", "departed",
                            "home"):
            return holding(memory, memory.phase, memory.status.message)
        if memory.phase == "contact":
            return self._contact_step(context, memory)
        return self._motion_step(context, memory)

    def _held_item(self, context: Context, X_WT: RigidTransform
                   ) -> typing.Tuple[str, RigidTransform]:
        """The type of the item on the cup ("" for none) and its pose on the cup."""
        held_type = self.target_type_input.Eval(context)
        if not held_type:
            return "", RigidTransform()
        _, X_WO = self._target(context)
        return held_type, X_WT.inverse() @ X_WO

    def _start_retreat(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """The depart's first motion: straight back out along the cup's axis by the
        approach margin, to where the approach ended (the augmented surface, whose tool
        pose `grasp_choice` found clear of the clutter), orientation held; the learned
        depart starts from there."""
        self._kin.set_positions(self._kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        held_type, X_TO = self._held_item(context, X_WT)
        return replaced(memory, phase="retreat", s=0.0, tick=0, events={},
                         R_start=X_WT.rotation().matrix(), p_pick=X_WT.translation().copy(),
                         held_type=held_type, X_TO=X_TO, surface=None,
                         status=ControllerStatus(phase="retreat"))

    def _retreat_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """One tick of the retreat, by resolved rates like the contact motion (along
        the line through the pick-up point, out of the cup), then the depart."""
        c = self._config
        self._kin.set_positions(self._kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        out = -memory.R_start[:, 2]  # the cup's axis points into the item
        offset = X_WT.translation() - memory.p_pick
        travelled = float(out @ offset)
        if travelled >= c.approach_margin:
            return self._start(context, replaced(memory, qdot=np.zeros(self._nq)), "depart",
                               held=(memory.held_type, memory.X_TO))
        lateral = offset - travelled * out
        v_des = -c.tracking_gain * lateral + c.contact_speed * out
        w_des = -c.tracking_gain * log_rotation(X_WT.rotation().matrix() @ memory.R_start.T)
        qdot = np.linalg.lstsq(self._kin.tool_jacobian(), np.concatenate([w_des, v_des]),
                               rcond=1e-6)[0]
        qdot = np.clip(qdot, -self._kin.v_upper, self._kin.v_upper)
        return replaced(memory, q=memory.q + c.period * qdot, qdot=qdot,
                         tick=memory.tick + 1,
                         status=replaced(memory.status, phase="retreat",
                                          endpoint_distance=c.approach_margin - travelled))

    def _start(self, context: Context, memory: ControllerMemory, command: str,
               held: typing.Optional[typing.Tuple[str, RigidTransform]] = None) -> ControllerMemory:
        """Initial chi (and grasp point) of a new motion from the current tool pose; a
        depart after a retreat is given the held item as it was taken (`held`)."""
        self._kin.set_positions(self._kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        model = self._model(context, command)
        if command == "depart":
            p = X_WT.translation()
            held_type, X_TO = held if held is not None else self._held_item(context, X_WT)
            p_drop = np.full(3, np.nan)
            chi = model.condition_on_endpoint(p, s=0.0)
            if self.drop_input.HasValue(context):
                p_drop = np.array(self.drop_input.Eval(context), dtype=float)
                if not np.all(np.isfinite(p_drop)):
                    raise ControllerFault(f"the drop point {p_drop} is not finite")
                chi = model.condition_on_points(np.array([0.0, 1.0]), np.vstack([p, p_drop]))
            return replaced(memory, phase="depart", s=0.0, tick=0, events={}, warm_start=None,
                             R_start=X_WT.rotation().matrix(), chi=chi, p_pick=p.copy(),
                             alpha=self._depart_spin.spin(memory.q[-1]),
                             p_drop=p_drop, surface=None, held_type=held_type, X_TO=X_TO,
                             status=ControllerStatus(phase="depart"))
        object_type, X_WO = self._target(context)
        c = self._config
        # The learned approaches enter the bin vertically: the grasp starts on a
        # surface facing up, at its top (a ball's cone of grasp directions points up),
        # where the tool is clear of the bin and the clutter (`grasp_choice`).
        up_O = X_WO.rotation().inverse().multiply(np.array([0.0, 0.0, 1.0]))
        surfaces = grasp_surfaces(object_type.shape, self._kin.tool.cup_diameter,
                                  sphere_direction_O=up_O)
        memory = replaced(memory, field=self._field(context, False))
        choice = choose_clear_grasp(
            surfaces, X_WO, X_WO.translation() + np.array([0.0, 0.0, 1.0]), memory.field,
            self._tool_centers_T, self._tool_radii, margin=c.approach_margin,
            pre_grasp_clearance=c.tool_clearance, grasp_clearance=c.grasp_clearance,
            R_start=X_WT.rotation().matrix(), max_distance=c.damper_influence_distance,
            reachable=lambda p_pre, p_grasp, axis: self._reach.reachable(
                [(p_pre, axis), (p_grasp, axis)], memory.q))
        if choice.clearance < c.min_grasp_clearance:
            raise ControllerFault(f"no clear grasp: the tool would come within "
                         f"{1000 * max(choice.clearance, -1.0):.0f} mm of the bin or the "
                         f"clutter at every allowable grasp point tried (best: "
                         f"{choice.surface.name})", code="no_clear_grasp")
        # Where inverse kinematics reaches none of the candidates asked, the approach
        # still aims at the first: its grasp point slides as it goes, and may end
        # where the arm reaches (a lying can's side, 26 degrees round); where it does
        # not, a joint stops at its limit and `_check_limit_stall` says so.
        surface, features = choice.surface, choice.features
        p_end = X_WO.multiply(augmented_point(surface, features, c.approach_margin))
        if np.linalg.norm(p_end - self._kin.shoulder) > self._kin.reach:
            raise ControllerFault(f"target out of reach: its grasp point is "
                         f"{np.linalg.norm(p_end - self._kin.shoulder):.2f} m from the "
                         f"shoulder, the arm reaches {self._kin.reach:.2f} m",
                         code="out_of_reach")
        return replaced(memory, phase="approach", s=0.0, tick=0, events={}, warm_start=None,
                         at_limit_since=math.nan,
                         R_start=X_WT.rotation().matrix(), held_type="", X_WO_followed=X_WO,
                         chi=model.condition_on_endpoint(p_end, s=1.0),
                         features=np.array(features, dtype=float), alpha=0.0,
                         preferred=np.array(features, dtype=float),
                         surface=surface, status=ControllerStatus(phase="approach"))

    # ------------------------------------------------------------------ inputs

    def _model(self, context: Context, motion: str) -> MotionModel:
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

    def _target(self, context: Context) -> typing.Tuple[ObjectType, RigidTransform]:
        type_name = self.target_type_input.Eval(context)
        X_WO = self.X_WO_input.Eval(context)
        return self._check_target(type_name, X_WO), X_WO

    def _followed(self, memory: ControllerMemory, X_WO: RigidTransform) -> RigidTransform:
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

    def _check_target(self, type_name: str, X_WO: RigidTransform) -> ObjectType:
        if type_name not in self._catalog.types:
            raise ControllerFault(f"unknown object type '{type_name}'; expected one of "
                         f"{sorted(self._catalog.types)}")
        if not np.all(np.isfinite(X_WO.GetAsMatrix34())):
            raise ControllerFault("target pose X_WO is not finite")
        return self._catalog.types[type_name]

    def _margin(self, departing: bool) -> float:
        """How far about the target its points are cut from the field: departing, what
        touches the held item (what it lay on, what lies on it) goes with it."""
        return self._config.held_item_margin if departing else self._config.target_margin

    def _field_ready(self, context: Context) -> bool:
        """Whether the obstacle field is the one a new approach to the current target
        needs (its type, near its pose), or one that says why there is none."""
        field: ObstacleField = self.obstacle_field_input.Eval(context)
        if field.builds == 0:
            return False
        return field.problem != "" or (
            field.serves(self.target_type_input.Eval(context), self._margin(False), False)
            and field.near(self.X_WO_input.Eval(context).GetAsMatrix4(), START_TOLERANCE))

    def _field(self, context: Context, departing: bool) -> typing.Optional[CloudDistance]:
        """The distance field for this tick's rows; None while the builder has not yet
        cut out what this motion needs (a new target's or the held item's field comes a
        tick after the command). A cloud that cannot be used stops the arm."""
        field: ObstacleField = self.obstacle_field_input.Eval(context)
        if field.builds == 0:
            return None
        if field.problem:
            raise ControllerFault(field.problem)
        if not field.serves(self.target_type_input.Eval(context), self._margin(departing),
                            departing):
            return None
        return field.distance

    # ------------------------------------------------------------------ geometry

    def _end_orientation(self, memory: ControllerMemory, X_WO: typing.Optional[RigidTransform]):
        """R_end (3, 3) at s = 1, the turn a = log(R_end R_start^T) that R(s) follows,
        R_end's z axis and dz/dfeatures (3, 2); X_WO is the target's pose (unused when
        departing)."""
        if memory.phase == "depart":
            # R_end with the spin; a, the turn to cup-down alone (the spin follows the
            # swing, `_path_rotations`).
            return (depart_end_turn(memory.R_start, memory.alpha)[0],
                    depart_end_turn(memory.R_start)[1], DEPART_END_AXIS, np.zeros((3, 2)))
        surface = memory.surface
        R_WO = X_WO.rotation().matrix()
        z = -R_WO @ surface.normal(memory.features)
        dz_df = -R_WO @ surface.normal_jacobian(memory.features)
        return (*tool_turn(z, memory.alpha, memory.R_start), z, dz_df)

    def _path_rotations(self, memory: ControllerMemory, a: np.ndarray, s_values: np.ndarray):
        """R(s) at each of `s_values`: (n, 3, 3). Approaching, exp(s a) R_start;
        departing, the same turn to cup-down, spun about the vertical by the share
        sigma(s) of the depart's spin (`SwingProgress`)."""
        R = rotations_along(a, s_values, memory.R_start)
        if memory.phase != "depart" or memory.alpha == 0.0:
            return R
        return spun_down(self._swing(s_values)[0] * memory.alpha) @ R

    def _lookahead_s(self, s: float) -> np.ndarray:
        """The values of s at which the virtual tools are, ahead of s."""
        return np.minimum(1.0, s + self._lookahead)

    def _virtual_tools(self, memory: ControllerMemory, model: MotionModel, a: np.ndarray):
        """Look-ahead values s_i and the virtual tool poses X_WT(s_i)."""
        s_ahead = self._lookahead_s(memory.s)
        f_ahead = model.evaluate(s_ahead, memory.chi)
        R_ahead = self._path_rotations(memory, a, s_ahead)
        poses = [RigidTransform(RotationMatrix(R), f) for R, f in zip(R_ahead, f_ahead)]
        return s_ahead, poses

    # ------------------------------------------------------------------ per tick

    def _motion_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """One tick of an approach or a depart: this tick's numbers into the rows of
        the motion's program (written in place, `CompiledTask.row`), one solve, the
        velocities integrated over the period."""
        c = self._config
        approach = memory.phase == "approach"
        model = self._model(context, memory.phase)
        task = self._tasks[memory.phase]
        sl = self._slices[memory.phase]
        rows = self._rows[memory.phase]
        type_name = self.target_type_input.Eval(context)
        X_WO = self.X_WO_input.Eval(context)
        field = self._field(context, not approach)
        if field is None:  # its field comes next tick; the arm waits at rest
            return replaced(memory, qdot=np.zeros(self._nq), status=replaced(
                memory.status, message="waiting for the distance field"))
        memory = replaced(memory, field=field)
        if approach:
            self._check_target(type_name, X_WO)
            X_WO = self._followed(memory, X_WO)

        self._kin.set_positions(self._kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        p_WT, R_WT = X_WT.translation(), X_WT.rotation().matrix()
        J_WT = self._kin.tool_jacobian()
        s = memory.s
        # One pass of the motion model: at s, at the end that row 2 holds (s = 1 when
        # approaching, 0 when departing), at the virtual tools' look-ahead values and
        # at s = 1 (a depart's drop point).
        s_ahead = self._lookahead_s(s)
        f, df, W = model.evaluate_all(
            np.concatenate([[s, 1.0 if approach else 0.0], s_ahead, [1.0]]), memory.chi)
        f_s = f[0]
        tracking_error = p_WT - f_s
        if math.sqrt(tracking_error @ tracking_error) > c.max_tracking_error:
            raise ControllerFault(f"the arm cannot follow the trajectory (tool "
                         f"{np.linalg.norm(tracking_error):.3f} m from f(s, chi))")

        # 1. Position tracking, e = p_WT - f(s, chi).
        J, e = rows["position"]
        J[:, sl["qdot"]] = J_WT[3:]
        J[:, sl["sdot"]] = -df[0][:, None]
        J[:, sl["chidot"]] = -W[0]
        e[:] = tracking_error

        # 1b. Orientation tracking of R(s) (`_path_rotations`); R_end turns with the
        # surface normal (features) and with alpha about the cup axis. R(s) at the
        # look-ahead values orients the virtual tools.
        R_end, a, z_end, dz_df = self._end_orientation(memory, X_WO)
        R_path = self._path_rotations(memory, a, np.concatenate([[s], s_ahead]))
        J, e = rows["orientation"]
        J[:, sl["qdot"]] = J_WT[:3]
        if approach or memory.alpha == 0.0:
            J[:, sl["sdot"]] = -a[:, None]
        else:  # dR/ds: the spin's rate about the vertical, then the turn, spun
            sigma, dsigma = self._swing(s)
            J[:, sl["sdot"]] = -(dsigma * memory.alpha * DEPART_END_AXIS
                                 + spun_down(sigma * memory.alpha) @ a)[:, None]
        J[:, sl["fdot"]] = -s * (skew(z_end) @ dz_df)  # z_end x dz/df
        J[:, sl["alphadot"]] = -s * z_end[:, None]
        e[:] = log_rotation(R_WT @ R_path[0].T)

        # 2. The end on the augmented surface (approach), or the start pinned (depart).
        J, e_end = rows["endpoint"]
        J[:, sl["chidot"]] = W[1]
        if approach:
            # The grasp point P(f) in W and dP/df; its point on the augmented surface
            # P + m n = P - m z_end.
            surface = memory.surface
            p_grasp = X_WO.multiply(surface.point(memory.features))
            dp_df = X_WO.rotation().matrix() @ surface.point_jacobian(memory.features)
            m = c.approach_margin
            J[:, sl["fdot"]] = m * dz_df - dp_df
            e_end[:] = f[1] - p_grasp + m * z_end
        else:
            e_end[:] = f[1] - memory.p_pick
            # The end at this pick's drop point, when one is given.
            J, e = rows["drop"]
            if np.all(np.isfinite(memory.p_drop)):
                J[:, sl["chidot"]] = W[-1]
                e[:] = f[-1] - memory.p_drop
            else:
                J[:] = 0.0
                e[:] = 0.0

        # 3. Grasp limits and the preferred point (approach only; features fixed else).
        dampers = self._dampers[memory.phase]
        if approach:
            J, e = rows["preferred"]
            weight = surface.preferred_weight
            J[:, sl["fdot"]] = weight * _EYE2
            e[:] = weight * (memory.features - memory.preferred)
            lower, upper = dampers["feature_limits"]
            np.subtract(memory.features, surface.lower, out=lower)  # inf: no limit
            np.subtract(surface.upper, memory.features, out=upper)

        # 4. Latent prior.
        rows["prior"][1][:] = memory.chi
        lower, upper = dampers["chi_limits"]
        np.add(c.chi_limit, memory.chi, out=lower)
        np.subtract(c.chi_limit, memory.chi, out=upper)

        # 5. Clearance of the virtual tools ahead, of the arm, and of the tool at the
        # grasp pose (its crowding only where a point is near).
        grasp_centers = self._no_centers
        if approach:
            grasp_centers = p_grasp + self._tool_centers_T @ R_end.T
        min_clearance, d_grasp = self._clearance_rows(
            memory, rows, sl, (f[2:-1], df[2:-1], W[2:-1], R_path[1:]),
            min(len(s_ahead), int(np.count_nonzero(s_ahead < 1.0)) + 1), grasp_centers)
        if approach:
            J, e = rows["grasp_clearance"]
            if d_grasp.min() < c.grasp_clearance:
                crowd, grad = crowding(memory.field, grasp_centers,
                                       self._tool_radii + c.grasp_clearance)
                J[:, sl["fdot"]] = (grad @ dp_df) / CROWDING_SCALE
                e[:] = crowd / CROWDING_SCALE
            else:
                J[:] = 0.0
                e[:] = 0.0

        # 6. Joint limits, path speed. While the features initialise, the arm is frozen:
        # its limit dampers' e = 0 hold qdot at 0, and s is not pulled along.
        moving = 0.0 if memory.tick < c.init_ticks else 1.0
        lower, upper = dampers["joint_limits"]
        np.multiply(moving, memory.q - self._q_lower, out=lower)
        np.multiply(moving, self._q_upper - memory.q, out=upper)
        rows["speed"][1][0] = -c.nominal_sdot * moving
        dampers["path_end"][1][0] = 1.0 - s

        solution = task.solve(memory.warm_start or task.cold_start)
        if not solution.success:
            return stopped(memory, f"QP failed: {solution.status}", solver_ok=False)
        v, dt = solution.v, c.period
        at_limit_since = self._check_limit_stall(
            memory, approach and moving > 0.0, float(v[sl["sdot"]][0]), context.get_time())
        new_s = path_variable(s + dt * float(v[sl["sdot"]][0]))
        features = memory.features + dt * v[sl["fdot"]]
        # Monitor "end_reached": at the end of the path with the tool on it (and, for an
        # approach, aligned with the surface normal). Its events live in the memory.
        phase = memory.phase
        task.reset_monitors(memory.events)
        end_error = np.inf
        if s >= 1.0 - END_OF_PATH:
            angle = np.degrees(np.linalg.norm(log_rotation(R_WT @ R_end.T)))
            end_error = max(np.linalg.norm(tracking_error) / c.converged_distance,
                            angle / c.converged_angle_deg if approach else 0.0)
        if task.update_monitor("end_reached", end_error, context.get_time()):
            phase = "contact" if approach else "departed"
        events = task.monitors()
        status = ControllerStatus(
            phase=phase, s=new_s, endpoint_distance=math.sqrt(e_end @ e_end),
            min_clearance=min_clearance, grasp_surface=surface.name if approach else "",
            target_type=type_name if approach else "",
            grasp_features=tuple(features.tolist()) if approach else (),
            solve_time_s=solution.solve_time_s, events=tuple(sorted(events.items())),
            qp_iterations=solution.iterations, binding_rows=solution.binding)
        qdot = v[sl["qdot"]]
        return replaced(
            memory, phase=phase, q=memory.q + dt * qdot, qdot=qdot, s=new_s,
            chi=memory.chi + dt * v[sl["chidot"]], features=features,
            X_WO_followed=X_WO if approach else memory.X_WO_followed,
            alpha=memory.alpha + dt * float(v[sl["alphadot"]][0]), tick=memory.tick + 1,
            events=events, status=status, warm_start=solution.warm_start,
            at_limit_since=at_limit_since)

    def _check_limit_stall(self, memory: ControllerMemory, watched: bool, sdot: float,
                           t: float) -> float:
        """Since when the motion has stood at a joint limit (NaN: not now), or the
        out-of-reach fault once it has for `LIMIT_STALL_TIME`."""
        c = self._config
        q = memory.q
        near = np.minimum(q - self._q_lower, self._q_upper - q) < LIMIT_STALL_MARGIN
        # The speed s would have: the nominal, or less near the end (the path-end damper).
        expected = min(c.nominal_sdot, c.limit_gain * (1.0 - memory.s))
        if not (watched and near.any() and sdot < LIMIT_STALL_SDOT * expected
                and memory.s < 1.0 - END_OF_PATH):
            return math.nan
        since = t if math.isnan(memory.at_limit_since) else memory.at_limit_since
        if t - since >= LIMIT_STALL_TIME:
            joint = int(np.argmax(near))
            raise ControllerFault(f"target out of reach: joint {joint + 1} stands at its limit at s = "
                         f"{memory.s:.2f} (the grasp needs the arm beyond it)",
                         code="out_of_reach")
        return since

    def _clearance_rows(self, memory: ControllerMemory, rows, sl, ahead, distinct: int,
                        grasp_centers: np.ndarray) -> typing.Tuple[float, np.ndarray]:
        """Dampers d_i - d_safe >= 0 for the virtual tools and the arm's spheres.

        `ahead` holds f, df/ds, W = df/dchi and R at the look-ahead values of s, of
        which the first `distinct` differ: the look-ahead values clamped at s = 1
        repeat the last virtual tool, which is queried once and its clearances copied
        (the same program, fewer queries near the end of a motion). Returns the
        smallest of the clearances, and the clearances of the tool's spheres at
        `grasp_centers` (one k-d tree query answers all)."""
        c = self._config
        field = memory.field
        f_ahead, df_ahead, W_ahead, R_ahead = ahead
        tool = self._distinct_tool[distinct]
        # (distinct tools, spheres, 3): f(s_i) + R(s_i) offset.
        centers = (f_ahead[:distinct, None, :]
                   + (R_ahead[:distinct] @ self._tool_centers_T.T).transpose(0, 2, 1))
        centers_arm, _, J_arm = self._kin.sphere_kinematics()
        n_tools = centers.shape[0] * centers.shape[1]
        n_robot = n_tools + len(centers_arm)
        d_all, grad_all, _ = field.query(
            np.concatenate([centers.reshape(-1, 3), centers_arm, grasp_centers]),
            self._query_radii[distinct, len(grasp_centers) > 0],
            max_distance=c.damper_influence_distance)
        J, e = rows["tool_clearance"]
        tool_damper_rows(grad_all, d_all, tool, len(self._tool_spheres), df_ahead, W_ahead,
                          c.tool_clearance, J[:, sl["sdot"].start], J[:, sl["chidot"]], e)
        if memory.phase == "depart":  # the held item at each virtual tool's pose
            J, e = rows["held_clearance"]
            if memory.held_type:
                R_X, p_X = memory.X_TO.rotation().matrix(), memory.X_TO.translation()
                d_held, grad_held = shape_clearance(
                    field, R_ahead[:distinct] @ R_X, f_ahead[:distinct] + R_ahead[:distinct] @ p_X,
                    self._catalog.types[memory.held_type].shape,
                    self._held_seeds[memory.held_type], max_distance=c.damper_influence_distance)
                tool_damper_rows(grad_held, d_held, tool, 1, df_ahead, W_ahead,
                                  c.tool_clearance, J[:, sl["sdot"].start], J[:, sl["chidot"]], e)
            else:  # nothing on the cup: the rows stay inactive
                J[:] = 0.0
                e[:] = np.inf
        J, e = rows["robot_clearance"]
        arm_damper_rows(grad_all[n_tools:n_robot], d_all[n_tools:n_robot], J_arm,
                         c.robot_clearance, J[:, sl["qdot"]], e)
        return float(d_all[:n_robot].min(initial=np.inf)), d_all[n_robot:]

    def _contact_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """The last motion: straight along -n onto the grasp point, orientation held,
        by resolved rates (a few centimetres in a straight line need none of the
        approach's rows), until the cup's rim touches the item."""
        c = self._config
        object_type, X_WO = self._target(context)
        X_WO = self._followed(memory, X_WO)
        surface = memory.surface
        self._kin.set_positions(self._kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        p_grasp = X_WO.multiply(surface.point(memory.features))
        n_W = X_WO.rotation().matrix() @ surface.normal(memory.features)
        R_end = tool_rotation(-n_W, memory.alpha, memory.R_start)
        # How far the rim is from the item: on a curved surface it touches before the
        # cup's centre does.
        rim_W = X_WT.multiply(self._rim_T)
        gap = float(signed_distance_to_shape(X_WO.inverse().multiply(rim_W).T,
                                             object_type.shape).min())
        offset = X_WT.translation() - p_grasp
        lateral = offset - float(n_W @ offset) * n_W
        # Slow down over the last centimetre, so the cup does not shove the item.
        along = min(c.contact_speed, max(gap, 0.0) / 0.2)
        v_des = -c.tracking_gain * lateral - along * n_W
        w_des = -c.tracking_gain * log_rotation(X_WT.rotation().matrix() @ R_end.T)
        qdot = np.linalg.lstsq(self._kin.tool_jacobian(), np.concatenate([w_des, v_des]),
                               rcond=1e-6)[0]
        qdot = np.clip(qdot, -self._kin.v_upper, self._kin.v_upper)
        done = gap <= c.contact_tolerance
        phase = "at_grasp" if done else "contact"
        events = {**memory.events, "contact": context.get_time()} if done else memory.events
        status = replaced(memory.status, phase=phase, endpoint_distance=gap,
                           message="cup rim on the item" if done else "",
                           events=tuple(sorted(events.items())))
        return replaced(memory, phase=phase, q=memory.q + c.period * qdot,
                         qdot=np.zeros(self._nq) if done else qdot, tick=memory.tick + 1,
                         events=events, status=status, X_WO_followed=X_WO)

    def _home_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """Back to the home configuration (where the approaches start) from above the
        box or the bin: in joint space at half the joint speed limits where nothing is
        near, the arm's spheres kept clear of the cloud by the same hard dampers as in
        an approach. Stops the arm when the dampers have held it for
        `HOMING_STALL_TIME` (something in the cloud is in the way home)."""
        c = self._config
        error = self._kin.home_q - memory.q
        remaining = float(np.max(np.abs(error)))
        if remaining <= np.radians(0.1):
            return holding(replaced(memory, q=self._kin.home_q.copy()), "home", "at home")
        field = self._field(context, False)
        if field is None:  # the field for the current target comes next tick
            return replaced(memory, qdot=np.zeros(self._nq))
        t = context.get_time()
        # The best progress so far and when it was made (in `events`, in the Context).
        best, since = memory.events.get("best", np.inf), memory.events.get("progress", t)
        if remaining < best - np.radians(0.5):
            best, since = remaining, t
        if t - since > HOMING_STALL_TIME:
            raise ControllerFault(f"the arm cannot get home clear of the point cloud: held "
                         f"{math.degrees(remaining):.0f} deg from it for "
                         f"{HOMING_STALL_TIME:.0f} s", code="blocked")
        step = 0.5 * self._kin.v_upper * c.period
        task = self._home_task
        self._home_rows["homing"][1][:] = -np.clip(error, -step, step) / c.period
        self._kin.set_positions(self._kinematics_q(context, memory))
        centers, _, J_arm = self._kin.sphere_kinematics()
        d, grad, _ = field.query(centers, self._kin.sphere_radii,
                                 max_distance=c.damper_influence_distance)
        J, e = self._home_rows["robot_clearance"]
        arm_damper_rows(grad, d, J_arm, c.robot_clearance, J, e)
        J, e = self._home_rows["lift"]
        if d.min(initial=np.inf) < c.robot_clearance + HOMING_LIFT_NEAR:
            J[0] = self._kin.tool_jacobian()[5]
            e[0] = -HOMING_LIFT_SPEED
        else:
            J[:] = 0.0
            e[:] = 0.0
        lower, upper = task.limit_damper("joint_limits")
        np.subtract(memory.q, self._q_lower, out=lower)
        np.subtract(self._q_upper, memory.q, out=upper)
        solution = task.solve(memory.warm_start or task.cold_start)
        if not solution.success:
            return stopped(memory, f"QP failed: {solution.status}", solver_ok=False)
        qdot = solution.v
        return replaced(memory, phase="homing", q=memory.q + c.period * qdot, qdot=qdot,
                         tick=memory.tick + 1, warm_start=solution.warm_start,
                         events={"best": best, "progress": since},
                         status=replaced(memory.status, phase="homing", message="",
                                          min_clearance=float(d.min(initial=np.inf)),
                                          solve_time_s=solution.solve_time_s,
                                          qp_iterations=solution.iterations,
                                          binding_rows=solution.binding))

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
                _, X_WO = self._target(context)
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
        _, a, _, _ = self._end_orientation(memory, self.X_WO_input.Eval(context))
        _, poses = self._virtual_tools(memory, self.motion_model_input.Eval(context), a)
        value.set_value([(X, self._tool_spheres) for X in poses])
