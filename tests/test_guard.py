"""A simulation that diverges ends with what was seen: a report, one line, exit code 3."""

import dataclasses as dc
import json

import numpy as np
import pytest
from pydrake.multibody.math import SpatialVelocity

from ramo_drake.application.report import run_pick_and_place
from ramo_drake.cell.guard import EXIT_DIVERGED, SimulationDiverged
from ramo_drake.cell.simulation import build_simulation, simulate
from ramo_drake.cli import main
from tests.helpers import placed


@pytest.fixture(scope="module")
def one_can(default_scenario):
    scenario = default_scenario.scenario
    x, y, _ = scenario.workcell.bin.X_WC.translation
    return dc.replace(default_scenario, scenario=dc.replace(
        scenario, clutter=None, objects=[placed("can", "can", [x, y, 0.06], (90, 0, 0))],
        sequencer=dc.replace(scenario.sequencer, start_after=0.2)))


def test_a_non_finite_state_is_named_with_its_body(one_can):
    run = build_simulation(one_can)
    run.simulator.Initialize()
    context = run.plant_context
    assert run.guard.check(context) is None
    body = run.station.scene.objects["can"]
    # As a step that went wrong leaves it (Drake's SetPositions refuses NaN).
    context.get_mutable_discrete_state_vector().SetAtIndex(
        body.floating_positions_start() + 5, np.nan)
    divergence = run.guard.check(context)
    assert divergence.body == "can" and "not finite" in divergence.what


def test_an_item_thrown_out_of_the_cell_stops_the_simulation_at_once(one_can):
    run = build_simulation(one_can)
    run.simulator.Initialize()
    scene = run.station.scene  # an absurd push: 40 m/s up
    scene.plant.SetFreeBodySpatialVelocity(run.plant_context, scene.objects["can"],
                                           SpatialVelocity(w=[0, 0, 0], v=[0, 0, 40.0]))
    with pytest.raises(SimulationDiverged, match=r"diverged at t = 0.00\d s: can: moves at "
                                                 r"\d+ m/s, above the bound of 10 m/s"):
        run.advance_to(1.0)
    assert run.simulator.get_context().get_time() < 0.01  # stopped at the first step


def test_a_run_that_diverges_mid_pick_reports_the_picks_so_far_and_why(one_can):
    def push(run, t):  # an absurd external push on the target during its approach
        if 1.0 <= t < 1.01:
            scene = run.station.scene
            scene.plant.SetFreeBodySpatialVelocity(run.plant_context, scene.objects["can"],
                                                   SpatialVelocity(w=[0, 0, 0], v=[0, 0, 40.0]))

    report, _ = run_pick_and_place(one_can, observer=push)
    summary = report["summary"]
    assert summary["outcome"] == "diverged"
    assert summary["diverged"]["body"] == "can"
    assert "moves at" in summary["diverged"]["what"]
    assert 1.0 <= summary["diverged"]["time"] <= 1.03
    assert [p["outcome"] for p in report["picks"]] == ["unfinished: the simulation diverged"]
    assert summary["simulated_s"] <= 1.03


def test_the_command_writes_the_report_prints_one_line_and_exits_3(tmp_path, capsys,
                                                                    scenario_file):
    # Items falling into the bin move at about 2 m/s: a bound of 0.5 m/s is crossed.
    path = scenario_file(append="divergence: {max_speed: 0.5}\n")
    report = tmp_path / "r.json"
    code = main(["simulate", "--scenario", str(path), "--no-live", "--report", str(report)])
    assert code == EXIT_DIVERGED
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert err[0].startswith("ramo-drake: stopped: the simulation diverged at t = ")
    assert "above the bound of 0.5 m/s" in err[0] and str(report) in err[0]
    written = json.loads(report.read_text())
    assert written["summary"]["outcome"] == "diverged" and written["picks"] == []


@pytest.mark.parametrize("command", ["settle", "simulate"])
def test_every_simulating_command_stops_the_same_way(tmp_path, capsys, scenario_file, command):
    path = scenario_file("command: pick_and_place", "command: hold",
                         append="divergence: {max_speed: 0.5}\n")
    extra = ["-o", str(tmp_path / "s.yaml")] if command == "settle" else ["--no-live"]
    assert main([command, "--scenario", str(path), *extra]) == EXIT_DIVERGED
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ramo-drake: stopped: the simulation diverged")
    assert not (tmp_path / "s.yaml").exists()


def test_a_bound_that_is_not_positive_is_refused(capsys, scenario_file):
    path = scenario_file(append="divergence: {max_angular_speed: -1.0}\n")
    assert main(["simulate", "--scenario", str(path), "--no-live"]) == 2
    assert "divergence.max_angular_speed: expected a positive number" in capsys.readouterr().err


def test_simulate_raises_rather_than_returning_a_diverged_run(one_can):
    loaded = dc.replace(one_can, scenario=dc.replace(one_can.scenario, divergence=dc.replace(
        one_can.scenario.divergence, min_z=-0.1, max_z=0.05)))  # the can starts above 5 cm
    with pytest.raises(SimulationDiverged, match="left the cell's bounds"):
        simulate(loaded, 0.1)


def test_items_already_in_the_box_stay_counted_when_another_diverges(one_can):
    # Two cans: the first is picked into the box; then the second, still in the bin,
    # is thrown (an absurd push) and the simulation diverges on it.
    scenario = one_can.scenario
    x, y, _ = scenario.workcell.bin.X_WC.translation
    two = dc.replace(one_can, scenario=dc.replace(scenario, objects=scenario.objects + [
        placed("other", "can", [x + 0.12, y + 0.08, 0.06], (90, 0, 0))]))
    state = {}

    def throw_other_once_one_is_picked(run, t):
        sequencer = run.diagram.GetSubsystemByName("pick_sequencer")
        context = sequencer.GetMyContextFromRoot(run.simulator.get_context())
        picked = [r for r in sequencer.report_output.Eval(context) if r.success]
        if picked and sequencer.phase(context) != "depart" and "thrown" not in state:
            state["thrown"] = t
            scene = run.station.scene
            scene.plant.SetFreeBodySpatialVelocity(run.plant_context, scene.objects["other"],
                                                   SpatialVelocity(w=[0, 0, 0], v=[0, 0, 40.0]))

    report, _ = run_pick_and_place(two, observer=throw_other_once_one_is_picked)
    assert report["summary"]["outcome"] == "diverged"
    assert report["summary"]["diverged"]["body"] == "other"
    first = report["picks"][0]
    assert first["success"] and first["outcome"] == "in the box", first
    assert report["summary"]["picked"] == 1
