"""The grasp an approach aims at: clear of the bin and the clutter (grasp_choice)."""

import math

import numpy as np
import pytest
from helpers import shipped_tool
from pydrake.math import RigidTransform, RotationMatrix

from ramo_drake.config.catalog import CylinderShape
from ramo_drake.control.grasp_choice import (AVOID_DISTANCE, MAX_REACH_CHECKS, Reach,
                                             candidate_features, choose_clear_grasp, refusal)
from ramo_drake.geometry.distance import CloudDistance
from ramo_drake.geometry.primitives import choose_surface, grasp_surfaces
from ramo_drake.geometry.rotations import tool_rotation
from ramo_drake.geometry.tool import virtual_tool_spheres

CUP = 0.035
MARGIN = 0.03
CAN = CylinderShape(diameter=0.066, height=0.12)
SPHERES = virtual_tool_spheres(shipped_tool())
CENTERS_T = np.array([sphere.center for sphere in SPHERES])
RADII = np.array([sphere.radius for sphere in SPHERES])
ABOVE = np.array([0.0, 0.0, 1.0])
ARM_CLEARANCE = 0.01


def corner_walls(spacing=0.005):
    """The inner faces of two bin walls meeting at (0.2, -0.67), 0.2 m high."""
    a = np.arange(0.0, 0.3, spacing)
    z = np.arange(0.0, 0.2 + 1e-9, spacing)
    A, Z = np.meshgrid(a, z)
    x_wall = np.stack([np.full(A.size, 0.2), -0.67 + A.ravel(), Z.ravel()], axis=1)
    y_wall = np.stack([0.2 - A.ravel(), np.full(A.size, -0.67), Z.ravel()], axis=1)
    return np.vstack([x_wall, y_wall])


def leaning_can(tilt_deg=38.0):
    """A can leaning into the corner: its top cap's normal points the tool's tube at
    both walls."""
    towards = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    tilt = math.radians(tilt_deg)
    axis = math.sin(tilt) * towards + math.cos(tilt) * np.array([0.0, 0.0, 1.0])
    R = tool_rotation(axis, 0.0, np.eye(3))  # some rotation taking z to the axis
    return RigidTransform(RotationMatrix(R), [0.12, -0.60, 0.09])


def tool_clearance(points, surface, f, X_WO):
    """The tool spheres' clearance to the points, at the pre-grasp and the grasp pose,
    by brute force."""
    R_WO, p_WO = X_WO.rotation().matrix(), X_WO.translation()
    n = R_WO @ surface.normal(f)
    p = R_WO @ surface.point(f) + p_WO
    R = tool_rotation(-n, 0.0, np.eye(3))
    worst = np.inf
    for offset in (MARGIN, 0.0):
        centers = p + offset * n + CENTERS_T @ R.T
        d = np.linalg.norm(points[None, :, :] - centers[:, None, :], axis=2).min(axis=1)
        worst = min(worst, float((d - RADII).min()))
    return worst


def choose(points, X_WO, min_needed=0.01, reach=None, avoid=()):
    return choose_clear_grasp(grasp_surfaces(CAN, CUP, sphere_direction_O=X_WO.rotation()
                                             .inverse().multiply(ABOVE)),
                              X_WO, X_WO.translation() + ABOVE, CloudDistance(points),
                              CENTERS_T, RADII, margin=MARGIN, pre_grasp_clearance=min_needed,
                              grasp_clearance=0.005, R_start=np.eye(3), max_distance=0.2,
                              reach=reach, arm_clearance=ARM_CLEARANCE, avoid=avoid)


def test_a_clear_bin_keeps_the_best_facing_surface_at_its_preferred_point():
    X_WO = leaning_can()
    floor = np.array([[x, y, 0.0] for x in np.linspace(-0.2, 0.2, 20)
                      for y in np.linspace(-0.8, -0.4, 20)])
    choice = choose(floor, X_WO)
    surfaces = grasp_surfaces(CAN, CUP)
    surface, f = choose_surface(surfaces, X_WO, X_WO.translation() + ABOVE)
    assert choice.surface.name == surface.name == "top"
    np.testing.assert_allclose(choice.features, f)
    assert choice.clearance >= 0.01


