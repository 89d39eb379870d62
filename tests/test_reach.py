"""Whether the arm can take a tool pose (reach.ReachCheck)."""

import math

import numpy as np
import pytest

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.scenario import load_scenario
from ramo_drake.control.reach import AXIS_TOLERANCE_DEG, POSITION_TOLERANCE, ReachCheck
from ramo_drake.geometry.distance import CloudDistance

DOWN = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def kin():
    return RobotKinematics(load_scenario())


def test_a_pose_in_the_bin_is_solved_to_the_tolerances_within_the_joint_limits(kin):
    check = ReachCheck(kin)
    target = np.array([0.05, -0.55, 0.10])
    axis = np.array([0.3, 0.0, -1.0]) / math.hypot(0.3, 1.0)
    q = check.solve(target, axis, kin.home_q)
    assert q is not None
    kin.set_positions(q)
    X_WT = kin.tool_pose()
    assert np.linalg.norm(X_WT.translation() - target) <= math.sqrt(3) * POSITION_TOLERANCE + 1e-5
    angle = math.degrees(math.acos(np.clip(X_WT.rotation().matrix()[:, 2] @ axis, -1, 1)))
    assert angle <= AXIS_TOLERANCE_DEG + 1e-3
    margin = math.radians(2.0) - 1e-9
    assert np.all(q >= kin.q_lower + margin) and np.all(q <= kin.q_upper - margin)


def test_poses_beyond_the_reach_or_folding_the_elbow_past_its_limit_are_refused(kin):
    check = ReachCheck(kin)
    assert not check.reachable([(np.array([1.6, 0.0, 0.1]), DOWN)], kin.home_q)
    # 0.3 m in front of the base, low: well inside the reach sphere, but the wrist is
    # then nearer the shoulder than the elbow's limit allows.
    close = np.array([0.0, -0.30, 0.10])
    assert np.linalg.norm(close - kin.shoulder) < kin.reach
    assert not check.reachable([(close, DOWN)], kin.home_q)
    # The same point 0.2 m farther out is taken.
    assert check.reachable([(close + [0.0, -0.2, 0.0], DOWN)], kin.home_q)


def test_a_joint_margin_larger_than_a_joint_range_is_refused(kin):
    with pytest.raises(ValueError, match="margin 200.0 deg: larger than half"):
        ReachCheck(kin, joint_margin_deg=200.0)


def far_wall_points(scenario, spacing=0.005):
    """The bin's far (-y) wall as the cloud shows it: its inner face and its rim."""
    bin_ = scenario.workcell.bin
    (x0, y0, _), (sx, sy, sz) = bin_.X_WC.translation, bin_.inner_size
    top, y_in = bin_.floor_thickness + sz, y0 - sy / 2
    xs = np.arange(x0 - sx / 2, x0 + sx / 2, spacing)
    inner = [[x, y_in, z] for x in xs for z in np.arange(bin_.floor_thickness, top, spacing)]
    rim = [[x, y, top] for x in xs
           for y in np.arange(y_in - bin_.wall_thickness, y_in + 1e-9, spacing)]
    return np.array(inner + rim)


def test_a_grasp_that_brings_the_forearm_onto_the_far_walls_rim_is_measured_so(kin):
    # Seed 314's parcel, taken by its side with the cup's axis towards the robot: the
    # forearm came down onto the far wall's rim in the last centimetres.
    scenario = load_scenario().scenario
    field = CloudDistance(far_wall_points(scenario))
    kin.set_positions(np.radians([-98.0, 62.7, -6.3, -74.7, 25.8, 97.8, -46.9]))
    X_WT = kin.tool_pose()
    p, axis = X_WT.translation(), X_WT.rotation().matrix()[:, 2]
    check = ReachCheck(kin)

    def clearance(shift):
        grasp = p + shift
        solved = check.configurations([(grasp - 0.03 * axis, axis), (grasp, axis)],
                                      kin.home_q)
        return check.arm_clearance(field, solved, needed=0.05)

    assert clearance(np.zeros(3)) < 0.0
    assert 0.03 < clearance(np.array([0.0, 0.06, 0.0])) < 0.05  # 6 cm nearer the robot
    assert clearance(np.array([0.0, 0.2, 0.0])) == 0.05  # as clear as asked, or more


def test_a_grasp_the_arm_takes_but_cannot_lift_from_is_told_apart(kin):
    # The cup tilted 45 degrees towards the robot, in the bin's middle: the arm takes
    # the grasp with its elbow near its limit, and cannot rise 8 cm from there with the
    # cup so (the depart's straight lift; the learned depart then stood at the limit).
    check = ReachCheck(kin)
    axis = np.array([0.0, 1.0, -1.0]) / math.sqrt(2)
    grasp = np.array([0.0, -0.56, 0.07])
    pre = grasp - 0.03 * axis
    assert check.reachable([(pre, axis), (grasp, axis)], kin.home_q)
    assert not check.reachable([(pre, axis), (grasp, axis), (pre + [0.0, 0.0, 0.08], axis)],
                               kin.home_q)
