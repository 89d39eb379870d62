"""Point-cloud sources: camera accuracy against the CAD geometry, self-filter, sensor
effects, files, wiring, and the replay of the changing cloud."""

import base64
import dataclasses as dc

import numpy as np
import open3d as o3d
import pytest
from helpers import placed
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import Cylinder, Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ramo_drake.cell.station import build_station
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.perception import PerceptionConfig, TimedCloudFile
from ramo_drake.config.scenario import check_scenario
from ramo_drake.geometry.signed_distance import signed_distance_to_shape
from ramo_drake.perception.cameras import CameraPointCloudSource, CameraRays, snapshot_cameras
from ramo_drake.perception.cell_model import known_wall_points
from ramo_drake.perception.cloud_files import load_cloud_file, save_cloud_file
from ramo_drake.perception.cloud_source import voxel_downsample
from ramo_drake.perception.self_filter import bin_wall_solids, distance_to_solids, work_volume
from ramo_drake.perception.sources import (AddPointCloudSource, FilePointCloudSource,
                                           GeometryPointCloudSource)
from ramo_drake.visualization.clouds import PointCloudVisualizer

# The arm reaching over the bin with the tool 0.4 m above the floor, in both cameras'
# view (found with Drake's InverseKinematics: T at (0.05, -0.50, 0.42), cup down).
Q_OVER_BIN_DEG = [-78.43, 15.81, -9.62, -80.61, 4.21, 84.62, 89.62]


# Four items resting apart on the bin floor (its top is at z = 0.02).
ITEMS = [placed("can", "can", [-0.1, -0.6, 0.08], [0, 0, 0]),
         placed("parcel", "parcel", [0.1, -0.6, 0.045], [0, 0, 30]),
         placed("envelope", "envelope", [0.02, -0.45, 0.025], [0, 0, -20]),
         placed("can_lying", "can", [-0.12, -0.45, 0.053], [90, 0, 25])]


@pytest.fixture(scope="module")
def cell(default_scenario):
    scenario = dc.replace(default_scenario.scenario, objects=ITEMS, clutter=None)
    return check_scenario(scenario, source="test cell", base_dir=default_scenario.base_dir)


@pytest.fixture(scope="module")
def at_home(cell):
    return snapshot_cameras(cell)


@pytest.fixture(scope="module")
def over_bin(cell, at_home):
    return snapshot_cameras(cell, np.radians(Q_OVER_BIN_DEG), station=at_home.station)


def camera_source(cell, snapshot, config=PerceptionConfig(), held=""):
    """A camera source fed with the snapshot's images; its context, initialized."""
    cameras = cell.scenario.cameras
    dut = CameraPointCloudSource(cameras, snapshot.station.scene, cell, config)
    context = dut.CreateDefaultContext()
    for camera, port in zip(cameras, dut.depth_image_inputs):
        port.FixValue(context, snapshot.depth_images[camera.name])
    dut.body_poses_input.FixValue(context, snapshot.body_poses)
    dut.held_object_input.FixValue(context, held)
    dut.ExecuteInitializationEvents(context)
    return dut, context


def geometry_source(cell, snapshot, config=PerceptionConfig(source="geometry")):
    dut = GeometryPointCloudSource(snapshot.station.scene, cell, config)
    context = dut.CreateDefaultContext()
    dut.body_poses_input.FixValue(context, snapshot.body_poses)
    dut.ExecuteInitializationEvents(context)
    return dut, context


def xyz(dut, context):
    return np.asarray(dut.point_cloud_W_output.Eval(context).xyzs(), dtype=float)


def nearest_distances(a, b):
    """Distance from each point of a (3 x N) to its nearest neighbour in b."""
    cloud = lambda p: o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p.T))
    return np.asarray(cloud(a).compute_point_cloud_distance(cloud(b)))


