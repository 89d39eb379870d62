"""The pick sequencer's choice of target, as a unit (the whole sequence runs in
test_application.py)."""

import dataclasses as dc

import numpy as np
import pytest
from helpers import placed
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from ramo_drake.application.sequencer import PickSequencer
from ramo_drake.cell.scene import container_interior
from ramo_drake.cell.station import build_station
from ramo_drake.config.sequencer import SequencerConfig
from ramo_drake.control.limit_stall import DEPART_AT_LIMIT
from ramo_drake.control.memory import ControllerStatus

ITEMS = [placed("low_can", "can", [0.1, -0.6, 0.053], [90, 0, 0]),
         placed("high_can", "can", [-0.1, -0.45, 0.08]),
         placed("boxed", "parcel", [0.0, 0.55, 0.035])]  # already in the box


def _first_target(default_scenario, items, target="", **sequencer):
    """The target a sequencer over `items` at rest (named `target` first, with the
    default `SequencerConfig` but for the `sequencer` fields) takes first, after checking it only holds the arm meanwhile."""
    scenario = dc.replace(default_scenario.scenario, objects=items, clutter=None,
                          task=dc.replace(default_scenario.scenario.task, target=target))
    loaded = dc.replace(default_scenario, scenario=scenario)
    station = build_station(loaded)
    dut = PickSequencer(station.scene, loaded, SequencerConfig(**sequencer))
    context = dut.CreateDefaultContext()
    plant = station.scene.plant
    poses = plant.get_body_poses_output_port().Eval(plant.CreateDefaultContext())
    dut.body_poses_input.FixValue(context, AbstractValue.Make(poses))
    dut.controller_status_input.FixValue(context, AbstractValue.Make(ControllerStatus()))
    dut.robot_state_input.FixValue(context, np.zeros(14))
    dut.seal_input.FixValue(context, [0.0])
    dut.held_object_input.FixValue(context, AbstractValue.Make(""))
    dut.estimated_object_input.FixValue(context, AbstractValue.Make(""))
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.02)
    # Until the pose estimator reports that item, the arm is only told to hold.
    assert dut.task_command_output.Eval(context) == "hold"
    assert dut.suction_on_output.Eval(context)[0] == 0.0
    return dut.target_object_output.Eval(context)


def test_the_sequencer_reads_its_inputs_into_one_reading(default_scenario):
    scenario = dc.replace(default_scenario.scenario, objects=ITEMS, clutter=None)
    loaded = dc.replace(default_scenario, scenario=scenario)
    scene = build_station(loaded).scene
    dut = PickSequencer(scene, loaded)
    context = dut.CreateDefaultContext()
    context.SetTime(1.25)
    poses = scene.plant.get_body_poses_output_port().Eval(scene.plant.CreateDefaultContext())
    status = ControllerStatus(phase="approach", s=0.5)
    dut.body_poses_input.FixValue(context, AbstractValue.Make(poses))
    dut.controller_status_input.FixValue(context, AbstractValue.Make(status))
    dut.robot_state_input.FixValue(context, np.arange(14.0))
    dut.held_object_input.FixValue(context, AbstractValue.Make("high_can"))
    dut.estimated_object_input.FixValue(context, AbstractValue.Make("low_can"))
    now = dut.reading(context)
    assert now.t == 1.25 and now.status == status
    assert (now.held, now.estimated) == ("high_can", "low_can")
    np.testing.assert_array_equal(now.q, np.arange(7.0))
    np.testing.assert_array_equal(now.qdot, np.arange(7.0, 14.0))
    assert len(now.X_WB) == scene.plant.num_bodies()


@pytest.mark.parametrize("target, expected", [("", "high_can"), ("low_can", "low_can"),
                                              ("boxed", "high_can")])
def test_target_is_the_named_item_or_the_highest_left_in_the_bin(default_scenario, target,
                                                                 expected):
    assert _first_target(default_scenario, ITEMS, target) == expected


