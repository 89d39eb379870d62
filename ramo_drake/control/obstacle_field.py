"""`ObstacleFieldBuilder`: the distance field the controller's dampers query, made where
the cloud changes and not in the control tick.

The controller keeps its virtual tools and the arm clear of the point cloud without
the target's own points (departing: without what touches the held item, which goes
with it). That field is a k-d tree (`distance.CloudDistance`) of up to some 50,000
points, about 10 ms to build against a tick of half a millisecond. It changes when
the cloud does (at the sensor's refresh), when the target moves, or when the motion
changes what is cut out; so it is built by a system of its own, in its own update
event, and published on a port: the controller's tick only queries it.

In the Simulator both events run in the same step on one thread, so the build does
not run in parallel with the tick; what the split buys is that the tick's time and
its deadline never include a build, and a deployment may run the builder in the
perception process. The price is one tick of latency: the field a tick uses was made
from the inputs of the tick before (a new target's field arrives one tick after the
approach is commanded; the controller waits for it).

A field is rebuilt only when it would change: a resting pile creeps by micrometres
between refreshes (`CLOUD_TOLERANCE`), a pose estimate jitters (`TARGET_TOLERANCE`);
a held item moves with the cup, but its points only with the cloud, so while
departing only a new cloud rebuilds it.
"""

import dataclasses as dc
import math
import time
import typing

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.perception import PointCloud
from pydrake.systems.framework import Context, LeafSystem, State, ValueProducer

from ramo_drake.config.catalog import ObjectCatalog
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.geometry.distance import CloudDistance, SeparatedCloudDistance
from ramo_drake.geometry.jit import kernel
from ramo_drake.geometry.signed_distance import points_near_shape

# The field is kept while no cloud point has moved farther than this (m).
CLOUD_TOLERANCE = 5e-4
# How far (m) or how much (rotation matrix entry, about 1 degree) the target may move
# before its points are cut from the field again.
TARGET_TOLERANCE = (1e-3, math.sin(math.radians(1.0)))


@dc.dataclass(frozen=True)
class ObstacleField:
    """The cloud's distance field without the target's points, and what it was made
    from: the target's catalog type ("" for none), the margin about it within which
    points were cut, whether the target was held (departing), its pose X_WO (4, 4),
    and the cloud (3, N); `seen_cloud` is the last cloud found within `CLOUD_TOLERANCE`
    of that one. `problem` says why a build made no field ("" when it did);
    `builds` counts the builds so far (0: none yet, no field) and `build_time_s` is
    the last one's wall time."""

    distance: typing.Optional[CloudDistance] = None
    target_type: str = ""
    margin: float = 0.0
    departing: bool = False
    X_WO: np.ndarray = dc.field(default_factory=lambda: np.full((4, 4), np.nan))
    cloud: np.ndarray = dc.field(default_factory=lambda: np.zeros((3, 0)))
    seen_cloud: np.ndarray = dc.field(default_factory=lambda: np.zeros((3, 0)))
    problem: str = ""
    builds: int = 0
    build_time_s: float = 0.0

    def __deepcopy__(self, memo):
        # Never mutated (each build makes a new one): a copy may share the k-d tree.
        return self

    def serves(self, target_type: str, margin: float, departing: bool) -> bool:
        """Whether this field cuts out the target a motion needs cut out."""
        return (self.target_type, self.margin, self.departing) == (target_type, margin,
                                                                  departing)

    def near(self, X_WO: np.ndarray, tolerance=TARGET_TOLERANCE) -> bool:
        """Whether its target pose is within `tolerance` (m, rotation matrix entry) of
        X_WO (4, 4)."""
        return _within(np.asarray(X_WO, dtype=float), self.X_WO, *tolerance)


@dc.dataclass(frozen=True)
class AboveRim:
    """The space above the bin, whose points a field keeps `separation` (m) farther
    from: world heights above `rim_z` + RIM_TOLERANCE."""

    rim_z: float
    separation: float


