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
