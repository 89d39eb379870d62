"""The move home between picks (`HomingMotion`): back to the home configuration, where
the approaches start, with the arm's spheres kept clear of the cloud by the same hard
dampers as in an approach, and lifted over what is in the way."""

import math

import numpy as np
from pydrake.systems.framework import Context

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.damper_rows import arm_damper_rows
from ramo_drake.control.memory import (ControllerFault, ControllerMemory, holding, replaced,
                                       stopped)
from ramo_drake.control.task import CompiledTask
from ramo_drake.control.task_spec import TaskSpec

# A move home held by the dampers this long without getting 0.5 deg closer stops (s).
HOMING_STALL_TIME = 2.0
# Where an arm's sphere comes this near its clearance to the cloud (m), the move home
# also lifts the tool at this speed (m/s), with this weight against the joint rows.
HOMING_LIFT_NEAR = 0.05
HOMING_LIFT_SPEED = 0.2
HOMING_LIFT_WEIGHT = 10.0

class HomingMotion:
    """The move home, in joint space with the arm's dampers against the cloud."""

    def __init__(self, kin: RobotKinematics, inputs, config: ControllerConfig):
        self._kin = kin
        self._inputs = inputs
        self._config = config
        self._nq = kin.plant.num_positions()
        self._q_lower, self._q_upper = kin.limits_within(config.joint_limit_margin_deg)
        self._home_task = self._compile()
        self._home_rows = {row: self._home_task.row(row)
                           for row in self._home_task.row_names()}

    def _compile(self) -> CompiledTask:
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

    def step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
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
        field = self._inputs.field(context, False)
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
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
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