@pytest.mark.parametrize("uncovered_first, expected", [(True, "ball"), (False, "envelope")])
def test_an_item_something_rests_on_is_taken_after_it_though_higher(default_scenario,
                                                                    uncovered_first, expected):
    # An envelope leaning at 36 degrees, its centre 6.5 cm up, a ball resting on its
    # upper face near the lower end (the ball's centre 5 cm up): taken first, the
    # envelope would drag the ball along, or peel off the cup under it.
    X_WE = RigidTransform(RollPitchYaw(0.0, np.radians(36.0), 0.0), [0.0, -0.5, 0.066])
    p_WB = X_WE.multiply([0.08, 0.0, 0.005 + 0.035 - 0.0005])
    assert p_WB[2] < X_WE.translation()[2]
    items = [placed("envelope", "envelope", X_WE.translation(), [0.0, 36.0, 0.0]),
             placed("ball", "ball", p_WB)]
    assert _first_target(default_scenario, items, uncovered_first=uncovered_first) == expected


@pytest.mark.parametrize("stuck_in, put_asides", [("approach", 0), ("approach", 1),
                                                  ("depart", 0), ("depart", 1)])
def test_a_motion_that_stops_making_progress_is_given_up_and_the_item_let_go(
        default_scenario, stuck_in, put_asides):
    dut, context, config, _, simulator = _driven_sequencer(
        default_scenario, dc.replace(default_scenario.scenario.sequencer,
                                     max_put_asides=put_asides))
    dut.seal_input.FixValue(context, [1.0])
    dut.estimated_object_input.FixValue(context, AbstractValue.Make("high_can"))
    held = "high_can" if stuck_in == "depart" else ""
    dut.held_object_input.FixValue(context, AbstractValue.Make(held))

    def status(s):
        phase = "at_grasp" if held and dut.phase(context) == "approach" else stuck_in
        dut.controller_status_input.FixValue(context, AbstractValue.Make(ControllerStatus(
            phase=phase, s=s, grasp_surface="side", grasp_features=(0.1, 0.0))))

    t = config.start_after
    # The status shows the previous motion's end until the new motion starts; then
    # progress for a second (s grows), then none: given up stall_time after the last
    # progress, not before.
    for s in np.concatenate([[1.0] * 5, np.linspace(0.0, 0.3, 101)]):
        t += 0.01
        status(s)
        simulator.AdvanceTo(t)
    assert dut.phase(context) == stuck_in
    simulator.AdvanceTo(t + config.stall_time - 0.1)
    assert dut.phase(context) == stuck_in
    assert dut.report_output.Eval(context) == ()
    simulator.AdvanceTo(t + config.stall_time + 0.1)
    assert dut.phase(context) == "homing"
    assert dut.suction_on_output.Eval(context)[0] == 0.0  # a held item is let go
    if put_asides:  # put aside (a held item falls back into the bin), tried again later
        assert dut.report_output.Eval(context) == ()
        assert dut.skipped_output.Eval(context) == (("high_can",
                                                     f"stalled in {stuck_in} at s = 0.30"),)
        return
    record, = dut.report_output.Eval(context)
    assert record.object == "high_can" and not record.success
    assert record.outcome == f"stalled in {stuck_in} at s = 0.30"
    assert record.grasp_surface == "side"  # where the approach was aiming


def test_a_controller_that_plans_its_motion_is_not_taken_for_stalled(default_scenario):
    # The sense-plan-act baseline waits at rest while it plans; its s does not move.
    dut, context, config, _, simulator = _driven_sequencer(default_scenario,
                                                           default_scenario.scenario.sequencer)
    dut.estimated_object_input.FixValue(context, AbstractValue.Make("high_can"))
    dut.held_object_input.FixValue(context, AbstractValue.Make(""))
    dut.seal_input.FixValue(context, [0.0])
    t = config.start_after + 0.05
    dut.controller_status_input.FixValue(context, AbstractValue.Make(ControllerStatus(
        phase="approach", s=0.0, planning=True)))
    simulator.AdvanceTo(t + 2 * config.stall_time)
    assert dut.phase(context) == "approach"
    dut.controller_status_input.FixValue(context, AbstractValue.Make(ControllerStatus(
        phase="approach", s=0.0, planning=False)))
    simulator.AdvanceTo(t + 3 * config.stall_time + 0.2)
    assert dut.phase(context) != "approach"  # then, standing still, it is given up


@pytest.mark.parametrize("yaw_deg, grip_offset, wrist", [
    (0, 0.0, None), (0, 0.08, None), (90, -0.08, None), (35, 0.06, None), (0, 0.08, -2.0),
    (35, 0.06, 0.5)])
