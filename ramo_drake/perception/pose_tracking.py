"""Tracking a fitted primitive from one refresh of the cameras to the next.

A global fit (`pose_estimation.fit_primitive`: several initial orientations, each
refined by ICP) costs 0.1 to 0.3 s per item and may land on another of the primitive's
symmetric poses at every refresh. Between refreshes an item moves little, so its last
pose is a good start: a few Gauss-Newton steps on the signed distance of the item's
own points to the primitive (`refine_pose`, a few milliseconds) follow it, and
`same_branch` keeps the estimate on the symmetric pose nearest the last one, so a
can's axis, a box's face labels and the grasp features defined on them do not flip.

`track` is the rule that decides what the controller is given: an estimate that
jumps farther than a bound from the last good one, or explains the points poorly, is
held back (the last good pose is kept, with a reason) until it has persisted for a few
refreshes; then it is taken as the item's new pose (the item was pushed, or the last
pose was wrong).
"""

import dataclasses as dc
import typing

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import Box, Cylinder, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from ramo_drake.config.catalog import CylinderShape, ObjectShape, SphereShape

# The 180-degree turns about a box's axes: the symmetries of a box (and an envelope).
BOX_FLIPS = (np.diag([1.0, 1.0, 1.0]), np.diag([1.0, -1.0, -1.0]),
             np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0]))


@dc.dataclass(frozen=True)
class Refinement:
    """The result of `refine_pose`."""

    X_WO: RigidTransform
    # Share of the points within the inlier tolerance of a camera-facing face...
    inlier_ratio: float
    # ...and within the gate: below about a half, the item has moved away from the
    # start (or the start was wrong) and is to be fitted anew.
    near_ratio: float
    # RMS distance of the inliers to the surface (m).
    rmse: float


def distance_and_normal(p_O: np.ndarray, shape_G) -> typing.Tuple[np.ndarray, np.ndarray]:
    """Signed distance (m, negative inside) of points p_O (3 x N, in the shape's frame)
    to a Drake Box, Cylinder (axis z) or Sphere, and the outward unit normal of the
    surface at the nearest point (3 x N), in closed form."""
    p = np.asarray(p_O, dtype=float)
    if isinstance(shape_G, Sphere):
        r = np.linalg.norm(p, axis=0)
        return r - shape_G.radius(), p / np.maximum(r, 1e-12)
    sign = np.where(p < 0, -1.0, 1.0)
    if isinstance(shape_G, Box):
        q = np.abs(p) - np.asarray(shape_G.size())[:, None] / 2
        outside = np.maximum(q, 0.0)
        out_norm = np.linalg.norm(outside, axis=0)
        inside = np.eye(3)[:, np.argmax(q, axis=0)]  # the nearest face's axis
        n = sign * np.where(out_norm > 0, outside / np.maximum(out_norm, 1e-12), inside)
        return out_norm + np.minimum(q.max(axis=0), 0.0), n
    if isinstance(shape_G, Cylinder):
        r = np.hypot(p[0], p[1])
        radial = np.vstack([p[:2] / np.maximum(r, 1e-12), np.zeros_like(r)])
        axial = np.vstack([np.zeros((2, r.size)), sign[2]])
        q = np.vstack([r - shape_G.radius(), np.abs(p[2]) - shape_G.length() / 2])
        outside = np.maximum(q, 0.0)
        out_norm = np.linalg.norm(outside, axis=0)
        n = np.where(out_norm > 0, (outside[0] * radial + outside[1] * axial)
                     / np.maximum(out_norm, 1e-12),
                     np.where(q[0] > q[1], radial, axial))
        return out_norm + np.minimum(q.max(axis=0), 0.0), n
    raise ValueError(f"distance_and_normal: unsupported shape {shape_G}")


