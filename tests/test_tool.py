"""The tool's geometry comes from its model: the virtual tools cover its cylinders, and
a changed tool model changes the suction cup's pull and the controller's virtual tools;
a tool the virtual tools cannot cover is refused."""

import dataclasses as dc
import math

import numpy as np
import pytest
from helpers import placed, shipped_tool
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from ramo_drake.cell.scene import AddBinPickingScene
from ramo_drake.cell.suction import SuctionGripper, suction_items
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import MODELS_DIR
from ramo_drake.control.controller import ReactiveController
from ramo_drake.control.trajectory_generator import TrajectoryGenerator
from ramo_drake.geometry.distance import sphere_arrays
from ramo_drake.geometry.tool import virtual_tool_spheres

SHIPPED_SDF = (MODELS_DIR / "suction_tool.sdf").read_text()


def _covered(spheres, points) -> np.ndarray:
    """Which points (n, 3) lie in at least one of the spheres."""
    centers, radii = sphere_arrays(spheres)
    return (np.linalg.norm(points[:, None] - centers[None], axis=2) <= radii + 1e-12).any(1)


def _in_cylinder(rng, radius, z0, z1, n=2000) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform(size=n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(z0, z1, n)])


def _with_tool(default_scenario, tmp_path, sdf_text):
    """The default scenario, no clutter, with its tool model replaced by `sdf_text`."""
    path = tmp_path / "tool.sdf"
    path.write_text(sdf_text)
    scenario = default_scenario.scenario
    robot = dc.replace(scenario.robot, tool_model=str(path))
    return dc.replace(default_scenario,
                      scenario=dc.replace(scenario, robot=robot, clutter=None, objects=[]))


def test_the_shipped_tool_is_read_from_its_model_and_its_virtual_tools_cover_it():
    tool = shipped_tool()
    # models/suction_tool.sdf, in the tool frame T at the lip: cup, tube, plate.
    assert [(c.name, c.radius) for c in tool.cylinders] == [
        ("cup", 0.0175), ("tube", 0.01), ("plate", 0.04)]
    assert np.allclose([(c.z0, c.z1) for c in tool.cylinders],
                       [(-0.02, 0.0), (-0.15, -0.02), (-0.17, -0.15)], atol=1e-12)
    assert tool.cup_diameter == pytest.approx(0.035)
    spheres = virtual_tool_spheres(tool)
    assert len(spheres) == 6
    rng = np.random.default_rng(0)
    for c in tool.cylinders:
        assert _covered(spheres, _in_cylinder(rng, c.radius, c.z0, c.z1)).all(), c.name
    angles = np.linspace(0, 2 * np.pi, 50)
    lip = tool.cup_radius * np.column_stack([np.cos(angles), np.sin(angles), 0 * angles])
    assert _covered(spheres, lip).all()
    with pytest.raises(Exception):
        spheres[0].center[0] = 1.0  # spheres are immutable


def test_a_wider_cup_in_the_tool_model_changes_the_pull_and_the_virtual_tools(
        default_scenario, tmp_path):
    shipped = ReactiveController(default_scenario,
                                 TrajectoryGenerator(default_scenario).models).tool_spheres
    wider = SHIPPED_SDF.replace("<radius>0.0175</radius>", "<radius>0.025</radius>")
    loaded = _with_tool(default_scenario, tmp_path, wider)

    controller = ReactiveController(loaded, TrajectoryGenerator(loaded).models)
    spheres = controller.tool_spheres
    assert [s.radius for s in spheres] != [s.radius for s in shipped]
    rng = np.random.default_rng(1)
    cup = _in_cylinder(rng, 0.025, -0.02, 0.0)
    assert _covered(spheres, cup).all()
    assert not _covered(shipped, cup).all()  # the shipped tool's spheres miss the wider cup

    # The pull of a full seal on a parcel's top face is the pressure on the wider cup.
    scene = AddBinPickingScene(dc.replace(loaded, scenario=dc.replace(
        loaded.scenario, objects=[placed("parcel", "parcel", [0.0, -0.52, 0.045])])),
        DiagramBuilder())
    assert scene.tool_geometry.cup_radius == 0.025
    gripper = SuctionGripper(scene.plant, scene.tool_frame, scene.tool_geometry.cup_radius,
                             suction_items(scene, loaded))
    context = gripper.CreateDefaultContext()
    poses = [RigidTransform()] * scene.plant.num_bodies()
    X_BT = scene.tool_frame.GetFixedPoseInBodyFrame()
    X_WT = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, -0.52, 0.071])
    poses[int(scene.tool_frame.body().index())] = X_WT @ X_BT.inverse()
    poses[int(scene.objects["parcel"].index())] = RigidTransform([0.0, -0.52, 0.045])
    gripper.body_poses_input.FixValue(context, poses)
    gripper.suction_on_input.FixValue(context, [1.0])
    force = gripper.GetOutputPort("force").Eval(context)[0]
    assert force == pytest.approx(90e3 * math.pi * 0.025**2, rel=1e-6)


@pytest.mark.parametrize("change, message", [
    (("<collision name=\"cup\">\n        <pose>0 0 0.16 0 0 0</pose>\n        <geometry>"
      "<cylinder><radius>0.0175</radius><length>0.02</length></cylinder>",
      "<collision name=\"cup\">\n        <pose>0 0 0.16 0 0 0</pose>\n        <geometry>"
      "<box><size>0.035 0.035 0.02</size></box>"),
     "collision geometry 'cup' of the tool is a Box"),
    (("<pose relative_to=\"suction_tool\">0 0 0.17 0 0 0</pose>",
      "<pose relative_to=\"suction_tool\">0 0 0.18 0 0 0</pose>"),
     "no collision cylinder of the tool ends at the origin of frame 'T'"),
    (("<collision name=\"tube\">\n        <pose>0 0 0.085 0 0 0</pose>",
      "<collision name=\"tube\">\n        <pose>0.02 0 0.085 0 0 0</pose>"),
     "collision cylinder 'tube' of the tool is not on the cup's axis"),
])
def test_a_tool_the_virtual_tools_cannot_cover_is_refused(default_scenario, tmp_path,
                                                           change, message):
    old, new = change
    assert SHIPPED_SDF.count(old) == 1, "test setup: the shipped SDF changed"
    loaded = _with_tool(default_scenario, tmp_path, SHIPPED_SDF.replace(old, new))
    with pytest.raises(RamoInputError, match=message) as error:
        AddBinPickingScene(loaded, DiagramBuilder())
    assert "robot.tool_model" in str(error.value) and "tool.sdf" in str(error.value)
