"""The obstacle field: built by its own system when the cloud or the target changes,
never inside the controller's tick, and the same motion as a field built in the tick."""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator

from ramo_drake.application.bench_controller import bin_cloud
from ramo_drake.config.scenario import DEFAULT_SCENARIO, container_interior, load_scenario
from ramo_drake.control.obstacle_field import (CLOUD_TOLERANCE, TARGET_TOLERANCE, AboveRim,
                                               BinWalls, ObstacleFieldBuilder,
                                               build_obstacle_field)
from ramo_drake.geometry.distance import CloudDistance

APPROACH = DEFAULT_SCENARIO.parent / "approach.yaml"
CAN_POSE = RigidTransform(RollPitchYaw(0, np.pi / 2, 0), [0.02, -0.52, 0.053])


def _builder(points=None):
    loaded = load_scenario(APPROACH)
    dut = ObstacleFieldBuilder(loaded.catalog, loaded.scenario.controller)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    if points is not None:
        cloud = PointCloud(points.shape[1])
        cloud.mutable_xyzs()[:] = points
        dut.point_cloud_input.FixValue(context, cloud)
    dut.X_WO_input.FixValue(context, CAN_POSE)
    dut.target_type_input.FixValue(context, "can")
    dut.task_command_input.FixValue(context, "approach")
    return loaded, dut, simulator, context


def test_the_field_is_rebuilt_only_when_the_cloud_really_moves():
    # A resting pile creeps by micrometres between refreshes; a k-d tree costs about
    # 10 ms to build. Moves within CLOUD_TOLERANCE keep the field, larger ones rebuild it,
    # and a slow creep is compared with the cloud the field was built from.
    loaded, dut, simulator, context = _builder()
    points = bin_cloud(loaded, 5000)
    fields = []
    for tick, shift in enumerate([0.0, 0.0, 0.2, 0.6, 0.9, 3.0]):
        cloud = PointCloud(points.shape[1])
        cloud.mutable_xyzs()[:] = points + np.array([[0.0], [0.0], [shift * CLOUD_TOLERANCE]])
        dut.point_cloud_input.FixValue(context, cloud)
        simulator.AdvanceTo((tick + 1) * loaded.scenario.controller.period)
        fields.append(dut.obstacle_field_output.Eval(context))
    distances = [field.distance for field in fields]
    assert distances[0] is not None and all(d is distances[0] for d in distances[:5])
    assert distances[5] is not distances[4]
    assert [field.builds for field in fields] == [1, 1, 1, 1, 1, 2]


def test_the_field_follows_the_target_beyond_a_millimetre_and_cuts_out_its_points():
    # The target's own points are cut from the field at its pose; a pose estimate that
    # jitters within TARGET_TOLERANCE keeps the field, a larger move rebuilds it.
    on_can = CAN_POSE.multiply([0.033, 0.0, 0.0])  # on its side
    points = np.hstack([bin_cloud(load_scenario(APPROACH), 5000), on_can[:, None]])
    loaded, dut, simulator, context = _builder(points)
    fields = []
    for tick, shift in enumerate([0.0, 0.0, 0.5 * TARGET_TOLERANCE[0],
                                  2 * TARGET_TOLERANCE[0]]):
        dut.X_WO_input.FixValue(context, RigidTransform(CAN_POSE.rotation(),
                                                        CAN_POSE.translation() + [shift, 0, 0]))
        simulator.AdvanceTo((tick + 1) * loaded.scenario.controller.period)
        fields.append(dut.obstacle_field_output.Eval(context).distance)
    assert fields[0] is not None and fields[0] is fields[1] is fields[2]
    assert fields[3] is not fields[2]
    # The point on the can's side is not in the field; without a target it is.
    d, _, _ = fields[0].query(on_can[None, :], 0.0)
    assert d[0] > loaded.scenario.controller.target_margin
    uncut = build_obstacle_field(points, loaded.catalog, "", CAN_POSE.GetAsMatrix4(),
                                 loaded.scenario.controller.target_margin, False)
    assert uncut.distance.query(on_can[None, :], 0.0)[0][0] < 1e-9


def test_departing_cuts_with_the_held_item_margin_and_follows_only_the_cloud():
    loaded, dut, simulator, context = _builder(bin_cloud(load_scenario(APPROACH), 5000))
    config = loaded.scenario.controller
    simulator.AdvanceTo(config.period)
    approach = dut.obstacle_field_output.Eval(context)
    assert approach.serves("can", config.target_margin, False)
    dut.task_command_input.FixValue(context, "depart")
    simulator.AdvanceTo(2 * config.period)
    depart = dut.obstacle_field_output.Eval(context)
    assert depart.serves("can", config.held_item_margin, True) and depart.builds == 2
    # The held item moves with the cup: no rebuild for it.
    dut.X_WO_input.FixValue(context, RigidTransform([0.0, 0.0, 0.3]) @ CAN_POSE)
    simulator.AdvanceTo(3 * config.period)
    assert dut.obstacle_field_output.Eval(context).builds == 2


def test_an_unusable_cloud_gives_a_field_that_says_why():
    loaded = load_scenario(APPROACH)
    empty = build_obstacle_field(np.zeros((3, 0)), loaded.catalog, "can",
                                 CAN_POSE.GetAsMatrix4(), 0.004, False)
    assert empty.distance is None and "empty" in empty.problem
    points = bin_cloud(loaded, 100)
    points[:, :3] = np.nan
    bad = build_obstacle_field(points, loaded.catalog, "can", CAN_POSE.GetAsMatrix4(), 0.004,
                               False)
    assert bad.distance is None and "3 non-finite points" in bad.problem