def test_camera_cloud_matches_the_sampled_geometry(cell, at_home):
    camera, camera_context = camera_source(cell, at_home)
    reference, reference_context = geometry_source(
        cell, at_home, PerceptionConfig(source="geometry", geometry_spacing=0.002, voxel_size=0))
    seen = xyz(camera, camera_context)
    assert seen.shape[1] > 5000
    distance = nearest_distances(seen, xyz(reference, reference_context))
    assert distance.mean() < 3e-3, f"mean nearest-neighbour distance {distance.mean():.4f} m"
    assert np.percentile(distance, 99) < 5e-3
    # Every item is in it.
    for item in ITEMS:
        p = item.X_WO.GetDeterministicValue().translation()
        assert np.min(np.linalg.norm(seen - p[:, None], axis=0)) < 0.06, item.name
    assert camera.cloud_age_output.Eval(camera_context)[0] == pytest.approx(0.0, abs=1e-12)


def test_cloud_stays_in_the_work_volume(cell, at_home):
    camera, context = camera_source(cell, at_home)
    volume = work_volume(cell, PerceptionConfig())
    assert volume.contains(xyz(camera, context)).all()


def test_self_filter_removes_the_robot_and_keeps_the_rest(cell, over_bin):
    scene = over_bin.station.scene
    plant = scene.plant
    robot_labels = {int(i) for instance in (scene.robot, scene.tool)
                    for i in plant.GetBodyIndices(instance)}
    dut, _ = camera_source(cell, over_bin)
    volume = work_volume(cell, PerceptionConfig())
    points, labels = [], []
    for camera in cell.scenario.cameras:
        rays = CameraRays(camera, 1, volume)
        p_W, index = rays.points_W(rays.depth_values(over_bin.depth_images[camera.name]))
        points.append(p_W.astype(float))
        labels.append(np.asarray(over_bin.label_images[camera.name].data).reshape(-1)[index])
    points, labels = np.hstack(points), np.concatenate(labels)
    on_robot = np.isin(labels, list(robot_labels))
    assert on_robot.sum() > 2000, "test setup: the arm should be in the cameras' view"
    keep = dut.self_filter.keep(points, over_bin.body_poses)
    assert 1 - keep[on_robot].mean() >= 0.99, f"removed {1 - keep[on_robot].mean():.4f}"
    assert keep[~on_robot].mean() >= 0.99, f"kept {keep[~on_robot].mean():.4f}"


def test_self_filter_removes_the_held_item(cell, over_bin):
    can = over_bin.body_poses[int(over_bin.station.scene.objects["can"].index())]
    near_can = lambda p: np.linalg.norm(p[:2] - can.translation()[:2, None], axis=0) < 0.03
    dut, context = camera_source(cell, over_bin)
    assert near_can(xyz(dut, context)).sum() > 50
    dut, context = camera_source(cell, over_bin, held="can")
    assert near_can(xyz(dut, context)).sum() == 0
    with pytest.raises(ValueError, match="held_object: unknown item 'nothing'"):
        camera_source(cell, over_bin, held="nothing")


def test_walls_not_sensed_removes_the_wall_points(cell, at_home):
    scene = at_home.station.scene
    walls = bin_wall_solids(scene)
    for make, kind in ((camera_source, "cameras"), (geometry_source, "geometry")):
        with_walls = xyz(*make(cell, at_home, PerceptionConfig(source=kind)))
        without = xyz(*make(cell, at_home, PerceptionConfig(source=kind, walls_sensed=False)))
        to_wall = lambda p: distance_to_solids(p, walls, at_home.body_poses)
        assert (to_wall(with_walls) < 2e-3).sum() > 1000, kind
        assert (to_wall(without) < 2e-3).sum() == 0, kind
        # The floor and the items stay (the voxel grids differ a little in origin).
        away = lambda p: (to_wall(p) > 0.01).sum()
        assert away(without) == pytest.approx(away(with_walls), rel=0.03), kind


