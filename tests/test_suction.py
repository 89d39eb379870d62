"""The suction cup's force law (unit tests of the system on fixed body poses) and
picking in simulation: a sealed item rises with the tool, held by physics alone;
without suction, or when it is too heavy, it stays."""

import dataclasses as dc
import math

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (ConstantVectorSource, SharedPointerSystem,
                                        TrajectorySource)
from pydrake.trajectories import PiecewisePolynomial

from ramo_drake.cell.scene import AddBinPickingScene
from ramo_drake.cell.station import make_robot_plant
from ramo_drake.cell.suction import (AddSuctionGripper, SuctionGripper, max_suction_force,
                                     suction_items)
from ramo_drake.config.catalog import ObjectCatalog
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import MODELS_DIR, ObjectInstance
from ramo_drake.config.suction import SuctionConfig, check_suction_config
from ramo_drake.geometry.shapes import extents, half_extent_along

F_MAX = 90e3 * math.pi * 0.0175**2  # 86.59 N: the default pressure on the 35 mm cup
BIN_FLOOR_Z = 0.02  # top of the default bin's floor
BIN_XY = np.array([0.0, -0.52])  # centre of the default bin
DOWN = RotationMatrix.MakeXRotation(np.pi)  # R_WT of a cup pointing down


def _scenario(default_scenario, objects, *, heavy_mass=None, tool_model=None):
    """The default scenario with only `objects` [(name, type, X_WO)] and no clutter;
    with `heavy_mass`, the catalog gains a type "heavy_parcel" (a parcel of that mass)."""
    scenario = default_scenario.scenario
    if tool_model is not None:
        scenario = dc.replace(scenario, robot=dc.replace(scenario.robot, tool_model=tool_model))
    instances = [ObjectInstance(name=n, type=t, X_WO=Transform(X)) for n, t, X in objects]
    loaded = dc.replace(default_scenario,
                        scenario=dc.replace(scenario, objects=instances, clutter=None))
    if heavy_mass is not None:
        types = dict(loaded.catalog.types)
        types["heavy_parcel"] = dc.replace(types["parcel"], mass=heavy_mass)
        loaded = dc.replace(loaded, catalog=ObjectCatalog(types=types))
    return loaded


# ---------------------------------------------------------------- the force law


def _dut(default_scenario, objects, config=None, **kw):
    """A gripper for a scene of `objects`, its context, and a function that fixes its
    inputs: the lip at X_WT, the items at their X_WO (by name), suction on or off."""
    loaded = _scenario(default_scenario, objects, **kw)
    scene = AddBinPickingScene(loaded, DiagramBuilder())
    plant = scene.plant
    dut = SuctionGripper(plant, scene.tool_frame, scene.tool_geometry.cup_radius,
                         suction_items(scene, loaded), config)
    context = dut.CreateDefaultContext()
    tool_body = scene.tool_frame.body()
    X_BT = scene.tool_frame.GetFixedPoseInBodyFrame()
    default_poses = {name: X for name, _, X in objects}

    def fix(X_WT, suction_on=True, poses=None):
        body_poses = [RigidTransform()] * plant.num_bodies()
        body_poses[int(tool_body.index())] = X_WT @ X_BT.inverse()
        for name, body in scene.objects.items():
            body_poses[int(body.index())] = (poses or default_poses)[name]
        dut.body_poses_input.FixValue(context, body_poses)
        dut.suction_on_input.FixValue(context, [1.0 if suction_on else 0.0])
        return body_poses

    return dut, context, fix


def _outputs(dut, context):
    return (dut.spatial_forces_output.Eval(context), dut.seal_output.Eval(context)[0],
            dut.force_output.Eval(context)[0], dut.held_object_output.Eval(context))


def _net_wrench(forces, body_poses):
    """Sum over the applied forces of the force and of its moment about W's origin."""
    f, m = np.zeros(3), np.zeros(3)
    for applied in forces:
        p_W = body_poses[int(applied.body_index)].multiply(applied.p_BoBq_B)
        f += applied.F_Bq_W.translational()
        m += applied.F_Bq_W.rotational() + np.cross(p_W, applied.F_Bq_W.translational())
    return f, m


X_PARCEL = RigidTransform(RollPitchYaw(0, 0, 0.3), [0.1, -0.5, 0.045])  # 5 cm tall, on a yaw


def _lip_on_parcel(offset_O, X_WO=X_PARCEL, R_OT=DOWN):
    """The lip at `offset_O` from the parcel's top-face centre (in the parcel's frame)."""
    return X_WO @ RigidTransform(R_OT, np.array([0, 0, 0.025]) + offset_O)


