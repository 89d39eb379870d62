"""The sense-plan-act baseline's planning: a joint path around what the cloud shows,
checked at every state and edge, refused where its start or goal is in collision,
and timed within the arm's limits."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.cell.station import build_station
from ramo_drake.config.catalog import BoxShape
from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario
from ramo_drake.control.obstacle_field import build_obstacle_field
from ramo_drake.control.reach import ReachCheck
from ramo_drake.geometry.distance import CloudDistance
from ramo_drake.geometry.primitives import grasp_surfaces
from ramo_drake.geometry.tool import virtual_tool_spheres
from ramo_drake.perception.sources import AddPointCloudSource
from ramo_drake.planning.approach_plan import plan_approach
from ramo_drake.planning.clearance import ArmClearance, HeldItem
from ramo_drake.planning.depart_path import plan_depart
from ramo_drake.planning.joint_path import plan_joint_path, seed_planner
from ramo_drake.planning.timing import time_path

MARGIN = 0.01


@pytest.fixture(scope="module")
def kin():
    seed_planner(0)
    return RobotKinematics(load_scenario())


def _field_between(kin, start, goal) -> CloudDistance:
    """A square of points, 16 cm across, where the tool passes half-way along the
    straight joint-space line from `start` to `goal`, facing the tool's way."""
    kin.set_positions((start + goal) / 2)
    p_mid = kin.tool_pose().translation()
    kin.set_positions(start + 0.51 * (goal - start))
    along = kin.tool_pose().translation() - p_mid
    along /= np.linalg.norm(along)
    u = np.cross(along, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(along, u)
    a, b = np.meshgrid(np.linspace(-0.08, 0.08, 33), np.linspace(-0.08, 0.08, 33))
    return CloudDistance(p_mid + np.outer(a.ravel(), u) + np.outer(b.ravel(), v))


def _configurations(kin):
    start = kin.home_q.copy()
    goal = start.copy()
    goal[0] += np.radians(90.0)  # the arm swings a quarter turn about its base
    return start, goal


def test_a_path_around_a_wall_of_points_is_clear_at_every_state_and_between(kin):
    start, goal = _configurations(kin)
    clearance = ArmClearance(kin, _field_between(kin, start, goal), MARGIN)
    straight = [start + a * (goal - start) for a in np.linspace(0, 1, 101)]
    assert not all(clearance.valid(q) for q in straight), "test setup: nothing in the way"
    plan = plan_joint_path(start, goal, clearance.valid, kin.q_lower, kin.q_upper)
    assert plan.ok, plan.problem
    np.testing.assert_allclose(plan.path[0], start)
    np.testing.assert_allclose(plan.path[-1], goal)
    assert plan.checks > 0 and plan.planning_s > 0
    # Every state of the sampled path, and every 5 mrad between them, is clear.
    fine = [a + t * (b - a) for a, b in zip(plan.path[:-1], plan.path[1:])
            for t in np.linspace(0, 1, max(2, int(np.ceil(np.abs(b - a).max() / 0.005))))]
    assert min(clearance.clearance(q) for q in fine) >= MARGIN - 2e-3


@pytest.mark.parametrize("which", ["start", "goal"])
def test_a_start_or_goal_in_collision_is_reported_not_planned(kin, which):
    start, goal = _configurations(kin)
    kin.set_positions(start if which == "start" else goal)
    centers, _, _ = kin.sphere_kinematics()
    field = CloudDistance(centers[-1:] + 0.001)  # a point inside the tool
    clearance = ArmClearance(kin, field, MARGIN)
    plan = plan_joint_path(start, goal, clearance.valid, kin.q_lower, kin.q_upper)
    assert not plan.ok and plan.path.shape == (0, 7)
    assert f"the {which} configuration is in collision" in plan.problem


def test_a_goal_the_planner_cannot_reach_gives_no_path(kin):
    start, goal = _configurations(kin)
    # Every configuration but the start's neighbourhood counts as blocked.
    plan = plan_joint_path(start, goal, lambda q: bool(np.abs(q - start).max() < 0.2 or
                                                      np.abs(q - goal).max() < 0.2),
                           kin.q_lower, kin.q_upper, max_checks=2000)
    assert not plan.ok and "no collision-free path found within 2000 validity checks" in \
        plan.problem
    assert 2000 <= plan.checks < 2100


def test_the_timed_path_keeps_the_joint_limits_and_ends_at_rest_at_the_goal(kin):
    start, goal = _configurations(kin)
    path = np.array([start + a * (goal - start) for a in np.linspace(0, 1, 20)])
    v_max, a_max = kin.v_upper, np.full(7, 5.0)
    trajectory = time_path(path, kin.plant, v_max, a_max)
    t = np.linspace(trajectory.start_time(), trajectory.end_time(), 400)
    qdot = np.array([trajectory.EvalDerivative(ti, 1).ravel() for ti in t])
    assert np.all(np.abs(qdot) <= v_max * 1.0 + 1e-6)
    np.testing.assert_allclose(trajectory.value(trajectory.end_time()).ravel(), goal,
                               atol=1e-9)
    np.testing.assert_allclose(qdot[-1], 0.0, atol=1e-6)
    # The first joint turns a quarter turn at most at its speed limit.
    assert trajectory.end_time() >= np.radians(90.0) / v_max[0]
    with pytest.raises(ValueError, match="does not move"):
        time_path(np.array([start, start]), kin.plant, v_max, a_max)


_PLAN_IN_A_PROCESS = """
import numpy as np, sys
sys.path.insert(0, {tests!r})
from test_planning import MARGIN, _configurations, _field_between
from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.scenario import load_scenario
from ramo_drake.planning.clearance import ArmClearance
from ramo_drake.planning.joint_path import plan_joint_path, seed_planner
seed_planner(7)
kin = RobotKinematics(load_scenario())
start, goal = _configurations(kin)
clearance = ArmClearance(kin, _field_between(kin, start, goal), MARGIN)
plan = plan_joint_path(start, goal, clearance.valid, kin.q_lower, kin.q_upper)
print(plan.problem or np.round(plan.path, 12).tobytes().hex()[:4000])
"""


def test_a_seeded_process_plans_the_same_path_every_run():
    import subprocess
    import sys
    from pathlib import Path
    code = _PLAN_IN_A_PROCESS.format(tests=str(Path(__file__).parent))
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=300) for _ in range(2)]
    for run in runs:
        assert run.returncode == 0, run.stderr[-2000:]
    assert runs[0].stdout == runs[1].stdout and len(runs[0].stdout) > 100


