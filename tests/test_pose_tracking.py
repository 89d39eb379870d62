"""Tracking a primitive's pose between refreshes: the Gauss-Newton refinement, the
symmetric branch, and the rule that holds back an estimate that jumps."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from ramo_drake.config.catalog import BoxShape, CylinderShape, EnvelopeShape, SphereShape
from ramo_drake.geometry.sampling import surface_samples
from ramo_drake.geometry.shapes import drake_shape
from ramo_drake.perception.pose_tracking import (TrackingLimits, pose_jump, refine_pose,
                                                 same_branch, track)
from ramo_drake.perception.primitive_fit import rotation_error_deg

CAN = CylinderShape(diameter=0.066, height=0.12)
PARCEL = BoxShape(size=[0.15, 0.10, 0.05])
ENVELOPE = EnvelopeShape(length=0.22, width=0.11, thickness=0.01)
BALL = SphereShape(diameter=0.07)
CAMERA = np.array([0.0, -0.5, 0.8])
X_TRUE = RigidTransform(RollPitchYaw(0.3, -0.2, 0.8), [0.05, -0.5, 0.1])


def seen_points(shape, X_WO, noise, seed=0):
    """Points on the primitive's faces that face CAMERA, with noise along the rays."""
    p_O, n_O = surface_samples(drake_shape(shape), 0.003)
    p_W = X_WO.multiply(p_O)
    n_W = X_WO.rotation().matrix() @ n_O
    facing = np.sum(n_W * (CAMERA[:, None] - p_W), axis=0) > 0.2 * np.linalg.norm(
        CAMERA[:, None] - p_W, axis=0)
    p_W = p_W[:, facing]
    ray = (p_W - CAMERA[:, None]) / np.linalg.norm(p_W - CAMERA[:, None], axis=0)
    return p_W + ray * np.random.default_rng(seed).normal(0, noise, p_W.shape[1])


@pytest.mark.parametrize("shape", [CAN, PARCEL, ENVELOPE, BALL], ids=type)
def test_refinement_from_a_nearby_start_finds_the_pose_within_3_mm_and_3_degrees(shape):
    points = seen_points(shape, X_TRUE, noise=0.002)
    start = RigidTransform(RollPitchYaw(0.05, -0.04, 0.06), [0.006, -0.005, 0.004]) @ X_TRUE
    refined = refine_pose(points, np.repeat(CAMERA[:, None], points.shape[1], axis=1),
                          drake_shape(shape), start)
    assert np.linalg.norm(refined.X_WO.translation() - X_TRUE.translation()) < 3e-3
    assert rotation_error_deg(shape, refined.X_WO.rotation(), X_TRUE.rotation()) < 3.0
    assert refined.inlier_ratio > 0.6


def test_refinement_keeps_the_start_in_directions_the_points_do_not_constrain():
    # A can's spin about its axis: any spin fits the points; the start's is kept.
    points = seen_points(CAN, X_TRUE, noise=0.0)
    spun = X_TRUE @ RigidTransform(RotationMatrix.MakeZRotation(0.7))
    refined = refine_pose(points, np.repeat(CAMERA[:, None], points.shape[1], axis=1),
                          drake_shape(CAN), spun)
    turn = spun.rotation().inverse() @ refined.X_WO.rotation()
    assert np.degrees(turn.ToAngleAxis().angle()) < 0.5


@pytest.mark.parametrize("shape, symmetry", [
    (CAN, RotationMatrix.MakeXRotation(np.pi) @ RotationMatrix.MakeZRotation(1.0)),
    (PARCEL, RotationMatrix.MakeYRotation(np.pi)),
    (ENVELOPE, RotationMatrix.MakeZRotation(np.pi))], ids=["can", "parcel", "envelope"])
def test_the_symmetric_pose_nearest_the_last_one_is_kept(shape, symmetry):
    R_last = X_TRUE.rotation()
    slightly = RotationMatrix(RollPitchYaw(0.02, 0.0, -0.03)) @ R_last
    flipped = slightly @ symmetry  # the same shape, its frame's labels changed
    R = same_branch(shape, flipped, R_last)
    assert np.degrees((R_last.inverse() @ R).ToAngleAxis().angle()) < 3.0
    assert rotation_error_deg(shape, R, flipped) < 1e-6  # still the estimate


