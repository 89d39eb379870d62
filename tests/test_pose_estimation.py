"""Pose estimation of the target item and target selection, on rendered camera images."""

import dataclasses as dc

import numpy as np
import pytest
from helpers import placed
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import InitializeParams, Simulator

from ramo_drake.config.catalog import BoxShape, CylinderShape, SphereShape
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.perception import PoseEstimationConfig
from ramo_drake.config.scenario import check_scenario
from ramo_drake.perception.cameras import snapshot_cameras
from ramo_drake.perception.pose_estimation import (ObjectObservation, ObjectPoseEstimator,
                                                   select_target)
from ramo_drake.perception.primitive_fit import rotation_error_deg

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


def test_ground_truth_leaves_out_turns_about_the_shapes_axes_of_symmetry(apart):
    # A can lying on the floor rolls 40 degrees about its axis and 2 cm along the
    # floor under the cup: its spin is left out (its grasp point stays where it was in
    # the world, as a fit sees it), its motion is not; its axis tilting is followed.
    loaded, snapshot = apart
    dut, context = estimator(loaded, snapshot, PoseEstimationConfig(mode="ground_truth"),
                             target="can_lying")
    X_first = RigidTransform(dut.X_WO_output.Eval(context))  # (a copy: Eval's is the state's)
    assert X_first.IsNearlyEqualTo(truth(APART, "can_lying"), 1e-12)
    index = int(snapshot.station.scene.objects["can_lying"].index())

    def estimate_at(X_WO):
        poses = list(snapshot.body_poses)
        poses[index] = X_WO
        dut.body_poses_input.FixValue(context, poses)
        dut.ExecuteInitializationEvents(context)  # a new estimate of the same target
        return RigidTransform(dut.X_WO_output.Eval(context))

    rolled = RigidTransform(X_first.rotation() @ RotationMatrix.MakeZRotation(np.radians(40)),
                            X_first.translation() + [0.0, 0.02, 0.0])
    X = estimate_at(rolled)
    np.testing.assert_allclose(X.translation(), rolled.translation(), atol=1e-12)
    np.testing.assert_allclose(X.rotation().matrix(), X_first.rotation().matrix(), atol=1e-9)
    tilted = RigidTransform(rolled.rotation() @ RotationMatrix.MakeXRotation(np.radians(10)),
                            rolled.translation())
    X = estimate_at(tilted)
    np.testing.assert_allclose(X.rotation().col(2), tilted.rotation().col(2), atol=1e-9)
    # A box has no such axis: its estimate is the plant's pose, whatever it turns by.
    dut, context = estimator(loaded, snapshot, PoseEstimationConfig(mode="ground_truth"),
                             target="parcel")
    index = int(snapshot.station.scene.objects["parcel"].index())
    X_parcel = truth(APART, "parcel")
    turned = RigidTransform(X_parcel.rotation() @ RotationMatrix.MakeZRotation(np.radians(40)),
                            X_parcel.translation())
    assert estimate_at(turned).IsNearlyEqualTo(turned, 1e-12)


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


# One item of each primitive type, apart, for the noisy fits.
ONE_OF_EACH = [APART[0], APART[1], APART[2],
               placed("ball", "ball", [-0.13, -0.45, 0.055])]


def noisy(loaded, depth_noise_std):
    perception = dc.replace(loaded.scenario.perception, depth_noise_std=depth_noise_std)
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, perception=perception))


class Refreshes:
    """Periodic estimates by a Simulator of the estimator alone (after the one its
    initialization made), on images that can be swapped between refreshes."""

    def __init__(self, dut, context, period):
        self.dut, self.period = dut, period
        self.simulator = Simulator(dut, context)
        self.simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        self.context = self.simulator.get_mutable_context()

    def show(self, snapshot):
        for camera, depth, label in zip(snapshot.depth_images, self.dut.depth_image_inputs,
                                        self.dut.label_image_inputs):
            depth.FixValue(self.context, snapshot.depth_images[camera])
            label.FixValue(self.context, snapshot.label_images[camera])

    def run(self, count=1):
        self.simulator.AdvanceTo(self.context.get_time() + count * self.period + 1e-9)


@pytest.fixture(scope="module")
def one_of_each(default_scenario):
    loaded = noisy(cell(default_scenario, ONE_OF_EACH), 0.002)
    return loaded, snapshot_cameras(loaded)