@pytest.fixture(scope="module")
def approach_case():
    """The scene of `diagrams/approach.yaml` at rest with the arm at home: its
    scenario, the distance field of its cloud without the target, the target's
    pose and catalog type, and the arm's kinematics."""
    loaded = load_scenario(DEFAULT_SCENARIO.parent / "approach.yaml")
    station = build_station(loaded)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    home = np.concatenate([station.scene.home_q, np.zeros(7)])
    builder.Connect(builder.AddSystem(ConstantVectorSource(home)).get_output_port(),
                    station.diagram.GetInputPort("robot_desired_state"))
    source = AddPointCloudSource(builder, station, loaded, loaded.scenario.perception)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    cloud = np.array(source.GetOutputPort("point_cloud_W").Eval(
        source.GetMyContextFromRoot(simulator.get_context())).xyzs(), dtype=float)
    target = loaded.scenario.task.target
    plant = station.scene.plant
    X_WO = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(simulator.get_context()),
                                     station.scene.objects[target])
    return loaded, cloud, X_WO, station.scene.object_types[target], RobotKinematics(loaded)


def _planned_approach(case, cloud):
    loaded, _, X_WO, type_name, kin = case
    config = loaded.scenario.controller
    field = build_obstacle_field(cloud, loaded.catalog, type_name, X_WO.GetAsMatrix4(),
                                 config.target_margin, False).distance
    return field, plan_approach(kin, ReachCheck(kin, config.joint_limit_margin_deg), config,
                                field, virtual_tool_spheres(kin.tool),
                                loaded.catalog.types[type_name], X_WO, kin.home_q)