def test_a_held_item_is_let_go_where_it_hangs_clear_of_the_box_walls(default_scenario, yaw_deg,
                                                                     grip_offset, wrist):
    # An envelope held off its centre hung over the box's rim at the nominal drop
    # offsets; meeting the rim as it fell, it tumbled and was thrown out of the box.
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    from ramo_drake.application.drop_points import DROP_WALL_CLEARANCE
    from ramo_drake.application.pick_plan import PickPlan
    from ramo_drake.cell.scene import container_interior
    from ramo_drake.control.depart_plan import DepartSpin, depart_end_turn
    from ramo_drake.geometry.shapes import half_extent_along

    scenario = dc.replace(default_scenario.scenario, clutter=None, objects=[
        placed("envelope", "envelope", [0.0, -0.52, 0.03])])
    loaded = dc.replace(default_scenario, scenario=scenario)
    station = build_station(loaded)
    scene = station.scene
    # Without a depart spin, or with one that turns the cup by up to 150 degrees for a
    # last joint at `wrist` (rad).
    spin = DepartSpin(0.0, 0.0) if wrist is None else DepartSpin(np.pi, 1.0)
    dut = PickSequencer(scene, loaded, depart_spin=spin)
    q = np.zeros(7)
    q[6] = wrist or 0.0
    plant = scene.plant
    plant_context = plant.CreateDefaultContext()
    # The cup on the envelope's top face, grip_offset along its length from its centre.
    X_WO = RigidTransform(RollPitchYaw(0, 0, np.radians(yaw_deg)), [0.0, -0.52, 0.03])
    plant.SetFreeBodyPose(plant_context, scene.objects["envelope"], X_WO)
    poses = list(plant.get_body_poses_output_port().Eval(plant_context))
    X_WT = X_WO @ RigidTransform(RollPitchYaw(np.pi, 0, 0), [grip_offset, 0, 0.005])
    frame = scene.tool_frame
    poses[int(frame.body().index())] = X_WT @ frame.GetFixedPoseInBodyFrame().inverse()
    now = _reading(poses, q)
    X_WX, half = container_interior(scenario.workcell.box)
    for picks in range(4):  # each drop offset in turn
        plan = PickPlan(target="envelope", records=(None,) * picks)
        p_drop = np.array(dut.transitions.drop_point(plan, now))
        # The item as the cup holds it at the drop: cup down (R_start is a half turn
        # about x, so the smallest turn to cup-down is none), spun as the depart will.
        R_end, _ = depart_end_turn(X_WT.rotation().matrix(), spin.spin(q[6]))
        X_WO_drop = RigidTransform(RotationMatrix(R_end), p_drop) @ X_WT.inverse() @ X_WO
        p = X_WX.inverse().multiply(X_WO_drop.translation())
        R_OW = X_WO_drop.rotation().matrix().T
        shape = loaded.catalog.types["envelope"].shape
        for k in range(2):
            reach = half_extent_along(shape, R_OW[:, k])
            assert abs(p[k]) + reach <= half[k] - DROP_WALL_CLEARANCE + 1e-9, (picks, k, p)
        nominal = dut._drops.nominal_for(picks)
        assert p_drop[2] == pytest.approx(nominal[2])
        assert np.linalg.norm(p_drop[:2] - X_WX.translation()[:2]) <= 0.12


def test_the_drop_offsets_are_taken_in_turn_among_those_with_least_under_them():
    from ramo_drake.application.drop_points import HEAP_TOLERANCE, lowest_offset

    assert [lowest_offset([0.0] * 4, pick) for pick in range(6)] == [0, 1, 2, 3, 0, 1]
    # Pick 4's own offset holds a heap: the next one in turn that is as low as the
    # lowest, counting one within HEAP_TOLERANCE of it as low.
    tops = [0.15, 0.10, HEAP_TOLERANCE, 0.0]
    assert lowest_offset(tops, 4) == 2
    assert lowest_offset(tops, 3) == 3
    assert lowest_offset([0.0, 0.0, HEAP_TOLERANCE + 1e-3, 0.0], 2) == 3


