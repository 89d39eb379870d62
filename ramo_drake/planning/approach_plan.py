"""An approach planned once, as a sense-plan-act pipeline plans it (`plan_approach`):
from the cloud and the target's pose taken at the start, the same grasp choice as the
reactive controller's (the surface's preferred point, else the nearest clear
alternative the arm reaches, here with its own clearance to the cloud:
`grasp_choice`), the pre-grasp and grasp configurations by Drake's
`InverseKinematics` (`ReachCheck`), a joint path from the arm's configuration to the
pre-grasp planned against the cloud (`plan_joint_path`), and its timing within the
joint limits (`time_path`). The straight contact motion from the pre-grasp onto the
surface is the same as the reactive controller's.
"""

import dataclasses as dc
import time
import typing

import numpy as np
from pydrake.trajectories import Trajectory

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.catalog import ObjectType
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.grasp_choice import AvoidedGrasp, Reach, choose_clear_grasp, refusal
from ramo_drake.control.reach import ReachCheck
from ramo_drake.geometry.distance import CloudDistance, sphere_arrays
from ramo_drake.geometry.grasp_surface import GraspSurface
from ramo_drake.geometry.primitives import grasp_surfaces
from ramo_drake.planning.clearance import ArmClearance
from ramo_drake.planning.joint_path import JointPlan, plan_joint_path
from ramo_drake.planning.timing import acceleration_limits, time_path


@dc.dataclass(frozen=True)
class ApproachPlan:
    """A planned approach, or why there is none (`problem`, "" when there is one): the
    grasp (surface name, the surface itself and features), the pre-grasp and grasp configurations, the
    joint plan to the pre-grasp and its timed trajectory, and the wall time (s) of the
    whole planning (grasp choice, inverse kinematics, path and timing)."""

    problem: str
    planning_s: float
    surface: str = ""
    grasp_surface: typing.Optional[GraspSurface] = None
    features: typing.Tuple[float, ...] = ()
    q_pre: typing.Optional[np.ndarray] = None
    q_grasp: typing.Optional[np.ndarray] = None
    path: typing.Optional[JointPlan] = None
    trajectory: typing.Optional[Trajectory] = None

    @property
    def ok(self) -> bool:
        return self.problem == ""


def plan_approach(kin: RobotKinematics, reach: ReachCheck, config: ControllerConfig,
                  field: CloudDistance, tool_spheres, target: ObjectType, X_WO,
                  q_start: np.ndarray, *,
                  max_checks: int = ControllerConfig.planning_max_checks,
                  avoid: typing.Sequence[AvoidedGrasp] = ()) -> ApproachPlan:
    """The approach from `q_start` to the target (its catalog type, posed at X_WO),
    against `field` (the cloud without the target's points), with the controller's
    clearances and margins (`config`), at a grasp away from those to `avoid`
    (`grasp_choice`)."""
    begin = time.perf_counter()

    def failed(problem: str) -> ApproachPlan:
        return ApproachPlan(problem=problem, planning_s=time.perf_counter() - begin)

    kin.set_positions(q_start)
    R_start = kin.tool_pose().rotation().matrix()
    up_O = X_WO.rotation().inverse().multiply(np.array([0.0, 0.0, 1.0]))
    surfaces = grasp_surfaces(target.shape, kin.tool.cup_diameter, sphere_direction_O=up_O)
    centers_T, radii = sphere_arrays(tool_spheres)
    clearance = ArmClearance(kin, field, config.robot_clearance)

    def reachable_clear(p_pre, p_grasp, axis) -> typing.Optional[Reach]:
        # Inverse kinematics with the arm's clearance: a pre-grasp the arm takes only
        # with its wrist in the clutter is passed over for the next candidate (and the
        # grasp, where the arm's links come near the bin: the reactive controller's
        # check). The depart is planned on its own.
        q_pre = reach.solve(p_pre, axis, q_start)
        if q_pre is None or not clearance.valid(q_pre):
            return None
        q_grasp = reach.solve(p_grasp, axis, q_pre)
        if q_grasp is None:
            return None
        return Reach(reach.arm_clearance(field, [q_grasp], config.min_grasp_arm_clearance))

    choice = choose_clear_grasp(
        surfaces, X_WO, X_WO.translation() + np.array([0.0, 0.0, 1.0]), field, centers_T,
        radii, margin=config.approach_margin, pre_grasp_clearance=config.tool_clearance,
        grasp_clearance=config.grasp_clearance, R_start=R_start,
        max_distance=config.damper_influence_distance,
        reach=reachable_clear, arm_clearance=config.min_grasp_arm_clearance, avoid=avoid)
    problem = refusal(choice, config.min_grasp_clearance, config.min_grasp_arm_clearance)
    if problem:
        return failed(problem)
    surface, features = choice.surface, tuple(float(f) for f in choice.features)
    n_W = X_WO.rotation().matrix() @ surface.normal(np.array(features))
    p_grasp = X_WO.multiply(surface.point(np.array(features)))
    p_pre = p_grasp + config.approach_margin * n_W
    q_pre = reach.solve(p_pre, -n_W, q_start)
    q_grasp = reach.solve(p_grasp, -n_W, q_pre) if q_pre is not None else None
    if q_pre is None or q_grasp is None:
        return failed(f"out of reach: inverse kinematics found no configuration for the "
                      f"{'pre-grasp' if q_pre is None else 'grasp'} on {surface.name}")
    path = plan_joint_path(q_start, q_pre, clearance.valid, kin.q_lower, kin.q_upper,
                           max_checks=max_checks, step=config.planning_range)
    if not path.ok:
        return dc.replace(failed(path.problem), surface=surface.name, grasp_surface=surface,
                          features=features,
                          q_pre=q_pre, q_grasp=q_grasp, path=path)
    trajectory = time_path(path.path, kin.plant, kin.v_upper, acceleration_limits(kin.plant))
    return ApproachPlan(problem="", planning_s=time.perf_counter() - begin,
                        surface=surface.name, grasp_surface=surface, features=features,
                        q_pre=q_pre,
                        q_grasp=q_grasp, path=path, trajectory=trajectory)