@pytest.mark.xdist_group("approach_case")
def test_the_approach_to_the_can_of_approach_yaml_is_planned_clear_to_its_pre_grasp(
        approach_case):
    loaded, cloud, X_WO, type_name, kin = approach_case
    config = loaded.scenario.controller
    field, plan = _planned_approach(approach_case, cloud)
    assert plan.ok, plan.problem
    clearance = ArmClearance(kin, field, config.robot_clearance)
    assert all(clearance.valid(q) for q in plan.path.path)
    # The trajectory ends at the pre-grasp: the cup's lip the approach margin out along
    # the normal of the chosen grasp point, the cup's axis against it.
    q_end = plan.trajectory.value(plan.trajectory.end_time()).ravel()
    np.testing.assert_allclose(q_end, plan.q_pre, atol=1e-9)
    kin.set_positions(q_end)
    X_WT = kin.tool_pose()
    surface = next(s for s in grasp_surfaces(loaded.catalog.types[type_name].shape,
                                             kin.tool.cup_diameter) if s.name == plan.surface)
    n_W = X_WO.rotation().matrix() @ surface.normal(np.array(plan.features))
    p_grasp = X_WO.multiply(surface.point(np.array(plan.features)))
    np.testing.assert_allclose(X_WT.translation(), p_grasp + config.approach_margin * n_W,
                               atol=2e-3)
    assert X_WT.rotation().col(2) @ -n_W > np.cos(np.radians(1.5))



@pytest.mark.xdist_group("approach_case")
def test_a_grasp_whose_pre_grasp_puts_the_wrist_in_the_clutter_is_passed_over(approach_case):
    # Inverse kinematics with the arm's clearance: points beside the wrist at the
    # preferred grasp's pre-grasp, clear of the tool, make the planner take another
    # grasp, not plan to a goal in collision (14 of the baseline's 68 losses on seeds
    # 300 to 349 before).
    loaded, cloud, X_WO, _, kin = approach_case
    config = loaded.scenario.controller
    _, preferred = _planned_approach(approach_case, cloud)
    assert preferred.ok, preferred.problem
    kin.set_positions(preferred.q_pre)
    X_WT = kin.tool_pose()
    axis = X_WT.rotation().col(2)
    centers, radii = kin.sphere_centers(), kin.sphere_radii
    wrist = max(range(len(radii)), key=lambda i: radii[i] * (
        np.linalg.norm(np.cross(centers[i] - X_WT.translation(), axis)) < 1e-3 and
        (centers[i] - X_WT.translation()) @ axis < -0.16))
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, axis)
    a, b = np.meshgrid(np.linspace(-0.015, 0.015, 7), np.linspace(-0.015, 0.015, 7))
    patch = (centers[wrist] + (radii[wrist] + 0.005) * side + np.outer(a.ravel(), axis)
             + np.outer(b.ravel(), up))
    field, plan = _planned_approach(approach_case, np.hstack([cloud, patch.T]))
    assert ArmClearance(kin, field, config.robot_clearance).clearance(preferred.q_pre) < \
        config.robot_clearance, "test setup: the wrist is clear at the preferred pre-grasp"
    assert plan.ok, plan.problem
    assert (plan.surface, plan.features) != (preferred.surface, preferred.features)
    assert ArmClearance(kin, field, config.robot_clearance).valid(plan.q_pre)

