"""Allowable grasp surfaces: geometry, Jacobians, limits, warm starts and the choice."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from ramo_drake.config.catalog import BoxShape, CylinderShape, EnvelopeShape, SphereShape
from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.grasp_surface import augmented_point, augmented_point_jacobian
from ramo_drake.geometry.primitives import (choose_surface, default_surface_names,
                                            grasp_surfaces)
from ramo_drake.geometry.signed_distance import signed_distance_to_shape

CUP = 0.035
SHAPES = [
    CylinderShape(diameter=0.066, height=0.12),
    BoxShape(size=[0.1, 0.08, 0.05]),
    SphereShape(diameter=0.07),
    EnvelopeShape(length=0.22, width=0.11, thickness=0.01),
]


def _all_surfaces():
    for shape in SHAPES:
        for surface in grasp_surfaces(shape, CUP):
            yield shape, surface
    tilted = SphereShape(diameter=0.07)
    yield tilted, grasp_surfaces(tilted, CUP, sphere_direction_O=[1.0, -2.0, 0.5])[0]


def _samples(surface, rng, n=5):
    """Feature values inside the limits (theta sampled over a few turns)."""
    lo = np.where(np.isfinite(surface.lower), surface.lower, -7.0)
    hi = np.where(np.isfinite(surface.upper), surface.upper, 7.0)
    return [lo + (hi - lo) * rng.uniform(size=len(lo)) for _ in range(n)]


def _numeric_jacobian(fun, f, step=1e-6):
    f = np.asarray(f, dtype=float)
    cols = []
    for i in range(len(f)):
        df = np.zeros_like(f)
        df[i] = step
        cols.append((fun(f + df) - fun(f - df)) / (2 * step))
    return np.column_stack(cols)


SURFACES = list(_all_surfaces())
IDS = [f"{type(shape).__name__}:{surface.name}" for shape, surface in SURFACES]


@pytest.mark.parametrize("shape,surface", SURFACES, ids=IDS)
def test_jacobians_match_finite_differences(shape, surface):
    rng = np.random.default_rng(1)
    for f in _samples(surface, rng):
        np.testing.assert_allclose(surface.point_jacobian(f),
                                   _numeric_jacobian(surface.point, f), atol=1e-8)
        np.testing.assert_allclose(surface.normal_jacobian(f),
                                   _numeric_jacobian(surface.normal, f), atol=1e-7)
        margin = 0.05
        np.testing.assert_allclose(
            augmented_point_jacobian(surface, f, margin),
            _numeric_jacobian(lambda g: augmented_point(surface, g, margin), f), atol=1e-7)


@pytest.mark.parametrize("shape,surface", SURFACES, ids=IDS)
def test_points_lie_on_the_primitive_with_outward_unit_normals(shape, surface):
    rng = np.random.default_rng(2)
    for f in _samples(surface, rng):
        p, n = surface.point(f), surface.normal(f)
        assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-12)
        assert signed_distance_to_shape(p[None], shape)[0] == pytest.approx(0.0, abs=1e-12)
        # Outward: a step along n leaves the shape, a step against it enters.
        step = 1e-4
        assert signed_distance_to_shape((p + step * n)[None], shape)[0] == pytest.approx(
            step, abs=1e-9)
        assert signed_distance_to_shape((p - step * n)[None], shape)[0] < 0
        # Augmented point: at the margin along the normal.
        q = augmented_point(surface, f, 0.03)
        np.testing.assert_allclose(q - p, 0.03 * n, atol=1e-12)


@pytest.mark.parametrize("shape,surface", SURFACES, ids=IDS)
def test_preferred_point_is_within_limits(shape, surface):
    assert np.all(surface.lower <= surface.preferred)
    assert np.all(surface.preferred <= surface.upper)
    assert surface.preferred.shape == surface.preferred_weight.shape == (
        len(surface.feature_names),)
    with pytest.raises((AttributeError, ValueError)):
        surface.lower[0] = 1.0


def test_cylinder_side_limits_follow_the_cup_diameter():
    H, D = 0.12, 0.035
    side = grasp_surfaces(CylinderShape(diameter=0.066, height=H), D, ["side"])[0]
    assert side.feature_names == ("theta", "h")
    # Paper: D/2 <= h <= H - D/2 from the bottom, i.e. |h| <= H/2 - D/2 from mid-height.
    np.testing.assert_allclose(side.upper[1], H / 2 - D / 2, atol=1e-15)
    np.testing.assert_allclose(side.lower[1], -(H / 2 - D / 2), atol=1e-15)
    assert side.lower[0] == -np.inf and side.upper[0] == np.inf
    np.testing.assert_array_equal(side.preferred, [0.0, 0.0])
    assert side.preferred_weight[0] == 0.0 and side.preferred_weight[1] > 0.0
    # A can shorter than the cup has no side to grasp.
    names = [s.name for s in grasp_surfaces(CylinderShape(diameter=0.066, height=0.03), D)]
    assert names == ["top", "bottom"]


def test_cylinder_caps_are_squares_inside_the_shrunk_disk():
    R, D = 0.033, 0.035
    top, bottom = grasp_surfaces(CylinderShape(diameter=2 * R, height=0.12), D,
                                 ["top", "bottom"])
    half = (R - D / 2) / math.sqrt(2)
    for cap, z in ((top, 0.06), (bottom, -0.06)):
        np.testing.assert_allclose(cap.upper, [half, half], atol=1e-15)
        np.testing.assert_allclose(cap.lower, [-half, -half], atol=1e-15)
        corner = cap.point(cap.upper)
        # The corner's cup rim (radius D/2) stays on the cap disk of radius R.
        assert math.hypot(corner[0], corner[1]) + D / 2 == pytest.approx(R, abs=1e-12)
        assert corner[2] == pytest.approx(z, abs=1e-15)
    np.testing.assert_array_equal(top.normal([0, 0]), [0, 0, 1])
    np.testing.assert_array_equal(bottom.normal([0, 0]), [0, 0, -1])


def test_box_faces_shrink_by_the_cup_radius_and_tiny_faces_are_skipped():
    D = 0.035
    box = BoxShape(size=[0.1, 0.08, 0.03])
    faces = {s.name: s for s in grasp_surfaces(box, D)}
    assert set(faces) == set(default_surface_names(box))
    # +z face: u along x, v along y.
    np.testing.assert_allclose(faces["+z"].upper, [0.05 - D / 2, 0.04 - D / 2], atol=1e-15)
    np.testing.assert_allclose(faces["+z"].point([0, 0]), [0, 0, 0.015], atol=1e-15)
    # +x face: (y, z); z is thinner than the cup (0.03 < 0.035) so v is pinned to 0.
    np.testing.assert_allclose(faces["+x"].upper, [0.04 - D / 2, 0.0], atol=1e-15)
    np.testing.assert_allclose(faces["+x"].lower, [-(0.04 - D / 2), 0.0], atol=1e-15)
    # A stick thinner than the cup both ways: its end faces are skipped.
    stick = BoxShape(size=[0.02, 0.02, 0.3])
    names = [s.name for s in grasp_surfaces(stick, D)]
    assert "+z" not in names and "-z" not in names
    assert set(names) == {"+x", "-x", "+y", "-y"}
    # Nothing left: refused with a message.
    with pytest.raises(RamoInputError, match="fits on none"):
        grasp_surfaces(stick, D, ["+z", "-z"])


def test_envelope_has_its_two_large_faces_taken_within_the_middle_half_of_its_length():
    envelope = EnvelopeShape(length=0.22, width=0.11, thickness=0.01)
    up, down = grasp_surfaces(envelope, CUP)
    assert (up.name, down.name) == ("+z", "-z")
    # Along its length, the middle half (not the face shrunk by the cup radius, to
    # 0.11 - D/2); across it, the face shrunk by the cup radius.
    np.testing.assert_allclose(up.upper, [0.055, 0.055 - CUP / 2], atol=1e-15)
    np.testing.assert_allclose(down.lower, [-0.055, -(0.055 - CUP / 2)], atol=1e-15)
    np.testing.assert_allclose(up.point([0, 0]), [0, 0, 0.005], atol=1e-15)
    np.testing.assert_allclose(down.normal([0, 0]), [0, 0, -1], atol=1e-15)
    with pytest.raises(RamoInputError, match=r"'\+x'.*valid names: \['\+z', '-z'\]"):
        grasp_surfaces(envelope, CUP, ["+x"])


def test_sphere_cap_limits_and_direction():
    r = 0.035
    cap = grasp_surfaces(SphereShape(diameter=2 * r), CUP)[0]
    np.testing.assert_allclose(cap.upper, [1.0, 1.0], atol=1e-12)  # tan(45 deg)
    np.testing.assert_allclose(cap.point([0, 0]), [0, 0, r], atol=1e-15)
    # Along a limit axis the normal is 45 deg off the cap axis.
    assert cap.normal([1.0, 0.0])[2] == pytest.approx(math.cos(math.radians(45)), abs=1e-12)
    d = np.array([0.0, -1.0, 1.0]) / math.sqrt(2)
    tilted = grasp_surfaces(SphereShape(diameter=2 * r), CUP, sphere_direction_O=d,
                            sphere_half_angle=math.radians(30))[0]
    np.testing.assert_allclose(tilted.normal([0, 0]), d, atol=1e-15)
    np.testing.assert_allclose(tilted.upper, [math.tan(math.radians(30))] * 2, atol=1e-12)
    with pytest.raises(RamoInputError, match="half angle"):
        grasp_surfaces(SphereShape(), CUP, sphere_half_angle=math.radians(95))


def test_unknown_surface_name_is_refused_with_the_valid_names():
    with pytest.raises(RamoInputError, match=r"'rim'.*cylinder.*\['side', 'top', 'bottom'\]"):
        grasp_surfaces(CylinderShape(), CUP, ["side", "rim"])
    with pytest.raises(RamoInputError, match="cup diameter"):
        grasp_surfaces(CylinderShape(), 0.0)


def test_closest_features_project_onto_the_surface():
    cylinder = CylinderShape(diameter=0.066, height=0.12)
    side, top, _ = grasp_surfaces(cylinder, CUP)
    f = side.closest_features([0.0, 0.2, 0.01])
    np.testing.assert_allclose(f, [math.pi / 2, 0.01], atol=1e-12)
    # Clipped to the height limits.
    f = side.closest_features([0.1, 0.0, 0.5])
    np.testing.assert_allclose(f, [0.0, side.upper[1]], atol=1e-12)
    # theta unwrapped near a reference (continuity of warm starts).
    f = side.closest_features([-1.0, -1e-3, 0.0], f_ref=[3.1, 0.0])
    assert f[0] == pytest.approx(math.pi + 1e-3, abs=1e-6)
    # Planar: exact projection, clipped.
    np.testing.assert_allclose(top.closest_features([0.005, -0.004, 0.3]), [0.005, -0.004],
                               atol=1e-15)
    np.testing.assert_allclose(top.closest_features([1.0, -1.0, 0.3]),
                               [top.upper[0], top.lower[1]], atol=1e-15)
    # Sphere: the feature of the radial projection; nearest to the query among samples.
    cap = grasp_surfaces(SphereShape(diameter=0.07), CUP)[0]
    q = np.array([0.01, -0.02, 0.05])
    f = cap.closest_features(q)
    np.testing.assert_allclose(cap.normal(f), q / np.linalg.norm(q), atol=1e-12)
    # Behind the cap: the limit towards the query's direction.
    f = cap.closest_features([0.0, 0.05, -0.05])
    np.testing.assert_allclose(f, [0.0, cap.upper[1]], atol=1e-12)


def test_closest_features_is_nearest_among_samples():
    rng = np.random.default_rng(3)
    for shape, surface in SURFACES:
        for _ in range(5):
            q = rng.normal(scale=0.1, size=3)
            f = surface.closest_features(q)
            best = np.linalg.norm(surface.point(f) - q)
            for g in _samples(surface, rng, 200):
                assert best <= np.linalg.norm(surface.point(g) - q) + 1e-9, (
                    shape, surface.name)


def test_choose_surface_top_for_upright_can_side_for_lying_can():
    can = CylinderShape(diameter=0.066, height=0.12)
    surfaces = grasp_surfaces(can, CUP)
    above = [0.52, 0.03, 0.6]
    upright = RigidTransform([0.5, 0.0, 0.1])
    surface, f = choose_surface(surfaces, upright, above)
    assert surface.name == "top"
    np.testing.assert_array_equal(f, [0.0, 0.0])
    # Lying along world x, rotated about its axis by 0.3 rad: the side facing up.
    lying = RigidTransform(RollPitchYaw(0.3, math.pi / 2, 0.0), [0.5, 0.0, 0.05])
    surface, f = choose_surface(surfaces, lying, [0.5, 0.0, 0.6])
    assert surface.name == "side"
    assert f[1] == 0.0  # preferred mid-height
    n_W = lying.rotation().matrix() @ surface.normal(f)
    assert n_W[2] == pytest.approx(1.0, abs=1e-9)
    # Upside down: the bottom cap faces the tool. 4x4 matrices work too.
    flipped = RigidTransform(RollPitchYaw(math.pi, 0.0, 0.0), [0.5, 0.0, 0.1])
    surface, _ = choose_surface(surfaces, flipped.GetAsMatrix4(), above)
    assert surface.name == "bottom"


def test_choose_surface_box_face_towards_the_tool():
    box = BoxShape(size=[0.1, 0.08, 0.05])
    X_WO = RigidTransform(RollPitchYaw(0.0, math.pi / 2, 0.0), [0.0, 0.0, 0.0])
    surface, f = choose_surface(grasp_surfaces(box, CUP), X_WO, [0.0, 0.0, 1.0])
    # Pitch +90 deg maps O's -x to world +z.
    assert surface.name == "-x"
    np.testing.assert_array_equal(f, [0.0, 0.0])
    with pytest.raises(RamoInputError):
        choose_surface([], X_WO, [0, 0, 1])