def test_a_held_item_is_dropped_beside_a_heap_not_on_it(default_scenario):
    # Seed 0 of the dense bin: taken in turn, the offsets piled three items under each,
    # and the twelfth rested above the rim on the heap under its offset.
    from pydrake.math import RigidTransform, RollPitchYaw

    from ramo_drake.application.pick_plan import PickPlan
    from ramo_drake.cell.scene import container_interior

    X_WX, half = container_interior(default_scenario.scenario.workcell.box)
    offsets = default_scenario.scenario.sequencer.drop_offsets
    first = X_WX.multiply([offsets[0].x, offsets[0].y, 0.0])
    # Two parcels stacked on their ends (12 cm each) under pick 0's own offset.
    heap = [placed(f"boxed_{k}", "parcel", first + [0.0, 0.0, 0.07 + 0.12 * k], [0, 90, 0])
            for k in range(2)]
    scenario = dc.replace(default_scenario.scenario, clutter=None, objects=[
        *heap, placed("held", "parcel", [0.0, -0.5, 0.03])])
    loaded = dc.replace(default_scenario, scenario=scenario)
    scene = build_station(loaded).scene
    dut = PickSequencer(scene, loaded, loaded.scenario.sequencer)
    plant_context = scene.plant.CreateDefaultContext()
    X_WO = RigidTransform([0.0, -0.5, 0.03])
    scene.plant.SetFreeBodyPose(plant_context, scene.objects["held"], X_WO)
    poses = list(scene.plant.get_body_poses_output_port().Eval(plant_context))
    frame = scene.tool_frame
    X_WT = X_WO @ RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.0, 0.0, 0.025])
    poses[int(frame.body().index())] = X_WT @ frame.GetFixedPoseInBodyFrame().inverse()
    p_drop = np.array(dut.transitions.drop_point(PickPlan(target="held"),
                                                 _reading(poses, np.zeros(7))))
    # Not over the heap (pick 0's offset), but over the next offset in turn.
    p_X = X_WX.inverse().multiply(p_drop)
    np.testing.assert_allclose(p_X[:2], [offsets[1].x, offsets[1].y], atol=1e-9)


def test_an_item_without_a_clear_grasp_is_put_aside_tried_again_after_a_pick_and_reported(
        default_scenario):
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    blocked = "the tool would come within -3 mm of the bin or the clutter"

    # The highest item first; its approach does not start: put aside, no record.
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    assert dut.target_object_output.Eval(context) == "high_can"
    run(ControllerStatus(phase="stopped", message=blocked, fault="no_clear_grasp"), "high_can")
    assert dut.report_output.Eval(context) == ()
    assert dut.skipped_output.Eval(context) == (("high_can", blocked),)
    run(ControllerStatus(phase="home"), "")
    # Nothing has been picked since: the other item in the bin is next...
    assert dut.target_object_output.Eval(context) == "low_can"
    # ...and fails in an ordinary way (a record: the bin may have changed).
    run(ControllerStatus(phase="stopped", message="QP failed", fault="fault"), "low_can")
    record, = dut.report_output.Eval(context)
    assert record.object == "low_can" and record.outcome == "QP failed"
    run(ControllerStatus(phase="home"), "")
    # Then the item put aside is tried again; put aside again, with nothing else left to
    # pick, the sequence ends and reports it as not attempted, with the reason.
    assert dut.target_object_output.Eval(context) == "high_can"
    run(ControllerStatus(phase="stopped", message=blocked, fault="no_clear_grasp"), "high_can")
    run(ControllerStatus(phase="home"), "")
    assert dut.done_output.Eval(context)[0] == 1.0
    assert dut.skipped_output.Eval(context) == (("high_can", blocked),)
    assert len(dut.report_output.Eval(context)) == 1