def test_a_held_parcel_is_carried_to_the_drop_point_over_a_wall_between_bin_and_box(kin):
    config = load_scenario().scenario.controller
    reach = ReachCheck(kin, config.joint_limit_margin_deg)
    down = np.array([0.0, 0.0, -1.0])
    q_start = reach.solve(np.array([0.0, -0.52, 0.30]), down, kin.home_q)
    p_drop = np.array([0.0, 0.55, 0.40])
    # Walls of points across the way from the bin (y = -0.52) to the box (y = 0.55) on
    # either side of the robot's base, 0.75 m high: the held parcel goes over them or
    # between them, past the base.
    sides = np.concatenate([np.linspace(-0.8, -0.25, 56), np.linspace(0.25, 0.8, 56)])
    u, z = np.meshgrid(sides, np.linspace(0.0, 0.75, 76))
    field = CloudDistance(np.column_stack([u.ravel(), np.full(u.size, 0.0), z.ravel()]))
    straight = [q_start + a * (reach.solve(p_drop, down, q_start) - q_start)
                for a in np.linspace(0, 1, 51)]
    blocked = ArmClearance(kin, field, config.robot_clearance)
    assert not all(blocked.valid(q) for q in straight), "test setup: nothing in the way"
    parcel = BoxShape(size=[0.12, 0.08, 0.05])
    held = HeldItem(shape=parcel, X_TO=RigidTransform([0.0, 0.0, 0.025]), margin=0.01)
    plan = plan_depart(kin, reach, config, field, held, q_start, p_drop)
    assert plan.ok, plan.problem
    kin.set_positions(plan.trajectory.value(plan.trajectory.end_time()).ravel())
    X_WT = kin.tool_pose()
    np.testing.assert_allclose(X_WT.translation(), p_drop, atol=2e-3)
    assert X_WT.rotation().col(2) @ down > np.cos(np.radians(1.5))
    # The edges are checked every 0.02 rad (`plan_joint_path`'s resolution); the path
    # is then sampled densely for its timing, and a sample between two checks may come
    # a fraction of a millimetre nearer (0.43 and 0.47 mm seen, with other tests' draws
    # first; CI failed on it at the end of session 16).
    clearance = ArmClearance(kin, field, config.robot_clearance, held)
    between_checks = 2e-3
    assert min(clearance.held_clearance(q) for q in plan.path.path) >= 0.01 - between_checks
    assert min(clearance.clearance(q) for q in plan.path.path) >= \
        config.robot_clearance - between_checks


def test_a_held_item_may_touch_what_is_beside_it_only_near_where_its_depart_starts(kin):
    # As MoveIt's allowed-collision matrix lets an attached object leave what it rested
    # among: within `contact_lift` of the start the held item may touch the cloud,
    # beyond it it keeps its margin; the arm keeps its clearance everywhere.
    reach = ReachCheck(kin, 2.0)
    down = np.array([0.0, 0.0, -1.0])
    p_start = np.array([0.0, -0.52, 0.30])
    q_start = reach.solve(p_start, down, kin.home_q)
    parcel = BoxShape(size=[0.12, 0.08, 0.05])
    X_TO = RigidTransform([0.0, 0.0, 0.025])
    kin.set_positions(q_start)
    X_WO = kin.tool_pose() @ X_TO
    corners = np.array([[sx * 0.06, sy * 0.04, sz * 0.025] for sx in (-1, 1)
                        for sy in (-1, 1) for sz in (-1, 1)])
    corners_W = corners @ X_WO.rotation().matrix().T + X_WO.translation()
    # A low wall of points 4 mm beside the parcel's +x side, up to its middle.
    bottom = corners_W[:, 2].min()
    y, z = np.meshgrid(np.linspace(-0.8, -0.2, 121),
                       np.linspace(bottom - 0.01, bottom + 0.025, 8))
    wall_x = corners_W[:, 0].max() + 0.004
    field = CloudDistance(np.column_stack([np.full(y.size, wall_x), y.ravel(), z.ravel()]))

    def moved(dp):
        return reach.solve(p_start + np.asarray(dp), down, q_start)

    into_wall, far_into_wall = moved([0.02, 0.0, 0.0]), moved([0.02, -0.08, 0.0])
    for lift, near, far in ((0.05, True, False), (0.0, False, False)):
        clearance = ArmClearance(kin, field, MARGIN,
                                 HeldItem(shape=parcel, X_TO=X_TO, margin=0.01,
                                          contact_lift=lift))
        clearance.start_at(q_start)
        assert clearance.valid(q_start)
        assert clearance.held_clearance(into_wall) < 0, "test setup: the parcel is clear"
        assert clearance.clearance(into_wall) >= MARGIN, "test setup: the arm in the wall"
        assert clearance.valid(into_wall) == near, lift
        assert clearance.held_clearance(far_into_wall) < 0
        assert clearance.valid(far_into_wall) == far, lift
