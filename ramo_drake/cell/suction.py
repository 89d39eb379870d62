"""The suction cup as a force law (DESIGN §4.3): pressure times sealed area, pulling the
item under the lip towards the cup, and the equal and opposite pull on the tool.

The item is held by physics only: `SuctionGripper` outputs two
`ExternallyAppliedSpatialForce`s into the plant's applied-spatial-force input, and
contact between the cup and the item does the rest. Nothing is welded or moved by
hand, so an item heavier than the pull stays where it is, and one whose seal is lost
(peeled off over an edge, knocked sideways, suction switched off) falls.

The model, every time the outputs are evaluated (a pure function of the inputs, so
the system has no state of its own). The plant evaluates the spatial forces at every
time step; with suction off they are empty, and nothing is held, without evaluating
the model, which then runs only when its seal or force is read:

1. The *item under the cup* is the pickable item whose surface is nearest to the
   centre of the lip (the origin of the tool frame T), by the exact signed distance
   of `ramo_drake.geometry.distance.signed_distance_to_shape`; that distance is the *gap*
   (negative when the compliant item is pressed into the lip).
2. The *seal*: `rim_points` points on the lip's rim (the cup's radius, from the tool
   model, about T's
   origin in T's xy plane, at angles 2 pi (i + 1/2) / n) each seal when the item's
   surface lies within `seal_reach` of the point *along the cup axis* (+z of T, out
   of the cup): the give of a compliant lip (bellows) that conforms to a curved
   surface. A rim point already inside the item seals too. Measuring along the axis
   keeps edges sharp: a rim point beyond a box's edge never seals, however close the
   edge is, while a 70 mm ball (the rim 4.7 mm off its surface when the lip's centre
   touches it) or a 66 mm can's side (5.0 mm) seal fully. The seal fraction is the
   sealed rim points over all of them.
3. The *pull*: with suction on, its magnitude is ``vacuum_pressure * pi * r**2
   * seal * falloff(gap)`` for the cup's radius r, where falloff is 1 up to `full_force_gap`
   and falls linearly to 0 at `zero_force_gap` (about 86.6 N for 90 kPa on a 35 mm
   cup, fully sealed and touching). It acts on the item along the item's outward
   surface normal at the point of its surface nearest to the lip's centre (from the
   surface towards the cup), applied at that surface point; the reaction acts on the
   tool's body at the same world point, so that forces and moments balance exactly.
"""

import dataclasses as dc
import math
import typing

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import Body, Frame
from pydrake.systems.framework import (BasicVector, Context, DiagramBuilder, InputPort,
                                       LeafSystem, NumericParameterIndex, OutputPort,
                                       ValueProducer)

from ramo_drake.cell.scene import Scene
from ramo_drake.config.catalog import ObjectShape
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.config.suction import SuctionConfig, check_suction_config
from ramo_drake.geometry.shapes import bounding_radius
from ramo_drake.geometry.signed_distance import (signed_distance_gradient,
                                                 signed_distance_to_shape)

# The seal test samples each rim point's reach along the cup axis at this spacing (m);
# a surface counts as reached to within half of it.
SEAL_SAMPLE_STEP = 0.5e-3
# Step of the central differences that give the item's surface normal (m).
NORMAL_STEP = 1e-6


def max_suction_force(config: SuctionConfig, cup_radius: float) -> float:
    """The pull of a full seal at zero gap, in N: pressure times the area of a cup of
    `cup_radius` (m)."""
    return config.vacuum_pressure * math.pi * cup_radius**2


@dc.dataclass(frozen=True)
class SuctionItem:
    """A pickable item as the cup sees it: its body and its shape primitive."""

    body: Body
    shape: ObjectShape


@dc.dataclass(frozen=True)
class SuctionReading:
    """What the cup does now (the cached result of one evaluation)."""

    # The item under the cup ("" when there are no items).
    item: str = ""
    # Seal fraction 0..1 on that item, whether suction is on or not.
    seal: float = 0.0
    # Signed distance from the lip's centre to the item's surface, m.
    gap: float = math.inf
    # Magnitude of the pull, N (0 with suction off).
    force: float = 0.0
    # The surface point under the cup and the force on the item there, in world.
    p_W: np.ndarray = dc.field(default_factory=lambda: np.zeros(3))
    f_W: np.ndarray = dc.field(default_factory=lambda: np.zeros(3))
    # The item's name if it counts as held, else "".
    held: str = ""


