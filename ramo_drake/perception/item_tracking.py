"""Every seen item followed from refresh to refresh (`follow_items`): tracked from its
last pose by Gauss-Newton (`pose_tracking.refine_pose`), or fitted anew
(`primitive_fit.fit_primitive`) where it is not tracked yet or was lost, with a quality
from the fit and the item's visible surface. The pose estimator
(`ramo_drake.perception.pose_estimation`) chooses among the items it gives."""

import dataclasses as dc
import typing

import numpy as np

from ramo_drake.config.perception import PoseEstimationConfig
from ramo_drake.perception.cameras import CameraRays
from ramo_drake.perception.pose_tracking import TrackedPose, TrackingLimits, refine_pose, track
from ramo_drake.perception.primitive_fit import (fit_primitive, thinned_by_camera,
                                                 visible_fraction)


def follow_items(tracks: typing.Dict[str, TrackedPose], seen: typing.Mapping[str, typing.Any],
                 target: str, cameras: typing.Sequence[CameraRays],
                 drake_shapes: typing.Mapping[str, typing.Any], config: PoseEstimationConfig,
                 limits: TrackingLimits) -> typing.Dict[str, TrackedPose]:
    """The tracks after this refresh: each item `seen` (its `ObjectObservation`, by
    name) followed from its last pose in `tracks`, or fitted anew (an item not tracked yet or lost: the target, and at most one
    other per refresh, so that a refresh's cost stays bounded)."""
    tracks = dict(tracks)
    fitted_other = False
    for name in sorted(seen, key=lambda n: (n != target, n)):
        observation, previous = seen[name], tracks.get(name)
        points, camera_p = thinned_by_camera(observation.points_W, observation.camera,
                                             cameras, config.voxel_size)
        X_WO = None
        if previous is not None:
            stride = int(np.ceil(points.shape[1] / config.max_tracking_points))
            refined = refine_pose(points[:, ::stride], camera_p[:, ::stride],
                                  drake_shapes[name], previous.X_WO,
                                  inlier_tolerance=config.inlier_tolerance)
            if refined.near_ratio >= config.min_tracked_inliers:
                X_WO, inliers, how = refined.X_WO, refined.inlier_ratio, "tracked"
        if X_WO is None:
            if name != target and fitted_other:
                continue
            fitted_other |= name != target
            fit = fit_primitive(observation.points_W, observation.camera,
                                observation.shape, cameras,
                                voxel_size=config.voxel_size,
                                inlier_tolerance=config.inlier_tolerance,
                                coverage_tolerance=config.coverage_tolerance)
            if fit is None:
                if previous is not None:
                    tracks[name] = dc.replace(
                        previous, status="lost: too few points to fit anew, the "
                                         "last estimate is kept")
                continue
            X_WO, inliers, how = fit.X_WO, fit.inlier_ratio, "fitted"
        stride = int(np.ceil(points.shape[1] / (3 * config.max_tracking_points)))
        quality = inliers * visible_fraction(X_WO, observation.shape, points[:, ::stride],
                                             cameras, config.coverage_tolerance)
        tracks[name] = track(previous, observation.shape, X_WO, quality,
                             f"{how} (quality {quality:.2f})", limits)
    return tracks