def test_the_known_walls_are_the_walls_a_sensed_cloud_shows(cell, at_home):
    scene = at_home.station.scene
    walls = bin_wall_solids(scene)
    config = PerceptionConfig(source="geometry")
    known = known_wall_points(scene, cell, config)
    assert np.abs(distance_to_solids(known, walls, at_home.body_poses)).max() < 1e-6
    sensed = xyz(*geometry_source(cell, at_home, config))
    on_walls = sensed[:, distance_to_solids(sensed, walls, at_home.body_poses) < 2e-3]
    # Every wall point the sensor would show has a known one within a voxel's diagonal
    # (both thinned on voxel grids), and the known points reach no farther than the
    # work volume the cloud is cut to.
    assert nearest_distances(on_walls, known).max() < np.sqrt(3) * config.voxel_size
    assert work_volume(cell, config).contains(known).all()


def test_geometry_cloud_moves_with_the_items(cell, at_home):
    dut, context = geometry_source(cell, at_home)
    index = int(at_home.station.scene.objects["can"].index())
    X_old = at_home.body_poses[index]
    moved = list(at_home.body_poses)
    moved[index] = RigidTransform([0.05, -0.52, 0.2]) @ RigidTransform(X_old.rotation())

    def on_can(X_WO):
        cloud = xyz(dut, context)
        above_floor = cloud[:, cloud[2] > 0.03]  # the bin floor touches the can's bottom
        return (np.abs(signed_distance_to_shape((X_WO.inverse() @ above_floor).T,
                                                Cylinder(0.033, 0.12)))
                < 1e-3).sum()

    assert on_can(X_old) > 300
    dut.body_poses_input.FixValue(context, moved)
    simulator = Simulator(dut, context)
    simulator.Initialize(InitializeParams(suppress_initialization_events=True))
    assert on_can(X_old) > 300  # not refreshed yet
    simulator.AdvanceTo(0.15)  # one periodic refresh, at 0.1 s
    assert on_can(moved[index]) > 300
    assert on_can(X_old) == 0
    assert dut.cloud_age_output.Eval(context)[0] == pytest.approx(0.05, abs=1e-9)


def test_geometry_cloud_leaves_out_the_held_item(cell, at_home):
    dut, context = geometry_source(cell, at_home)
    index = int(at_home.station.scene.objects["can"].index())
    X_WO = at_home.body_poses[index]

    def on_can():
        cloud = xyz(dut, context)
        above_floor = cloud[:, cloud[2] > 0.03]
        return (np.abs(signed_distance_to_shape((X_WO.inverse() @ above_floor).T,
                                                Cylinder(0.033, 0.12)))
                < 1e-3).sum()

    assert on_can() > 300
    n_all = xyz(dut, context).shape[1]
    dut.held_object_input.FixValue(context, "can")
    dut.ExecuteInitializationEvents(context)
    assert on_can() == 0
    assert 0 < xyz(dut, context).shape[1] < n_all  # the rest of the bin is still there


def test_a_dropout_keeps_the_last_cloud_and_its_age_grows(cell, at_home):
    config = PerceptionConfig(dropout_probability=0.5, seed=3)
    dut, context = camera_source(cell, at_home, config)
    simulator = Simulator(dut, context)
    ages, clouds = [], []
    for k in range(1, 13):
        simulator.AdvanceTo(0.1 * k + 0.05)
        ages.append(dut.cloud_age_output.Eval(context)[0])
        clouds.append(xyz(dut, context).copy())
    ages = np.array(ages)
    # Some refreshes dropped out (the age passed one period) and some did not.
    assert (ages > 0.1 + 1e-9).any() and (np.abs(ages - 0.05) < 1e-9).any()
    for k in range(1, len(ages)):
        if ages[k] > ages[k - 1]:  # no refresh since the previous sample
            assert ages[k] == pytest.approx(ages[k - 1] + 0.1, abs=1e-9)
            np.testing.assert_array_equal(clouds[k], clouds[k - 1])
    # The same seed gives the same dropouts.
    again, again_context = camera_source(cell, at_home, config)
    Simulator(again, again_context).AdvanceTo(1.25)
    assert again.cloud_age_output.Eval(again_context)[0] == pytest.approx(ages[-1], abs=1e-9)


