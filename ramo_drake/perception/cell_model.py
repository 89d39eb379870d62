"""The cell's known static geometry as points, for where the cameras do not see it.

The paper's sensor did not see the bin's walls (its Fig. 6), and its learned motions
kept clear of them by demonstration alone. A cell's model is known, though, and with
the walls missing from the cloud the arm and the tool, reacting to the clutter, were
pushed into them: the cameras scenario's eight arm or tool contacts on seeds 300 to
329 were all with the unsensed walls. `known_wall_points` samples the walls as a
sensed cloud would show them (their surfaces at the cloud's voxel size, cut to the
work volume), for the controller's distance field to hold beside the cloud
(`ObstacleFieldBuilder`'s ``known_points``, wired when `walls_sensed` is false and
`ControllerConfig.known_walls` is true).
"""

import numpy as np

from ramo_drake.config.perception import PerceptionConfig
from ramo_drake.geometry.sampling import surface_samples
from ramo_drake.perception.cloud_source import voxel_downsample
from ramo_drake.perception.self_filter import (bin_wall_solids, collision_solids,
                                               distance_to_solids, fixed_body_poses,
                                               work_volume)


def known_wall_points(scene, loaded, config: PerceptionConfig) -> np.ndarray:
    """(3, M) points on the surfaces of the bin's walls in world, `config.voxel_size`
    apart (`geometry_spacing` if no thinning), without those hidden inside another
    slab of the bin and cropped to the work volume when the cloud is."""
    plant = scene.plant
    poses = fixed_body_poses(plant)
    walls = bin_wall_solids(scene)
    slabs = collision_solids(plant, scene.scene_graph, [plant.GetBodyByName("bin")])
    spacing = config.voxel_size if config.voxel_size > 0 else config.geometry_spacing
    parts = []
    for wall in walls:
        p_G, _ = surface_samples(wall.shape, spacing)
        X_WG = poses[wall.body] @ wall.X_BG
        p_W = X_WG.rotation().matrix() @ p_G + X_WG.translation()[:, None]
        others = [slab for slab in slabs if slab.name != wall.name]
        parts.append(p_W[:, distance_to_solids(p_W, others, poses) > -1e-6])
    points = np.hstack(parts) if parts else np.zeros((3, 0))
    if config.crop_to_work_volume and points.shape[1]:
        points = points[:, work_volume(loaded, config).contains(points)]
    return voxel_downsample(points, config.voxel_size)