def test_an_approach_that_stalls_is_tried_once_more_when_nothing_else_is_left(default_scenario):
    dut, context, config, run, _ = _driven_sequencer(default_scenario)

    def stall(name):  # an approach that gets to s = 0.4 and stops there
        run(ControllerStatus(phase="approach", s=0.4), name, 0.5)
        run(ControllerStatus(phase="approach", s=0.4), name, config.stall_time + 0.1)
        assert dut.phase(context) == "homing"
        run(ControllerStatus(phase="home"), "")

    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    assert dut.target_object_output.Eval(context) == "high_can"
    stall("high_can")  # put aside
    assert dut.target_object_output.Eval(context) == "low_can"
    run(ControllerStatus(phase="stopped", message="no clear grasp", fault="no_clear_grasp"),
        "low_can")  # put aside too: nothing but items put aside since is left
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "high_can"  # the stalled one again
    stall("high_can")  # its second stall fails the pick
    record, = dut.report_output.Eval(context)
    assert (record.object, record.outcome, record.retries) == (
        "high_can", "stalled in approach at s = 0.40", 1)
    # A pick has been recorded since low_can was put aside: it is tried again.
    assert dut.target_object_output.Eval(context) == "low_can"
    run(ControllerStatus(phase="stopped", message="no clear grasp", fault="no_clear_grasp"),
        "low_can")
    run(ControllerStatus(phase="home"), "")
    assert dut.done_output.Eval(context)[0] == 1.0
    assert dut.skipped_output.Eval(context) == (("low_can", "no clear grasp"),)


def test_an_approach_its_hard_rows_hold_still_is_given_up_early_and_aimed_elsewhere_next(
        default_scenario):
    # Seed 381: ball_1's approach crept to s = 0.90 against two binding clearance rows
    # and stood there until the watchdog, 5 s later; taken again it aimed at the same
    # grasp and stood there again.
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    assert dut.target_object_output.Eval(context) == "high_can"
    aimed = ControllerStatus(phase="approach", s=0.2, grasp_surface="top",
                             grasp_features=(0.0, 0.0))
    run(aimed, "high_can", 0.1)
    held = dc.replace(aimed, s=0.9, grasp_features=(0.01, 0.0), binding_rows=2)
    run(held, "high_can", 0.2)
    # Still without binding rows (waiting on something else) is not stuck...
    run(dc.replace(held, binding_rows=0), "high_can", config.stuck_time)
    assert dut.phase(context) == "approach"
    # ...held by them, it is, well before the watchdog.
    run(held, "high_can", 0.05)
    assert dut.phase(context) == "homing"
    assert dut.skipped_output.Eval(context) == (("high_can", "stuck in approach at s = 0.90"),)
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "low_can"
    assert dut.avoided_grasps_output.Eval(context) == ()
    run(ControllerStatus(phase="stopped", message="no clear grasp", fault="no_clear_grasp"),
        "low_can")
    run(ControllerStatus(phase="home"), "")
    # Taken again, its approach is told where the stuck one first aimed and stood.
    assert dut.target_object_output.Eval(context) == "high_can"
    assert set(dut.avoided_grasps_output.Eval(context)) == {("top", (0.0, 0.0)),
                                                           ("top", (0.01, 0.0))}


def test_an_approach_out_of_reach_where_the_arm_went_aims_elsewhere_when_taken_again(
        default_scenario):
    dut, context, config, run, _ = _driven_sequencer(default_scenario, dc.replace(
        default_scenario.scenario.sequencer, max_put_asides=0))
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    run(ControllerStatus(phase="approach", s=0.5, grasp_surface="side",
                         grasp_features=(0.3, 0.0)), "high_can", 0.1)
    run(ControllerStatus(phase="stopped", message="target out of reach: joint 4 stands at "
                         "its limit", fault="out_of_reach"), "high_can", 0.01)
    run(ControllerStatus(phase="home"), "")
    # Put aside, not failed (out of reach is a reason to leave an item); low_can's
    # pick then fails, stuck, and high_can is taken again, aimed elsewhere.
    assert dut.report_output.Eval(context) == ()
    assert dut.target_object_output.Eval(context) == "low_can"
    run(ControllerStatus(phase="approach", s=0.3, binding_rows=1), "low_can",
        config.stuck_time + 0.1)
    run(ControllerStatus(phase="home"), "")
    assert len(dut.report_output.Eval(context)) == 1
    assert dut.target_object_output.Eval(context) == "high_can"
    assert dut.avoided_grasps_output.Eval(context) == (("side", (0.3, 0.0)),)