def test_a_can_leaning_into_a_corner_is_taken_where_the_tool_clears_both_walls():
    X_WO, walls = leaning_can(), corner_walls()
    surfaces = grasp_surfaces(CAN, CUP)
    # The facing rule alone aims at the top cap, where the tube would cross the walls.
    top, f_top = choose_surface(surfaces, X_WO, X_WO.translation() + ABOVE)
    assert top.name == "top" and tool_clearance(walls, top, f_top, X_WO) < 0.0
    choice = choose(walls, X_WO)
    assert choice.clearance >= 0.01
    assert tool_clearance(walls, choice.surface, choice.features, X_WO) == pytest.approx(
        choice.clearance, abs=1e-6)
    assert choice.facing >= math.cos(math.radians(60.0))  # still from above


def test_a_grasp_an_approach_stalled_at_is_not_aimed_at_again():
    X_WO, walls = leaning_can(), corner_walls()
    first = choose(walls, X_WO)
    stalled = (first.surface.name, tuple(first.features))
    second = choose(walls, X_WO, avoid=[stalled])
    assert second.clearance >= 0.01
    moved = np.linalg.norm(second.surface.point(second.features)
                           - first.surface.point(first.features))
    assert second.surface.name != first.surface.name or moved >= AVOID_DISTANCE
    # Grasps of another surface, or of another primitive's, change nothing.
    other = choose(walls, X_WO, avoid=[("no such surface", tuple(first.features))])
    np.testing.assert_allclose(other.features, first.features)


def test_with_every_clear_grasp_avoided_one_of_them_is_taken_again():
    # An upright can in the open: every candidate of every face is one where an
    # earlier motion failed. The item has been put aside since and the bin has
    # changed, so it is tried again where it failed rather than never again.
    X_WO = RigidTransform([0.0, -0.5, 0.06])
    surfaces = grasp_surfaces(CAN, CUP)
    avoid = [(surface.name, tuple(f)) for surface in surfaces
             for f in candidate_features(surface, surface.preferred)]
    alone = choose(np.array([[1.0, 1.0, 1.0]]), X_WO)
    choice = choose(np.array([[1.0, 1.0, 1.0]]), X_WO, avoid=avoid)
    assert refusal(choice, 0.005, ARM_CLEARANCE) == ""
    assert choice.surface.name == alone.surface.name
    np.testing.assert_allclose(choice.features, alone.features)


def test_no_clear_grasp_is_reported_by_a_clearance_below_what_is_needed():
    X_WO = RigidTransform([0.0, -0.5, 0.06])
    # A lid of points 2 cm over the can: no pre-grasp pose is clear.
    u = np.linspace(-0.15, 0.15, 61)
    U, V = np.meshgrid(u, u)
    lid = np.stack([U.ravel(), -0.5 + V.ravel(), np.full(U.size, 0.14)], axis=1)
    choice = choose(lid, X_WO)
    assert choice.clearance < 0.0
    assert tool_clearance(lid, choice.surface, choice.features, X_WO) == pytest.approx(
        choice.clearance, abs=1e-6)


def test_candidates_start_at_the_warm_start_and_stay_within_the_limits():
    by_name = {s.name: s for s in grasp_surfaces(CAN, CUP)}
    top, side = by_name["top"], by_name["side"]
    f0 = top.preferred
    candidates = candidate_features(top, f0)
    np.testing.assert_array_equal(candidates[0], f0)
    assert np.all(candidates >= top.lower - 1e-12) and np.all(candidates <= top.upper + 1e-12)
    assert len(candidates) == 9
    candidates = candidate_features(side, np.array([0.3, 0.0]))
    np.testing.assert_allclose(candidates[0], [0.3, 0.0])
    assert np.ptp(candidates[:, 0]) == pytest.approx(math.radians(120.0))


def _can_lying_on_a_floor():
    """A floor of points, a can lying on it, the grasp chosen with no reach test and
    its grasp point."""
    floor = np.array([[x, y, 0.0] for x in np.linspace(-0.2, 0.2, 20)
                      for y in np.linspace(-0.8, -0.4, 20)])
    X_WO = RigidTransform(RotationMatrix.MakeXRotation(math.pi / 2), [0.0, -0.6, 0.033])
    free = choose(floor, X_WO)
    return floor, X_WO, free, X_WO.multiply(free.surface.point(free.features))


class _Reach:
    """A reach test that refuses grasp points on one side (x above a bound), puts
    the arm near a wall beyond another (arm clearance 3 mm), cannot lift beyond a
    third, and counts what it is asked."""

    def __init__(self, x_max, x_arm_clear=np.inf, x_liftable=np.inf):
        self.x_max, self.x_arm_clear, self.x_liftable = x_max, x_arm_clear, x_liftable
        self.asked = []

    def __call__(self, p_pre, p_grasp, axis):
        self.asked.append((p_pre.copy(), p_grasp.copy(), axis.copy()))
        if p_grasp[0] > self.x_max:
            return None
        return Reach(0.05 if p_grasp[0] <= self.x_arm_clear else 0.003,
                     liftable=p_grasp[0] <= self.x_liftable)


