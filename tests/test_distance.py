"""Cloud distances and gradients, and the point masks."""

import math
import time

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from ramo_drake.config.catalog import BoxShape, CylinderShape, EnvelopeShape, SphereShape
from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.distance import (CloudDistance, Sphere, exclude_points,
                                          points_in_approach_zone)
from ramo_drake.geometry.signed_distance import (points_near_shape, shape_clearance,
                                                 shape_seeds, signed_distance_to_shape)


def _brute(points, centers, radii):
    delta = centers[:, None, :] - points[None, :, :]
    dist = np.linalg.norm(delta, axis=2)
    j = dist.argmin(axis=1)
    d = dist[np.arange(len(centers)), j]
    return d - radii, delta[np.arange(len(centers)), j] / d[:, None], points[j]


def test_query_matches_brute_force_and_finite_differences():
    rng = np.random.default_rng(1)
    points = rng.uniform(-0.2, 0.2, (3000, 3))
    cloud = CloudDistance(points)
    assert cloud.num_points == 3000
    centers = rng.uniform(-0.25, 0.25, (20, 3))
    radii = rng.uniform(0.005, 0.03, 20)
    d, grad, nearest = cloud.query(centers, radii)
    d_ref, grad_ref, nearest_ref = _brute(points, centers, radii)
    np.testing.assert_allclose(d, d_ref, atol=1e-12)
    np.testing.assert_allclose(grad, grad_ref, atol=1e-9)
    np.testing.assert_allclose(nearest, nearest_ref, atol=0)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-12)
    # Gradient = finite differences of d w.r.t. the centre (nearest point unchanged
    # for a small step).
    step = 1e-7
    for i in range(len(centers)):
        fd = np.array([(cloud.query(centers[i] + step * e, radii[i])[0][0]
                        - cloud.query(centers[i] - step * e, radii[i])[0][0]) / (2 * step)
                       for e in np.eye(3)])
        np.testing.assert_allclose(grad[i], fd, atol=1e-5)


