"""The learned motions, approach and depart (`LearnedMotions`): the motion model's
trajectory f(s, chi) adapted on-line by one QP per tick, eTaSL style (the rows are
listed in `ramo_drake.control.controller`'s docstring). The program is declared by
`learned_program`, a tick's numbers written into it by `learned_rows`, and a motion
starts as `learned_start` says."""

import math
import typing

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Context

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.catalog import ObjectCatalog
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.depart_plan import (DEPART_END_AXIS, DepartSpin, SwingProgress,
                                            depart_end_turn, spun_down)
from ramo_drake.control.learned_program import learned_program
from ramo_drake.control.learned_rows import LearnedRows
from ramo_drake.control.learned_start import LearnedStart
from ramo_drake.control.limit_stall import limit_stall_since
from ramo_drake.control.memory import (END_OF_PATH, ControllerFault, ControllerMemory,
                                       ControllerStatus, path_variable, replaced, stopped)
from ramo_drake.control.task import CompiledTask
from ramo_drake.geometry.distance import Sphere
from ramo_drake.geometry.rotations import log_rotation, rotations_along, tool_turn
from ramo_drake.learning.motion_model import MotionModel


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
        self._nq = kin.plant.num_positions()
        self._tool_spheres = list(tool_spheres)
        self._tasks = {name: learned_program(name, model.n_components, config, kin,
                                             len(self._tool_spheres))
                       for name, model in models.items()}
        self._lookahead = np.asarray(config.lookahead, dtype=float)
        self._no_centers = np.zeros((0, 3))
        self._depart_spin = DepartSpin.of(kin, models["depart"])
        self._swing = SwingProgress.of(kin, models["depart"])
        self._rows = LearnedRows(kin, config, catalog, self._tool_spheres, self._tasks,
                                 self._swing)
        # The memory a new motion starts from.
        self.start = LearnedStart(kin, inputs, config, self._depart_spin)

    @property
    def depart_spin(self) -> DepartSpin:
        return self._depart_spin

    def task(self, motion: str) -> CompiledTask:
        return self._tasks[motion]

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
        sl = self._rows.slices[memory.phase]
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
        s = memory.s
        # One pass of the motion model: at s, at the end that row 2 holds (s = 1 when
        # approaching, 0 when departing), at the virtual tools' look-ahead values and
        # at s = 1 (a depart's drop point).
        s_ahead = self._lookahead_s(s)
        f, df, W = model.evaluate_all(
            np.concatenate([[s, 1.0 if approach else 0.0], s_ahead, [1.0]]), memory.chi)
        tracking_error = X_WT.translation() - f[0]
        if math.sqrt(tracking_error @ tracking_error) > c.max_tracking_error:
            raise ControllerFault(f"the arm cannot follow the trajectory (tool "
                                  f"{np.linalg.norm(tracking_error):.3f} m from f(s, chi))",
                                  code="lost_track")
        R_end, a, z_end, dz_df = self.end_orientation(memory, X_WO)
        R_path = self._path_rotations(memory, a, np.concatenate([[s], s_ahead]))
        rows = self._rows
        rows.tracking(memory, X_WT, tracking_error, df, W, (a, z_end, dz_df, R_path))
        e_end, grasp = rows.end(memory, f, W, X_WO, z_end, dz_df)
        moving = rows.limits(memory)
        # Clearance of the virtual tools ahead, of the arm, and of the tool at the
        # grasp pose.
        grasp_centers = self._no_centers
        if approach:
            grasp_centers = rows.grasp_tool_centers(grasp[0], R_end)
        min_clearance, d_grasp = rows.clearance(
            memory, (f[2:-1], df[2:-1], W[2:-1], R_path[1:]),
            min(len(s_ahead), int(np.count_nonzero(s_ahead < 1.0)) + 1), grasp_centers)
        if approach:
            rows.grasp_clearance(memory, d_grasp, grasp_centers, grasp[1])

        solution = task.solve(memory.warm_start or task.cold_start)
        if not solution.success:
            return stopped(memory, f"QP failed: {solution.status}", solver_ok=False)
        v, dt = solution.v, c.period
        at_limit_since = limit_stall_since(
            memory, c, moving > 0.0, float(v[sl["sdot"]][0]), context.get_time(),
            self._rows.q_lower, self._rows.q_upper)
        new_s = path_variable(s + dt * float(v[sl["sdot"]][0]))
        features = memory.features + dt * v[sl["fdot"]]
        # Monitor "end_reached": at the end of the path with the tool on it (and, for an
        # approach, aligned with the surface normal). Its events live in the memory.
        phase = memory.phase
        task.reset_monitors(memory.events)
        end_error = np.inf
        if s >= 1.0 - END_OF_PATH:
            angle = np.degrees(np.linalg.norm(log_rotation(X_WT.rotation().matrix() @ R_end.T)))
            end_error = max(np.linalg.norm(tracking_error) / c.converged_distance,
                            angle / c.converged_angle_deg if approach else 0.0)
        if task.update_monitor("end_reached", end_error, context.get_time()):
            phase = "contact" if approach else "departed"
        events = task.monitors()
        status = ControllerStatus(
            phase=phase, s=new_s, endpoint_distance=math.sqrt(e_end @ e_end),
            min_clearance=min_clearance,
            grasp_surface=memory.surface.name if approach else "",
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

