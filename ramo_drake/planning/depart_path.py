"""A depart planned once, as a sense-plan-act pipeline plans it (`plan_depart`): from
where the straight retreat left the arm, the held item on the cup, to the drop point
over the box with the cup down and spun as the reactive depart spins it
(`depart_plan.depart_end_turn`), by a joint path against the cloud (the arm and the
held item clear of it) and its timing within the joint limits."""

import dataclasses as dc
import time
import typing

import numpy as np
from pydrake.trajectories import Trajectory

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.depart_plan import DEPART_END_AXIS
from ramo_drake.control.reach import ReachCheck
from ramo_drake.geometry.distance import CloudDistance
from ramo_drake.planning.clearance import ArmClearance, HeldItem
from ramo_drake.planning.joint_path import JointPlan, plan_joint_path
from ramo_drake.planning.timing import acceleration_limits, time_path


@dc.dataclass(frozen=True)
class DepartPlan:
    """A planned depart, or why there is none (`problem`, "" when there is one): the
    drop configuration, the joint plan and its timed trajectory, and the planning's
    wall time (s: inverse kinematics, path and timing)."""

    problem: str
    planning_s: float
    q_drop: typing.Optional[np.ndarray] = None
    path: typing.Optional[JointPlan] = None
    trajectory: typing.Optional[Trajectory] = None

    @property
    def ok(self) -> bool:
        return self.problem == ""


def plan_depart(kin: RobotKinematics, reach: ReachCheck, config: ControllerConfig,
                field: CloudDistance, held: typing.Optional[HeldItem], q_start: np.ndarray,
                p_drop: np.ndarray, *,
                max_checks: int = ControllerConfig.planning_max_checks) -> DepartPlan:
    """The depart from `q_start` to the tool at `p_drop` (world) with the cup down,
    against `field` (the cloud without the held item and what touches it), the arm
    `config.robot_clearance` and the held item `held.margin` clear of it (or no
    nearer than where it starts)."""
    begin = time.perf_counter()
    q_drop = reach.solve(np.asarray(p_drop, dtype=float), DEPART_END_AXIS, q_start)
    if q_drop is None:
        return DepartPlan(f"out of reach: inverse kinematics found no configuration with "
                          f"the cup down at the drop point {np.round(p_drop, 3)}",
                          time.perf_counter() - begin)
    clearance = ArmClearance(kin, field, config.robot_clearance, held)
    clearance.start_at(q_start)
    path = plan_joint_path(q_start, q_drop, clearance.valid, kin.q_lower, kin.q_upper,
                           max_checks=max_checks, step=config.planning_range)
    if not path.ok:
        return DepartPlan(path.problem, time.perf_counter() - begin, q_drop, path)
    trajectory = time_path(path.path, kin.plant, kin.v_upper, acceleration_limits(kin.plant))
    return DepartPlan("", time.perf_counter() - begin, q_drop, path, trajectory)