def test_a_jump_is_held_back_with_its_reason_until_it_persists():
    limits = TrackingLimits(max_jump=0.02, max_held=3)
    first = track(None, PARCEL, X_TRUE, 0.9, "fitted", limits)
    assert first.X_WO.IsExactlyEqualTo(X_TRUE) and "first estimate" in first.status
    small = RigidTransform([0.005, 0.0, 0.0]) @ X_TRUE
    assert track(first, PARCEL, small, 0.9, "tracked", limits).X_WO.IsNearlyEqualTo(
        small, 1e-12)

    moved = RigidTransform([0.0, 0.03, 0.0]) @ X_TRUE
    state = first
    for k in (1, 2):
        state = track(state, PARCEL, moved, 0.9, "fitted", limits)
        assert state.X_WO.IsExactlyEqualTo(X_TRUE), k
        assert state.status.startswith(f"held ({k} of 3)") and "moved 3.0 cm > 2.0 cm" in \
            state.status
    state = track(state, PARCEL, moved, 0.9, "fitted", limits)
    assert state.X_WO.IsNearlyEqualTo(moved, 1e-12)
    assert "taken once seen on 3 refreshes in a row" in state.status


def test_estimates_that_flicker_or_fit_poorly_are_never_taken():
    limits = TrackingLimits(max_jump=0.02, max_held=3, min_quality=0.2)
    state = track(None, PARCEL, X_TRUE, 0.9, "fitted", limits)
    for k in range(6):  # a wrong fit on alternate sides of the item
        wrong = RigidTransform([0.05 * (-1) ** k, 0.0, 0.0]) @ X_TRUE
        state = track(state, PARCEL, wrong, 0.9, "fitted", limits)
        assert state.X_WO.IsExactlyEqualTo(X_TRUE)
    for _ in range(6):
        state = track(state, PARCEL, RigidTransform([0.001, 0, 0]) @ X_TRUE, 0.1, "tracked",
                      limits)
        assert state.X_WO.IsExactlyEqualTo(X_TRUE) and "quality 0.10 < 0.20" in state.status
    for _ in range(6):  # far and poor: never taken either
        state = track(state, PARCEL, RigidTransform([0.05, 0, 0]) @ X_TRUE, 0.1, "fitted",
                      limits)
        assert state.X_WO.IsExactlyEqualTo(X_TRUE)


def test_a_poor_first_estimate_is_replaced_by_the_first_good_one():
    poor = track(None, PARCEL, RigidTransform([0.06, 0, 0]) @ X_TRUE, 0.05, "fitted")
    good = track(poor, PARCEL, X_TRUE, 0.9, "fitted")
    assert good.X_WO.IsNearlyEqualTo(X_TRUE, 1e-12) and "replacing an estimate of quality 0.05" in \
        good.status


def test_a_flipped_estimate_is_no_jump():
    flipped = RigidTransform(X_TRUE.rotation() @ RotationMatrix.MakeXRotation(np.pi),
                             X_TRUE.translation())
    assert pose_jump(ENVELOPE, X_TRUE, flipped) == pytest.approx((0.0, 0.0), abs=1e-6)
    state = track(track(None, ENVELOPE, X_TRUE, 0.9, "fitted"), ENVELOPE, flipped, 0.9,
                  "fitted")
    assert state.status == "fitted"
    assert np.allclose(state.X_WO.rotation().matrix(), X_TRUE.rotation().matrix(), atol=1e-9)


@pytest.mark.parametrize("shape", [CAN, PARCEL, BALL], ids=type)
def test_closed_form_distances_and_normals_match_the_signed_distance(shape):
    from ramo_drake.geometry.signed_distance import signed_distance_to_shape
    from ramo_drake.perception.pose_tracking import distance_and_normal
    signed_distance = lambda p_G, shape_G: signed_distance_to_shape(p_G.T, shape_G)
    shape_G = drake_shape(shape)
    p = np.random.default_rng(3).uniform(-0.12, 0.12, (3, 500))
    d, n = distance_and_normal(p, shape_G)
    assert np.allclose(d, signed_distance(p, shape_G), atol=1e-12)
    h = 1e-6
    grad = np.stack([(signed_distance(p + h * e[:, None], shape_G)
                      - signed_distance(p - h * e[:, None], shape_G)) / (2 * h) for e in np.eye(3)])
    assert np.allclose(n, grad, atol=1e-4)