# Points this close above the rim (m) are the walls' top faces (and their noise).
RIM_TOLERANCE = 0.01


@dc.dataclass(frozen=True)
class BinWalls:
    """The bin's walls as the field builder tells them apart from the items: points
    within `margin` (m) of the interior's side faces or beyond them, the interior posed
    at X_WI (4, 4; at the centre of its floor) with half sizes `half` (3,)."""

    X_WI: np.ndarray
    half: np.ndarray
    margin: float

    def holds(self, points_W: np.ndarray) -> np.ndarray:
        """Mask (N,) of the points (N, 3) on or in the walls."""
        R, p = self.X_WI[:3, :3], self.X_WI[:3, 3]
        points_I = (points_W - p) @ R  # rows: R^T (p_W - p)
        return np.any(np.abs(points_I[:, :2]) >= self.half[:2] - self.margin, axis=1)


def build_obstacle_field(xyzs: np.ndarray, catalog: ObjectCatalog, target_type: str,
                         X_WO: np.ndarray, margin: float, departing: bool,
                         builds: int = 0,
                         known_points: typing.Optional[np.ndarray] = None,
                         above_rim: typing.Optional[AboveRim] = None,
                         bin_walls: typing.Optional[BinWalls] = None) -> ObstacleField:
    """The field of the cloud `xyzs` (3, N) and the `known_points` (3, M) of the cell
    the cloud does not show (none by default), without the points within `margin` of
    the target (its type in `catalog`, posed at X_WO (4, 4)) except, approaching, those
    of the `bin_walls`; with `above_rim`, the points above the bin's rim are kept
    `above_rim.separation` farther from (a `SeparatedCloudDistance`). An empty or
    non-finite cloud gives a field with its `problem` and no distance."""
    start = time.perf_counter()
    X_WO = np.asarray(X_WO, dtype=float)
    made = dict(target_type=target_type, margin=margin, departing=departing, X_WO=X_WO,
                cloud=xyzs, seen_cloud=xyzs, builds=builds + 1)
    if xyzs.shape[1] == 0:
        return ObstacleField(problem="the point cloud is empty: no view of the bin", **made)
    points = xyzs.T
    finite = np.all(np.isfinite(points), axis=1)
    if not finite.all():
        return ObstacleField(problem=f"the point cloud has {int((~finite).sum())} "
                                     f"non-finite points", **made)
    if known_points is not None and known_points.shape[1]:
        points = np.vstack([points, known_points.T])
    if target_type in catalog.types and np.all(np.isfinite(X_WO)):
        near = points_near_shape(points, X_WO, catalog.types[target_type].shape, margin)
        if bin_walls is not None and not departing and near.any():
            # (A held item goes with what it touches, walls included.)
            near[near] = ~bin_walls.holds(points[near])
        points = points[~near]
    distance = CloudDistance(points)
    if above_rim is not None and above_rim.separation > 0:
        above = points[:, 2] > above_rim.rim_z + RIM_TOLERANCE
        if above.any():
            distance = SeparatedCloudDistance(CloudDistance(points[~above]),
                                              CloudDistance(points[above]),
                                              above_rim.separation)
    return ObstacleField(distance=distance, problem="", **made,
                         build_time_s=time.perf_counter() - start)


