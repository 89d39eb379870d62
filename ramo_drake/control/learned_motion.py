"""The learned motions, approach and depart (`LearnedMotions`): the motion model's
trajectory f(s, chi) adapted on-line by one QP per tick, eTaSL style (the rows are
listed in `ramo_drake.control.controller`'s docstring)."""

import math
import typing

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Context

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.catalog import ObjectCatalog
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.damper_rows import arm_damper_rows, tool_damper_rows
from ramo_drake.control.depart_plan import (DEPART_END_AXIS, DepartSpin, SwingProgress,
                                            depart_end_turn, spun_down)
from ramo_drake.control.grasp_choice import choose_clear_grasp
from ramo_drake.control.memory import (END_OF_PATH, ControllerFault, ControllerMemory,
                                       ControllerStatus, path_variable, replaced, stopped)
from ramo_drake.control.reach import ReachCheck
from ramo_drake.control.task import CompiledTask
from ramo_drake.control.task_spec import TaskSpec
from ramo_drake.geometry.distance import Sphere, crowding
from ramo_drake.geometry.grasp_surface import augmented_point
from ramo_drake.geometry.primitives import grasp_surfaces
from ramo_drake.geometry.rotations import log_rotation, rotations_along, skew, tool_turn
from ramo_drake.geometry.signed_distance import shape_clearance, shape_seeds
from ramo_drake.learning.motion_model import MotionModel

# Crowding (m^2, see `distance.crowding`) of a few points a centimetre deep: the unit
# of the grasp-clearance rows.
CROWDING_SCALE = 0.03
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

