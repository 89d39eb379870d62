"""Fitting an item's shape primitive to its own points: the first fit from the
points' principal axes, its quality (visible fraction), and the rotation error
modulo the primitive's symmetries."""

import dataclasses as dc
import typing

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from ramo_drake.config.catalog import BoxShape, CylinderShape, ObjectShape, SphereShape
from ramo_drake.geometry.sampling import surface_samples
from ramo_drake.geometry.shapes import drake_shape, half_extent_along
from ramo_drake.perception.cameras import CameraRays
from ramo_drake.perception.cloud_source import voxel_downsample
from ramo_drake.perception.pose_tracking import distance_and_normal, orthonormal


def surface_area(shape: ObjectShape) -> float:
    """Area of the primitive's surface, m^2."""
    if isinstance(shape, CylinderShape):
        r = shape.diameter / 2
        return float(2 * np.pi * r * shape.height + 2 * np.pi * r**2)
    if isinstance(shape, SphereShape):
        return float(np.pi * shape.diameter**2)
    if isinstance(shape, BoxShape):
        a, b, c = shape.size
    else:
        a, b, c = shape.length, shape.width, shape.thickness
    return float(2 * (a * b + b * c + a * c))


# ---------------------------------------------------------------------------------------
# Fitting a primitive.

@dc.dataclass
class PrimitiveFit:
    """A primitive's fitted pose and how well it explains what was seen."""

    X_WO: RigidTransform
    # Share of the item's points on a camera-facing face of the fitted primitive.
    inlier_ratio: float
    # Share of the fitted primitive's camera-facing surface that was seen.
    visible_fraction: float
    # RMS distance of the inliers to the surface, m.
    rmse: float

    @property
    def quality(self) -> float:
        return float(self.inlier_ratio * self.visible_fraction)


def _unit(v):
    return v / np.linalg.norm(v)


def _right_handed(E: np.ndarray) -> np.ndarray:
    E = E.copy()
    if np.linalg.det(E) < 0:
        E[:, 2] = -E[:, 2]
    return E


def _frame_candidates(points: np.ndarray) -> typing.List[np.ndarray]:
    """Candidate frames (columns: directions in W): principal axes, and the normal of the
    largest RANSAC plane with the principal axes of that plane's points."""
    import open3d as o3d
    centred = points - points.mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(centred @ centred.T)
    frames = [_right_handed(vectors[:, ::-1])]
    if points.shape[1] >= 20:
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.T))
        o3d.utility.random.seed(0)
        plane, inliers = cloud.segment_plane(0.002, 3, 200)
        if len(inliers) >= 10:
            n = _unit(np.asarray(plane[:3]))
            on_plane = points[:, inliers]
            q = on_plane - on_plane.mean(axis=1, keepdims=True)
            q -= np.outer(n, n @ q)
            _, vectors = np.linalg.eigh(q @ q.T)
            e1 = _unit(vectors[:, -1] - n * (n @ vectors[:, -1]))
            frames.append(_right_handed(np.column_stack([e1, np.cross(n, e1), n])))
    return frames


def _orientations(shape: ObjectShape, points: np.ndarray) -> typing.List[RotationMatrix]:
    """Initial orientations R_WO to try for the primitive."""
    frames = _frame_candidates(points)
    if isinstance(shape, SphereShape):
        return [RotationMatrix()]
    out = []
    if isinstance(shape, CylinderShape):
        for E in frames:
            for k in range(3):
                axis = E[:, k]
                other = E[:, (k + 1) % 3]
                out.append(RotationMatrix(_right_handed(
                    np.column_stack([other, np.cross(axis, other), axis]))))
        return out
    for E in frames:
        for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (1, 0, 2), (0, 2, 1), (2, 1, 0)):
            out.append(RotationMatrix(_right_handed(E[:, perm])))
    return out


def _facing(p_W: np.ndarray, n_W: np.ndarray, camera_W: np.ndarray,
            min_cos: float = 0.0) -> np.ndarray:
    to_camera = camera_W - p_W
    return np.sum(n_W * to_camera, axis=0) > min_cos * np.linalg.norm(to_camera, axis=0)