def test_the_field_built_a_tick_late_leaves_the_motion_within_a_millimetre():
    # The bench's approach with the arm's dampers binding (a ball of points on its
    # path) in a cloud re-sensed at 10 Hz with 2 mm of noise on every point: every
    # refresh rebuilds the field. Built by its own system, the field reaches the tick
    # one tick later than when the tick built it; refreshing the cloud one tick
    # earlier gives the tick the timing it had then. The tool's paths stay within 1 mm.
    from ramo_drake.application.bench_controller import (_ball_on_the_arm_path,
                                                         _run_controller_bench)
    from ramo_drake.cell.kinematics import RobotKinematics

    loaded = load_scenario(DEFAULT_SCENARIO)
    ball = _ball_on_the_arm_path(loaded, 10_000, 250)
    runs = [_run_controller_bench(loaded, 10_000, 250, 10.0, ball, paced=False,
                                  shift_std=0.0, noise_std=0.002, cloud_lead=lead)
            for lead in (0.0, loaded.scenario.controller.period)]
    assert all(run["refreshes"] >= 24 and run["binding"]["share"] > 0.3 for run in runs)
    kin = RobotKinematics(loaded)

    def path(q):
        points = []
        for q_k in q:
            kin.set_positions(q_k)
            points.append(kin.tool_pose().translation().copy())
        return np.array(points)

    now, then = (path(run["q"]) for run in runs)
    assert np.linalg.norm(now[-1] - now[0]) > 0.2  # it went somewhere
    gap = np.linalg.norm(now - then, axis=1)
    assert gap.max() < 1e-3, gap.max()


def test_points_above_the_rim_are_kept_a_separation_farther_away():
    """A hand above the bin is kept `separation_above_rim` farther from than the
    clutter in it; without points above the rim the field is the plain one."""
    loaded = load_scenario(APPROACH)
    assert loaded.scenario.controller.separation_above_rim == 0.0  # off by default
    separation = load_scenario(DEFAULT_SCENARIO.parent / "dynamic" / "intrusion.yaml") \
        .scenario.controller.separation_above_rim
    assert separation == 0.03
    rim = 0.2  # the shipped bin's rim height
    clutter = np.array([[0.1, -0.5, 0.1]]).T  # in the bin
    hand = np.array([[-0.1, -0.5, 0.3]]).T  # 10 cm above the rim
    wall_top = np.array([[0.0, -0.37, rim + 0.004]]).T  # a wall's top face, with noise
    field = build_obstacle_field(np.hstack([clutter, hand, wall_top]), loaded.catalog, "",
                                 np.full((4, 4), np.nan), 0.0, False,
                                 above_rim=AboveRim(rim, separation)).distance
    centers = np.array([[0.1, -0.5, 0.15], [-0.1, -0.5, 0.35], [0.0, -0.37, 0.25]])
    d, grad, nearest = field.query(centers, 0.01)
    np.testing.assert_allclose(d, [0.05 - 0.01, 0.05 - 0.01 - separation, 0.046 - 0.01],
                               atol=1e-6)
    np.testing.assert_allclose(nearest[1], hand[:, 0], atol=1e-6)
    np.testing.assert_allclose(grad[1], [0, 0, 1], atol=1e-6)
    plain = build_obstacle_field(np.hstack([clutter, wall_top]), loaded.catalog, "",
                                 np.full((4, 4), np.nan), 0.0, False,
                                 above_rim=AboveRim(rim, separation)).distance
    assert isinstance(plain, CloudDistance)


def test_the_walls_next_to_a_target_stay_in_an_approach_field_and_go_with_a_held_item():
    """An envelope lying against the bin's -x wall: its own points are cut from the
    approach's field, the wall's beside it are not (the cup would go onto the wall
    through the gap); a held item takes what it touches with it, the wall too."""
    loaded = load_scenario(DEFAULT_SCENARIO)
    X_WI, half = container_interior(loaded.scenario.workcell.bin)
    walls = BinWalls(X_WI.GetAsMatrix4(), half, loaded.scenario.perception.wall_margin)
    envelope = loaded.catalog.types["envelope"].shape
    inner_x = float((X_WI @ np.array([-half[0], 0.0, 0.0]))[0])  # the -x wall's face
    # Standing on its edge by the wall, its broad face 2 mm from it; a point on its far
    # face (the one a cup would take).
    thickness = envelope.thickness
    X_WO = RigidTransform(RollPitchYaw(0, np.pi / 2, 0),
                          [inner_x + 0.002 + thickness / 2, -0.52, 0.06]).GetAsMatrix4()
    on_wall = np.array([[inner_x, -0.52, 0.06], [inner_x - 0.005, -0.50, 0.08]]).T
    on_envelope = np.array([[inner_x + 0.002 + thickness, -0.52, 0.06]]).T
    cloud = np.hstack([on_wall, on_envelope])
    margin = 0.004
    approach = build_obstacle_field(cloud, loaded.catalog, "envelope", X_WO, margin, False,
                                    bin_walls=walls).distance
    np.testing.assert_allclose(approach.points, on_wall.T)
    # Without the walls told apart, the wall's point beside the envelope was cut.
    cut = build_obstacle_field(cloud, loaded.catalog, "envelope", X_WO, margin, False)
    np.testing.assert_allclose(cut.distance.points, on_wall[:, 1:].T)
    depart = build_obstacle_field(cloud, loaded.catalog, "envelope", X_WO, 0.01, True,
                                  bin_walls=walls).distance
    assert depart.num_points == 0