class SuctionGripper(LeafSystem):
    """The suction cup's pull on the item under it, and the reaction on the tool.

    .. pydrake_system::

        name: suction_gripper
        input_ports:
        - suction_on
        - body_poses
        output_ports:
        - spatial_forces
        - seal
        - force
        - held_object

    ``suction_on`` is a 1-vector: the vacuum is on when its value is > 0.5 (a vector,
    so that a `ConstantVectorSource` or a sequencer can drive it and a logger record
    it). ``body_poses`` is the plant's body-poses output. The system has no state: all
    outputs are a function of these inputs and of the vacuum pressure, a numeric
    parameter of the Context (`set_vacuum_pressure` injects a failing pump or a
    leak), computed once per Context in a cache entry (the model is described in
    this module's docstring).

    ``spatial_forces`` is the list for the plant's applied-spatial-force input: empty
    while there is no pull, else the force on the item and the opposite force on the
    tool's body, both at the item's surface point under the cup. ``seal`` is the
    1-vector seal fraction 0..1 on the item under the cup (geometric: reported with
    suction off too, 0 when no surface is within reach of the rim). ``force`` is the
    1-vector magnitude of the pull in N (0 with suction off). ``held_object`` is the
    name (str) of the item under the cup when it is held, else "": held means
    suction on, seal >= `held_seal_threshold`, gap <= `full_force_gap` (the item is
    at the lip) and a pull larger than the item's weight (its default mass times
    gravity), i.e. the cup could lift it.
    """

    def __init__(self, plant: MultibodyPlant, tool_frame: Frame, cup_radius: float,
                 items: typing.Mapping[str, SuctionItem],
                 config: typing.Optional[SuctionConfig] = None):
        super().__init__()
        self._config = config = config if config is not None else SuctionConfig()
        check_suction_config(config, "SuctionConfig")
        if not (math.isfinite(cup_radius) and cup_radius > 0):
            raise RamoInputError(f"SuctionGripper cup_radius: expected a positive radius "
                                 f"in m, got {cup_radius}")
        self._cup_radius = float(cup_radius)
        self._items = dict(items)
        # Body indices and bounding radii of the items, in the order of _items, for
        # the bounding-sphere search of the item under the cup.
        self._item_indices = [int(item.body.index()) for item in self._items.values()]
        self._item_radii = np.array([bounding_radius(item.shape)
                                     for item in self._items.values()])
        self._tool_body_index = tool_frame.body().index()
        self._X_BT = tool_frame.GetFixedPoseInBodyFrame()
        gravity = float(np.linalg.norm(plant.gravity_field().gravity_vector()))
        self._weights = {name: item.body.default_mass() * gravity
                         for name, item in self._items.items()}
        self._f_max = max_suction_force(config, cup_radius)

        # Rim points and their reach along the cup axis, in T: (rim, sample, xyz).
        angles = 2 * np.pi * (np.arange(config.rim_points) + 0.5) / config.rim_points
        rim = cup_radius * np.column_stack(
            [np.cos(angles), np.sin(angles), np.zeros_like(angles)])
        samples = max(2, math.ceil(config.seal_reach / SEAL_SAMPLE_STEP) + 1)
        reach = np.linspace(0.0, config.seal_reach, samples)
        self._seal_slack = config.seal_reach / (samples - 1) / 2
        self._reach_T = (rim[:, None, :] + reach[None, :, None] * np.array([0.0, 0.0, 1.0]))

        # The vacuum the pump achieves is a parameter in the Context: a run may lower it
        # (a leak, a failing pump) with `set_vacuum_pressure`.
        self._pressure_index = self.DeclareNumericParameter(
            BasicVector([config.vacuum_pressure]))
        self.suction_on_input: InputPort = self.DeclareVectorInputPort("suction_on", 1)
        self.body_poses_input: InputPort = self.DeclareAbstractInputPort(
            "body_poses", Value([RigidTransform()] * plant.num_bodies()))
        self._reading = self.DeclareCacheEntry(
            "suction reading",
            ValueProducer(allocate=lambda: AbstractValue.Make(SuctionReading()),
                          calc=self._calc_reading),
            {self.suction_on_input.ticket(), self.body_poses_input.ticket(),
             self.numeric_parameter_ticket(NumericParameterIndex(self._pressure_index))})
        depends = {self._reading.ticket()}
        # (Outputs that are known without the model when suction is off.)
        gated = {self.suction_on_input.ticket(), self._reading.ticket()}
        self.spatial_forces_output: OutputPort = self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial_forces, prerequisites_of_calc=gated)
        self.seal_output: OutputPort = self.DeclareVectorOutputPort(
            "seal", 1, lambda c, out: out.SetAtIndex(0, self.reading(c).seal),
            prerequisites_of_calc=depends)
        self.force_output: OutputPort = self.DeclareVectorOutputPort(
            "force", 1, lambda c, out: out.SetAtIndex(0, self.reading(c).force),
            prerequisites_of_calc=depends)
        self.held_object_output: OutputPort = self.DeclareAbstractOutputPort(
            "held_object", lambda: AbstractValue.Make(""), self._calc_held,
            prerequisites_of_calc=gated)

    @property
    def config(self) -> SuctionConfig:
        return self._config

    def vacuum_pressure(self, context: Context) -> float:
        """The vacuum (Pa below ambient) the cup has in `context`."""
        return float(context.get_numeric_parameter(self._pressure_index)[0])

    def set_vacuum_pressure(self, context: Context, pressure: float) -> None:
        """Sets the vacuum (Pa, >= 0) in `context`: 0 is a pump that fails, a value
        below the item's weight over the cup's area is a leak that drops it."""
        if not (math.isfinite(pressure) and pressure >= 0):
            raise RamoInputError(f"vacuum_pressure: expected a number >= 0 Pa, got {pressure}")
        context.get_mutable_numeric_parameter(self._pressure_index).SetAtIndex(0, pressure)

    def reading(self, context: Context) -> SuctionReading:
        """The cached model result for `context`: item, seal, gap, force and more."""
        return self._reading.Eval(context)

    # ------------------------------------------------------------------ model

    def _suction_on(self, context: Context) -> bool:
        return self.suction_on_input.Eval(context)[0] > 0.5

    def _calc_reading(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self.evaluate(self.body_poses_input.Eval(context),
                                      self._suction_on(context),
                                      self.vacuum_pressure(context)))

    def evaluate(self, body_poses: typing.Sequence[RigidTransform], suction_on: bool,
                 vacuum_pressure: typing.Optional[float] = None) -> SuctionReading:
        """The model of the module docstring for the given body poses (indexed by body
        index, as the plant outputs them) and vacuum (Pa; default: the config's)."""
        c = self._config
        if not self._items:
            return SuctionReading()
        X_WT = body_poses[int(self._tool_body_index)] @ self._X_BT
        # 1. The item whose surface is nearest to the lip's centre.
        name, gap = self._nearest_item(body_poses, X_WT.translation())
        item = self._items[name]
        X_WO = body_poses[int(item.body.index())]
        X_OT = X_WO.inverse() @ X_WT

        # 2. Seal: does the surface lie within reach along the axis of each rim point?
        reach_O = X_OT.multiply(self._reach_T.reshape(-1, 3).T).T
        distances = signed_distance_to_shape(reach_O, item.shape).reshape(
            self._reach_T.shape[:2])
        seal = float(np.mean(distances.min(axis=1) <= self._seal_slack))

        # 3. Pull along the outward normal at the surface point nearest the lip's centre.
        falloff = np.clip((c.zero_force_gap - gap) / (c.zero_force_gap - c.full_force_gap),
                          0.0, 1.0)
        f_max = self._f_max if vacuum_pressure is None else (
            vacuum_pressure * math.pi * self._cup_radius**2)
        force = f_max * seal * falloff if suction_on else 0.0
        p_OT = X_OT.translation()
        n_O = _outward_normal(p_OT, item.shape)
        R_WO = X_WO.rotation()
        p_W = X_WO.multiply(p_OT - gap * n_O)
        f_W = force * R_WO.multiply(n_O)
        held = (name if suction_on and seal >= c.held_seal_threshold
                and gap <= c.full_force_gap and force > self._weights[name] else "")
        return SuctionReading(item=name, seal=seal, gap=gap, force=float(force), p_W=p_W,
                              f_W=f_W, held=held)

    def _nearest_item(self, body_poses: typing.Sequence[RigidTransform],
                      p_WT: np.ndarray) -> typing.Tuple[str, float]:
        """The item whose surface is nearest to p_WT, and its signed distance.

        An item's signed distance is at least the distance from p_WT to its frame's
        origin less its bounding radius, so the items are tested in the order of that
        bound and the search stops at the first bound beyond the nearest surface found:
        the answer of testing every item, but usually after one or two of them.
        """
        names = list(self._items)
        centres = np.array([body_poses[i].translation() for i in self._item_indices])
        bounds = np.linalg.norm(centres - p_WT, axis=1) - self._item_radii
        best, best_gap = "", math.inf
        for k in np.argsort(bounds, kind="stable"):
            if bounds[k] > best_gap:
                break
            p_OT = body_poses[self._item_indices[k]].inverse().multiply(p_WT)
            gap = float(signed_distance_to_shape(p_OT[None, :],
                                                 self._items[names[k]].shape)[0])
            if gap < best_gap:
                best, best_gap = names[k], gap
        return best, best_gap

    def _calc_held(self, context: Context, output: AbstractValue) -> None:
        # Nothing is held with suction off: the model need not run.
        output.set_value(self.reading(context).held if self._suction_on(context) else "")

    def _calc_spatial_forces(self, context: Context, output: AbstractValue) -> None:
        forces = []
        if not self._suction_on(context):
            output.set_value(forces)  # no pull: the model need not run
            return
        reading = self.reading(context)
        if reading.force > 0.0:
            body_poses = self.body_poses_input.Eval(context)
            item_index = self._items[reading.item].body.index()
            for index, f_W in ((item_index, reading.f_W),
                               (self._tool_body_index, -reading.f_W)):
                applied = ExternallyAppliedSpatialForce()
                applied.body_index = index
                applied.p_BoBq_B = body_poses[int(index)].inverse().multiply(reading.p_W)
                applied.F_Bq_W = SpatialForce(np.zeros(3), f_W)
                forces.append(applied)
        output.set_value(forces)