def test_an_item_that_stalled_and_then_found_no_clear_grasp_is_not_taken_again_at_once(
        default_scenario):
    # Seed 330: envelope_3 stalled once, was taken again once nothing else was left and
    # found no clear grasp; counted still as stalled, it was taken again at once, and
    # again, until the time limit 58 s later.
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    no_clear_grasp = ControllerStatus(phase="stopped", message="no clear grasp",
                                      fault="no_clear_grasp")
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    assert dut.target_object_output.Eval(context) == "high_can"
    run(ControllerStatus(phase="approach", s=0.4), "high_can", 0.5)
    run(ControllerStatus(phase="approach", s=0.4), "high_can", config.stall_time + 0.1)
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "low_can"
    run(no_clear_grasp, "low_can")
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "high_can"  # the stalled one again
    run(no_clear_grasp, "high_can")
    run(ControllerStatus(phase="home"), "")
    # Neither would start in the same bin: the sequence ends, saying why.
    assert dut.done_output.Eval(context)[0] == 1.0
    assert set(dut.skipped_output.Eval(context)) == {("high_can", "no clear grasp"),
                                                     ("low_can", "no clear grasp")}


def test_an_approach_that_loses_its_moving_target_is_put_aside_and_taken_again(
        default_scenario):
    # The arm fell behind its trajectory (a pushed item moved faster than the motion
    # followed): the item is approached again from home, after the others; a second
    # loss fails the pick.
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    lost = ControllerStatus(phase="stopped", fault="lost_track", message=(
        "the arm cannot follow the trajectory (tool 0.101 m from f(s, chi))"))
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    assert dut.target_object_output.Eval(context) == "high_can"
    run(ControllerStatus(phase="approach", s=0.3), "high_can", 0.5)
    run(lost, "high_can")
    assert dut.phase(context) == "homing" and dut.report_output.Eval(context) == ()
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "low_can"  # the other one first
    run(ControllerStatus(phase="stopped", message="no clear grasp", fault="no_clear_grasp"),
        "low_can")
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "high_can"  # then again
    run(ControllerStatus(phase="approach", s=0.3), "high_can", 0.5)
    run(lost, "high_can")
    record, = dut.report_output.Eval(context)
    assert (record.object, record.success, record.retries) == ("high_can", False, 1)
    assert record.outcome.startswith("the arm cannot follow the trajectory")


@pytest.mark.parametrize("over_bin", [True, False])
def test_an_item_lost_over_the_bin_is_put_aside_and_taken_again_one_lost_beyond_it_fails(
        default_scenario, over_bin):
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    assert dut.target_object_output.Eval(context) == "high_can"
    dut.seal_input.FixValue(context, [1.0])
    dut.held_object_input.FixValue(context, AbstractValue.Make("high_can"))
    run(ControllerStatus(phase="at_grasp", s=1.0), "high_can", 0.1)
    run(ControllerStatus(phase="depart", s=0.05), "high_can", config.seal_time + 0.1)
    assert dut.phase(context) == "depart"
    if not over_bin:  # on its way to the box, beyond the bin's +y wall (y = -0.37)
        poses = list(dut.body_poses_input.Eval(context))
        index = int(dut.transitions.items.bodies["high_can"])
        poses[index] = RigidTransform(poses[index].rotation(), [-0.1, -0.2, 0.4])
        dut.body_poses_input.FixValue(context, AbstractValue.Make(poses))
    dut.held_object_input.FixValue(context, AbstractValue.Make(""))
    run(ControllerStatus(phase="depart", s=0.06), "high_can")
    assert dut.phase(context) == "homing"
    if not over_bin:
        record, = dut.report_output.Eval(context)
        assert (record.object, record.success) == ("high_can", False)
        assert record.outcome == "lost during depart"
        return
    assert dut.report_output.Eval(context) == ()
    assert dut.skipped_output.Eval(context) == (("high_can", "lost during depart"),)
    # The next pick is another item; then the lost one again, a last time.
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "low_can"
    run(ControllerStatus(phase="stopped", message="QP failed", fault="fault"), "low_can")
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "high_can"


