"""Demonstrations made in the simulated cell, and the commands that learn from them."""

import numpy as np
import pytest
from pydrake.geometry import StartMeshcat
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve

from ramo_drake.application.recording import (cell_demo_geometry, home_tool_pose,
                                              teleop_commander)
from ramo_drake.cell.simulation import build_simulation
from ramo_drake.cell.station import make_robot_plant
from ramo_drake.cli import main
from ramo_drake.config.scenario import MODELS_DIR
from ramo_drake.learning.demonstrations import load_demonstration
from ramo_drake.learning.motion_model import MotionModel
from ramo_drake.learning.synthetic_demos import DemoGeometry

APPROACH_DEMOS = sorted(str(p) for p in (MODELS_DIR / "demos" / "approach").glob("*.csv"))


def test_shipped_demonstrations_are_for_the_shipped_cell(default_scenario):
    assert cell_demo_geometry(default_scenario) == DemoGeometry()
    start = np.array(DemoGeometry().approach_start)
    assert np.linalg.norm(home_tool_pose(default_scenario).translation() - start) < 1e-3


def test_every_corner_target_is_reachable_with_the_cup_down(default_scenario):
    plant = make_robot_plant(default_scenario)
    tool = plant.GetFrameByName(default_scenario.scenario.robot.tool_frame)
    for corner, p_WT in enumerate(DemoGeometry().corner_targets()):
        ik = InverseKinematics(plant)
        ik.AddPositionConstraint(tool, [0, 0, 0], plant.world_frame(), p_WT - 1e-4, p_WT + 1e-4)
        ik.AddAngleBetweenVectorsConstraint(tool, [0, 0, 1], plant.world_frame(), [0, 0, -1],
                                            0.0, np.radians(1))
        ik.get_mutable_prog().SetInitialGuess(ik.q(), plant.GetPositions(
            plant.CreateDefaultContext()))
        assert Solve(ik.prog()).is_success(), f"corner {corner} at {p_WT}"


def test_simulate_records_the_tool_trajectory(tmp_path, capsys, scenario_file):
    demo_path = tmp_path / "hold.csv"
    hold = scenario_file("command: pick_and_place", "command: hold")
    args = ["simulate", "--scenario", str(hold), "--no-live", "--duration", "0.5",
            "--record-demo", str(demo_path)]
    assert main(args) == 0
    demo = load_demonstration(demo_path)
    assert demo.t[0] == 0.0 and demo.t[-1] == pytest.approx(0.5)
    assert np.ptp(demo.p_WT, axis=0).max() < 1e-3  # the arm held still
    np.testing.assert_allclose(demo.p_WT[0], DemoGeometry().approach_start, atol=1e-3)
    assert demo.quat_WT is not None
    before = demo_path.read_text()
    assert main(args) == 2  # never overwritten
    assert "exists already" in capsys.readouterr().err
    assert demo_path.read_text() == before


def test_teleoperation_drives_the_tool_and_records_it(default_scenario):
    meshcat = StartMeshcat()
    run = build_simulation(default_scenario, meshcat=meshcat,
                           commander=teleop_commander(default_scenario), record_tool_period=0.01)
    run.simulator.Initialize()
    run.simulator.AdvanceTo(0.3)
    start = run.tool_pose().translation()
    np.testing.assert_allclose(start, DemoGeometry().approach_start, atol=2e-3)
    target = np.array([0.1, -0.45, 0.40])
    for axis, value in zip("xyz", target):  # as a user would move the sliders
        meshcat.SetSliderValue(axis, value)
    run.simulator.AdvanceTo(3.0)
    assert np.linalg.norm(run.tool_pose().translation() - target) < 5e-3
    assert run.tool_pose().rotation().matrix()[:, 2] @ [0, 0, -1] > np.cos(np.radians(2))
    demo = run.recorded_demonstration()
    assert np.linalg.norm(demo.p_WT[0] - start) < 2e-3
    assert np.linalg.norm(demo.p_WT[-1] - target) < 5e-3


def test_learn_writes_model_and_plot_and_refuses_to_overwrite(tmp_path, capsys):
    model_path, plot_path = tmp_path / "approach_model.npz", tmp_path / "approach_model.png"
    assert main(["learn", *APPROACH_DEMOS, "-k", "2", "-o", str(model_path),
                 "--plot", str(plot_path)]) == 0
    model = MotionModel.load(model_path)
    assert model.n_components == 2 and model.kind == "approach"
    assert plot_path.read_bytes().startswith(b"\x89PNG")
    saved = model_path.read_bytes()
    assert main(["learn", *APPROACH_DEMOS, "-o", str(model_path)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert model_path.read_bytes() == saved
    assert main(["learn", *APPROACH_DEMOS, "-k", "3", "-o", str(model_path), "--force"]) == 0
    assert MotionModel.load(model_path).n_components == 3


def test_learn_refuses_a_malformed_demonstration(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y\n0,0,0\n1,1,1\n")
    assert main(["learn", APPROACH_DEMOS[0], str(bad), "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "z" in err
    assert not (tmp_path / "m.npz").exists()


def test_synthesize_demos_writes_a_set_and_never_overwrites(tmp_path, capsys):
    out = tmp_path / "demos"
    assert main(["synthesize-demos", "--kind", "depart", "--per-corner", "1", "-o", str(out)]) == 0
    assert len(list(out.glob("depart_c*_0.csv"))) == 8
    assert main(["synthesize-demos", "--kind", "depart", "--per-corner", "1", "-o", str(out)]) == 2
    assert "exists already" in capsys.readouterr().err