def refine_pose(points_W: np.ndarray, camera_W: np.ndarray, shape_G, X_WO: RigidTransform,
                *, iterations: int = 10, inlier_tolerance: float = 0.003,
                gate: float = 0.015) -> Refinement:
    """Gauss-Newton on the signed distances of `points_W` (3 x N) to the Drake shape
    `shape_G` posed at X_WO, started at X_WO.

    Only points within `gate` of a face of the primitive that faces the camera which
    saw them (`camera_W`, 3 x N, that camera's position) take part, with Huber
    weights beyond `inlier_tolerance`. Moving the primitive by a small twist (w, v)
    about the points' centroid c changes a point's distance by -n . (w x (p - c) + v),
    which gives the Jacobian. Directions the points do not constrain (a cylinder's
    spin, a face seen alone sliding in its plane) are damped to a negligible step: the
    start is kept there.
    """
    p = np.asarray(points_W, dtype=float)
    R, t = X_WO.rotation().matrix(), X_WO.translation()
    c = p.mean(axis=1)
    for _ in range(iterations):
        d, n_O = distance_and_normal(R.T @ (p - t[:, None]), shape_G)
        n_W = R @ n_O
        used = (np.abs(d) < gate) & (np.sum(n_W * (camera_W - p), axis=0) > 0)
        if np.count_nonzero(used) < 6:
            break
        n, r = n_W[:, used], d[used]
        J = -np.vstack([np.cross((p[:, used] - c[:, None]).T, n.T).T, n]).T  # (M, 6)
        w = np.minimum(1.0, inlier_tolerance / np.maximum(np.abs(r), 1e-12))
        A = J.T @ (w[:, None] * J)
        # Levenberg-Marquardt: a small multiple of the diagonal, and a floor that keeps
        # unconstrained directions where they are.
        A += np.diag(1e-3 * np.diag(A) + 1e-6 * len(r))
        step = np.linalg.solve(A, -J.T @ (w * r))
        turn = _exp(step[:3])
        R = turn @ R
        t = c + turn @ (t - c) + step[3:]
        if np.linalg.norm(step[3:]) < 1e-5 and np.linalg.norm(step[:3]) < 1e-4:
            break
    R = orthonormal(R)
    d, n_O = distance_and_normal(R.T @ (p - t[:, None]), shape_G)
    d, n_W = np.abs(d), R @ n_O
    facing = np.sum(n_W * (camera_W - p), axis=0) > 0
    inlier = (d < inlier_tolerance) & facing
    rmse = float(np.sqrt(np.mean(d[inlier]**2))) if inlier.any() else np.inf
    share = (lambda mask: float(mask.mean())) if p.shape[1] else (lambda mask: 0.0)
    return Refinement(X_WO=RigidTransform(RotationMatrix(R), t), inlier_ratio=share(inlier),
                      near_ratio=share((d < gate) & facing), rmse=rmse)


