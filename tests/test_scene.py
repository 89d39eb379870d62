"""The bin-picking scene: it builds, the clutter settles in the bin, the arm holds still,
and the arm's kinematics are those of the KUKA LBR iiwa 14."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram

from ramo_drake.cell.scene import items_not_in_bin
from ramo_drake.cell.simulation import build_simulation, settle, simulate
from ramo_drake.cell.station import build_station
from ramo_drake.config.catalog import SphereShape
from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario, with_seed


def _all_systems(diagram):
    for system in diagram.GetSystems():
        yield system
        if isinstance(system, Diagram):
            yield from _all_systems(system)


def test_every_system_and_port_is_named(default_scenario):
    run = build_simulation(default_scenario, record_tool_period=0.01)
    diagram = run.diagram
    assert diagram.get_name() == "ramo_simulation"
    systems = list(_all_systems(diagram))
    names = [system.get_name() for system in systems]
    assert all(names) and len(set(names)) == len(names)
    assert {"ramo_station", "plant", "robot_command", "tool_trajectory_log"} <= set(names)
    for system in [diagram, *systems]:
        ports = [system.get_input_port(i) for i in range(system.num_input_ports())] + [
            system.get_output_port(i) for i in range(system.num_output_ports())]
        assert all(port.get_name() for port in ports), system.get_name()
    station = run.station.diagram
    exported = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert {"robot_state", "X_WT", "body_poses", "query_object", "contact_results",
            "camera_bin_left_depth_image", "camera_bin_right_label_image"} <= exported
    assert station.GetInputPort("robot_desired_state").size() == 14


@pytest.fixture(scope="module")
def snapshots(default_scenario):
    """Settled scenarios: seed 0 twice and seed 1."""
    return [settle(default_scenario), settle(default_scenario),
            settle(with_seed(default_scenario, 1))]


def _poses(snapshot):
    return {o.name: o.X_WO.GetDeterministicValue() for o in snapshot.scenario.objects}


@pytest.mark.xdist_group("scene_snapshots")
def test_settled_clutter_rests_inside_the_bin_below_the_rim(default_scenario, snapshots):
    for snapshot in snapshots:
        assert snapshot.scenario.clutter is None
        assert len(snapshot.scenario.objects) == 5
        assert items_not_in_bin(snapshot, _poses(snapshot)) == []


@pytest.mark.xdist_group("scene_snapshots")
def test_the_bin_check_sees_an_item_outside(default_scenario, snapshots):
    poses = _poses(snapshots[0])
    name = next(iter(poses))
    lifted = RigidTransform([0, 0, 0.2]) @ poses[name]  # above the rim now
    assert items_not_in_bin(snapshots[0], {**poses, name: lifted}) == [name]


@pytest.mark.xdist_group("scene_snapshots")
def test_same_seed_same_poses_other_seed_other_poses(snapshots):
    first, again, other = (_poses(s) for s in snapshots)
    assert first.keys() == again.keys()
    for name in first:
        assert np.allclose(first[name].translation(), again[name].translation(), atol=1e-6)
        assert np.allclose(first[name].rotation().matrix(), again[name].rotation().matrix(),
                           atol=1e-6)
    moved = [np.linalg.norm(first[n].translation() - other[n].translation())
             for n in first.keys() & other.keys()]
    assert first.keys() != other.keys() or min(moved) > 0.01


@pytest.mark.xdist_group("scene_snapshots")
def test_snapshot_loads_back_at_rest(snapshots):
    snapshot = snapshots[0]
    run = simulate(snapshot, 0.5)
    for obj in snapshot.scenario.objects:
        drift = np.linalg.norm(run.object_poses()[obj.name].translation()
                               - obj.X_WO.GetDeterministicValue().translation())
        # A ball on a slope rolls on a little: the model has no rolling resistance.
        rolls = isinstance(snapshot.catalog.types[obj.type].shape, SphereShape)
        assert drift < (5e-3 if rolls else 1e-4), obj.name


def test_robot_holds_home_within_a_millimetre(default_scenario):
    run = simulate(default_scenario, 0.0)
    start = run.tool_pose().translation()
    worst = 0.0
    for t in np.arange(0.1, 2.0001, 0.1):
        run.simulator.AdvanceTo(t)
        worst = max(worst, np.linalg.norm(run.tool_pose().translation() - start))
    assert worst < 1e-3
    # and the cup points down into the bin, as the home configuration promises
    assert run.tool_pose().rotation().matrix()[:, 2] @ [0, 0, -1] > np.cos(np.radians(1))


def _tool_position_from_published_dh(q):
    """KUKA LBR iiwa 14 R820: d_bs 0.36, d_se 0.42, d_ew 0.40, d_wf 0.126 m (standard
    Denavit-Hartenberg, all a_i = 0), plus the suction tool's 0.17 m to the cup lip."""
    d = [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126 + 0.17]
    alpha = np.pi / 2 * np.array([-1, 1, 1, -1, -1, 1, 0])
    X = np.eye(4)
    for qi, di, ai in zip(q, d, alpha):
        ct, st, ca, sa = np.cos(qi), np.sin(qi), np.cos(ai), np.sin(ai)
        X = X @ np.array([[ct, -st * ca, st * sa, 0], [st, ct * ca, -ct * sa, 0],
                          [0, sa, ca, di], [0, 0, 0, 1]])
    return X[:3, 3]


