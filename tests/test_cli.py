"""The command line: simulate writes a replay, diagram an SVG, settle a snapshot."""

import base64
import re

import pytest

from ramo_drake.cell.scene import clutter_drop_poses
from ramo_drake.cli import main
from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario


def _replay_payload(path) -> bytes:
    """The scene commands a Meshcat replay carries (base64 blobs in the HTML)."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)",
                       path.read_text())
    return b"".join(base64.b64decode(blob) for blob in blobs)


def test_simulate_writes_a_replay_of_the_scene(tmp_path, capsys, scenario_file):
    replay = tmp_path / "replay.html"
    hold = scenario_file("command: pick_and_place", "command: hold")
    assert main(["simulate", "--scenario", str(hold), "--no-live", "--duration", "0.3",
                 "--replay", str(replay)]) == 0
    payload = _replay_payload(replay)
    for name in [b"iiwa_link_7", b"suction_tool", b"bin_wall_+x", b"box_floor", b"floor"]:
        assert name in payload, name
    for pose in clutter_drop_poses(load_scenario(DEFAULT_SCENARIO)):
        assert pose.name.encode() in payload, pose.name
    assert b"animation" in payload  # the recording, not just the final frame
    assert b"/Cameras/default" in payload  # the viewer opens on the cell
    out = capsys.readouterr().out
    assert "Replay:" in out and "Simulated 0.3 s" in out


def test_the_main_job_writes_its_report_and_a_replay_of_the_application(tmp_path, capsys):
    # The default scenario for its first 4 s: the settle time and the first approach.
    import json

    report, replay = tmp_path / "report.json", tmp_path / "replay.html"
    assert main(["simulate", "--no-live", "--seed", "0", "--duration", "4", "--report",
                 str(report), "--replay", str(replay)]) == 0
    summary = json.loads(report.read_text())["summary"]
    assert summary["simulated_s"] == pytest.approx(4.0) and summary["realtime_rate"] > 0
    payload = _replay_payload(replay)
    # The arm, the cloud and the controller's drawings are in the replay.
    for name in [b"iiwa_link_7", b"/cloud/0", b"/ramo/trajectory/", b"/ramo/virtual_tools/"]:
        assert name in payload, name
    assert "Report:" in capsys.readouterr().out


def test_diagram_renders_svg(tmp_path):
    svg = tmp_path / "station.svg"
    assert main(["diagram", "-o", str(svg)]) == 0
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    for name in ["ramo_simulation", "ramo_station", "plant", "scene_graph",
                 "gravity_compensation", "robot_desired_state", "reactive_controller",
                 "pick_sequencer", "suction_gripper", "point_cloud_source"]:
        assert name in text, name


def test_settle_writes_a_loadable_snapshot_and_never_overwrites(tmp_path, capsys):
    snapshot = tmp_path / "snapshot.yaml"
    assert main(["settle", "--seed", "4", "-o", str(snapshot)]) == 0
    loaded = load_scenario(snapshot)
    assert loaded.scenario.clutter is None
    assert len(loaded.scenario.objects) == 5
    before = snapshot.read_text()
    assert main(["settle", "-o", str(snapshot)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert snapshot.read_text() == before


def test_seed_without_clutter_is_refused(tmp_path, capsys):
    snapshot = tmp_path / "snapshot.yaml"
    assert main(["settle", "-o", str(snapshot)]) == 0
    assert main(["simulate", "--scenario", str(snapshot), "--seed", "3", "--no-live"]) == 2
    assert "--seed given, but the scenario has no clutter" in capsys.readouterr().err


@pytest.mark.parametrize("duration", ["0", "-1"])
def test_non_positive_duration_is_refused(capsys, duration):
    assert main(["simulate", "--no-live", "--duration", duration]) == 2
    assert "--duration: expected a positive number" in capsys.readouterr().err


def test_approach_scenario_replay_shows_trajectory_virtual_tools_surface_and_cloud(
        tmp_path, capsys):
    replay = tmp_path / "approach.html"
    scenario = DEFAULT_SCENARIO.parent / "approach.yaml"
    assert main(["simulate", "--scenario", str(scenario), "--no-live", "--duration", "1.0",
                 "--replay", str(replay)]) == 0
    payload = _replay_payload(replay)
    for path in [b"/ramo/trajectory/0", b"/ramo/virtual_tools/0/0", b"/ramo/surfaces/",
                 b"/cloud/0", b"/cloud/5"]:
        assert path in payload, path
    out = capsys.readouterr().out
    assert "controller: approach" in out and "grasp point on can side" in out
