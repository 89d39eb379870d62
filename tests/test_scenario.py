"""Scenario loading: the default loads, and each kind of bad input is refused clearly."""

import shutil

import pytest

from ramo_drake.cli import main
from ramo_drake.config.catalog import BoxShape, CylinderShape, EnvelopeShape, SphereShape
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import MODELS_DIR, load_scenario, with_seed


def test_default_scenario_loads_with_every_primitive(default_scenario):
    scenario = default_scenario.scenario
    assert scenario.clutter.count == 5
    assert len(scenario.cameras) == 2
    shapes = {type(t.shape) for t in default_scenario.catalog.types.values()}
    assert shapes == {CylinderShape, BoxShape, SphereShape, EnvelopeShape}
    assert default_scenario.resolve(scenario.robot.model, "robot.model").is_file()


def test_seed_override_copies(default_scenario):
    reseeded = with_seed(default_scenario, 7)
    assert reseeded.scenario.clutter.seed == 7
    assert default_scenario.scenario.clutter.seed == 0


def _refused(capsys, path, *extra):
    """Runs `simulate` on `path`; returns stderr after checking the exit code is 2."""
    assert main(["simulate", "--scenario", str(path), "--no-live", *extra]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("old, new, expected", [
    ("simulation_duration: 2.0", "simulation_duraton: 2.0",
     "simulation_duraton: unknown field"),
    ("  seed: 0", "  seed: zero", "clutter.seed: expected an integer, got 'zero'"),
    ("  seed: 0", "  seed: 1.5", "clutter.seed: expected an integer, got 1.5"),
    ("types: [can, parcel, envelope, can, ball]", "types: [can, teapot]",
     "clutter.types[1]: unknown object type 'teapot'"),
    ("inner_size: [0.40, 0.30, 0.18]", "inner_size: [0.40, -0.30, 0.18]",
     "workcell.bin.inner_size: expected 3 positive edge lengths"),
    ("model: package://ramo_drake/iiwa14_primitive.sdf",
     "model: package://ramo_drake/iiwa7.sdf",
     "robot.model: model file 'package://ramo_drake/iiwa7.sdf' not found"),
    ("tool_model: package://ramo_drake/suction_tool.sdf", "tool_model: tools/cup.sdf",
     "robot.tool_model: model file 'tools/cup.sdf' not found"),
    ("home_q_deg: [-90.0, -8.463, 0.0, -73.221, 0.0, 115.241, 0.0]",
     "home_q_deg: [-90.0, 9.39, 0.0, -62.93, 0.0, 107.63]",
     "robot.home_q_deg: expected 7 values"),
    ("home_q_deg: [-90.0, -8.463, 0.0, -73.221, 0.0, 115.241, 0.0]",
     "home_q_deg: [-90.0, 9.39, 0.0, -62.93, 0.0, 127.63, 0.0]",
     "robot.home_q_deg[5]: 127.63 deg is outside the joint limits"),
    ("  time_limit: 120.0", "  time_limit: 120.0\n  drop_offsets: [{x: 0.0}, {x: 0.2, y: 0}]",
     "sequencer.drop_offsets[1]: (0.2, 0.0) is outside the box"),
    ("  time_limit: 120.0", "  time_limit: 120.0\n  drop_offsets: []",
     "sequencer.drop_offsets: expected one or more offsets"),
    ("  time_limit: 120.0", "  time_limit: 120.0\n  stall_time: -1",
     "sequencer.stall_time: expected a positive number of seconds, got -1"),
    ("  time_limit: 120.0", "  time_limit: 120.0\n  place_clearance: -0.01",
     "sequencer.place_clearance: expected a distance >= 0 m above the box's contents"),
    ("item_mesh_resolution: 0.02", "item_mesh_resolution: 0",
     "item_mesh_resolution: expected a positive number of metres, got 0"),
])
def test_bad_scenario_is_refused_naming_the_field(capsys, scenario_file, old, new, expected):
    err = _refused(capsys, scenario_file(old, new))
    assert expected in err
    assert "scenario.yaml" in err


def test_unknown_object_type_in_explicit_objects(capsys, scenario_file):
    path = scenario_file(append=(
        "objects:\n  - name: thing\n    type: teapot\n"
        "    X_WO: {translation: [0, -0.5, 0.1]}\n"))
    assert "objects[0].type: unknown object type 'teapot'; expected one of" in _refused(
        capsys, path)


def test_non_positive_dimension_in_catalog(capsys, scenario_file, tmp_path):
    catalog = tmp_path / "catalog.yaml"
    text = (MODELS_DIR / "object_types.yaml").read_text()
    catalog.write_text(text.replace("diameter: 0.066, height: 0.12", "diameter: 0.0, height: 0.12"))
    path = scenario_file("object_catalog: package://ramo_drake/object_types.yaml",
                         f"object_catalog: {catalog.name}")
    err = _refused(capsys, path)
    assert "catalog.yaml: types.can.shape.diameter: expected a positive dimension" in err


def test_missing_scenario_file_and_bad_seed_argument(capsys, tmp_path):
    assert "no such file" in _refused(capsys, tmp_path / "nope.yaml")
    with pytest.raises(SystemExit) as exit_info:  # argparse's own check of --seed
        main(["simulate", "--seed", "abc", "--no-live"])
    assert exit_info.value.code == 2
    assert "invalid int value: 'abc'" in capsys.readouterr().err


def test_refusal_happens_before_anything_is_written(capsys, scenario_file, tmp_path):
    replay = tmp_path / "replay.html"
    _refused(capsys, scenario_file("  seed: 0", "  seed: x"), "--replay", str(replay))
    assert not replay.exists()


def test_relative_model_paths_resolve_next_to_the_scenario(scenario_file, tmp_path):
    shutil.copy(MODELS_DIR / "suction_tool.sdf", tmp_path / "my_tool.sdf")
    loaded = load_scenario(scenario_file(
        "tool_model: package://ramo_drake/suction_tool.sdf", "tool_model: my_tool.sdf"))
    assert loaded.resolve(loaded.scenario.robot.tool_model, "robot.tool_model") == (
        tmp_path / "my_tool.sdf")


def test_library_callers_get_the_same_errors(scenario_file):
    with pytest.raises(RamoInputError, match="clutter.seed"):
        load_scenario(scenario_file("  seed: 0", "  seed: []"))


@pytest.mark.parametrize("old, new, field", [
    ("time_step: 0.0025", "time_step: .nan", "plant_config.time_step"),
    ("target_realtime_rate: 1.0", "target_realtime_rate: .inf",
     "simulator_config.target_realtime_rate"),
    ("inner_size: [0.40, 0.30, 0.18]", "inner_size: [0.40, .nan, 0.18]",
     "workcell.bin.inner_size[1]")])
def test_a_non_finite_number_anywhere_is_refused_naming_the_field(capsys, scenario_file, old,
                                                                  new, field):
    # Drake's own structs included: a NaN time step made Drake abort with exit code 1.
    path = scenario_file(old, new)
    assert main(["simulate", "--scenario", str(path), "--no-live"]) == 2
    assert f"{field}: expected a finite number" in capsys.readouterr().err
