"""What the controller sees and how: the point-cloud source (`PerceptionConfig`)
and the estimation of the items' poses (`PoseEstimationConfig`), with their checks."""

import dataclasses as dc
import typing

import numpy as np

from ramo_drake.config.errors import RamoInputError

# Cameras, geometry, file: the kinds of point-cloud source.
SOURCES = ("cameras", "geometry", "file")


@dc.dataclass
class TimedCloudFile:
    """One cloud of a recorded sequence: shown from `time` until the next one's."""

    # Simulated time (s) from which this cloud is the current one.
    time: float = 0.0
    # A .pcd, .ply or .npy file (N x 3 or 3 x N xyz, world frame); a path relative to
    # the scenario file, or absolute.
    file: str = ""


@dc.dataclass
class PerceptionConfig:
    """Where the controller's point cloud comes from and what the sensor does to it.

    All sensor effects are off by default. Meant to be a field of `Scenario`.
    """

    # "cameras" (the scenario's depth cameras), "geometry" (the scene's surfaces
    # sampled, as from a CAD model) or "file" (`file` or `file_sequence`).
    source: str = "cameras"
    # Seconds between refreshes of the cloud (0.1 s: 10 Hz).
    refresh_period: float = 0.1
    # Edge of the voxel grid that thins the cloud (m); 0 keeps every point.
    voxel_size: float = 0.005
    # Keep only points in the work volume: the bin interior widened by
    # `work_volume_margin` on each side and reaching `height_above_rim` above the rim.
    crop_to_work_volume: bool = True
    work_volume_margin: float = 0.03
    height_above_rim: float = 0.3
    # Points closer than this to the robot's or the held item's collision geometry are
    # removed (m); cameras only.
    self_filter_margin: float = 0.01
    # Use every n-th pixel row and column of the depth images (1: all).
    pixel_stride: int = 1
    # Standard deviation of Gaussian depth noise (m) for cameras; of isotropic
    # position noise for the geometry source. 0 is noise-free.
    depth_noise_std: float = 0.0
    # Probability that a refresh yields nothing (the previous cloud is kept and its
    # age grows).
    dropout_probability: float = 0.0
    # Seed of the noise and dropouts; draws are derived from (seed, refresh index).
    seed: int = 0
    # False removes the points on the bin walls (within `wall_margin`), as the
    # paper's sensor did not see them.
    walls_sensed: bool = True
    wall_margin: float = 0.005
    # Spacing of the samples on the scene's surfaces for the geometry source (m).
    geometry_spacing: float = 0.005
    # The cloud file for the file source (static cloud), or...
    file: str = ""
    # ...a timed sequence of files, switching at their times (first time 0).
    file_sequence: typing.List[TimedCloudFile] = dc.field(default_factory=list)


def check_perception_config(config: PerceptionConfig, where: str = "perception") -> None:
    """Refuses a config that cannot work, naming the field."""
    if config.source not in SOURCES:
        raise RamoInputError(
            f"{where}.source: unknown source '{config.source}'; expected one of {list(SOURCES)}")
    for field in ("refresh_period", "geometry_spacing"):
        value = getattr(config, field)
        if not (np.isfinite(value) and value > 0):
            raise RamoInputError(f"{where}.{field}: expected a positive number, got {value}")
    for field in ("voxel_size", "work_volume_margin", "height_above_rim", "self_filter_margin",
                  "depth_noise_std", "wall_margin"):
        value = getattr(config, field)
        if not (np.isfinite(value) and value >= 0):
            raise RamoInputError(f"{where}.{field}: expected 0 or more, got {value}")
    if not 0 <= config.dropout_probability < 1:
        raise RamoInputError(f"{where}.dropout_probability: expected a probability in [0, 1), "
                             f"got {config.dropout_probability}")
    if config.pixel_stride < 1:
        raise RamoInputError(f"{where}.pixel_stride: expected 1 or more, got {config.pixel_stride}")
    if config.source == "file":
        if bool(config.file) == bool(config.file_sequence):
            raise RamoInputError(
                f"{where}: the file source needs exactly one of `file` or `file_sequence`")
        times = [entry.time for entry in config.file_sequence]
        if times and (times[0] != 0 or any(b <= a for a, b in zip(times, times[1:]))):
            raise RamoInputError(f"{where}.file_sequence: times must start at 0 and increase, "
                                 f"got {times}")