def test_a_depart_that_stands_at_a_joint_limit_lets_the_item_fall_back_and_takes_it_again(
        default_scenario):
    # The controller stops a depart that stands at a joint's limit half a second after
    # it stops there: over the bin, the item is let go and put aside like one whose
    # depart stalled, not failed at once, and not after the watchdog's 5 s.
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    dut.seal_input.FixValue(context, [1.0])
    dut.held_object_input.FixValue(context, AbstractValue.Make("high_can"))
    run(ControllerStatus(phase="at_grasp", s=1.0, grasp_surface="side",
                         grasp_features=(1.2, 0.0)), "high_can", 0.1)
    run(ControllerStatus(phase="depart", s=0.05), "high_can", config.seal_time + 0.1)
    message = "stalled in depart at s = 0.13: joint 4 stands at its limit"
    run(ControllerStatus(phase="stopped", s=0.13, message=message, fault=DEPART_AT_LIMIT),
        "high_can")
    assert dut.phase(context) == "homing"
    assert dut.suction_on_output.Eval(context)[0] == 0.0
    assert dut.report_output.Eval(context) == ()
    assert dut.skipped_output.Eval(context) == (("high_can", message),)
    # Taken again (nothing else is left), it is not taken where the arm cannot lift it.
    run(ControllerStatus(phase="home"), "")
    run(ControllerStatus(phase="stopped", message="no clear grasp", fault="no_clear_grasp"),
        "low_can")
    run(ControllerStatus(phase="home"), "")
    assert dut.target_object_output.Eval(context) == "high_can"
    assert dut.avoided_grasps_output.Eval(context) == (("side", (1.2, 0.0)),)


def test_a_target_the_pose_estimator_never_reports_is_recorded_not_waited_for(
        default_scenario):
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    assert dut.phase(context) == "locate" and dut.target_object_output.Eval(context) == \
        "high_can"
    run(ControllerStatus(phase="hold"), "", config.stall_time - 0.2)
    assert dut.phase(context) == "locate"  # still waiting for the estimate
    run(ControllerStatus(phase="hold"), "", 0.5)
    record, = dut.report_output.Eval(context)
    assert (record.object, record.success, record.outcome) == (
        "high_can", False, "not located by the pose estimator")


def _place_point_of(default_scenario, boxed, X_WO, X_OT):
    """The place point of a sequencer whose cup holds a parcel "held" at X_WO (the
    tool at X_WO X_OT) over a box holding the items `boxed`."""
    from ramo_drake.application.pick_plan import PickPlan

    scenario = dc.replace(default_scenario.scenario, clutter=None, objects=[
        *boxed, placed("held", "parcel", [0, -0.5, 0.03])])
    loaded = dc.replace(default_scenario, scenario=scenario)
    scene = build_station(loaded).scene
    dut = PickSequencer(scene, loaded, loaded.scenario.sequencer)
    plant_context = scene.plant.CreateDefaultContext()
    scene.plant.SetFreeBodyPose(plant_context, scene.objects["held"], X_WO)
    poses = list(scene.plant.get_body_poses_output_port().Eval(plant_context))
    frame = scene.tool_frame
    poses[int(frame.body().index())] = (X_WO @ X_OT
                                        @ frame.GetFixedPoseInBodyFrame().inverse())
    return np.array(dut.transitions.place_point(PickPlan(target="held"),
                                                _reading(poses, np.zeros(7))))


def _reading(poses, q):
    """What a sequencer reads with the bodies at `poses` and the arm still at `q`."""
    from ramo_drake.application.pick_transitions import SequencerReading

    return SequencerReading(0.0, ControllerStatus(), "", "", poses, q, np.zeros(7))


@pytest.mark.parametrize("held_at, lands_on", [
    ((-0.07, 0.56), "parcel"),  # over the parcel already in the box
    ((0.09, 0.55), "floor"),  # beside it
])
def test_a_held_item_is_placed_a_few_centimetres_above_what_is_in_the_box(
        default_scenario, held_at, lands_on):
    # Dropped from 27 cm above the rim, items fell some 45 cm at 3 m/s and a few
    # bounced out of the box. The place lowers the cup straight down until the held
    # item's lowest point is place_clearance above what lies under it.
    config = default_scenario.scenario.sequencer
    X_WX, half = container_interior(default_scenario.scenario.workcell.box)
    floor, rim = X_WX.translation()[2], X_WX.translation()[2] + 2 * half[2]
    # The held parcel flat (5 cm thick) on the cup, 27 cm above the rim.
    X_WO = RigidTransform([held_at[0], held_at[1], rim + config.drop_height - 0.03])
    X_OT = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.0, 0.0, 0.025])
    X_WT = X_WO @ X_OT
    p_place = _place_point_of(default_scenario, [placed("boxed", "parcel",
                                                        [-0.08, 0.55, 0.035])], X_WO, X_OT)
    np.testing.assert_allclose(p_place[:2], X_WT.translation()[:2])  # straight down
    below = floor + (0.05 if lands_on == "parcel" else 0.0)
    wanted = X_WT.translation()[2] - (X_WO.translation()[2] - 0.025 - below
                                      - config.place_clearance)
    assert p_place[2] == pytest.approx(max(wanted, rim - config.place_max_depth))
    if lands_on == "parcel":  # the parcel's top 5 cm above the floor: not the depth cap
        assert p_place[2] == pytest.approx(wanted)
    # A cup already low is never raised.
    assert p_place[2] <= X_WT.translation()[2]


