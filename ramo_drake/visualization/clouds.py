"""Drawing the changing point cloud in Meshcat, live and in the saved replay.

Meshcat's recording replays transforms and properties, not `SetObject` calls: a
cloud replaced in place would show only its last version in the replay. So each
refreshed cloud is drawn once under its own path ``<prefix>/<k>`` and the recording
animates the ``visible`` property: cloud k is hidden from the start of the replay,
shown from the time it was refreshed and hidden when cloud k + 1 replaces it.
"""

import typing

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import Meshcat, Rgba
from pydrake.perception import PointCloud
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State

# Clouds kept in Meshcat: older ones are deleted (and vanish from the replay) beyond
# this many, so a long run does not grow the replay without bound.
DEFAULT_MAX_CLOUDS = 600
# A refreshed cloud none of whose points moved more than this (m) from the cloud drawn
# last is not drawn again: at 10 Hz, a resting pile would otherwise put a copy of the
# same cloud into the replay ten times a second (about 0.3 MB each).
DEFAULT_MIN_CHANGE = 0.002


class PointCloudVisualizer(LeafSystem):
    """Draws ``point_cloud_W`` in Meshcat whenever its source has refreshed it.

    .. pydrake_system::

        name: point_cloud_visualizer
        input_ports:
        - point_cloud_W
        - cloud_age
        output_ports: []

    Every `check_period` seconds an update event compares the refresh time (now minus
    ``cloud_age``) with the last one seen, and keeps a newer cloud as the next to draw
    unless it has the same number of points as the one kept last and none moved more
    than `min_change`: the Context holds [refresh time seen last, clouds kept, time the
    last was kept] and the points kept last. A publish event at the same times draws
    the cloud kept last, if Meshcat does not have it yet, under the next path and
    shown in place of the previous one, live and at that time in Meshcat's recording:
    drawing changes nothing in the Context, and drawing again draws nothing new.
    """

    def __init__(self, meshcat: Meshcat, *, prefix: str = "/cloud", check_period: float = 0.05,
                 point_size: float = 0.004, rgba: typing.Optional[Rgba] = None,
                 max_clouds: int = DEFAULT_MAX_CLOUDS, min_change: float = DEFAULT_MIN_CHANGE):
        rgba = rgba if rgba is not None else Rgba(0.15, 0.45, 1.0, 1.0)
        super().__init__()
        self._meshcat = meshcat
        self._prefix = prefix.rstrip("/")
        self._point_size = point_size
        self._rgba = rgba
        self._max_clouds = max_clouds
        self._min_change = min_change
        self.point_cloud_W_input = self.DeclareAbstractInputPort("point_cloud_W",
                                                                 Value(PointCloud()))
        self.cloud_age_input = self.DeclareVectorInputPort("cloud_age", 1)
        # [refresh time of the cloud seen last (-inf: none), clouds kept so far, the
        # time the last was kept]
        self._kept_index = self.DeclareDiscreteState([-np.inf, 0.0, 0.0])
        self._last_points_index = self.DeclareAbstractState(Value(PointCloud()))
        # Updates come before publishes at the same time: the publish draws what the
        # update kept.
        self.DeclareInitializationUnrestrictedUpdateEvent(self._keep)
        self.DeclarePeriodicUnrestrictedUpdateEvent(check_period, 0.0, self._keep)
        self.DeclareInitializationPublishEvent(self._draw)
        self.DeclarePeriodicPublishEvent(check_period, 0.0, self._draw)

    def path(self, k: int) -> str:
        """The Meshcat path of the k-th cloud drawn (from 0)."""
        return f"{self._prefix}/{k}"

    def _keep(self, context: Context, state: State) -> None:
        last_time, count, kept_at = context.get_discrete_state(self._kept_index).value()
        t = context.get_time()
        refresh_time = t - float(self.cloud_age_input.Eval(context)[0])
        if not np.isfinite(refresh_time) or refresh_time <= last_time + 1e-9:
            return
        cloud = self.point_cloud_W_input.Eval(context)
        kept = context.get_abstract_state(self._last_points_index).get_value()
        if (count > 0 and kept.xyzs().shape == cloud.xyzs().shape
                and np.max(np.abs(cloud.xyzs() - kept.xyzs()), initial=0.0)
                <= self._min_change):
            state.get_mutable_discrete_state(self._kept_index).set_value(
                [refresh_time, count, kept_at])
            return
        state.get_mutable_discrete_state(self._kept_index).set_value([refresh_time, count + 1, t])
        state.get_mutable_abstract_state(self._last_points_index).set_value(PointCloud(cloud))

    def _draw(self, context: Context) -> EventStatus:
        _, count, t = context.get_discrete_state(self._kept_index).value()
        k = int(count) - 1
        if k < 0 or self._meshcat.HasPath(self.path(k)):
            return EventStatus.DidNothing()
        meshcat = self._meshcat
        new = self.path(k)
        meshcat.SetObject(new, context.get_abstract_state(self._last_points_index).get_value(),
                          self._point_size, self._rgba)
        # Hidden in the replay until it is refreshed; shown from then on.
        if k > 0 or t > 0:
            meshcat.SetProperty(new, "visible", False, time_in_recording=0.0)
        meshcat.SetProperty(new, "visible", True, time_in_recording=t)
        if k > 0:
            meshcat.SetProperty(self.path(k - 1), "visible", False, time_in_recording=t)
        if k >= self._max_clouds:
            meshcat.Delete(self.path(k - self._max_clouds))
        return EventStatus.Succeeded()


def AddPointCloudVisualizer(builder, source, meshcat: Meshcat, **kwargs) -> PointCloudVisualizer:
    """Adds a visualizer named "point_cloud_visualizer" fed by `source`'s
    ``point_cloud_W`` and ``cloud_age`` outputs."""
    visualizer = builder.AddNamedSystem("point_cloud_visualizer",
                                        PointCloudVisualizer(meshcat, **kwargs))
    builder.Connect(source.GetOutputPort("point_cloud_W"), visualizer.point_cloud_W_input)
    builder.Connect(source.GetOutputPort("cloud_age"), visualizer.cloud_age_input)
    return visualizer