MODES = ("fit", "ground_truth")
STRATEGIES = ("highest", "most_exposed")


@dc.dataclass
class PoseEstimationConfig:
    """How the target item is chosen and its pose estimated. Meant to be a field of
    `Scenario`."""

    # "fit" (primitive fitted to the cameras' points) or "ground_truth" (the plant's
    # poses, plus the noise below).
    mode: str = "fit"
    # Seconds between estimates.
    period: float = 0.1
    # "highest" (the item whose top is highest) or "most_exposed" (the largest seen
    # share of its surface).
    strategy: str = "highest"
    # Keep the chosen target while it is still seen, instead of choosing anew.
    keep_target: bool = True
    # Items with fewer points than this (after thinning) are not considered seen.
    min_points: int = 30
    # Thinning of each item's points before fitting (m).
    voxel_size: float = 0.003
    # A point is an inlier within this distance of the fitted primitive's surface (m).
    inlier_tolerance: float = 0.003
    # A camera-facing surface sample counts as seen with a point within this (m).
    coverage_tolerance: float = 0.006
    # Tracking ("fit"): an item fitted before is followed from its last pose by
    # Gauss-Newton steps on at most this many of its points (`pose_tracking`); when
    # fewer than `min_tracked_inliers` of them lie near the result (1.5 cm), it is
    # fitted anew.
    max_tracking_points: int = 800
    min_tracked_inliers: float = 0.5
    # A new estimate farther than these from the last good one (m, deg per refresh),
    # or of lower quality than `min_quality`, is held back (the last good pose stays the
    # output, the reason on pose_status) until it has persisted for `max_held` refreshes.
    max_jump: float = 0.02
    max_jump_deg: float = 15.0
    min_quality: float = 0.2
    max_held: int = 3
    # Ground-truth noise: position (m, per axis) and rotation angle (deg), seeded.
    position_noise_std: float = 0.0
    orientation_noise_std_deg: float = 0.0
    seed: int = 0


def check_pose_estimation_config(config: PoseEstimationConfig,
                                 where: str = "pose_estimation") -> None:
    """Refuses a config that cannot work, naming the field."""
    if config.mode not in MODES:
        raise RamoInputError(f"{where}.mode: unknown mode '{config.mode}'; expected one of "
                             f"{list(MODES)}")
    if config.strategy not in STRATEGIES:
        raise RamoInputError(f"{where}.strategy: unknown strategy '{config.strategy}'; "
                             f"expected one of {list(STRATEGIES)}")
    for field in ("period", "voxel_size", "inlier_tolerance", "coverage_tolerance",
                  "max_jump", "max_jump_deg"):
        value = getattr(config, field)
        if not (np.isfinite(value) and value > 0):
            raise RamoInputError(f"{where}.{field}: expected a positive number, got {value}")
    for field in ("position_noise_std", "orientation_noise_std_deg"):
        value = getattr(config, field)
        if not (np.isfinite(value) and value >= 0):
            raise RamoInputError(f"{where}.{field}: expected 0 or more, got {value}")
    for field, lowest in (("min_tracked_inliers", 0.01), ("min_quality", 0.0)):
        value = getattr(config, field)
        if not lowest <= value <= 1:
            raise RamoInputError(f"{where}.{field}: expected a share in [{lowest:g}, 1], "
                                 f"got {value}")
    for field in ("min_points", "max_tracking_points", "max_held"):
        value = getattr(config, field)
        if value < 1:
            raise RamoInputError(f"{where}.{field}: expected 1 or more, got {value}")