def _outward_normal(p_O: np.ndarray, shape: ObjectShape) -> np.ndarray:
    """Unit gradient of the shape's signed distance at p_O (the outward normal of the
    surface point nearest to p_O); +z of O where it vanishes."""
    grad = signed_distance_gradient(p_O[None, :], shape, NORMAL_STEP)[0]
    norm = np.linalg.norm(grad)
    return grad / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


def suction_items(scene: Scene, loaded: LoadedScenario) -> typing.Dict[str, SuctionItem]:
    """Every pickable item of the scene with its catalog shape."""
    return {name: SuctionItem(body=body,
                              shape=loaded.catalog.types[scene.object_types[name]].shape)
            for name, body in scene.objects.items()}


def AddSuctionGripper(builder: DiagramBuilder, scene: Scene, loaded: LoadedScenario,
                      config: typing.Optional[SuctionConfig] = None, *,
                      body_poses: typing.Optional[OutputPort] = None,
                      applied_spatial_force: typing.Optional[InputPort] = None
                      ) -> SuctionGripper:
    """Adds a `SuctionGripper` named "suction_gripper" for the scene's tool and items,
    and connects its body poses in and its spatial forces out.

    By default both are the plant's own ports (the plant is in `builder`). For a
    built station diagram, pass its exported ports instead, e.g.
    ``body_poses=station.diagram.GetOutputPort("body_poses"),
    applied_spatial_force=station.diagram.GetInputPort("applied_spatial_force")``.
    ``suction_on`` is left for the caller to connect.
    """
    plant = scene.plant
    gripper = builder.AddNamedSystem(
        "suction_gripper",
        SuctionGripper(plant, scene.tool_frame, scene.tool_geometry.cup_radius,
                       suction_items(scene, loaded), config))
    builder.Connect(body_poses if body_poses is not None else plant.get_body_poses_output_port(),
                    gripper.body_poses_input)
    builder.Connect(gripper.spatial_forces_output,
                    applied_spatial_force if applied_spatial_force is not None
                    else plant.get_applied_spatial_force_input_port())
    return gripper
