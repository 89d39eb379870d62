"""Pose estimation of the target item and target selection, on rendered camera images."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.math import RotationMatrix

from ramo_drake.errors import RamoInputError
from ramo_drake.objects import BoxShape, CylinderShape, SphereShape
from ramo_drake.perception import snapshot_cameras
from ramo_drake.pose_estimation import (ObjectObservation, ObjectPoseEstimator,
                                        PoseEstimationConfig, rotation_error_deg,
                                        select_target)
from ramo_drake.scenario import check_scenario
from helpers import placed


# Apart on the bin floor (top at z = 0.02), each in full view.
APART = [placed("can", "can", [-0.1, -0.6, 0.08], [0, 0, 0]),
         placed("parcel", "parcel", [0.1, -0.6, 0.045], [0, 0, 30]),
         placed("envelope", "envelope", [0.02, -0.45, 0.025], [0, 0, -20]),
         placed("can_lying", "can", [-0.12, -0.45, 0.053], [90, 0, 25])]
# The same parcel with an envelope held 4 cm above it, hiding about half of it.
OCCLUDED = [placed("parcel", "parcel", [0.1, -0.6, 0.045], [0, 0, 30]),
            placed("envelope", "envelope", [0.16, -0.6, 0.115], [0, 0, 90])]


def cell(default_scenario, items):
    scenario = dc.replace(default_scenario.scenario, objects=items, clutter=None)
    return check_scenario(scenario, source="test cell", base_dir=default_scenario.base_dir)


@pytest.fixture(scope="module")
def apart(default_scenario):
    loaded = cell(default_scenario, APART)
    return loaded, snapshot_cameras(loaded)


@pytest.fixture(scope="module")
def occluded(default_scenario):
    loaded = cell(default_scenario, OCCLUDED)
    return loaded, snapshot_cameras(loaded)


def estimator(loaded, snapshot, config=PoseEstimationConfig(), target=""):
    """An estimator fed with the snapshot's images, initialized (one estimate made)."""
    cameras = loaded.scenario.cameras
    dut = ObjectPoseEstimator(snapshot.station.scene, loaded, cameras, config)
    context = dut.CreateDefaultContext()
    for camera, depth, label in zip(cameras, dut.depth_image_inputs, dut.label_image_inputs):
        depth.FixValue(context, snapshot.depth_images[camera.name])
        label.FixValue(context, snapshot.label_images[camera.name])
    dut.body_poses_input.FixValue(context, snapshot.body_poses)
    dut.target_object_input.FixValue(context, target)
    dut.ExecuteInitializationEvents(context)
    return dut, context


def truth(items, name):
    return next(i for i in items if i.name == name).X_WO.GetDeterministicValue()


def test_label_images_hold_body_indices(apart):
    loaded, snapshot = apart
    labels = np.unique(np.asarray(snapshot.label_images["camera_bin_left"].data))
    for name, body in snapshot.station.scene.objects.items():
        assert int(body.index()) in labels, name
    assert int(snapshot.station.scene.plant.GetBodyByName("bin").index()) in labels


@pytest.mark.parametrize("name", ["can", "can_lying", "parcel", "envelope"])
def test_unoccluded_items_are_located_within_5_mm_and_5_degrees(apart, name):
    loaded, snapshot = apart
    dut, context = estimator(loaded, snapshot, target=name)
    assert dut.object_name_output.Eval(context) == name
    X_WO = dut.X_WO_output.Eval(context)
    X_true = truth(APART, name)
    shape = loaded.catalog.types[dut.type_name_output.Eval(context)].shape
    assert np.linalg.norm(X_WO.translation() - X_true.translation()) < 5e-3
    assert rotation_error_deg(shape, X_WO.rotation(), X_true.rotation()) < 5.0
    assert dut.fit_quality_output.Eval(context)[0] > 0.85


def test_a_partly_hidden_item_reports_a_lower_fit_quality(apart, occluded):
    in_view = estimator(*apart, target="parcel")
    hidden = estimator(*occluded, target="parcel")
    quality = lambda dut_context: dut_context[0].fit_quality_output.Eval(dut_context[1])[0]
    assert quality(in_view) > 0.85
    assert quality(hidden) < min(0.85, quality(in_view) - 0.1)