def test_a_held_item_that_hangs_over_a_wall_is_moved_in_before_it_is_placed(default_scenario):
    # Seed 342: an envelope whose hold had turned from the one the drop point was
    # chosen for hung over the box's +y wall; lowered, it came to rest on the rim.
    from ramo_drake.application.drop_points import DROP_WALL_CLEARANCE

    X_WX, half = container_interior(default_scenario.scenario.workcell.box)
    # The parcel (12 x 8 cm) turned a quarter: 6 cm of it along the box's y, its
    # centre 12 cm from the box's centre towards the +y wall (15 cm away).
    X_WO = RigidTransform(RollPitchYaw(0, 0, np.pi / 2),
                          X_WX.translation() + [0.02, 0.12, 2 * half[2] + 0.2])
    X_OT = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.03, 0.0, 0.025])
    p_place = _place_point_of(default_scenario, [], X_WO, X_OT)
    shift = p_place[:2] - (X_WO @ X_OT).translation()[:2]
    # In along y until its 6 cm half length is DROP_WALL_CLEARANCE inside the wall.
    wanted = half[1] - 0.06 - DROP_WALL_CLEARANCE - 0.12
    np.testing.assert_allclose(shift, [0.0, wanted], atol=1e-9)


def _driven_sequencer(default_scenario, config=None):
    """A sequencer over ITEMS at rest (with `config`, or the scenario's), its context,
    config, run(status, estimated, duration) that advances it with the controller
    status and the estimated object given, and its simulator."""
    scenario = dc.replace(default_scenario.scenario, objects=ITEMS, clutter=None)
    loaded = dc.replace(default_scenario, scenario=scenario)
    station = build_station(loaded)
    config = config or loaded.scenario.sequencer
    dut = PickSequencer(station.scene, loaded, config)
    context = dut.CreateDefaultContext()
    plant = station.scene.plant
    poses = plant.get_body_poses_output_port().Eval(plant.CreateDefaultContext())
    dut.body_poses_input.FixValue(context, AbstractValue.Make(poses))
    dut.robot_state_input.FixValue(context, np.zeros(14))
    dut.seal_input.FixValue(context, [0.0])
    dut.held_object_input.FixValue(context, AbstractValue.Make(""))
    simulator = Simulator(dut, context)

    def run(status, estimated, duration=0.05):
        dut.controller_status_input.FixValue(context, AbstractValue.Make(status))
        dut.estimated_object_input.FixValue(context, AbstractValue.Make(estimated))
        simulator.AdvanceTo(context.get_time() + duration)

    return dut, context, config, run, simulator


def test_an_arm_that_cannot_get_home_ends_the_sequence_saying_why(default_scenario):
    # Put aside for now (out of reach), the arm homes; stopped on its way, the run ends,
    # and the items left say why rather than that nothing more was to be picked.
    dut, context, config, run, _ = _driven_sequencer(default_scenario)
    run(ControllerStatus(phase="hold"), "", config.start_after + 0.05)
    target = dut.target_object_output.Eval(context)
    run(ControllerStatus(phase="approach", s=0.1), target, 0.02)
    run(ControllerStatus(phase="stopped", message="target out of reach", fault="out_of_reach"),
        target, 0.01)
    run(ControllerStatus(phase="homing"), "", 0.1)
    assert dut.phase(context) == "homing" and dut.end_reason(context) == ""
    blocked = "the arm cannot get home clear of the point cloud: held for 2.0 s"
    run(ControllerStatus(phase="stopped", message=blocked, fault="fault"), "", 0.2)
    assert dut.phase(context) == "finished"
    assert dut.end_reason(context) == f"the arm could not get home: {blocked}"