def fit_primitive(points_W: np.ndarray, camera_index: np.ndarray, shape: ObjectShape,
                  cameras: typing.Sequence[CameraRays], *, voxel_size: float = 0.003,
                  inlier_tolerance: float = 0.003,
                  coverage_tolerance: float = 0.006) -> typing.Optional[PrimitiveFit]:
    """Fits the primitive `shape` to the points of one item seen by `cameras`
    (`camera_index[i]` saw point i); None with too few points."""
    import open3d as o3d
    shape_G = drake_shape(shape)
    obs, obs_camera_p = thinned_by_camera(points_W, camera_index, cameras, voxel_size)
    if obs.shape[1] < 10:
        return None

    centroid = obs.mean(axis=1)
    view = _unit(centroid - obs_camera_p.mean(axis=1))
    model_p, model_n = surface_samples(shape_G, max(voxel_size, 0.002))
    model = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model_p.T))
    model.normals = o3d.utility.Vector3dVector(model_n.T)
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obs.T))
    estimation = o3d.pipelines.registration.TransformationEstimationPointToPlane()

    def score(X_WO: RigidTransform):
        X_OW = X_WO.inverse()
        p_O = X_OW.rotation().matrix() @ obs + X_OW.translation()[:, None]
        d, n_O = distance_and_normal(p_O, shape_G)
        d, n_W = np.abs(d), X_WO.rotation().matrix() @ n_O
        inlier = (d < inlier_tolerance) & _facing(obs, n_W, obs_camera_p)
        ratio = float(inlier.mean())
        rmse = float(np.sqrt(np.mean(d[inlier]**2))) if inlier.any() else np.inf
        return ratio, rmse

    def icp(X_WO: RigidTransform, cloud, distance: float, iterations: int) -> RigidTransform:
        result = o3d.pipelines.registration.registration_icp(
            cloud, model, distance, X_WO.inverse().GetAsMatrix4(), estimation,
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iterations))
        X_WO = RigidTransform(result.transformation).inverse()
        return RigidTransform(RotationMatrix(orthonormal(X_WO.rotation().matrix())),
                              X_WO.translation())

    # Coarse: every initial orientation, on a sparser cloud; fine: the two best.
    coarse = source.voxel_down_sample(2 * voxel_size)
    candidates = []
    for R_WO in _orientations(shape, obs):
        reach = half_extent_along(shape, R_WO.inverse() @ view)
        X_WO = icp(RigidTransform(R_WO, centroid + view * reach * 0.8), coarse, 0.02, 20)
        ratio, rmse = score(X_WO)
        candidates.append((ratio, -rmse, len(candidates), X_WO))
    best = None
    for _, _, _, X_WO in sorted(candidates, key=lambda c: c[:3], reverse=True)[:2]:
        for distance in (0.008, 0.004):
            X_WO = icp(X_WO, source, distance, 30)
        ratio, rmse = score(X_WO)
        if best is None or (ratio, -rmse) > (best[0], -best[1]):
            best = (ratio, rmse, X_WO)
    ratio, rmse, X_WO = best
    visible = visible_fraction(X_WO, shape, points_W, cameras, coverage_tolerance)
    return PrimitiveFit(X_WO=X_WO, inlier_ratio=ratio, visible_fraction=visible, rmse=rmse)


def thinned_by_camera(points_W: np.ndarray, camera_index: np.ndarray,
                      cameras: typing.Sequence[CameraRays], voxel_size: float,
                      max_points: int = 0) -> typing.Tuple[np.ndarray, np.ndarray]:
    """One item's points thinned on a voxel grid camera by camera, and the position
    of the camera that saw each (both 3 x M); with `max_points`, every k-th of them
    so that at most that many are left (deterministic)."""
    points_W = np.asarray(points_W, dtype=float)
    thinned, seen_from = [], []
    for k, camera in enumerate(cameras):
        mine = voxel_downsample(points_W[:, camera_index == k], voxel_size)
        thinned.append(mine)
        seen_from.append(np.repeat(camera.X_WC.translation()[:, None], mine.shape[1], axis=1))
    points, camera_p = np.hstack(thinned), np.hstack(seen_from)
    if max_points and points.shape[1] > max_points:
        keep = slice(None, None, int(np.ceil(points.shape[1] / max_points)))
        points, camera_p = points[:, keep], camera_p[:, keep]
    return points, camera_p


def visible_fraction(X_WO: RigidTransform, shape: ObjectShape, points_W: np.ndarray,
                     cameras: typing.Sequence[CameraRays], tolerance: float = 0.006,
                     spacing: float = 0.004) -> float:
    """Share of the primitive's surface (at X_WO) facing some camera, inside its image
    and not grazing (within 75 degrees of the view ray), that has a seen point within
    `tolerance`: 1 for an item in full view, less when others hide part of it."""
    import open3d as o3d
    p_O, n_O = surface_samples(drake_shape(shape), spacing)
    R = X_WO.rotation().matrix()
    p_W = R @ p_O + X_WO.translation()[:, None]
    n_W = R @ n_O
    expected = np.zeros(p_W.shape[1], dtype=bool)
    for camera in cameras:
        p_C = camera.X_WC.inverse() @ p_W
        z = p_C[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = camera.intrinsics.focal_x() * p_C[0] / z + camera.intrinsics.center_x()
            v = camera.intrinsics.focal_y() * p_C[1] / z + camera.intrinsics.center_y()
        in_image = ((z > 0) & (u >= 0) & (u <= camera.width - 1)
                    & (v >= 0) & (v <= camera.height - 1))
        camera_W = camera.X_WC.translation()[:, None]
        expected |= in_image & _facing(p_W, n_W, camera_W, np.cos(np.radians(75)))
    if not expected.any():
        return 0.0
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points_W).T))
    query = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p_W[:, expected].T))
    distance = np.asarray(query.compute_point_cloud_distance(target))
    return float(np.mean(distance < tolerance))


def rotation_error_deg(shape: ObjectShape, R_a: RotationMatrix, R_b: RotationMatrix) -> float:
    """Angle (deg) between two orientations of the primitive, modulo its symmetries:
    a cylinder's axis only (spin about it and end-for-end flips are the same shape), a
    box's or envelope's rotations by 180 degrees about its axes; 0 for a sphere."""
    if isinstance(shape, SphereShape):
        return 0.0
    A, B = R_a.matrix(), R_b.matrix()
    if isinstance(shape, CylinderShape):
        return float(np.degrees(np.arccos(np.clip(abs(A[:, 2] @ B[:, 2]), 0, 1))))
    errors = []
    for flip in (np.diag([1, 1, 1]), np.diag([1, -1, -1]), np.diag([-1, 1, -1]),
                 np.diag([-1, -1, 1])):
        relative = A.T @ B @ flip
        errors.append(np.degrees(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1, 1))))
    return float(min(errors))