def test_the_strategy_chooses_the_target_and_says_why(apart):
    loaded, snapshot = apart
    dut, context = estimator(loaded, snapshot, PoseEstimationConfig(strategy="highest"))
    assert dut.object_name_output.Eval(context) == "can"  # its top is at 0.14 m
    reason = dut.selection_reason_output.Eval(context)
    assert reason.startswith("highest: can (can) top at z = 0.14")
    observations = dut.observe(context)
    assert {o.name for o in observations} == {i.name for i in APART}
    name, reason = select_target(observations, "most_exposed")
    best = max(observations, key=lambda o: o.exposure)
    assert name == best.name and reason.startswith(f"most_exposed: {name}")


def test_select_target_on_given_observations():
    def seen(name, top_z, visible_area, count=100):
        return ObjectObservation(name=name, type_name="t", shape=SphereShape(),
                                 points_W=np.zeros((3, 0)), camera=np.zeros(0),
                                 thinned_count=count, visible_area=visible_area,
                                 surface_area=0.01, top_z=top_z)
    observations = [seen("low_open", 0.05, 0.006), seen("high_buried", 0.12, 0.002),
                    seen("barely", 0.30, 0.009, count=5)]
    assert select_target(observations, "highest", min_points=30)[0] == "high_buried"
    name, reason = select_target(observations, "most_exposed", min_points=30)
    assert name == "low_open" and "60%" in reason and "of 2 seen" in reason
    assert select_target([], "highest") == ("", "highest: no item seen with at least 1 points")
    with pytest.raises(ValueError, match="unknown 'random'"):
        select_target(observations, "random")


def test_ground_truth_mode_adds_seeded_noise(apart):
    loaded, snapshot = apart
    exact, context = estimator(loaded, snapshot, PoseEstimationConfig(mode="ground_truth"),
                               target="parcel")
    assert exact.X_WO_output.Eval(context).IsNearlyEqualTo(truth(APART, "parcel"), 1e-12)
    assert exact.fit_quality_output.Eval(context)[0] == 1.0
    noisy = PoseEstimationConfig(mode="ground_truth", position_noise_std=0.002,
                                 orientation_noise_std_deg=1.0, seed=4)
    poses = [estimator(loaded, snapshot, noisy, "parcel") for _ in range(2)]
    X = [dut.X_WO_output.Eval(c) for dut, c in poses]
    assert X[0].IsExactlyEqualTo(X[1])
    error = np.linalg.norm(X[0].translation() - truth(APART, "parcel").translation())
    assert 0 < error < 0.02


def test_the_target_is_kept_while_seen(apart):
    loaded, snapshot = apart
    dut, context = estimator(loaded, snapshot, PoseEstimationConfig(strategy="highest"),
                             target="envelope")
    dut.target_object_input.FixValue(context, "")
    dut.ExecuteInitializationEvents(context)  # a new estimate, no request
    assert dut.object_name_output.Eval(context) == "envelope"
    assert dut.selection_reason_output.Eval(context) == "kept: requested: envelope"


def test_rotation_error_respects_the_symmetries():
    flip = RotationMatrix.MakeXRotation(np.pi)
    spin = RotationMatrix.MakeZRotation(1.0)
    assert rotation_error_deg(CylinderShape(), RotationMatrix(), spin @ flip) == pytest.approx(
        0.0, abs=1e-6)
    assert rotation_error_deg(BoxShape(), RotationMatrix(), flip) == pytest.approx(0.0, abs=1e-6)
    assert rotation_error_deg(BoxShape(), RotationMatrix(), spin) == pytest.approx(
        np.degrees(1.0), abs=1e-6)


def test_bad_configs_are_refused(apart):
    loaded, snapshot = apart
    for config, fault in ((PoseEstimationConfig(mode="magic"), "mode: unknown mode 'magic'"),
                          (PoseEstimationConfig(strategy="lowest"), "unknown strategy"),
                          (PoseEstimationConfig(period=0), "period")):
        with pytest.raises(RamoInputError, match=fault):
            estimator(loaded, snapshot, config)