@pytest.mark.parametrize("q_deg", [
    [0, 0, 0, 0, 0, 0, 0],
    [20, 35, -15, -70, 25, 45, 10],
    [-90, 9.39, 0, -62.93, 0, 107.63, 0],
    [-70, 50, 60, -100, -40, 65, 120],
])
def test_forward_kinematics_matches_published_link_offsets(default_scenario, q_deg):
    scene = build_station(default_scenario).scene
    context = scene.plant.CreateDefaultContext()
    scene.plant.SetPositions(context, scene.robot, np.radians(q_deg))
    p_WT = scene.tool_frame.CalcPoseInWorld(context).translation()
    np.testing.assert_allclose(p_WT, _tool_position_from_published_dh(np.radians(q_deg)),
                               atol=1e-6)


def test_joint_limits_are_the_published_ones(default_scenario):
    scene = build_station(default_scenario).scene
    plant = scene.plant
    upper = np.degrees(plant.GetPositionsFromArray(scene.robot, plant.GetPositionUpperLimits()))
    speed = np.degrees(plant.GetVelocitiesFromArray(scene.robot, plant.GetVelocityUpperLimits()))
    np.testing.assert_allclose(upper, [170, 120, 170, 120, 170, 120, 175], atol=1e-6)
    np.testing.assert_allclose(speed, [85, 85, 100, 75, 130, 135, 135], atol=1e-6)


def _with_time_step(loaded, time_step):
    import copy
    import dataclasses as dc

    plant_config = copy.deepcopy(loaded.scenario.plant_config)
    plant_config.time_step = time_step
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, plant_config=plant_config))


@pytest.mark.parametrize("old_physics, lands", [(False, True), (True, False)])
def test_a_dropped_envelope_lands_on_the_bin_floor(default_scenario, monkeypatch, old_physics,
                                                   lands):
    # A 1 cm envelope falling 0.3 m moves 2.4 cm in one 10 ms step: without a margin
    # (scene.landing_margin) it passes its mid-plane into the bin's floor and
    # hydroelastic pressure pushes it through.
    import dataclasses as dc

    import ramo_drake.cell.scene as scene_module
    from tests.helpers import placed

    loaded = default_scenario
    if old_physics:
        monkeypatch.setattr(scene_module, "landing_speed", lambda scenario: 0.0)
        loaded = _with_time_step(loaded, 0.01)
    scenario = loaded.scenario
    floor_z = scenario.workcell.bin.floor_thickness
    x, y, _ = scenario.workcell.bin.X_WC.translation
    loaded = dc.replace(loaded, scenario=dc.replace(
        scenario, clutter=None, objects=[placed("envelope", "envelope", [x, y, floor_z + 0.3])]))
    run = simulate(loaded, 0.5)
    z = run.object_poses()["envelope"].translation()[2]
    assert (abs(z - (floor_z + 0.005)) < 0.002) == lands, z