def test_a_grasp_point_the_arm_cannot_take_is_passed_over_for_the_next_clear_one():
    floor, X_WO, _, p_free = _can_lying_on_a_floor()  # free: its side, at the top
    reach = _Reach(x_max=p_free[0] - 0.005)
    choice = choose(floor, X_WO, reach=reach)
    p_grasp = X_WO.multiply(choice.surface.point(choice.features))
    assert choice.reachable and choice.clearance >= 0.01
    assert p_grasp[0] <= reach.x_max and len(reach.asked) >= 2
    np.testing.assert_allclose(reach.asked[0][1], p_free, atol=1e-12)  # the first asked
    p_pre, p, axis = reach.asked[-1]
    np.testing.assert_allclose(p_pre, p - MARGIN * axis, atol=1e-12)  # margin out, cup in
    np.testing.assert_allclose(p, p_grasp, atol=1e-12)


def test_when_the_arm_reaches_no_clear_grasp_point_the_first_stays_after_a_bounded_search():
    floor, X_WO, free, _ = _can_lying_on_a_floor()
    reach = _Reach(x_max=-1.0)
    choice = choose(floor, X_WO, reach=reach)
    assert not choice.reachable and free.reachable
    assert choice.surface.name == free.surface.name
    np.testing.assert_allclose(choice.features, free.features)
    # Each asked at most once, none near one refused before, MAX_REACH_CHECKS at most.
    assert 2 <= len(reach.asked) <= MAX_REACH_CHECKS
    for i, (_, p_i, axis_i) in enumerate(reach.asked):
        for _, p_j, axis_j in reach.asked[:i]:
            assert (np.linalg.norm(p_i - p_j) > 0.03
                    or axis_i @ axis_j < math.cos(math.radians(5.0)))


def test_a_grasp_the_arm_takes_only_near_a_wall_is_passed_over_for_one_it_takes_clear():
    floor, X_WO, _, p_free = _can_lying_on_a_floor()
    reach = _Reach(x_max=1.0, x_arm_clear=p_free[0] - 0.005)
    choice = choose(floor, X_WO, reach=reach)
    p_grasp = X_WO.multiply(choice.surface.point(choice.features))
    assert p_grasp[0] <= reach.x_arm_clear and len(reach.asked) >= 2
    assert choice.arm_clearance == 0.05 and not refusal(choice, 0.01, ARM_CLEARANCE)


def test_a_grasp_the_arm_can_lift_from_is_preferred_and_else_one_it_can_take():
    floor, X_WO, _, p_free = _can_lying_on_a_floor()
    lifted = choose(floor, X_WO, reach=_Reach(x_max=1.0, x_liftable=p_free[0] - 0.005))
    assert lifted.liftable
    assert X_WO.multiply(lifted.surface.point(lifted.features))[0] <= p_free[0] - 0.005
    # None it can lift from: the first it can take, rather than the first clear one,
    # which it cannot.
    reach = _Reach(x_max=p_free[0] - 0.005, x_liftable=-1.0)
    taken = choose(floor, X_WO, reach=reach)
    assert taken.reachable and not taken.liftable
    assert X_WO.multiply(taken.surface.point(taken.features))[0] <= reach.x_max


def test_where_the_arm_reaches_no_grasp_clear_the_choice_is_refused_naming_the_arm():
    floor, X_WO, _, _ = _can_lying_on_a_floor()
    choice = choose(floor, X_WO, reach=_Reach(x_max=1.0, x_arm_clear=-1.0))
    assert choice.reachable and choice.clearance >= 0.01 and choice.arm_clearance == 0.003
    assert refusal(choice, 0.01, ARM_CLEARANCE) == (
        f"no clear grasp: the arm would come within 3 mm of the bin or the clutter at "
        f"every grasp point it reaches (best: {choice.surface.name})")


def test_reachability_is_asked_of_clear_candidates_only():
    X_WO = RigidTransform([0.0, -0.5, 0.06])
    u = np.linspace(-0.15, 0.15, 61)
    U, V = np.meshgrid(u, u)
    lid = np.stack([U.ravel(), -0.5 + V.ravel(), np.full(U.size, 0.14)], axis=1)
    reach = _Reach(x_max=1.0)
    choice = choose(lid, X_WO, reach=reach)
    assert choice.clearance < 0.0 and reach.asked == []