def _exp(w: np.ndarray) -> np.ndarray:
    """The rotation by the rotation vector w (Rodrigues)."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    K = np.cross(np.eye(3), w / angle)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def orthonormal(R: np.ndarray) -> np.ndarray:
    """The rotation matrix nearest R (a product of rounding)."""
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    return R if np.linalg.det(R) > 0 else u @ np.diag([1, 1, -1]) @ vt


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def same_branch(shape: ObjectShape, R_new: RotationMatrix,
                R_reference: RotationMatrix) -> RotationMatrix:
    """The orientation equivalent to R_new under the primitive's symmetries that is
    nearest R_reference: a sphere keeps R_reference; a cylinder's axis takes the
    sign nearer the reference's and its spin is the smallest turn from it; a box
    takes the 180-degree flip about its axes nearest the reference."""
    A = R_reference.matrix()
    if isinstance(shape, SphereShape):
        return R_reference
    if isinstance(shape, CylinderShape):
        z_new, z_ref = R_new.col(2), A[:, 2]
        if z_new @ z_ref < 0:
            z_new = -z_new
        axis = np.cross(z_ref, z_new)
        angle = np.arctan2(np.linalg.norm(axis), z_ref @ z_new)
        if np.linalg.norm(axis) < 1e-12:
            return R_reference
        return RotationMatrix(AngleAxis(angle, axis / np.linalg.norm(axis))) @ R_reference
    B = R_new.matrix()
    best = min((B @ flip for flip in BOX_FLIPS), key=lambda C: _angle_deg(A, C))
    return RotationMatrix(orthonormal(best))


def pose_jump(shape: ObjectShape, X_a: RigidTransform,
              X_b: RigidTransform) -> typing.Tuple[float, float]:
    """How far apart two poses of the primitive are: (m, deg), modulo its symmetries."""
    R_b = same_branch(shape, X_b.rotation(), X_a.rotation())
    return (float(np.linalg.norm(X_b.translation() - X_a.translation())),
            _angle_deg(X_a.rotation().matrix(), R_b.matrix()))


@dc.dataclass(frozen=True)
class TrackedPose:
    """What is known of one item's pose: the last estimate handed on, and the state of
    the rule that decides whether a new one is."""

    X_WO: RigidTransform
    quality: float
    # How the pose was last updated, or why a new estimate was held back.
    status: str
    # Refreshes in a row on which a new estimate was held back, all near `pending`,
    # the last of them.
    held: int = 0
    pending: typing.Optional[RigidTransform] = None


@dc.dataclass(frozen=True)
class TrackingLimits:
    """When a new estimate is taken (`track`)."""

    # Largest change from the last good pose between two refreshes (m, deg).
    max_jump: float = 0.02
    max_jump_deg: float = 15.0
    # Estimates of lower quality are held back.
    min_quality: float = 0.2
    # A held-back estimate is taken once it has been seen, each time within the jump
    # bounds of the one before, on this many refreshes in a row (the item did move,
    # or the last pose was wrong).
    max_held: int = 3


def track(previous: typing.Optional[TrackedPose], shape: ObjectShape,
          X_WO: RigidTransform, quality: float, how: str,
          limits: typing.Optional[TrackingLimits] = None) -> TrackedPose:
    """The item's pose after a refresh that estimated it at X_WO with `quality` (by
    `how`, e.g. "tracked" or "fitted"). The first estimate is taken as it is; later
    ones on the symmetric branch nearest the last good pose, unless they jump or
    their quality is low: then the last good pose is kept, until a new pose of good
    quality has persisted for `max_held` refreshes. A first estimate of low quality is
    no reference: the first good one replaces it."""
    limits = limits if limits is not None else TrackingLimits()
    if previous is None:
        return TrackedPose(X_WO=X_WO, quality=quality, status=f"{how} (first estimate)")
    X_WO = RigidTransform(same_branch(shape, X_WO.rotation(), previous.X_WO.rotation()),
                          X_WO.translation())
    problems = _jump_problems(shape, previous.X_WO, X_WO, limits)
    if quality < limits.min_quality:
        problems.append(f"quality {quality:.2f} < {limits.min_quality:.2f}")
    if not problems:
        return TrackedPose(X_WO=X_WO, quality=quality, status=how)
    good = quality >= limits.min_quality
    if good and previous.quality < limits.min_quality:  # no reference worth keeping
        return TrackedPose(X_WO=X_WO, quality=quality,
                           status=f"{how}, replacing an estimate of quality "
                                  f"{previous.quality:.2f}")
    persisted = (good and previous.pending is not None
                 and not _jump_problems(shape, previous.pending, X_WO, limits))
    held = previous.held + 1 if persisted else 1
    if good and held >= limits.max_held:
        return TrackedPose(X_WO=X_WO, quality=quality,
                           status=f"{how}, taken once seen on {held} refreshes in a row: "
                                  f"{', '.join(problems)}")
    return dc.replace(previous, held=held, pending=X_WO if good else None,
                      status=f"held ({held} of {limits.max_held}): the new estimate "
                             f"{', '.join(problems)}")


def _jump_problems(shape: ObjectShape, X_from: RigidTransform, X_to: RigidTransform,
                   limits: TrackingLimits) -> typing.List[str]:
    distance, angle = pose_jump(shape, X_from, X_to)
    problems = []
    if distance > limits.max_jump:
        problems.append(f"moved {100 * distance:.1f} cm > {100 * limits.max_jump:.1f} cm")
    if angle > limits.max_jump_deg:
        problems.append(f"turned {angle:.0f} deg > {limits.max_jump_deg:.0f} deg")
    return problems