def test_tracked_poses_of_every_primitive_type_are_within_3_mm_and_3_degrees_at_2_mm_noise(
        one_of_each):
    loaded, snapshot = one_of_each
    dut, context = estimator(loaded, snapshot, PoseEstimationConfig(period=0.1))
    refreshes = Refreshes(dut, context, 0.1)
    refreshes.run(4)  # each item fitted once, then tracked
    tracks = dut.tracked_poses(refreshes.context)
    assert sorted(tracks) == sorted(i.name for i in ONE_OF_EACH)
    for name, tracked in tracks.items():
        shape = loaded.catalog.types[snapshot.station.scene.object_types[name]].shape
        X_true = truth(ONE_OF_EACH, name)
        assert tracked.status.startswith("tracked"), (name, tracked.status)
        assert np.linalg.norm(tracked.X_WO.translation() - X_true.translation()) < 3e-3, name
        assert rotation_error_deg(shape, tracked.X_WO.rotation(), X_true.rotation()) < 3.0, name


def test_no_symmetric_primitive_flips_over_50_refreshes_of_a_resting_pile(default_scenario):
    from ramo_drake.cell.simulation import settle
    from ramo_drake.config.scenario import with_seed
    loaded = noisy(settle(with_seed(default_scenario, 1)), 0.002)
    snapshot = snapshot_cameras(loaded)
    dut, context = estimator(loaded, snapshot, PoseEstimationConfig(period=0.1))
    refreshes = Refreshes(dut, context, 0.1)
    refreshes.run(5)  # every item fitted once (one a refresh)
    last = dut.tracked_poses(refreshes.context)
    assert len(last) == len(loaded.scenario.objects)
    for _ in range(50):
        refreshes.run()
        now = dut.tracked_poses(refreshes.context)
        for name, tracked in now.items():
            # The frames themselves, not modulo the symmetries: no axis changes sign.
            turn = last[name].X_WO.rotation().inverse() @ tracked.X_WO.rotation()
            assert np.degrees(turn.ToAngleAxis().angle()) < 3.0, (name, tracked.status)
            assert np.linalg.norm(tracked.X_WO.translation()
                                  - last[name].X_WO.translation()) < 3e-3, name
        last = now


@pytest.fixture(scope="module")
def parcel_pushed(default_scenario):
    """APART with the parcel 3 cm further along -y."""
    items = [dc.replace(i, X_WO=Transform(RigidTransform([0.0, -0.03, 0.0])
                                          @ i.X_WO.GetDeterministicValue()))
             if i.name == "parcel" else i for i in APART]
    loaded = cell(default_scenario, items)
    return items, snapshot_cameras(loaded)


def test_a_pose_that_jumps_beyond_the_bound_is_held_back_with_a_reason_then_taken(
        apart, parcel_pushed):
    loaded, snapshot = apart
    config = PoseEstimationConfig(period=0.1, max_jump=0.02, max_held=3)
    dut, context = estimator(loaded, snapshot, config, target="parcel")
    refreshes = Refreshes(dut, context, 0.1)
    refreshes.run(2)
    before = dut.X_WO_output.Eval(refreshes.context)
    assert dut.pose_status_output.Eval(refreshes.context).startswith("tracked")
    items, pushed = parcel_pushed
    refreshes.show(pushed)
    for k in (1, 2):
        refreshes.run()
        assert dut.X_WO_output.Eval(refreshes.context).IsExactlyEqualTo(before)
        status = dut.pose_status_output.Eval(refreshes.context)
        assert status.startswith(f"held ({k} of 3): the new estimate moved 3.0 cm > 2.0 cm"), \
            status
    refreshes.run()
    assert "taken once seen on 3 refreshes in a row" in dut.pose_status_output.Eval(
        refreshes.context)
    X_WO = dut.X_WO_output.Eval(refreshes.context)
    assert np.linalg.norm(X_WO.translation()
                          - truth(items, "parcel").translation()) < 3e-3


def test_a_requested_item_never_seen_is_not_handed_on_with_a_made_up_pose(apart):
    from pydrake.systems.sensors import ImageLabel16I
    loaded, snapshot = apart
    dut, context = estimator(loaded, snapshot, target="parcel")
    blank = ImageLabel16I(*[snapshot.label_images["camera_bin_left"].width(),
                            snapshot.label_images["camera_bin_left"].height()])
    for label in dut.label_image_inputs:
        label.FixValue(context, blank)  # no pixel shows an item
    fresh = dut.CreateDefaultContext()
    context.SetTimeStateAndParametersFrom(fresh)
    dut.ExecuteInitializationEvents(context)
    assert dut.object_name_output.Eval(context) == ""
    assert dut.pose_status_output.Eval(context) == "parcel: not seen, no estimate yet"
    assert "parcel has no pose estimate yet" in dut.selection_reason_output.Eval(context)