def test_depth_noise_is_seeded(cell, at_home):
    noisy = lambda seed: xyz(*camera_source(
        cell, at_home, PerceptionConfig(depth_noise_std=0.002, seed=seed, voxel_size=0)))
    clean = xyz(*camera_source(cell, at_home, PerceptionConfig(voxel_size=0)))
    a, b, c = noisy(1), noisy(1), noisy(2)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or np.abs(a - c).max() > 1e-4
    # Depth noise of 2 mm moves points by about 2 mm (along the rays).
    common = min(a.shape[1], clean.shape[1])
    assert 1e-3 < np.median(nearest_distances(a[:, :common], clean)) < 3e-3


@pytest.mark.parametrize("suffix", [".pcd", ".ply", ".npy"])
def test_cloud_file_round_trip(tmp_path, suffix):
    points = np.random.default_rng(0).uniform(-1, 1, (3, 500))
    path = save_cloud_file(tmp_path / f"cloud{suffix}", points)
    np.testing.assert_allclose(load_cloud_file(path), points, atol=1e-6)
    with pytest.raises(RamoInputError, match="exists already"):
        save_cloud_file(path, points)


def test_bad_cloud_files_are_refused_naming_the_file(tmp_path):
    o3d_write = lambda path, p: o3d.io.write_point_cloud(
        str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)))
    np.save(tmp_path / "empty.npy", np.zeros((0, 3)))
    np.save(tmp_path / "nan.npy", np.full((10, 3), np.nan))
    np.save(tmp_path / "shape.npy", np.zeros((10, 4)))
    np.save(tmp_path / "flat.npy", np.zeros(12))
    (tmp_path / "zero_bytes.pcd").write_bytes(b"")
    (tmp_path / "garbage.ply").write_text("not a ply file\n")
    o3d_write(tmp_path / "empty.pcd", np.zeros((0, 3)))
    o3d_write(tmp_path / "nan.ply", np.full((5, 3), np.nan))
    cases = {"empty.npy": "empty", "nan.npy": "no finite points", "shape.npy": "N x 3",
             "flat.npy": "N x 3", "zero_bytes.pcd": "empty", "garbage.ply": "empty",
             "empty.pcd": "empty", "nan.ply": "no finite points", "missing.pcd": "not found",
             "cloud.xyz": "unknown point-cloud format"}
    for name, fault in cases.items():
        with pytest.raises(RamoInputError, match=fault) as error:
            load_cloud_file(tmp_path / name)
        assert name in str(error.value)


def test_file_source_switches_clouds_at_their_times(tmp_path):
    first = save_cloud_file(tmp_path / "a.npy", np.zeros((3, 4)))
    second = save_cloud_file(tmp_path / "b.pcd", np.ones((3, 7)))
    dut = FilePointCloudSource([(0.0, first), (1.0, second)], PerceptionConfig(voxel_size=0))
    context = dut.CreateDefaultContext()
    for t, size, age in ((0.0, 4, 0.0), (0.5, 4, 0.5), (1.0, 7, 0.0), (2.5, 7, 1.5)):
        context.SetTime(t)
        assert dut.point_cloud_W_output.Eval(context).size() == size
        assert dut.cloud_age_output.Eval(context)[0] == pytest.approx(age)


def station_diagram(cell, config):
    builder = DiagramBuilder()
    station = build_station(cell)
    builder.AddSystem(station.diagram)
    home = np.concatenate([station.scene.home_q, np.zeros(len(station.scene.home_q))])
    command = builder.AddSystem(ConstantVectorSource(home))
    builder.Connect(command.get_output_port(), station.diagram.GetInputPort("robot_desired_state"))
    source = AddPointCloudSource(builder, station, cell, config)
    return builder.Build(), source


