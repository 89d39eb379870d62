"""The pick sequencer's choice of target, as a unit (the whole sequence runs in
test_application.py)."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator

from helpers import placed
from ramo_drake.controller import ControllerStatus
from ramo_drake.sequencer import PickSequencer
from ramo_drake.station import build_station

ITEMS = [placed("low_can", "can", [0.1, -0.6, 0.053], [90, 0, 0]),
         placed("high_can", "can", [-0.1, -0.45, 0.08]),
         placed("boxed", "parcel", [0.0, 0.55, 0.035])]  # already in the box


@pytest.mark.parametrize("target, expected", [("", "high_can"), ("low_can", "low_can"),
                                              ("boxed", "high_can")])
def test_target_is_the_named_item_or_the_highest_left_in_the_bin(default_scenario, target,
                                                                 expected):
    scenario = dc.replace(default_scenario.scenario, objects=ITEMS, clutter=None,
                          task=dc.replace(default_scenario.scenario.task, target=target))
    loaded = dc.replace(default_scenario, scenario=scenario)
    station = build_station(loaded)
    dut = PickSequencer(station.scene, loaded)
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
    assert dut.target_object_output.Eval(context) == expected
    # Until the pose estimator reports that item, the arm is only told to hold.
    assert dut.task_command_output.Eval(context) == "hold"
    assert dut.suction_on_output.Eval(context)[0] == 0.0


@pytest.mark.parametrize("stuck_in", ["approach", "depart"])
def test_a_motion_that_stops_making_progress_is_given_up_and_the_item_let_go(
        default_scenario, stuck_in):
    scenario = dc.replace(default_scenario.scenario, objects=ITEMS, clutter=None)
    loaded = dc.replace(default_scenario, scenario=scenario)
    station = build_station(loaded)
    config = loaded.scenario.sequencer
    dut = PickSequencer(station.scene, loaded, config)
    context = dut.CreateDefaultContext()
    plant = station.scene.plant
    poses = plant.get_body_poses_output_port().Eval(plant.CreateDefaultContext())
    dut.body_poses_input.FixValue(context, AbstractValue.Make(poses))
    dut.robot_state_input.FixValue(context, np.zeros(14))
    dut.seal_input.FixValue(context, [1.0])
    dut.estimated_object_input.FixValue(context, AbstractValue.Make("high_can"))
    held = "high_can" if stuck_in == "depart" else ""
    dut.held_object_input.FixValue(context, AbstractValue.Make(held))

    def status(s):
        phase = "at_grasp" if held and dut.phase(context) == "approach" else stuck_in
        dut.controller_status_input.FixValue(
            context, AbstractValue.Make(ControllerStatus(phase=phase, s=s)))

    simulator = Simulator(dut, context)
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
    record, = dut.report_output.Eval(context)
    assert record.object == "high_can" and not record.success
    assert record.outcome == f"stalled in {stuck_in} at s = 0.30"
    assert dut.phase(context) == "homing"
    assert dut.suction_on_output.Eval(context)[0] == 0.0  # a held item is let go
