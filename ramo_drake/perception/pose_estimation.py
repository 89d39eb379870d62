"""Which item to pick next and where it is: target selection and the items' poses.

The paper's vision system (§V-C, [3]) gives the pose of the target item and its type,
to which a shape primitive is attached. Here the simulated cameras' label images
segment the depth images per item (Drake's MultibodyPlant labels every geometry with
its body's index), the target is chosen by a recorded strategy, and the item's
primitive (cylinder, box, envelope, sphere) is fitted to its points
(`ramo_drake.perception.primitive_fit`) and then tracked from refresh to refresh
(`ramo_drake.perception.pose_tracking`).

Fit quality is inlier ratio x visible-surface fraction: the share of the primitive's
camera-facing surface (as fitted) that the cameras actually saw; an item partly
hidden under others scores lower. Mode "ground_truth" reads the plant's body poses
instead, with optional seeded noise, as in the paper's simulation where "the exact
pose and geometric properties of the object were known". Known up to the primitive's
symmetries, as a fit knows it (`pose_tracking.same_branch`): while a target stays the
target, a ball's orientation and a can's spin about its axis are kept from its first
estimate. A rolling ball's body frame turns under the cup; its cap, its grasp point,
does not (turning with the ball, it tilted the tube into a wall it rolled towards).
"""

import dataclasses as dc
import time
import typing

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State
from pydrake.systems.sensors import CameraConfig, ImageDepth32F, ImageLabel16I

from ramo_drake.config.catalog import CylinderShape, ObjectShape, SphereShape
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.perception import (STRATEGIES, PerceptionConfig, PoseEstimationConfig,
                                          check_pose_estimation_config)
from ramo_drake.geometry.shapes import drake_shape, half_extent_along
from ramo_drake.perception.cameras import CameraRays
from ramo_drake.perception.cloud_source import voxel_downsample
from ramo_drake.perception.item_tracking import follow_items
from ramo_drake.perception.pose_tracking import TrackedPose, TrackingLimits, same_branch
from ramo_drake.perception.primitive_fit import _unit, surface_area
from ramo_drake.perception.self_filter import work_volume

# ---------------------------------------------------------------------------------------
# Observations and target selection.

@dc.dataclass
class ObjectObservation:
    """What the cameras saw of one item."""

    name: str
    type_name: str
    shape: ObjectShape
    # Its points in the world (3 x N), and the index of the camera each came from.
    points_W: np.ndarray
    camera: np.ndarray
    # Points after thinning on the estimator's voxel grid (the "seen" measure).
    thinned_count: int = 0
    # Seen area (thinned count x voxel area) and the primitive's whole surface, m^2.
    visible_area: float = 0.0
    surface_area: float = 1.0
    # Height of its top (98th percentile of z, robust to stray points), m.
    top_z: float = -np.inf

    @property
    def exposure(self) -> float:
        """Seen share of the surface, in [0, 1] (about half at most from above)."""
        return float(min(1.0, self.visible_area / self.surface_area))