def test_full_seal_pulls_pressure_times_area_and_the_tool_back(default_scenario):
    assert max_suction_force(SuctionConfig(), 0.0175) == pytest.approx(86.59, abs=0.01)
    dut, context, fix = _dut(default_scenario, [("parcel", "parcel", X_PARCEL)])
    body_poses = fix(_lip_on_parcel([0, 0, 0.001]))  # 1 mm above the top face
    forces, seal, force, held = _outputs(dut, context)
    assert seal == 1.0
    assert force == pytest.approx(F_MAX, rel=0.01)
    assert held == "parcel"
    assert len(forces) == 2
    on_item, on_tool = forces
    assert on_tool.body_index != on_item.body_index
    # Along the top face's normal (+z of the parcel), at the face's centre.
    np.testing.assert_allclose(on_item.F_Bq_W.translational(),
                               F_MAX * X_PARCEL.rotation().col(2), atol=1e-6 * F_MAX)
    np.testing.assert_allclose(on_item.F_Bq_W.rotational(), 0, atol=1e-12)
    np.testing.assert_allclose(on_item.p_BoBq_B, [0, 0, 0.025], atol=1e-6)
    # Newton's third law: equal and opposite, at the same point.
    f, m = _net_wrench(forces, body_poses)
    np.testing.assert_allclose(f, 0, atol=1e-9)
    np.testing.assert_allclose(m, 0, atol=1e-9)
    reading = dut.reading(context)
    assert reading.item == "parcel" and reading.gap == pytest.approx(0.001, abs=1e-9)


def test_full_seal_on_the_flat_face_of_an_envelope(default_scenario):
    X_WO = RigidTransform([0.0, -0.5, 0.025])
    dut, context, fix = _dut(default_scenario, [("envelope", "envelope", X_WO)])
    fix(X_WO @ RigidTransform(DOWN, [0.05, -0.02, 0.005]))  # lip on the top face
    _, seal, force, held = _outputs(dut, context)
    assert (seal, held) == (1.0, "envelope")
    assert force == pytest.approx(F_MAX, rel=0.01)


def test_a_lower_vacuum_in_the_context_pulls_less_and_drops_the_item(default_scenario):
    dut, context, fix = _dut(default_scenario, [("parcel", "parcel", X_PARCEL)])
    fix(_lip_on_parcel([0, 0, 0.001]))
    assert dut.vacuum_pressure(context) == SuctionConfig().vacuum_pressure
    dut.set_vacuum_pressure(context, 45e3)  # a leak: half the vacuum, half the pull
    _, seal, force, held = _outputs(dut, context)
    assert seal == 1.0 and force == pytest.approx(F_MAX / 2, rel=0.01) and held == "parcel"
    dut.set_vacuum_pressure(context, 1e3)  # less than the parcel's weight over the cup
    _, _, force, held = _outputs(dut, context)
    assert 0 < force < 0.25 * 9.81 and held == ""
    with pytest.raises(RamoInputError, match="vacuum_pressure"):
        dut.set_vacuum_pressure(context, -1.0)
    assert dut.vacuum_pressure(context) == 1e3  # the refused value changed nothing


def test_suction_off_pulls_nothing_but_still_reports_the_seal(default_scenario):
    dut, context, fix = _dut(default_scenario, [("parcel", "parcel", X_PARCEL)])
    fix(_lip_on_parcel([0, 0, 0.0005]), suction_on=False)
    forces, seal, force, held = _outputs(dut, context)
    assert (list(forces), seal, force, held) == ([], 1.0, 0.0, "")


def test_cup_half_over_an_edge_seals_half_and_pulls_half(default_scenario):
    dut, context, fix = _dut(default_scenario, [("parcel", "parcel", X_PARCEL)])
    body_poses = fix(_lip_on_parcel([0.06, 0.0, 0.0005]))  # centre over the +x edge
    forces, seal, force, held = _outputs(dut, context)
    assert seal == 0.5
    assert force == pytest.approx(0.5 * F_MAX, rel=0.01)
    assert held == "parcel"  # at the threshold 0.5, and 43 N > 2.5 N
    f, m = _net_wrench(forces, body_poses)
    np.testing.assert_allclose(f, 0, atol=1e-9)
    np.testing.assert_allclose(m, 0, atol=1e-9)
    # The centre 4 mm beyond the edge: half the rim still on the face, and the pull
    # reduced by the gap too, (8 - 4) / 6 of it.
    fix(_lip_on_parcel([0.064, 0.0, 0.0]))
    _, seal, force, held = _outputs(dut, context)
    assert seal == 0.5
    assert force == pytest.approx(0.5 * F_MAX * 4 / 6, rel=0.01)
    assert held == ""  # not at the lip
    # The centre r/2 beyond the edge: a third of the rim (4 of 12 points) is on the
    # face, but the lip's centre is 8.75 mm off the item: no pull at all.
    fix(_lip_on_parcel([0.06 + 0.0175 / 2, 0.0, 0.0]))
    forces, seal, force, held = _outputs(dut, context)
    assert seal == pytest.approx(4 / 12)
    assert (list(forces), force, held) == ([], 0.0, "")