def test_a_time_step_too_long_for_a_thin_item_to_land_is_refused(default_scenario):
    from ramo_drake.cell.station import build_station
    from ramo_drake.config.errors import RamoInputError

    with pytest.raises(RamoInputError, match=r"plant_config.time_step: 0.01 s is too long for "
                       r"an item of type 'envelope' .* expected at most 0.003"):
        build_station(_with_time_step(default_scenario, 0.01))


def test_the_landing_speed_covers_the_fall_from_the_release_point_to_the_box_floor(
        default_scenario):
    from ramo_drake.cell.scene import landing_speed

    scenario = default_scenario.scenario
    fall = scenario.workcell.box.inner_size[2] + scenario.sequencer.drop_height
    assert landing_speed(scenario) > np.sqrt(2 * 9.81 * fall)


@pytest.mark.parametrize("old_physics, stays", [(False, True), (True, False)])
def test_an_envelope_released_over_the_box_comes_to_rest_in_it(default_scenario, monkeypatch,
                                                               old_physics, stays):
    # What ended runs in a NaN plant state: an envelope released at the drop height fell
    # 0.49 m, landed at 3.1 m/s, faster than the margin of the old fixed landing speed
    # (2.5 m/s) covers in one 10 ms step; pressed past its mid-plane into the box's 1 cm
    # floor, it was thrown out at metres per second onto the wall's rim, and spun up.
    import dataclasses as dc

    import ramo_drake.cell.scene as scene_module
    from ramo_drake.cell.scene import container_interior
    from tests.helpers import placed

    loaded = default_scenario
    if old_physics:  # 10 ms steps, and the margin of a fixed 2.5 m/s landing speed
        monkeypatch.setattr(scene_module, "landing_speed", lambda scenario: 2.5)
        monkeypatch.setattr(scene_module, "_check_landing", lambda *args: None)
        loaded = _with_time_step(loaded, 0.01)
    scenario = loaded.scenario
    X_WI, half = container_interior(scenario.workcell.box)
    release_z = X_WI.translation()[2] + 2 * half[2] + scenario.sequencer.drop_height
    x, y, _ = X_WI.translation()
    loaded = dc.replace(loaded, scenario=dc.replace(
        scenario, clutter=None,
        objects=[placed("envelope", "envelope", [x, y, release_z])]))
    run = simulate(loaded, 1.5)
    context = run.plant_context
    body = run.station.scene.objects["envelope"]
    p_IO = X_WI.inverse().multiply(body.EvalPoseInWorld(context).translation())
    speed = np.linalg.norm(body.EvalSpatialVelocityInWorld(context).translational())
    in_box = bool(np.all(np.abs(p_IO[:2]) < half[:2]) and 0 < p_IO[2] < 0.01)
    assert (in_box and speed < 0.01) == stays, (p_IO, speed)


def test_an_item_is_in_the_box_when_inside_its_walls_even_pressed_into_one():
    from helpers import placed
    from pydrake.math import RollPitchYaw

    from ramo_drake.cell.scene import container_interior, items_outside

    loaded = load_scenario(DEFAULT_SCENARIO)
    loaded = dc.replace(loaded, scenario=dc.replace(
        loaded.scenario, clutter=None, objects=[placed("envelope", "envelope", [0, 0, 0])]))
    box = loaded.scenario.workcell.box
    X_WI, half = container_interior(box)
    tilted = RollPitchYaw(0.0, np.radians(20.0), np.pi / 2)  # long side along the box's y

    def pose(y_excess):  # the envelope leaning on the -y wall, its corner that far into it
        reach_y = 0.11 * np.cos(np.radians(20.0)) + 0.005 * np.sin(np.radians(20.0))
        return X_WI @ RigidTransform(tilted, [0.05, -(half[1] - reach_y + y_excess), 0.04])

    assert items_outside(loaded, box, {"envelope": pose(0.008)}) == []  # pressed in
    assert items_outside(loaded, box, {"envelope": pose(0.03)}) == ["envelope"]  # over it
    on_the_rim = X_WI @ RigidTransform([0.0, half[1], 2 * half[2] + 0.006])
    assert items_outside(loaded, box, {"envelope": on_the_rim}) == ["envelope"]
    beside = X_WI @ RigidTransform([0.0, half[1] + 0.08, 0.0])
    assert items_outside(loaded, box, {"envelope": beside}) == ["envelope"]