def test_inside_is_negative_and_coincident_has_zero_gradient():
    cloud = CloudDistance(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    d, grad, _ = cloud.query([[0.01, 0.0, 0.0], [0.0, 0.0, 0.0]], [0.02, 0.02])
    np.testing.assert_allclose(d, [-0.01, -0.02], atol=1e-15)
    np.testing.assert_allclose(grad, [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], atol=1e-15)
    # Scalar radius, NaN centre gives NaN d (the task layer then stops), no exception.
    d, grad, _ = cloud.query([[0.0, 0.0, 0.5], [np.nan, 0.0, 0.0]], 0.1)
    assert d[0] == pytest.approx(0.4, abs=1e-15) and math.isnan(d[1])
    np.testing.assert_array_equal(grad[1], [0.0, 0.0, 0.0])


def test_empty_cloud_is_infinitely_far():
    for empty in (np.zeros((0, 3)), [], np.array([[np.nan, 0.0, 0.0]])):
        cloud = CloudDistance(empty)
        assert cloud.num_points == 0
        d, grad, nearest = cloud.query(np.zeros((4, 3)), np.full(4, 0.02))
        assert np.all(d == np.inf)
        np.testing.assert_array_equal(grad, np.zeros((4, 3)))
        assert nearest.shape == (4, 3)
    with pytest.raises(RamoInputError, match=r"\(N, 3\)"):
        CloudDistance(np.zeros((5, 2)))


@pytest.mark.parametrize("shape,points,expected", [
    (SphereShape(diameter=0.1), [[0, 0, 0], [0.05, 0, 0], [0, 0.2, 0]], [-0.05, 0, 0.15]),
    (CylinderShape(diameter=0.066, height=0.12),
     [[0, 0, 0], [0.033, 0, 0], [0, 0, 0.06], [0.043, 0, 0], [0, 0, 0.1],
      [0.036, 0.0, 0.064], [0.0, 0.02, 0.05]],
     [-0.033, 0, 0, 0.01, 0.04, 0.005, -0.01]),
    (BoxShape(size=[0.1, 0.08, 0.05]),
     [[0, 0, 0], [0.05, 0, 0], [0.06, 0, 0], [0.08, 0.08, 0.025], [0.04, 0.0, 0.0]],
     [-0.025, 0, 0.01, 0.05, -0.01]),
    (EnvelopeShape(length=0.22, width=0.11, thickness=0.01),
     [[0, 0, 0], [0, 0, 0.005], [0, 0, 0.015], [0.12, 0, 0]],
     [-0.005, 0, 0.01, 0.01]),
])
def test_signed_distance_is_exact_on_simple_points(shape, points, expected):
    np.testing.assert_allclose(signed_distance_to_shape(np.array(points, float), shape),
                               expected, atol=1e-12)


def test_signed_distance_matches_dense_surface_sampling():
    """Outside points: the distance equals the distance to a dense surface sample."""
    rng = np.random.default_rng(2)
    shape = CylinderShape(diameter=0.066, height=0.12)
    theta = rng.uniform(0, 2 * np.pi, 40000)
    side = np.column_stack([0.033 * np.cos(theta), 0.033 * np.sin(theta),
                            rng.uniform(-0.06, 0.06, 40000)])
    r = 0.033 * np.sqrt(rng.uniform(size=40000))
    caps = np.column_stack([r * np.cos(theta), r * np.sin(theta),
                            np.where(rng.uniform(size=40000) < 0.5, 0.06, -0.06)])
    surface = np.vstack([side, caps])
    queries = rng.uniform(-0.12, 0.12, (50, 3))
    queries = queries[signed_distance_to_shape(queries, shape) > 0]
    sampled = np.linalg.norm(queries[:, None] - surface[None], axis=2).min(axis=1)
    np.testing.assert_allclose(signed_distance_to_shape(queries, shape), sampled, atol=2e-3)
    assert np.all(signed_distance_to_shape(queries, shape) <= sampled + 1e-12)


def test_points_near_shape_masks_the_object_not_the_rest():
    shape = CylinderShape(diameter=0.066, height=0.12)
    X_WO = RigidTransform(RollPitchYaw(0.3, math.pi / 2, 0.1), [0.5, 0.1, 0.05])
    theta = np.linspace(0, 2 * np.pi, 30)
    on_O = np.column_stack([0.033 * np.cos(theta), 0.033 * np.sin(theta),
                            np.linspace(-0.06, 0.06, 30)])
    on_W = on_O @ X_WO.rotation().matrix().T + X_WO.translation()
    inside_W = X_WO.multiply(np.array([[0.0, 0.0, 0.0]]).T).T
    far_O = on_O * np.array([1.5, 1.5, 1.0])  # 1.65 cm out radially
    far_W = far_O @ X_WO.rotation().matrix().T + X_WO.translation()
    points = np.vstack([on_W, inside_W, far_W])
    mask = points_near_shape(points, X_WO, shape, margin=0.005)
    assert mask[:31].all() and not mask[31:].any()
    # 4x4 matrices work too; a larger margin takes the far ring in.
    assert points_near_shape(points, X_WO.GetAsMatrix4(), shape, 0.02).all()
    kept = exclude_points(points, ~mask)
    np.testing.assert_array_equal(kept, far_W)
    with pytest.raises(RamoInputError, match="keep_mask"):
        exclude_points(points, mask[:-1])


def test_points_in_approach_zone_is_the_corridor_along_the_normal():
    grasp = np.array([0.1, 0.2, 0.3])
    n = np.array([0.0, 0.0, 2.0])  # not unit: normalised
    points = grasp + np.array([
        [0.0, 0.0, 0.05],  # on the axis, inside
        [0.019, 0.0, 0.1],  # inside radius 0.02
        [0.021, 0.0, 0.1],  # just outside radially
        [0.0, 0.0, 0.21],  # beyond length 0.2
        [0.0, 0.0, -0.01],  # behind the grasp point (the object)
        [0.0, 0.0, 0.0],  # the grasp point itself
    ])
    mask = points_in_approach_zone(points, grasp, n, radius=0.02, length=0.2)
    assert mask.tolist() == [True, True, False, False, False, True]
    with pytest.raises(RamoInputError, match="n_W"):
        points_in_approach_zone(points, grasp, [0, 0, 0], 0.02, 0.2)


def test_query_timing_20_spheres_50k_points():
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.3, -0.2, 0.0], [0.3, 0.2, 0.3], (50000, 3))
    start = time.perf_counter()
    cloud = CloudDistance(points)
    build = time.perf_counter() - start
    centers = rng.uniform([-0.3, -0.2, 0.0], [0.3, 0.2, 0.5], (20, 3))
    radii = np.full(20, 0.02)
    for _ in range(20):
        cloud.query(centers, radii)
    times = []
    for _ in range(300):
        start = time.perf_counter()
        cloud.query(centers, radii)
        times.append(time.perf_counter() - start)
    print(f"\nCloudDistance 50,000 points: build {1e3 * build:.1f} ms, 20 sphere queries "
          f"median {1e6 * np.median(times):.0f} us, p95 {1e6 * np.percentile(times, 95):.0f} us")
    # Correct on this cloud too.
    d, _, _ = cloud.query(centers[:3], radii[:3])
    np.testing.assert_allclose(d, _brute(points, centers[:3], radii[:3])[0], atol=1e-12)