def test_a_tilted_cup_seals_only_where_the_lip_reaches_the_face(default_scenario):
    dut, context, fix = _dut(default_scenario, [("parcel", "parcel", X_PARCEL)])
    # Tilted 30 deg about T's x: the rim rises up to 8.75 mm off the face on one side,
    # beyond the lip's 6 mm reach there.
    fix(_lip_on_parcel([0, 0, 0.0005], R_OT=DOWN @ RotationMatrix.MakeXRotation(0.5236)))
    _, seal, force, _ = _outputs(dut, context)
    assert 0.4 < seal < 1.0
    assert force == pytest.approx(seal * F_MAX, rel=0.01)


@pytest.mark.parametrize("gap, expected", [(-0.001, 1.0), (0.0019, 1.0), (0.005, 0.5),
                                           (0.008, 0.0), (0.010, 0.0)])
def test_the_pull_falls_off_with_the_gap(default_scenario, gap, expected):
    dut, context, fix = _dut(default_scenario, [("parcel", "parcel", X_PARCEL)])
    fix(_lip_on_parcel([0, 0, gap]))
    forces, seal, force, held = _outputs(dut, context)
    assert force == pytest.approx(expected * F_MAX, rel=0.01, abs=1e-9)
    assert seal == (1.0 if gap <= 0.006 else 0.0)  # the lip's reach
    assert len(forces) == (2 if expected > 0 else 0)
    assert held == ("parcel" if gap < 0.002 else "")


@pytest.mark.parametrize("kind, X_WO, offset", [
    ("ball", RigidTransform([0, -0.5, 0.055]), [0, 0, 0.035]),          # on its top
    ("can", RigidTransform(RollPitchYaw(np.pi / 2, 0, 0), [0, -0.5, 0.053]),
     [0, 0.033, 0]),                                                   # on its side
])
def test_a_curved_surface_seals_within_the_lips_reach(default_scenario, kind, X_WO, offset):
    dut, context, fix = _dut(default_scenario, [(kind, kind, X_WO)])
    p_W = X_WO.translation() + np.array([0, 0, np.linalg.norm(offset)])
    fix(RigidTransform(DOWN, p_W))
    _, seal, force, held = _outputs(dut, context)
    assert (seal, held) == (1.0, kind)
    assert force == pytest.approx(F_MAX, rel=0.01)


def test_the_item_nearest_to_the_lip_is_pulled(default_scenario):
    X_near, X_far = X_PARCEL, RigidTransform([0.1, -0.5 + 0.09, 0.045])  # side by side
    dut, context, fix = _dut(default_scenario, [("a", "parcel", X_far), ("b", "parcel", X_near)])
    fix(_lip_on_parcel([0, 0, 0.001]))
    _, _, _, held = _outputs(dut, context)
    assert held == "b"
    assert dut.reading(context).item == "b"


def test_an_item_heavier_than_the_pull_is_not_held(default_scenario):
    objects = [("heavy", "heavy_parcel", X_PARCEL)]
    dut, context, fix = _dut(default_scenario, objects, heavy_mass=12.0)
    fix(_lip_on_parcel([0, 0, 0.0]))
    _, seal, force, held = _outputs(dut, context)
    assert seal == 1.0 and force == pytest.approx(F_MAX, rel=0.01)
    assert held == ""  # 12 kg weighs 117.7 N > 86.6 N


def test_the_factory_names_the_gripper_and_wires_it_into_the_plant(default_scenario):
    loaded = _scenario(default_scenario, [("parcel", "parcel", X_PARCEL)])
    builder = DiagramBuilder()
    scene = AddBinPickingScene(loaded, builder)
    gripper = AddSuctionGripper(builder, scene, loaded)
    assert gripper.get_name() == "suction_gripper"
    assert [gripper.get_input_port(i).get_name() for i in range(2)] == [
        "suction_on", "body_poses"]
    assert [gripper.get_output_port(i).get_name() for i in range(4)] == [
        "spatial_forces", "seal", "force", "held_object"]
    assert builder.IsConnectedOrExported(scene.plant.get_applied_spatial_force_input_port())
    assert builder.IsConnectedOrExported(gripper.body_poses_input)
    assert not builder.IsConnectedOrExported(gripper.suction_on_input)


