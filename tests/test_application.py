"""Systems-level regression test of the whole application on the default scenario:
five random items dropped into the bin, picked with reactive approach motions and
suction, dropped into the box."""

import json

import pytest

from ramo_drake.application.report import run_pick_and_place, write_report
from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario


@pytest.fixture(scope="module")
def default_run():
    return run_pick_and_place(load_scenario(DEFAULT_SCENARIO))


@pytest.mark.xdist_group("default_run")
def test_default_scenario_puts_at_least_four_of_five_items_in_the_box(default_run):
    report, run = default_run
    summary = report["summary"]
    assert summary["attempted"] == 5
    assert summary["picked"] >= 4, report["picks"]
    in_box = [p["object"] for p in report["picks"] if p["success"]]
    from ramo_drake.cell.scene import container_interior

    X_WX, half = container_interior(load_scenario(DEFAULT_SCENARIO).scenario.workcell.box)
    for name in in_box:  # "success" means the item really lies in the box
        p = X_WX.inverse().multiply(run.object_poses()[name].translation())
        assert abs(p[0]) <= half[0] and abs(p[1]) <= half[1] and p[2] <= 2 * half[2], name


@pytest.mark.xdist_group("default_run")
def test_every_released_item_lands_in_the_box(default_run):
    # Drops are spread over the box (sequencer.drop_offsets): none piles up over the rim.
    report, _ = default_run
    released = [p for p in report["picks"] if p["outcome"] in ("in the box",
                                                                 "released outside the box")]
    assert len(released) >= 4
    assert all(p["outcome"] == "in the box" for p in released), report["picks"]


@pytest.mark.xdist_group("default_run")
def test_no_robot_contact_with_the_bin_walls(default_run):
    report, _ = default_run
    robot = ("iiwa::", "suction_tool::")  # geometry names of the arm and the tool
    walls = [c for p in report["picks"] for c in p["contacts"]
             if c.startswith(robot) and "bin_wall" in c]
    assert walls == []


@pytest.mark.xdist_group("default_run")
def test_report_has_every_field_and_is_written_whole(default_run, tmp_path):
    report, _ = default_run
    path = tmp_path / "report.json"
    path.write_text("earlier report")
    write_report(report, path)
    loaded = json.loads(path.read_text())
    assert set(loaded) == {"picks", "summary"}
    for pick in loaded["picks"]:
        assert {"object", "type", "grasp_features", "success", "approach_s", "depart_s",
                "first_motion_s", "min_clearance_m", "robot_contacts", "retries"} <= set(pick)
        if pick["success"]:
            assert 0 < pick["first_motion_s"] < 0.1  # the arm moves at once
    summary = loaded["summary"]
    assert {"attempted", "picked", "robot_contacts", "realtime_rate", "tick_ms"} <= set(summary)
    # The slowest tick is the maximum, with when it was.
    assert summary["slowest_tick"]["ms"] == pytest.approx(summary["tick_ms"]["max"])
    assert 0 < summary["slowest_tick"]["t"] <= summary["simulated_s"]
    assert summary["events"] == [] and summary["intruder_clearance_m"] is None
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]  # no temporary left


def test_make_ramo_station_wires_the_whole_application_into_one_diagram():
    from ramo_drake.application.commanders import MakeRamoStation

    diagram = MakeRamoStation(load_scenario(DEFAULT_SCENARIO))
    names = {system.get_name() for system in diagram.GetSystems()}
    assert {"ramo_station", "point_cloud_source", "object_pose_estimator",
            "reactive_controller", "suction_gripper", "pick_sequencer"} <= names, names


def test_the_cameras_scenario_picks_by_fitted_poses_into_the_box():
    # diagrams/bin_picking_cameras.yaml, its first pick: seen through noisy cameras
    # without walls, the target's pose fitted and tracked.
    import dataclasses as dc

    loaded = load_scenario(DEFAULT_SCENARIO.parent / "bin_picking_cameras.yaml")
    scenario = loaded.scenario
    assert (scenario.perception.source, scenario.perception.walls_sensed,
            scenario.perception.depth_noise_std, scenario.perception.dropout_probability,
            scenario.pose_estimation.mode) == ("cameras", False, 0.002, 0.05, "fit")
    one_pick = dc.replace(scenario, sequencer=dc.replace(scenario.sequencer, max_picks=1))
    report, run = run_pick_and_place(dc.replace(loaded, scenario=one_pick))
    assert report["summary"]["attempted"] == 1
    assert report["picks"][0]["outcome"] == "in the box", report["picks"]
    assert report["summary"]["arm_tool_contacts"] == 0
    estimator = run.diagram.GetSubsystemByName("object_pose_estimator")
    tracks = estimator.tracked_poses(estimator.GetMyContextFromRoot(run.simulator.get_context()))
    assert len(tracks) >= 4  # every item still in the bin is tracked


def test_a_contact_names_the_arm_link_it_is_on(default_scenario):
    # Links 1, 3 and 5 each have a "collision_1": a report of "iiwa::collision_1" on
    # the bin's wall did not say which part of the arm touched it.
    from ramo_drake.application.contact_log import _geometry_info
    from ramo_drake.cell.station import build_station

    scene = build_station(default_scenario).scene
    inspector = scene.scene_graph.model_inspector()
    names = {}
    for geometry in inspector.GetAllGeometryIds():
        body, robot, name, _ = _geometry_info(scene, geometry)
        if scene.plant.GetBodyByName(body).model_instance() == scene.robot:
            names.setdefault(name, []).append(body)
            assert name.startswith(f"iiwa::{body}::"), name
    assert all(len(bodies) == 1 for bodies in names.values()), names
    assert "iiwa::iiwa_link_5::collision_1" in names