def test_sphere_dataclass_copies_and_freezes():
    c = np.array([1.0, 2.0, 3.0])
    s = Sphere(c, 0.1)
    c[0] = 9.0
    assert s.center[0] == 1.0 and s.radius == 0.1


@pytest.mark.parametrize("shape", [EnvelopeShape(0.22, 0.11, 0.01), CylinderShape(0.066, 0.12),
                                   BoxShape((0.12, 0.08, 0.05))])
def test_shape_clearance_is_the_exact_distance_of_the_primitive(shape):
    # A flat floor, a wall and a scatter of points around the item, at three poses:
    # the clearance is the smallest exact signed distance over the whole cloud, and its
    # gradient that of moving the item.
    rng = np.random.default_rng(3)
    floor = np.column_stack([rng.uniform(-0.2, 0.2, (4000, 2)), np.zeros(4000)])
    wall = np.column_stack([rng.uniform(-0.2, 0.2, 1500), np.full(1500, -0.12),
                            rng.uniform(0, 0.2, 1500)])
    scatter = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.2], (500, 3))
    cloud = CloudDistance(np.vstack([floor, wall, scatter]))
    poses = [RigidTransform(RollPitchYaw(0.1, -0.2, 0.7), [0.01, -0.03, 0.09]),
             RigidTransform([0.0, 0.0, 0.08]),
             RigidTransform(RollPitchYaw(0.0, 0.0, 1.2), [0.05, -0.05, 0.02])]
    R = np.array([X.rotation().matrix() for X in poses])
    p = np.array([X.translation() for X in poses])
    seeds = shape_seeds(shape)
    assert np.all(signed_distance_to_shape(seeds, shape) <= 0)  # inside the primitive
    d, grad = shape_clearance(cloud, R, p, shape, seeds)
    for i, X in enumerate(poses):
        exact = signed_distance_to_shape(X.inverse().multiply(cloud.points.T).T, shape)
        if exact.min() < 0:  # in the floor: the candidates may miss the deepest point
            assert d[i] < 0
            continue
        assert d[i] == pytest.approx(exact.min(), abs=1e-9)
        step = 1e-6
        fd = [(shape_clearance(cloud, R[i], p[i] + step * e, shape, seeds)[0][0]
               - shape_clearance(cloud, R[i], p[i] - step * e, shape, seeds)[0][0]) / (2 * step)
              for e in np.eye(3)]
        np.testing.assert_allclose(grad[i], fd, atol=1e-4)
    empty_d, empty_grad = shape_clearance(CloudDistance(np.zeros((0, 3))), R, p, shape, seeds)
    assert np.all(np.isinf(empty_d)) and np.all(empty_grad == 0)


def test_spheres_beyond_max_distance_answer_infinity_without_changing_the_rest():
    rng = np.random.default_rng(4)
    cloud = CloudDistance(rng.uniform(-0.1, 0.1, (2000, 3)))
    centers = np.array([[0.0, 0.0, 0.15], [0.0, 0.0, 0.5], [0.3, 0.3, 0.3], [0.05, 0, 0]])
    radii = np.array([0.02, 0.02, 0.3, 0.01])
    d, grad, nearest = cloud.query(centers, radii)
    d_cut, grad_cut, nearest_cut = cloud.query(centers, radii, max_distance=0.1)
    # Within 0.1 m of the bounding box (counting the radius): the exact answer...
    for i in (0, 2, 3):
        assert d_cut[i] == d[i] and np.array_equal(grad_cut[i], grad[i])
    # ...beyond it: +inf, no gradient, no nearest point (and truly farther than 0.1 m).
    assert d[1] > 0.1 and np.isposinf(d_cut[1]) and np.all(grad_cut[1] == 0)
    assert np.all(np.isnan(nearest_cut[1]))