def test_point_cloud_source_factory_wires_each_kind(cell, at_home, tmp_path):
    save_cloud_file(tmp_path / "cloud.ply", np.array([[0.0], [-0.52], [0.1]]) + np.zeros((3, 3)))
    with_file = dc.replace(cell, base_dir=tmp_path)
    for config in (PerceptionConfig(), PerceptionConfig(source="geometry"),
                   PerceptionConfig(source="file", file="cloud.ply"),
                   PerceptionConfig(source="file", file_sequence=[
                       TimedCloudFile(0.0, "cloud.ply"), TimedCloudFile(0.5, "cloud.ply")])):
        diagram, source = station_diagram(with_file, config)
        context = diagram.CreateDefaultContext()
        diagram.ExecuteInitializationEvents(context)
        cloud = source.GetOutputPort("point_cloud_W").Eval(source.GetMyContextFromRoot(context))
        assert cloud.size() > 0, config.source
    with pytest.raises(RamoInputError, match=r"perception.file: .*missing.ply: point-cloud file "
                                              r"not found"):
        station_diagram(with_file, PerceptionConfig(source="file", file="missing.ply"))
    for bad, fault in ((PerceptionConfig(source="lidar"), "unknown source 'lidar'"),
                       (PerceptionConfig(source="file"), "exactly one of"),
                       (PerceptionConfig(refresh_period=0), "refresh_period"),
                       (PerceptionConfig(dropout_probability=1.0), "dropout_probability")):
        with pytest.raises(RamoInputError, match=fault):
            station_diagram(cell, bad)


def test_perception_config_loads_from_yaml():
    config = yaml_load_typed(schema=PerceptionConfig, data="""
        source: file
        walls_sensed: false
        file_sequence:
          - {time: 0.0, file: a.pcd}
          - {time: 1.5, file: b.pcd}
        """)
    assert config.source == "file" and not config.walls_sensed
    assert [(f.time, f.file) for f in config.file_sequence] == [(0.0, "a.pcd"), (1.5, "b.pcd")]
    assert config.refresh_period == pytest.approx(0.1)


def test_voxel_downsample_keeps_one_point_per_cell():
    points = np.array([[0.001, 0.002, 0.011, 0.0012], [0, 0, 0, 0.0049], [0, 0, 0, 0]])
    thinned = voxel_downsample(points, 0.005)
    np.testing.assert_array_equal(thinned, points[:, [0, 2]])
    assert voxel_downsample(points, 0.0).shape == (3, 4)


def test_replay_shows_the_cloud_changing_and_draws_a_still_one_once(cell, at_home):
    meshcat = Meshcat()
    builder = DiagramBuilder()
    source = builder.AddSystem(GeometryPointCloudSource(
        at_home.station.scene, cell, PerceptionConfig(source="geometry", geometry_spacing=0.02)))
    builder.ExportInput(source.body_poses_input, "body_poses")
    visualizer = builder.AddSystem(PointCloudVisualizer(meshcat))
    builder.Connect(source.point_cloud_W_output, visualizer.point_cloud_W_input)
    builder.Connect(source.cloud_age_output, visualizer.cloud_age_input)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.get_input_port(0).FixValue(context, at_home.body_poses)
    meshcat.StartRecording()
    # Refreshes at 0, 0.1, 0.2, 0.3 s, each drawn at the visualizer's next check: the
    # one at 0.1 s is the cloud of 0 s again, so only that one is drawn. An item then
    # rises by 1 cm: the cloud of 0.2 s is drawn; the one of 0.3 s is that one again.
    simulator.AdvanceTo(0.18)
    poses = list(at_home.body_poses)
    item = at_home.station.scene.objects[ITEMS[0].name].index()
    poses[item] = RigidTransform([0.0, 0.0, 0.01]) @ poses[item]
    diagram.get_input_port(0).FixValue(context, poses)
    simulator.AdvanceTo(0.38)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    commands = replay_commands(meshcat.StaticHtml())
    drawn = [k for k in range(4) if any(
        f"/cloud/{k}".encode() in c and b"set_object" in c for c in commands)]
    assert drawn == [0, 1]
    animation = [c for c in commands if b"set_animation" in c]
    assert len(animation) == 1
    for k in drawn:
        assert f"/cloud/{k}".encode() in animation[0]
    assert b".visible" in animation[0]


def replay_commands(html):
    """The Meshcat commands embedded in a StaticHtml replay (msgpack bytes each)."""
    prefix = 'fetch("data:application/octet-binary;base64,'
    chunks = html.split(prefix)[1:]
    return [base64.b64decode(chunk[:chunk.index('"')]) for chunk in chunks]
