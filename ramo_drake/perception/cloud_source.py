"""What every periodically refreshed point-cloud source shares (`RefreshedCloudSource`):
its cloud measured by a periodic update and kept in the Context, its age, the random
draws of each refresh; the work volume crop, wall removal and voxel thinning every
cloud goes through (`CloudPostProcess`, `voxel_downsample`); Drake point clouds of
point arrays (`make_point_cloud`)."""

import typing

import numpy as np
from pydrake.common.value import Value
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ramo_drake.config.perception import PerceptionConfig
from ramo_drake.perception.self_filter import Solid, WorkVolume, distance_to_solids


def make_point_cloud(xyz_W: np.ndarray) -> PointCloud:
    """A Drake PointCloud (xyz only) holding the 3 x N array `xyz_W`."""
    xyz_W = np.asarray(xyz_W, dtype=np.float32).reshape(3, -1)
    cloud = PointCloud(xyz_W.shape[1], Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = xyz_W
    return cloud


def voxel_downsample(xyz: np.ndarray, voxel_size: float) -> np.ndarray:
    """One point per occupied cell of a grid of `voxel_size`: the first point (in input
    order) that falls in it; 3 x M in the input's dtype.

    A measured point is kept rather than the cell's centroid: it stays on the surface
    (a centroid cuts corners and edges) and the thinning is O(N) with a dense table of
    cells, several times faster than a centroid of hundreds of thousands of points.
    """
    xyz = np.asarray(xyz)
    if voxel_size <= 0 or xyz.shape[1] == 0:
        return xyz
    lower = xyz.min(axis=1)
    cell = ((xyz - lower[:, None]) * (1.0 / voxel_size)).astype(np.int64)
    dims = cell.max(axis=1) + 1
    if np.prod(dims.astype(float)) < 5e7:
        index = cell[0] + dims[0] * (cell[1] + dims[1] * cell[2])
        first = np.full(int(np.prod(dims)), -1, dtype=np.int64)
        # Written back to front, so the first point of each cell is the one that stays.
        first[index[::-1]] = np.arange(index.size - 1, -1, -1)
        return xyz[:, first[first >= 0]]
    _, keep = np.unique(cell, axis=1, return_index=True)
    return xyz[:, np.sort(keep)]


class CloudPostProcess:
    """Crop to the work volume, remove the walls, thin on the voxel grid."""

    def __init__(self, config: PerceptionConfig, volume: typing.Optional[WorkVolume],
                 walls: typing.Sequence[Solid], wall_poses):
        self.config = config
        self.volume = volume if config.crop_to_work_volume else None
        self.walls = [] if config.walls_sensed else list(walls)
        self.wall_poses = wall_poses

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        if self.volume is not None and xyz.shape[1]:
            xyz = xyz[:, self.volume.contains(xyz)]
        if self.walls and xyz.shape[1]:
            xyz = xyz[:, distance_to_solids(xyz, self.walls, self.wall_poses)
                      > self.config.wall_margin]
        return voxel_downsample(xyz, self.config.voxel_size)


class RefreshedCloudSource(LeafSystem):
    """A source whose cloud is measured by a periodic unrestricted update and kept in
    abstract state; the outputs read the state. `measure(context, rng)` returns the
    new cloud (3 x N points in world); each subclass passes its own.

    State: abstract [the cloud]; discrete [refresh time, number of refresh ticks].
    """

    def __init__(self, config: PerceptionConfig,
                 measure: typing.Callable[[Context, np.random.Generator], np.ndarray]):
        super().__init__()
        self._config = config
        self._measure = measure
        self._cloud_index = self.DeclareAbstractState(Value(make_point_cloud(np.zeros((3, 0)))))
        # [time of the last good refresh, refresh ticks so far]; -inf: never refreshed.
        self._timing_index = self.DeclareDiscreteState([-np.inf, 0.0])
        self.point_cloud_W_output = self.DeclareStateOutputPort("point_cloud_W",
                                                                self._cloud_index)
        self.cloud_age_output = self.DeclareVectorOutputPort(
            "cloud_age", 1, self._calc_cloud_age, {self.time_ticket(),
                                                    self.discrete_state_ticket(self._timing_index)})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._refresh)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.refresh_period, config.refresh_period,
                                                    self._refresh)

    def _rng(self, tick: int) -> np.random.Generator:
        """The random draws of refresh number `tick`: a function of (seed, tick) only."""
        return np.random.default_rng([self._config.seed, tick])

    def _refresh(self, context: Context, state: State) -> None:
        refresh_time, ticks = context.get_discrete_state(self._timing_index).value()
        tick = int(ticks)
        rng = self._rng(tick)
        timing = state.get_mutable_discrete_state(self._timing_index)
        if rng.uniform() < self._config.dropout_probability:
            timing.set_value([refresh_time, tick + 1])
            return
        xyz = self._measure(context, rng)
        state.get_mutable_abstract_state(self._cloud_index).set_value(make_point_cloud(xyz))
        timing.set_value([context.get_time(), tick + 1])

    def _calc_cloud_age(self, context: Context, output: BasicVector) -> None:
        refresh_time = context.get_discrete_state(self._timing_index).value()[0]
        output.SetFromVector([context.get_time() - refresh_time])