def test_bad_configs_are_refused_naming_the_field():
    check_suction_config(SuctionConfig(), "suction")
    for field, value in [("vacuum_pressure", 0.0), ("rim_points", 2), ("seal_reach", -1e-3),
                         ("full_force_gap", 0.01), ("held_seal_threshold", 1.5)]:
        with pytest.raises(RamoInputError, match=f"suction.{field}"):
            check_suction_config(dc.replace(SuctionConfig(), **{field: value}), "suction")


# ---------------------------------------------------------------- picking in simulation


@pytest.fixture(scope="module")
def tool_model(tmp_path_factory):
    """The shipped suction tool, or, while its cup collision has no contact properties
    of its own, a copy whose cup is rigid-hydroelastic (so that compliant items press
    against its face as a contact patch). Without them Drake gives the cup a soft
    default point-contact stiffness and the pulled item sinks 16 mm into the cup."""
    shipped = MODELS_DIR / "suction_tool.sdf"
    text = shipped.read_text()
    start = text.index('<collision name="cup">')
    end = text.index("</collision>", start)
    if "drake:proximity_properties" in text[start:end]:
        return str(shipped)
    properties = ("<drake:proximity_properties><drake:rigid_hydroelastic/>"
                  "<drake:mesh_resolution_hint>0.005</drake:mesh_resolution_hint>"
                  "<drake:point_contact_stiffness>1e5</drake:point_contact_stiffness>"
                  "<drake:hunt_crossley_dissipation>20</drake:hunt_crossley_dissipation>"
                  "</drake:proximity_properties>")
    text = (text[:end] + properties + text[end:]).replace(
        '<sdf version="1.9">', '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">')
    path = tmp_path_factory.mktemp("tool") / "suction_tool.sdf"
    path.write_text(text)
    return str(path)


def _lip_ik(robot_plant, tool_frame_name, p_WT, q_guess, q_home):
    """Joint positions that put the lip at p_WT with the cup pointing straight down."""
    T = robot_plant.GetFrameByName(tool_frame_name)
    ik = InverseKinematics(robot_plant)
    ik.AddPositionConstraint(T, [0, 0, 0], robot_plant.world_frame(), p_WT, p_WT)
    ik.AddOrientationConstraint(robot_plant.world_frame(), DOWN, T, RotationMatrix(), 0.0)
    ik.prog().AddQuadraticErrorCost(np.eye(len(q_home)), q_home, ik.q())
    ik.prog().SetInitialGuess(ik.q(), q_guess)
    result = Solve(ik.prog())
    assert result.is_success(), f"test setup: no IK solution for the lip at {p_WT}"
    return result.GetSolution(ik.q())


LIFT = 0.05  # m
HOLD, RISE, DWELL = 0.3, 0.8, 0.3  # s: suction on at rest, lift, hold up