class ObstacleFieldBuilder(LeafSystem):
    """Publishes the distance field of the point cloud without the target's points.

    .. pydrake_system::

        name: obstacle_field_builder
        input_ports:
        - point_cloud_W
        - X_WO
        - target_type
        - task_command
        output_ports:
        - obstacle_field

    The inputs are the controller's own (the same cloud, target and command);
    ``obstacle_field`` (an `ObstacleField`) is its state, updated at the controller's
    period, rebuilt only when it would change (see the module's docstring). The cut
    margin is `ControllerConfig.target_margin`, or `held_item_margin` while the
    command is "depart". `known_points` (3, M), fixed, are the cell's surfaces the
    cloud does not show (the bin's walls, `ramo_drake.perception.cell_model`): every
    field holds them beside the cloud's points; the `bin_walls` stay in an approach's
    field where they are next to the target. With the bin's rim height `rim_z`
    (world, m), points above it are kept `controller.separation_above_rim` farther
    from (`AboveRim`).
    """

    def __init__(self, catalog: ObjectCatalog, config: typing.Optional[ControllerConfig] = None,
                 known_points: typing.Optional[np.ndarray] = None,
                 rim_z: typing.Optional[float] = None,
                 bin_walls: typing.Optional[BinWalls] = None):
        config = config if config is not None else ControllerConfig()
        super().__init__()
        self.set_name("obstacle_field_builder")
        self._catalog = catalog
        self._config = config
        self._above_rim = (AboveRim(rim_z, config.separation_above_rim)
                           if rim_z is not None else None)
        self._bin_walls = bin_walls if config.keep_walls_near_target else None
        self._known_points = None
        if known_points is not None:
            self._known_points = np.array(known_points, dtype=float).reshape(3, -1)
            self._known_points.setflags(write=False)
        self.point_cloud_input = self.DeclareAbstractInputPort(
            "point_cloud_W", Value(PointCloud(0)))
        self.X_WO_input = self.DeclareAbstractInputPort("X_WO", Value(RigidTransform()))
        self.target_type_input = self.DeclareAbstractInputPort("target_type", Value(""))
        self.task_command_input = self.DeclareAbstractInputPort("task_command", Value("hold"))
        # A read-only copy of the cloud's points, remade by Drake's cache only when the
        # cloud input changes: between two clouds, the update knows by identity that the
        # cloud is the one it has seen, without comparing 50,000 points.
        self._cloud_snapshot = self.DeclareCacheEntry(
            "point_cloud_W snapshot",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros((3, 0))),
                          calc=self._calc_cloud_snapshot),
            {self.input_port_ticket(self.point_cloud_input.get_index())})
        self._field = self.DeclareAbstractState(Value(ObstacleField()))
        self.obstacle_field_output = self.DeclareStateOutputPort("obstacle_field", self._field)
        # No build at initialisation: the cloud source's own is not done yet then.
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._update)

    def _calc_cloud_snapshot(self, context: Context, value: AbstractValue) -> None:
        xyzs = np.array(self.point_cloud_input.Eval(context).xyzs())
        xyzs.setflags(write=False)
        value.set_value(xyzs)

    def _update(self, context: Context, state: State) -> None:
        field: ObstacleField = context.get_abstract_state(self._field).get_value()
        xyzs = self._cloud_snapshot.Eval(context)
        target_type = self.target_type_input.Eval(context)
        X_WO = self.X_WO_input.Eval(context).GetAsMatrix4()
        departing = self.task_command_input.Eval(context) == "depart"
        margin = self._config.held_item_margin if departing else self._config.target_margin
        if field.serves(target_type, margin, departing) and (departing or field.near(X_WO)):
            if xyzs is field.seen_cloud:
                return
            if (xyzs.shape == field.cloud.shape
                    and np.max(np.abs(xyzs - field.cloud), initial=0.0) <= CLOUD_TOLERANCE):
                # NaN compares False: a non-finite cloud is rebuilt, and refused.
                state.get_mutable_abstract_state(self._field).set_value(
                    dc.replace(field, seen_cloud=xyzs))
                return
        state.get_mutable_abstract_state(self._field).set_value(build_obstacle_field(
            xyzs, self._catalog, target_type, X_WO, margin, departing, field.builds,
            self._known_points, self._above_rim, self._bin_walls))


@kernel
def _within(X_WO: np.ndarray, X_WO_before: np.ndarray, distance: float,
            entry: float) -> bool:
    """Whether a pose (4, 4) is within `distance` (translation) and `entry` (rotation
    matrix entries) of another (NaN: it is not)."""
    for i in range(3):
        for j in range(4):
            limit = distance if j == 3 else entry
            if not abs(X_WO[i, j] - X_WO_before[i, j]) <= limit:
                return False
    return True