@pytest.mark.parametrize("gap, touching", [(0.0005, False), (-0.0005, True)])
def test_a_contact_is_a_touch_that_pushes_not_a_surface_within_the_margin(gap, touching):
    # The hydroelastic margin (1 mm in the shipped scenarios) reports surfaces that
    # near apart as in contact, with no force: a cup 0.6 mm off an item counted as an
    # arm or tool contact.
    from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial,
                                  AddRigidHydroelasticProperties, Box, ProximityProperties)
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import (AddMultibodyPlant, CoulombFriction,
                                         MultibodyPlantConfig)
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from ramo_drake.application.contact_log import contact_pairs

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=0.001, contact_model="hydroelastic_with_fallback",
        discrete_contact_approximation="similar"), builder)
    rigid, soft = ProximityProperties(), ProximityProperties()
    AddRigidHydroelasticProperties(0.01, rigid)
    AddCompliantHydroelasticProperties(0.01, 1e6, soft)
    soft.AddProperty("hydroelastic", "margin", 0.001)
    for properties in (rigid, soft):
        AddContactMaterial(friction=CoulombFriction(0.5, 0.5), properties=properties)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.05]),
                                    Box(0.2, 0.2, 0.1), "floor", rigid)
    item = plant.AddRigidBody("item", SpatialInertia.SolidBoxWithMass(0.3, 0.1, 0.1, 0.1))
    plant.RegisterCollisionGeometry(item, RigidTransform(), Box(0.1, 0.1, 0.1), "item", soft)
    plant.Finalize()
    simulator = Simulator(builder.Build())
    plant_context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    plant.SetFreeBodyPose(plant_context, item, RigidTransform([0, 0, 0.05 + gap]))
    simulator.AdvanceTo(0.001)  # (the results are those of the last step)
    results = plant.get_contact_results_output_port().Eval(plant_context)
    assert results.num_hydroelastic_contacts() == 1  # within the margin, or touching
    assert bool(contact_pairs(results)) == touching
    # What an item nearly touches counts where it rests as the cup takes it.
    assert len(contact_pairs(results, pushing=False)) == 1


def test_a_held_item_counts_contacts_from_its_depart_on_not_where_it_lay():
    from ramo_drake.application.contact_log import RestingContacts

    floor = ("can_1::can_1", "bin::bin_floor")
    neighbour = ("can_1::can_1", "parcel_2::parcel_2")
    other = ("can_10::can_10", "bin::bin_wall_+x")
    resting = RestingContacts()
    # As the cup takes it: on the floor; the seal's pull rocks it onto a neighbour.
    assert resting.new({floor}, "can_1", "seal", lambda: {floor, other}) == set()
    assert resting.new({neighbour}, "can_1", "seal", lambda: {floor, neighbour}) == set()
    # In the depart, only what it was not lying against counts: a wall, and another
    # item's contacts (can_10 is not can_1).
    wall = ("can_1::can_1", "bin::bin_wall_-y")
    assert resting.new({floor, neighbour, wall}, "can_1", "depart",
                       lambda: {floor, neighbour, wall}) == {wall}
    assert resting.new({other}, "can_10", "depart", lambda: set()) == {other}
    # Nothing held (the approach): every contact counts.
    assert resting.new({floor}, "", "approach", lambda: {floor}) == {floor}


def test_a_release_is_judged_by_where_the_item_rests_at_the_end():
    from ramo_drake.application.report import judged_at_end

    # Let go over the box: in it when the sequencer looked, then bounced out.
    assert judged_at_end(True, "in the box", False) == (
        False, "left the box after its release")
    # Still on the rim when the sequencer looked, then rolled in: in the box.
    assert judged_at_end(False, "released outside the box", True) == (
        True, "rolled into the box after its release")
    assert judged_at_end(False, "released outside the box", False) == (
        False, "released outside the box")
    # Other failures stand, wherever the item ends (one lost over the box and fallen in
    # was not placed).
    assert judged_at_end(False, "lost during depart", True) == (False, "lost during depart")
    assert judged_at_end(True, "in the box", True) == (True, "in the box")


def test_an_item_fallen_out_of_the_bin_is_reported_as_outside_it():
    # Seed 1 of the dense bin: envelope_10 fell over the bin's corner as the clutter was
    # dropped, and the report said only that the sequencer found no more to pick.
    from pydrake.math import RigidTransform

    from ramo_drake.application.report import outside_bin
    from ramo_drake.cell.scene import clutter_drop_poses, container_interior

    loaded = load_scenario(DEFAULT_SCENARIO)
    names = [item.name for item in clutter_drop_poses(loaded)]
    X_WI, half = container_interior(loaded.scenario.workcell.bin)
    X_WX, _ = container_interior(loaded.scenario.workcell.box)
    lift = [0.0, 0.0, 0.05]
    poses = {names[0]: RigidTransform(X_WI.multiply(lift)),  # in the bin
             names[1]: RigidTransform(X_WI.multiply([half[0] + 0.04, 0.0, 0.05])),  # beside
             names[2]: RigidTransform(X_WX.multiply(lift))}  # in the box
    assert outside_bin(loaded, poses) == [names[1]]