def _pick(loaded, name, *, suction_on=True, drop_after=None):
    """Lip on the top of item `name` (as placed), suction on or off, then the arm lifts
    the tool LIFT straight up. Returns samples every 50 ms of (t, item z, height of the
    item's lowest point, lip z, gap, seal, force, held)
    and, with `drop_after` seconds, the item's z that long after suction goes off."""
    builder = DiagramBuilder()
    scene = AddBinPickingScene(loaded, builder)
    plant = scene.plant
    robot_plant = make_robot_plant(loaded)
    builder.AddNamedSystem("robot_plant_owner", SharedPointerSystem(robot_plant))
    gravity = builder.AddNamedSystem("gravity_compensation", InverseDynamics(
        robot_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    builder.Connect(plant.get_state_output_port(scene.robot),
                    gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(),
                    plant.get_actuation_input_port(scene.robot))

    placement = next(o for o in loaded.scenario.objects if o.name == name)
    X_WO = placement.X_WO.GetDeterministicValue()
    shape = loaded.catalog.types[placement.type].shape
    half_height = extents(shape)[2] / 2
    top = X_WO.translation() + [0, 0, half_height]
    frame = loaded.scenario.robot.tool_frame
    q_grasp = _lip_ik(robot_plant, frame, top, scene.home_q, scene.home_q)
    q_up = _lip_ik(robot_plant, frame, top + [0, 0, LIFT], q_grasp, scene.home_q)
    times = [0, HOLD, HOLD + RISE, HOLD + RISE + DWELL + 10]
    path = PiecewisePolynomial.CubicShapePreserving(
        times, np.column_stack([q_grasp, q_grasp, q_up, q_up]), zero_end_point_derivatives=True)
    command = builder.AddNamedSystem("robot_command", TrajectorySource(path, 1))
    builder.Connect(command.get_output_port(), plant.get_desired_state_input_port(scene.robot))
    gripper = AddSuctionGripper(builder, scene, loaded)
    switch = builder.AddNamedSystem("suction_switch",
                                    ConstantVectorSource([1.0 if suction_on else 0.0]))
    builder.Connect(switch.get_output_port(), gripper.suction_on_input)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, scene.robot, q_grasp)
    gripper_context = gripper.GetMyContextFromRoot(context)
    body = scene.objects[name]
    samples = []
    for t in np.arange(0.0, HOLD + RISE + DWELL + 1e-9, 0.05):
        simulator.AdvanceTo(t)
        reading = gripper.reading(gripper_context)
        X_WO = body.EvalPoseInWorld(plant_context)
        p_WT = scene.tool_frame.CalcPoseInWorld(plant_context).translation()
        # Height of the item's lowest point: off the floor only when it is lifted.
        bottom = X_WO.translation()[2] - half_extent_along(shape, X_WO.rotation().row(2))
        samples.append((t, X_WO.translation()[2], bottom, p_WT[2], reading.gap, reading.seal,
                        reading.force, reading.held))
    dropped = None
    if drop_after is not None:
        switch.get_mutable_source_value(switch.GetMyMutableContextFromRoot(context)) \
            .SetFromVector([0.0])
        simulator.AdvanceTo(context.get_time() + drop_after)
        dropped = body.EvalPoseInWorld(plant_context).translation()[2]
    return samples, dropped



def _on_bin_floor(height):
    """An item of this height lying flat at the bin's centre."""
    return RigidTransform([BIN_XY[0], BIN_XY[1], BIN_FLOOR_Z + height / 2])


@pytest.mark.parametrize("kind, height", [("parcel", 0.05), ("envelope", 0.01)])
def test_a_sealed_item_rises_with_the_tool_and_falls_when_released(
        default_scenario, tool_model, kind, height):
    loaded = _scenario(default_scenario, [(kind, kind, _on_bin_floor(height))],
                       tool_model=tool_model)
    samples, dropped = _pick(loaded, kind, drop_after=0.5)
    t, item_z, bottom, lip_z, gap, seal, force, held = map(np.array, zip(*samples))
    start_z = item_z[0]
    # Sealed and pulling the full force throughout, and held.
    assert np.all(seal == 1.0)
    np.testing.assert_allclose(force, F_MAX, rtol=0.01)
    assert set(held) == {kind}
    # It rises with the tool, its top within 5 mm of the lip all the way.
    assert np.max(np.abs(gap)) < 0.005
    np.testing.assert_allclose(item_z + height / 2, lip_z, atol=0.005)
    assert item_z[-1] - start_z == pytest.approx(LIFT, abs=0.005)
    assert bottom[-1] - bottom[0] == pytest.approx(LIFT, abs=0.005)
    # Suction off: nothing holds it any more, it falls back into the bin.
    assert dropped < start_z + 0.005


def test_without_suction_the_item_stays(default_scenario, tool_model):
    loaded = _scenario(default_scenario, [("parcel", "parcel", _on_bin_floor(0.05))],
                       tool_model=tool_model)
    samples, _ = _pick(loaded, "parcel", suction_on=False)
    t, item_z, bottom, lip_z, gap, seal, force, held = map(np.array, zip(*samples))
    assert np.all(force == 0.0) and set(held) == {""}
    assert seal[0] == 1.0  # the lip was on it all the same
    assert np.max(np.abs(item_z - item_z[0])) < 0.002
    assert gap[-1] == pytest.approx(LIFT, abs=0.005)


def test_an_item_heavier_than_the_pull_is_not_lifted(default_scenario, tool_model):
    loaded = _scenario(default_scenario, [("heavy", "heavy_parcel", _on_bin_floor(0.05))],
                       heavy_mass=12.0, tool_model=tool_model)
    samples, _ = _pick(loaded, "heavy")
    t, item_z, bottom, lip_z, gap, seal, force, held = map(np.array, zip(*samples))
    assert force[0] == pytest.approx(F_MAX, rel=0.01)  # it pulls, with 86.6 N < 117.7 N
    assert set(held) == {""}
    # The pull and the arm's sag under it tip the item but never lift it off the floor;
    # it comes back to rest where it was.
    assert np.max(bottom - bottom[0]) < 0.001
    assert abs(item_z[-1] - item_z[0]) < 0.001
    assert gap[-1] == pytest.approx(LIFT, abs=0.005) and force[-1] == 0.0