class LearnedMotions:
    """The approach and the depart: the learned motion adapted on-line, one QP per
    tick over v = [qdot, sdot, chidot, fdot, alphadot] (the module docstring of
    `ramo_drake.control.controller` lists the rows). One compiled program per motion,
    built here once; per tick only its numbers change."""

    def __init__(self, kin: RobotKinematics, inputs, config: ControllerConfig,
                 catalog: ObjectCatalog, models: typing.Mapping[str, MotionModel],
                 tool_spheres: typing.Sequence[Sphere]):
        self._kin = kin
        self._inputs = inputs
        self._config = config
        self._catalog = catalog
        self._nq = kin.plant.num_positions()
        self._reach = ReachCheck(kin, config.joint_limit_margin_deg)
        self._tool_spheres = list(tool_spheres)
        self._tool_centers_T = np.array([sphere.center for sphere in self._tool_spheres])
        self._tool_radii = np.array([sphere.radius for sphere in self._tool_spheres])
        # Where to look for the cloud points nearest to a held item, per catalog type.
        self._held_seeds = {name: shape_seeds(object_type.shape)
                            for name, object_type in catalog.types.items()}
        self._tasks = {name: self._compile(model, name) for name, model in models.items()}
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
            (n, grasp): np.concatenate([np.tile(self._tool_radii, n), kin.sphere_radii]
                                       + ([self._tool_radii] if grasp else []))
            for n in range(1, tools + 1) for grasp in (False, True)}
        self._distinct_tool = {n: np.minimum(np.arange(tools), n - 1)
                               for n in range(1, tools + 1)}
        self._no_centers = np.zeros((0, 3))
        margin = np.radians(config.joint_limit_margin_deg)
        self._q_lower, self._q_upper = kin.q_lower + margin, kin.q_upper - margin
        self._depart_spin = DepartSpin.of(kin, models["depart"])
        self._swing = SwingProgress.of(kin, models["depart"])

    @property
    def depart_spin(self) -> DepartSpin:
        return self._depart_spin

    def task(self, motion: str) -> CompiledTask:
        return self._tasks[motion]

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

    def start(self, context: Context, memory: ControllerMemory, command: str,
               held: typing.Optional[typing.Tuple[str, RigidTransform]] = None) -> ControllerMemory:
        """Initial chi (and grasp point) of a new motion from the current tool pose; a
        depart after a retreat is given the held item as it was taken (`held`)."""
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        model = self._inputs.model(context, command)
        if command == "depart":
            p = X_WT.translation()
            held_type, X_TO = held if held is not None else self._inputs.held_item(context, X_WT)
            p_drop = np.full(3, np.nan)
            chi = model.condition_on_endpoint(p, s=0.0)
            if self._inputs.drop_input.HasValue(context):
                p_drop = np.array(self._inputs.drop_input.Eval(context), dtype=float)
                if not np.all(np.isfinite(p_drop)):
                    raise ControllerFault(f"the drop point {p_drop} is not finite")
                chi = model.condition_on_points(np.array([0.0, 1.0]), np.vstack([p, p_drop]))
            return replaced(memory, phase="depart", s=0.0, tick=0, events={}, warm_start=None,
                             R_start=X_WT.rotation().matrix(), chi=chi, p_pick=p.copy(),
                             alpha=self._depart_spin.spin(memory.q[-1]),
                             p_drop=p_drop, surface=None, held_type=held_type, X_TO=X_TO,
                             status=ControllerStatus(phase="depart"))
        object_type, X_WO = self._inputs.target(context)
        c = self._config
        # The learned approaches enter the bin vertically: the grasp starts on a
        # surface facing up, at its top (a ball's cone of grasp directions points up),
        # where the tool is clear of the bin and the clutter (`grasp_choice`).
        up_O = X_WO.rotation().inverse().multiply(np.array([0.0, 0.0, 1.0]))
        surfaces = grasp_surfaces(object_type.shape, self._kin.tool.cup_diameter,
                                  sphere_direction_O=up_O)
        memory = replaced(memory, field=self._inputs.field(context, False))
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

    def end_orientation(self, memory: ControllerMemory, X_WO: typing.Optional[RigidTransform]):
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

    def virtual_tools(self, memory: ControllerMemory, model: MotionModel, a: np.ndarray):
        """Look-ahead values s_i and the virtual tool poses X_WT(s_i)."""
        s_ahead = self._lookahead_s(memory.s)
        f_ahead = model.evaluate(s_ahead, memory.chi)
        R_ahead = self._path_rotations(memory, a, s_ahead)
        poses = [RigidTransform(RotationMatrix(R), f) for R, f in zip(R_ahead, f_ahead)]
        return s_ahead, poses

    def step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """One tick of an approach or a depart: this tick's numbers into the rows of
        the motion's program (written in place, `CompiledTask.row`), one solve, the
        velocities integrated over the period."""
        c = self._config
        approach = memory.phase == "approach"
        model = self._inputs.model(context, memory.phase)
        task = self._tasks[memory.phase]
        sl = self._slices[memory.phase]
        rows = self._rows[memory.phase]
        type_name = self._inputs.target_type_input.Eval(context)
        X_WO = self._inputs.X_WO_input.Eval(context)
        field = self._inputs.field(context, not approach)
        if field is None:  # its field comes next tick; the arm waits at rest
            return replaced(memory, qdot=np.zeros(self._nq), status=replaced(
                memory.status, message="waiting for the distance field"))
        memory = replaced(memory, field=field)
        if approach:
            self._inputs.check_target(type_name, X_WO)
            X_WO = self._inputs.followed(memory, X_WO)

        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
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
                                  f"{np.linalg.norm(tracking_error):.3f} m from f(s, chi))",
                                  code="lost_track")

        # 1. Position tracking, e = p_WT - f(s, chi).
        J, e = rows["position"]
        J[:, sl["qdot"]] = J_WT[3:]
        J[:, sl["sdot"]] = -df[0][:, None]
        J[:, sl["chidot"]] = -W[0]
        e[:] = tracking_error

        # 1b. Orientation tracking of R(s) (`_path_rotations`); R_end turns with the
        # surface normal (features) and with alpha about the cup axis. R(s) at the
        # look-ahead values orients the virtual tools.
        R_end, a, z_end, dz_df = self.end_orientation(memory, X_WO)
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
