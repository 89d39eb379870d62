"""The trajectory generator owns the learned models: it hands the controller the model
of the commanded motion and predicts the trajectory the controller follows; the
controller refuses a model its program was not made for, and says so when none
comes."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator

from ramo_drake.application.bench_controller import bin_cloud
from ramo_drake.cell.scene import container_interior
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import MODELS_DIR
from ramo_drake.control.controller import ReactiveController
from ramo_drake.control.obstacle_field import build_obstacle_field
from ramo_drake.control.trajectory_generator import MotionState, TrajectoryGenerator
from ramo_drake.learning.demonstrations import load_demonstrations
from ramo_drake.learning.motion_model import MotionModel


@pytest.fixture(scope="module")
def generator(default_scenario):
    return TrajectoryGenerator(default_scenario)


def test_the_commanded_motion_gets_its_model_and_the_followed_path_is_predicted(generator):
    context = generator.CreateDefaultContext()
    models = generator.models
    for command, motion in [("approach", "approach"), ("depart", "depart"),
                            ("hold", "approach"), ("home", "approach")]:
        generator.task_command_input.FixValue(context, command)
        assert generator.motion_model_output.Eval(context) is models[motion], command
    chi = np.linspace(-1.0, 1.0, models["depart"].n_components)
    generator.motion_input.FixValue(context, MotionState(phase="depart", chi=chi))
    np.testing.assert_array_equal(generator.trajectory_output.Eval(context),
                                  models["depart"].evaluate(np.linspace(0, 1, 50), chi).T)
    generator.motion_input.FixValue(context, MotionState(phase="at_grasp", chi=chi))
    assert generator.trajectory_output.Eval(context).shape == (3, 0)
    # A planned motion (the sense-plan-act baseline's) has no latent values: no drawing.
    generator.motion_input.FixValue(context, MotionState(phase="approach"))
    assert generator.trajectory_output.Eval(context).shape == (3, 0)


def _first_status(loaded, models, model=None):
    """The controller's status after a few ticks of an approach to a lying can, with
    `model` on its motion_model input (None: unconnected)."""
    dut = ReactiveController(loaded, models)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    X_WI, _ = container_interior(loaded.scenario.workcell.bin)
    X_WO = X_WI @ RigidTransform(RollPitchYaw(np.pi / 2, 0, 0.3), [0.08, 0.0, 0.033])
    dut.obstacle_field_input.FixValue(context, build_obstacle_field(
        bin_cloud(loaded, 5000), loaded.catalog, "can", X_WO.GetAsMatrix4(),
        dut.config.target_margin, departing=False))
    dut.robot_state_input.FixValue(context, np.concatenate([dut._kin.home_q, np.zeros(7)]))
    dut.X_WO_input.FixValue(context, X_WO)
    dut.target_type_input.FixValue(context, "can")
    dut.task_command_input.FixValue(context, "approach")
    if model is not None:
        dut.motion_model_input.FixValue(context, model)
    simulator.AdvanceTo(0.05)
    return dut.status_output.Eval(context)


def test_the_controller_follows_the_model_it_is_given_and_refuses_one_of_another_size(
        default_scenario, generator):
    models = generator.models
    assert _first_status(default_scenario, models, models["approach"]).phase == "approach"
    k = models["approach"].n_components
    demos = load_demonstrations(sorted((MODELS_DIR / "demos" / "approach").glob("*.csv")))
    smaller = MotionModel.fit(demos, n_components=k - 1, kind="approach")
    status = _first_status(default_scenario, models, smaller)
    assert status.phase == "stopped", status
    assert (f"the approach model on the motion_model input has {k - 1} latent variables; "
            f"the approach program was made for {k}") in status.message
    status = _first_status(default_scenario, models, None)
    assert status.phase == "stopped" and "motion_model input is not connected" in status.message


def test_a_controller_without_a_model_of_each_motion_is_refused(default_scenario, generator):
    with pytest.raises(RamoInputError, match=r"no model of \['depart'\]"):
        ReactiveController(default_scenario, {"approach": generator.models["approach"]})