def select_target(observations: typing.Sequence[ObjectObservation], strategy: str,
                  min_points: int = 1) -> typing.Tuple[str, str]:
    """The item to pick next and why: (name, reason); ("", reason) if none is seen.

    "highest": the item whose top is highest (the least buried). "most_exposed": the
    item with the largest seen share of its surface. Ties go to the name first in
    alphabetical order, so the choice is deterministic.
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy: unknown '{strategy}'; expected one of {list(STRATEGIES)}")
    seen = sorted((o for o in observations if o.thinned_count >= min_points),
                  key=lambda o: o.name)
    if not seen:
        return "", f"{strategy}: no item seen with at least {min_points} points"
    if strategy == "highest":
        ranked = sorted(seen, key=lambda o: -o.top_z)
        best = ranked[0]
        reason = f"highest: {best.name} ({best.type_name}) top at z = {best.top_z:.3f} m"
        if len(ranked) > 1:
            reason += f"; next {ranked[1].name} at {ranked[1].top_z:.3f} m"
    else:
        ranked = sorted(seen, key=lambda o: -o.exposure)
        best = ranked[0]
        reason = (f"most_exposed: {best.name} ({best.type_name}) shows "
                  f"{100 * best.exposure:.0f}% of its surface")
        if len(ranked) > 1:
            reason += f"; next {ranked[1].name} {100 * ranked[1].exposure:.0f}%"
    return best.name, reason + f" (of {len(seen)} seen)"


# ---------------------------------------------------------------------------------------
# The system.

class ObjectPoseEstimator(LeafSystem):
    """Chooses the item to pick next and estimates its pose, periodically.

    .. pydrake_system::

        name: object_pose_estimator
        input_ports:
        - <camera name>_depth_image (one per camera)
        - <camera name>_label_image (one per camera)
        - body_poses
        - target_object
        - held_object
        output_ports:
        - X_WO
        - object_name
        - type_name
        - fit_quality
        - selection_reason
        - pose_status
        - refresh_stats

    ``target_object`` (optional, abstract str) asks for a given item; unconnected or
    "" lets the strategy choose. ``object_name`` is "" while no item is seen; then
    ``fit_quality`` is 0. ``body_poses`` is used in mode "ground_truth" (and by
    selection when there are no cameras). ``held_object`` (optional, str) names the
    item on the suction cup: it moves with the tool, is not estimated, and keeps its
    last pose.

    In mode "fit" every seen item is tracked (`ramo_drake.perception.pose_tracking`): fitted once
    from scratch (the target first, at most one other item per refresh), then followed
    from its last pose; an estimate that jumps or explains the points poorly is held
    back. ``pose_status`` says how the target's pose was obtained at the last refresh
    or why the new estimate was not handed on. The cameras' depth noise and dropouts
    are the scenario's (`perception.depth_noise_std`, `dropout_probability`, `seed`):
    the estimator sees a sensor of the same statistics as the point cloud (its own
    draws: a frame lost to one is not lost to the other). ``refresh_stats`` is
    [refreshes so far, wall-clock seconds the last one took, NaN for a dropout] (a
    measurement of this machine, like the controller's tick time; nothing depends
    on it).
    """

    def __init__(self, scene, loaded, cameras: typing.Sequence[CameraConfig],
                 config: typing.Optional[PoseEstimationConfig] = None):
        config = config if config is not None else PoseEstimationConfig()
        super().__init__()
        check_pose_estimation_config(config, f"{loaded.source}: pose_estimation")
        self._config = config
        self._sensor = loaded.scenario.perception
        self._limits = TrackingLimits(max_jump=config.max_jump, max_jump_deg=config.max_jump_deg,
                                      min_quality=config.min_quality, max_held=config.max_held)
        self._scene = scene
        plant = scene.plant
        self._shapes = {name: loaded.catalog.types[type_name].shape
                        for name, type_name in scene.object_types.items()}
        self._drake_shapes = {name: drake_shape(shape) for name, shape in self._shapes.items()}
        self._label_to_name = {int(body.index()): name for name, body in scene.objects.items()}
        self._item_labels = np.array(sorted(self._label_to_name))
        volume = work_volume(loaded, PerceptionConfig())
        self._cameras = []
        self.depth_image_inputs, self.label_image_inputs = [], []
        for camera in cameras:
            if not (camera.depth and camera.label):
                raise RamoInputError(f"{loaded.source}: cameras: '{camera.name}': the pose "
                                     f"estimator needs depth: true and label: true")
            rays = CameraRays(camera, 1, volume, f"{loaded.source}: cameras")
            self._cameras.append(rays)
            self.depth_image_inputs.append(self.DeclareAbstractInputPort(
                f"{camera.name}_depth_image", Value(ImageDepth32F(rays.width, rays.height))))
            self.label_image_inputs.append(self.DeclareAbstractInputPort(
                f"{camera.name}_label_image", Value(ImageLabel16I(rays.width, rays.height))))
        if config.mode == "fit" and not self._cameras:
            raise RamoInputError(f"{loaded.source}: pose_estimation.mode: 'fit' needs at least "
                                 f"one depth+label camera; use 'ground_truth' or add cameras")
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", Value([RigidTransform()] * plant.num_bodies()))
        self.target_object_input = self.DeclareAbstractInputPort("target_object", Value(""))
        self.held_object_input = self.DeclareAbstractInputPort("held_object", Value(""))

        self._X_WO_index = self.DeclareAbstractState(Value(RigidTransform()))
        self._name_index = self.DeclareAbstractState(Value(""))
        self._type_index = self.DeclareAbstractState(Value(""))
        self._reason_index = self.DeclareAbstractState(Value("not estimated yet"))
        self._pose_status_index = self.DeclareAbstractState(Value("not estimated yet"))
        # Every tracked item's TrackedPose, by name (mode "fit").
        self._tracks_index = self.DeclareAbstractState(Value({}))
        # [fit quality, estimate ticks so far, wall seconds of the last refresh]
        self._quality_index = self.DeclareDiscreteState([0.0, 0.0, 0.0])
        self.X_WO_output = self.DeclareStateOutputPort("X_WO", self._X_WO_index)
        self.object_name_output = self.DeclareStateOutputPort("object_name", self._name_index)
        self.type_name_output = self.DeclareStateOutputPort("type_name", self._type_index)
        self.fit_quality_output = self.DeclareVectorOutputPort(
            "fit_quality", 1, self._calc_quality,
            {self.discrete_state_ticket(self._quality_index)})
        self.selection_reason_output = self.DeclareStateOutputPort("selection_reason",
                                                                   self._reason_index)
        self.pose_status_output = self.DeclareStateOutputPort("pose_status",
                                                              self._pose_status_index)
        self.refresh_stats_output = self.DeclareVectorOutputPort(
            "refresh_stats", 2, self._calc_refresh_stats,
            {self.discrete_state_ticket(self._quality_index)})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, config.period, self._update)

    def observe(self, context: Context, rng: typing.Optional[np.random.Generator] = None
                ) -> typing.List[ObjectObservation]:
        """Each item's points in the current images (reads the inputs only), with the
        sensor's depth noise drawn from `rng` when one is given."""
        points = {name: [] for name in self._shapes}
        origin = {name: [] for name in self._shapes}
        noise = self._sensor.depth_noise_std if rng is not None else 0.0
        for k, (rays, depth_port, label_port) in enumerate(
                zip(self._cameras, self.depth_image_inputs, self.label_image_inputs)):
            z = rays.depth_values(depth_port.Eval(context))
            pixel_labels = np.asarray(label_port.Eval(context).data).reshape(-1)
            if noise > 0:  # on the items' pixels: the only ones used here
                on_items = np.flatnonzero(np.isin(pixel_labels, self._item_labels))
                z = z.copy()
                z[on_items] += rng.normal(0.0, noise, on_items.size).astype(np.float32)
            p_W, index = rays.points_W(z)
            labels = pixel_labels[index]
            for label in np.unique(labels):
                name = self._label_to_name.get(int(label))
                if name is not None:
                    mine = labels == label
                    points[name].append(p_W[:, mine].astype(float))
                    origin[name].append(np.full(int(mine.sum()), k))
        observations = []
        voxel = self._config.voxel_size
        for name, parts in points.items():
            if not parts:
                continue
            p_W = np.hstack(parts)
            thinned = voxel_downsample(p_W, voxel).shape[1]
            observations.append(ObjectObservation(
                name=name, type_name=self._scene.object_types[name], shape=self._shapes[name],
                points_W=p_W, camera=np.concatenate(origin[name]), thinned_count=thinned,
                visible_area=thinned * voxel**2, surface_area=surface_area(self._shapes[name]),
                top_z=float(np.percentile(p_W[2], 98))))
        return observations

    def tracked_poses(self, context: Context) -> typing.Dict[str, TrackedPose]:
        """Every tracked item's pose and its status after the last refresh (mode "fit")."""
        return dict(context.get_abstract_state(self._tracks_index).get_value())

    def _observe_poses(self, context: Context) -> typing.List[ObjectObservation]:
        """Without cameras: every item counts as seen, its top from its true pose."""
        X_WB = self.body_poses_input.Eval(context)
        out = []
        for name, body in self._scene.objects.items():
            X_WO = X_WB[int(body.index())]
            shape = self._shapes[name]
            top = X_WO.translation()[2] + half_extent_along(
                shape, X_WO.rotation().inverse() @ np.array([0.0, 0.0, 1.0]))
            out.append(ObjectObservation(
                name=name, type_name=self._scene.object_types[name], shape=shape,
                points_W=np.zeros((3, 0)), camera=np.zeros(0, dtype=int),
                thinned_count=self._config.min_points, visible_area=1.0,
                surface_area=1.0, top_z=float(top)))
        return out

    def _update(self, context: Context, state: State) -> None:
        start = time.perf_counter()
        self._estimate(context, state)
        stats = state.get_mutable_discrete_state(self._quality_index)
        if not np.isnan(stats.GetAtIndex(2)):  # NaN: a dropout, nothing was done
            stats.SetAtIndex(2, time.perf_counter() - start)

    def _estimate(self, context: Context, state: State) -> None:
        config = self._config
        quality, ticks, _ = context.get_discrete_state(self._quality_index).value()
        tick = int(ticks)
        # The sensor's draws of this refresh: a function of (seed, tick) only.
        rng = np.random.default_rng([self._sensor.seed, tick, 1])
        if self._cameras and rng.uniform() < self._sensor.dropout_probability:
            state.get_mutable_abstract_state(self._pose_status_index).set_value(
                "dropout: no new images, the last estimate is kept")
            state.get_mutable_discrete_state(self._quality_index).set_value(
                [quality, tick + 1, np.nan])
            return
        observations = (self.observe(context, rng) if self._cameras
                        else self._observe_poses(context))
        seen = {o.name: o for o in observations if o.thinned_count >= config.min_points}
        requested = (self.target_object_input.Eval(context)
                     if self.target_object_input.HasValue(context) else "")
        held = (self.held_object_input.Eval(context)
                if self.held_object_input.HasValue(context) else "")
        previous = context.get_abstract_state(self._name_index).get_value()
        if requested:
            if requested not in self._shapes:
                raise ValueError(f"target_object: unknown item '{requested}'")
            name, reason = requested, f"requested: {requested}"
        elif config.keep_target and previous in seen:
            name = previous
            reason = context.get_abstract_state(self._reason_index).get_value()
            if not reason.startswith("kept: "):
                reason = f"kept: {reason}"
        else:
            name, reason = select_target(observations, config.strategy, config.min_points)

        X_WO, quality, status = RigidTransform(), 0.0, "no target"
        if name and config.mode == "ground_truth":
            X_WO = self._noisy(self.body_poses_input.Eval(context)[
                int(self._scene.objects[name].index())], tick)
            shape = self._shapes[name]
            if name == previous and isinstance(shape, (SphereShape, CylinderShape)):
                # The same item: its turns about the shape's axes of symmetry left out.
                R_before = context.get_abstract_state(self._X_WO_index).get_value().rotation()
                X_WO = RigidTransform(same_branch(shape, X_WO.rotation(), R_before),
                                      X_WO.translation())
            quality, status = 1.0, "ground truth"
        elif name:
            tracks = follow_items(context.get_abstract_state(self._tracks_index).get_value(),
                                  {n: o for n, o in seen.items() if n != held}, name,
                                  self._cameras, self._drake_shapes, self._config,
                                  self._limits)
            state.get_mutable_abstract_state(self._tracks_index).set_value(tracks)
            mine = tracks.get(name)
            if mine is None:  # no pose yet: no target to hand on (not the identity)
                reason += f"; {name} has no pose estimate yet"
                name, status = "", f"{name}: not seen, no estimate yet"
            else:
                X_WO, quality, status = mine.X_WO, mine.quality, mine.status
                if name == held:
                    status = "held on the cup: not estimated, the last estimate is kept"
                elif name not in seen:
                    reason += f"; {name} is not seen"
                    status = "not seen: the last estimate is kept"
        state.get_mutable_abstract_state(self._X_WO_index).set_value(X_WO)
        state.get_mutable_abstract_state(self._name_index).set_value(name)
        state.get_mutable_abstract_state(self._type_index).set_value(
            self._scene.object_types.get(name, ""))
        state.get_mutable_abstract_state(self._reason_index).set_value(reason)
        state.get_mutable_abstract_state(self._pose_status_index).set_value(status)
        state.get_mutable_discrete_state(self._quality_index).set_value(
            [quality, tick + 1, 0.0])

    def _noisy(self, X_WO: RigidTransform, tick: int) -> RigidTransform:
        """X_WO with the configured noise, drawn from (seed, tick) only."""
        config = self._config
        if config.position_noise_std == 0 and config.orientation_noise_std_deg == 0:
            return X_WO
        rng = np.random.default_rng([config.seed, tick])
        dp = rng.normal(0.0, config.position_noise_std, 3)
        axis = _unit(rng.normal(size=3))
        angle = np.radians(rng.normal(0.0, config.orientation_noise_std_deg))
        R = RotationMatrix(AngleAxis(angle, axis)) @ X_WO.rotation()
        return RigidTransform(R, X_WO.translation() + dp)

    def _calc_quality(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([context.get_discrete_state(self._quality_index).value()[0]])

    def _calc_refresh_stats(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._quality_index).value()[1:])


def AddObjectPoseEstimator(builder, station, loaded,
                           config: typing.Optional[PoseEstimationConfig] = None
                           ) -> ObjectPoseEstimator:
    """Adds the estimator, named "object_pose_estimator", wired to the station's depth
    and label images of every camera that has both, and to its body poses."""
    config = config if config is not None else PoseEstimationConfig()
    cameras = [c for c in loaded.scenario.cameras if c.depth and c.label]
    estimator = builder.AddNamedSystem(
        "object_pose_estimator", ObjectPoseEstimator(station.scene, loaded, cameras, config))
    diagram = station.diagram
    for camera, depth, label in zip(cameras, estimator.depth_image_inputs,
                                    estimator.label_image_inputs):
        builder.Connect(diagram.GetOutputPort(f"{camera.name}_depth_image"), depth)
        builder.Connect(diagram.GetOutputPort(f"{camera.name}_label_image"), label)
    builder.Connect(diagram.GetOutputPort("body_poses"), estimator.body_poses_input)
    return estimator