def test_query_refuses_radii_that_do_not_match_the_centres():
    cloud = CloudDistance(np.zeros((3, 3)))
    with pytest.raises(RamoInputError, match=r"radii: expected a scalar or 2 radii"):
        cloud.query(np.zeros((2, 3)), [0.01, 0.02, 0.03])


def test_shape_clearance_beyond_max_distance_is_infinite_and_exact_within():
    shape = EnvelopeShape()
    rng = np.random.default_rng(5)
    cloud = CloudDistance(np.column_stack([rng.uniform(-0.2, 0.2, (3000, 2)), np.zeros(3000)]))
    seeds = shape_seeds(shape)
    R = np.broadcast_to(np.eye(3), (3, 3, 3))
    p = np.array([[0.0, 0.0, 0.03], [0.0, 0.0, 0.15], [0.0, 0.0, 0.5]])  # 2.5, 14.5, 49.5 cm up
    d, grad = shape_clearance(cloud, R, p, shape, seeds)
    d_cut, grad_cut = shape_clearance(cloud, R, p, shape, seeds, max_distance=0.2)
    np.testing.assert_array_equal(d_cut[:2], d[:2])
    np.testing.assert_array_equal(grad_cut[:2], grad[:2])
    assert d[2] == pytest.approx(0.495, abs=1e-3) and np.isposinf(d_cut[2])
    np.testing.assert_array_equal(grad_cut[2], 0.0)


def test_least_signed_distance_is_the_least_over_posed_shapes_of_each_kind():
    from pydrake.geometry import Box, Capsule, Cylinder
    from pydrake.geometry import Sphere as DrakeSphere

    from ramo_drake.geometry.signed_distance import least_signed_distance
    rng = np.random.default_rng(4)
    shapes = [Box(0.3, 0.02, 0.2), DrakeSphere(0.05), Cylinder(0.04, 0.2), Capsule(0.03, 0.3),
              EnvelopeShape(length=0.2, width=0.1, thickness=0.01)]
    X_WG = [RigidTransform(RollPitchYaw(rng.uniform(-1, 1, 3)), rng.uniform(-0.2, 0.2, 3))
            for _ in shapes]
    points = rng.uniform(-0.4, 0.4, (3, 3000))
    each = [signed_distance_to_shape((X.inverse() @ points).T, shape)
            for shape, X in zip(shapes, X_WG)]
    np.testing.assert_allclose(least_signed_distance(points, shapes, X_WG),
                               np.min(each, axis=0), atol=1e-15)
    assert np.all(least_signed_distance(points, [], []) == np.inf)
    # A capsule: the distance to its axis segment less its radius.
    capsule = signed_distance_to_shape(np.array([[0.0, 0.0, 0.25], [0.1, 0.0, 0.1],
                                                 [0.0, 0.0, 0.0]]), Capsule(0.03, 0.3))
    np.testing.assert_allclose(capsule, [0.07, 0.07, -0.03], atol=1e-15)
    with pytest.raises(RamoInputError, match="unsupported shape"):
        signed_distance_to_shape(points.T, "teapot")


def test_a_separated_field_answers_with_the_kernels_a_plain_one_loaded():
    """The two clouds queried as one: `apart`'s points `separation` nearer, and no
    kernel compiled again for another array layout (a broadcast radius did that, and
    a tick took 1.6 s when a hand first reached above the bin)."""
    from ramo_drake.geometry.distance import SeparatedCloudDistance
    from ramo_drake.geometry.jit import loaded_kernels

    near = CloudDistance(np.array([[0.0, 0.0, 0.0]]))
    apart = CloudDistance(np.array([[1.0, 0.0, 0.0]]))
    field = SeparatedCloudDistance(near, apart, 0.03)
    centers = np.array([[0.2, 0.0, 0.0], [0.9, 0.0, 0.0]])
    near.query(centers, np.full(2, 0.01))  # the specialisations a tick loads
    before = loaded_kernels()
    d, grad, nearest = field.query(centers, 0.01)
    assert loaded_kernels() == before
    np.testing.assert_allclose(d, [0.19, 0.1 - 0.01 - 0.03])
    np.testing.assert_allclose(grad, [[1, 0, 0], [-1, 0, 0]])
    np.testing.assert_allclose(nearest[1], [1.0, 0.0, 0.0])
