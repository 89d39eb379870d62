"""The bin-picking cell as a MultibodyPlant: arm with suction tool, bin, box, floor, items.

`AddBinPickingScene` adds and finalizes the plant in a builder and returns a `Scene`
of handles. Clutter is drawn from the scenario's seed by `clutter_drop_poses`: items
start above the bin, clear of each other, and come to rest by simulation, so the same
seed always gives the same settled poses.
"""

from __future__ import annotations

import dataclasses as dc
import typing

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.schema import Transform
from pydrake.geometry import (AddCompliantHydroelasticProperties,
                              AddRigidHydroelasticProperties, Box, CollisionFilterDeclaration,
                              GeometrySet, ProximityProperties, Rgba, SceneGraph, Shape)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import Body, Frame, ModelInstanceIndex, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from ramo_drake.cell.events import drop_item_poses
from ramo_drake.cell.intruder import add_intruder, exclude_intruder_from_cell, intrusion_event
from ramo_drake.cell.tool import read_tool_geometry
from ramo_drake.config.catalog import EnvelopeShape
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import (ContainerConfig, LoadedScenario, ObjectInstance,
                                        container_interior)
from ramo_drake.geometry.shapes import drake_shape, extents, half_extent_along, spatial_inertia
from ramo_drake.geometry.tool import ToolGeometry

FLOOR = Rgba(0.55, 0.55, 0.52, 1.0)
# Contact between items and the cell is hydroelastic (items compliant, the cell
# rigid): flat faces resting on flat faces, like an envelope on the bin floor, get a
# contact patch instead of one point that lets a thin item sink through at 2 ms
# steps. The suction tool is rigid hydroelastic too (its model file says so); the
# arm's links have no hydroelastic properties and use point contact.
HYDROELASTIC_MODULUS = 1e7  # Pa
# Point contact (arm and tool against anything): N/m per geometry; two in contact
# combine in series (half of this).
POINT_CONTACT_STIFFNESS = 1e5
GRAVITY = 9.81  # m/s^2
# An item lands at most this factor faster than a free fall from rest over the cell's
# longest drop (see `landing_speed`): it may be let go while still moving.
LANDING_SPEED_ALLOWANCE = 1.1
# A clutter item starts this far above the rim or the items beneath it (m).
CLUTTER_DROP_CLEARANCE = 0.01
# An item's hydroelastic margin must stay below this share of the thinnest wall or
# floor of the bin and the box: a margin as thick as the slab reaches through it, and
# an item landing on it falls through (seen at 2 cm on the bin's 2 cm floor).
MAX_MARGIN_SHARE_OF_SLAB = 0.75


@dc.dataclass(frozen=True)
class Scene:
    """Handles into a finalized bin-picking plant."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: ModelInstanceIndex
    tool: ModelInstanceIndex
    # The tool frame T at the cup lip.
    tool_frame: Frame
    # The tool's cylinders in T, the cup first, as its model has them.
    tool_geometry: ToolGeometry
    # Joint positions the robot starts at and holds, in rad.
    home_q: np.ndarray
    # The pickable items by name, and their type names.
    objects: typing.Dict[str, Body]
    object_types: typing.Dict[str, str]
    # The hand and forearm of a scenario's `Intrusion` event (None without one).
    intruder: typing.Optional[Body] = None


def AddBinPickingScene(loaded: LoadedScenario, builder: DiagramBuilder) -> Scene:
    """Adds the plant and scene graph of the cell to `builder`, finalized."""
    scenario = loaded.scenario
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config,
                                           scenario.scene_graph_config, builder)
    robot, tool, tool_frame = add_robot(plant, loaded)
    tool_geometry = read_tool_geometry(plant, scene_graph, tool_frame,
                                       tool_model_source(loaded))
    _add_floor(plant, scenario.workcell.floor_size)
    for name in ("bin", "box"):
        _add_container(plant, name, getattr(scenario.workcell, name))

    objects, object_types = {}, {}
    placements = list(scenario.objects) + clutter_drop_poses(loaded) + drop_item_poses(loaded)
    _check_landing(loaded, {placement.type for placement in placements})
    for placement in placements:
        object_type = loaded.catalog.types[placement.type]
        instance = plant.AddModelInstance(placement.name)
        body = plant.AddRigidBody(placement.name, instance, spatial_inertia(object_type))
        shape = drake_shape(object_type.shape)
        properties = _contact_properties(object_type.friction)
        AddCompliantHydroelasticProperties(scenario.item_mesh_resolution, HYDROELASTIC_MODULUS,
                                           properties)
        margin = landing_margin(object_type.shape, scenario.plant_config.time_step,
                                landing_speed(scenario))
        if margin > _default_margin(scenario):
            properties.AddProperty("hydroelastic", "margin", margin)
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, placement.name,
                                        properties)
        plant.RegisterVisualGeometry(body, RigidTransform(), shape, placement.name,
                                     object_type.color.rgba)
        objects[placement.name] = body
        object_types[placement.name] = placement.type

    _exclude_self_collisions(plant, scene_graph, [robot, tool])
    intruder = None
    if intrusion_event(loaded) is not None:
        intruder = add_intruder(plant, loaded, _contact_properties(0.5))
        exclude_intruder_from_cell(plant, scene_graph, intruder)
    plant.Finalize()

    home_q = np.radians(scenario.robot.home_q_deg)
    if home_q.shape != (plant.num_positions(robot),):
        raise RamoInputError(
            f"{loaded.source}: robot.home_q_deg: expected {plant.num_positions(robot)} values "
            f"(one per joint), got {len(home_q)}")
    lower = plant.GetPositionsFromArray(robot, plant.GetPositionLowerLimits())
    upper = plant.GetPositionsFromArray(robot, plant.GetPositionUpperLimits())
    outside = np.flatnonzero((home_q < lower) | (home_q > upper))
    if outside.size:
        j = int(outside[0])
        raise RamoInputError(
            f"{loaded.source}: robot.home_q_deg[{j}]: {scenario.robot.home_q_deg[j]} deg is "
            f"outside the joint limits [{np.degrees(lower[j]):.1f}, {np.degrees(upper[j]):.1f}] deg")
    plant.SetDefaultPositions(robot, home_q)
    for placement in placements:
        plant.SetDefaultFloatingBaseBodyPose(objects[placement.name], placement.X_WO.GetDeterministicValue())
    return Scene(plant=plant, scene_graph=scene_graph, robot=robot, tool=tool,
                 tool_frame=tool_frame, tool_geometry=tool_geometry, home_q=home_q, objects=objects,
                 object_types=object_types, intruder=intruder)


def tool_model_source(loaded: LoadedScenario) -> str:
    """Where the tool model comes from, for messages: the field and its file."""
    path = loaded.resolve(loaded.scenario.robot.tool_model, "robot.tool_model")
    return f"{loaded.source}: robot.tool_model ({path})"


def add_robot(plant: MultibodyPlant, loaded: LoadedScenario):
    """Adds the arm welded at its base and the tool welded to its mount frame.

    Returns the robot and tool model instances and the tool frame T. Used for the
    simulated plant and for the robot-only plant of controllers, so both agree.
    """
    config = loaded.scenario.robot
    parser = Parser(plant)
    parser.package_map().AddMap(loaded.package_map)
    robot = _add_model(parser, loaded.resolve(config.model, "robot.model"), "robot.model", loaded)
    tool = _add_model(parser, loaded.resolve(config.tool_model, "robot.tool_model"),
                      "robot.tool_model", loaded)
    base = _frame(plant, config.base_frame, robot, "robot.base_frame", loaded)
    mount = _frame(plant, config.mount_frame, robot, "robot.mount_frame", loaded)
    tool_bodies = plant.GetBodyIndices(tool)
    plant.WeldFrames(plant.world_frame(), base, config.X_WB.GetDeterministicValue())
    plant.WeldFrames(mount, plant.get_body(tool_bodies[0]).body_frame())
    tool_frame = _frame(plant, config.tool_frame, tool, "robot.tool_frame", loaded)
    return robot, tool, tool_frame


def clutter_drop_poses(loaded: LoadedScenario) -> typing.List[ObjectInstance]:
    """Where the scenario's random clutter starts: above the bin, apart, seeded.

    Each item gets a random yaw, a random face down (any face of a box, either end or
    the side of a cylinder; envelopes fall flat, as envelopes do), a tilt of up to 20
    degrees, and a random horizontal position over the bin interior at which it
    clears the walls. It starts 1 cm above the rim, or above any earlier item beneath
    it, so that no two overlap and none falls far; they drop into the bin when
    simulated.
    """
    clutter = loaded.scenario.clutter
    if clutter is None or clutter.count == 0:
        return []
    container = loaded.scenario.workcell.bin
    X_WI, half = container_interior(container)
    rng = np.random.default_rng(clutter.seed)
    taken = {obj.name for obj in loaded.scenario.objects}
    poses, placed = [], []  # placed: (xy, horizontal radius, top z) of earlier items
    for i in range(clutter.count):
        type_name = clutter.types[int(rng.integers(len(clutter.types)))]
        shape = loaded.catalog.types[type_name].shape
        face_down = _FACES_DOWN[int(rng.integers(len(_FACES_DOWN)))]
        if isinstance(shape, EnvelopeShape):
            face_down = _FACES_DOWN[0]
        tilt_axis = rng.uniform(0, 2 * np.pi)
        tilt = RotationMatrix(AngleAxis(np.radians(rng.uniform(0, 20)),
                                        [np.cos(tilt_axis), np.sin(tilt_axis), 0]))
        R_IO = tilt @ RotationMatrix.MakeZRotation(rng.uniform(0, 2 * np.pi)) @ face_down
        R_OI = R_IO.inverse().matrix()
        reach = np.array([half_extent_along(shape, R_OI[:, k]) for k in range(3)])
        xy = rng.uniform(-1, 1, size=2) * np.maximum(half[:2] - reach[:2], 0.0)
        # Drop just above the rim or above the earlier items it could land on.
        radius = float(np.hypot(*reach[:2]))
        floor = max([top for other_xy, other_radius, top in placed
                     if np.linalg.norm(xy - other_xy) < radius + other_radius],
                    default=2 * half[2])
        z = floor + CLUTTER_DROP_CLEARANCE + reach[2]
        placed.append((xy, radius, z + reach[2]))
        name = f"{type_name}_{i}"
        while name in taken:
            name += "_"
        taken.add(name)
        X_WO = X_WI @ RigidTransform(R_IO, [xy[0], xy[1], z])
        poses.append(ObjectInstance(name=name, type=type_name, X_WO=Transform(X_WO)))
    return poses


# Rotations that put each face of an object's bounding box down: +z, -z, +x, -x, +y, -y.
_FACES_DOWN = [RotationMatrix(), RotationMatrix.MakeXRotation(np.pi),
               RotationMatrix.MakeYRotation(np.pi / 2), RotationMatrix.MakeYRotation(-np.pi / 2),
               RotationMatrix.MakeXRotation(np.pi / 2), RotationMatrix.MakeXRotation(-np.pi / 2)]


def items_not_in_bin(loaded: LoadedScenario, poses: typing.Dict[str, RigidTransform],
                     tolerance: float = 5e-3) -> typing.List[str]:
    """The items (by name) that reach outside the bin (see `items_outside`)."""
    return items_outside(loaded, loaded.scenario.workcell.bin, poses, tolerance)


def items_outside(loaded: LoadedScenario, container: ContainerConfig,
                  poses: typing.Dict[str, RigidTransform],
                  tolerance: float = 5e-3) -> typing.List[str]:
    """The items (by name) not inside the container: its centre outside the interior,
    its geometry reaching through a wall or the floor (beyond their outer faces, so
    over a wall's rim too), or above the rim by more than `tolerance`.

    An item inside presses into a wall or the floor it leans on by a few millimetres
    (contact is compliant: a tilted envelope's corner, carrying its weight and what
    lies on it on a line, by 8 mm was seen), so the interior's own faces are too
    strict a test; nothing inside reaches beyond the walls' outer faces."""
    X_WI, half = container_interior(container)
    wall, floor = container.wall_thickness, container.floor_thickness
    types = {obj.name: obj.type for obj in loaded.scenario.objects}
    types.update({obj.name: obj.type
                  for obj in clutter_drop_poses(loaded) + drop_item_poses(loaded)})
    outside = []
    for name, X_WO in poses.items():
        shape = loaded.catalog.types[types[name]].shape
        X_IO = X_WI.inverse() @ X_WO
        p_IO, R_OI = X_IO.translation(), X_IO.rotation().matrix().T
        reach = np.array([half_extent_along(shape, R_OI[:, k]) for k in range(3)])
        inside = (np.all(np.abs(p_IO[:2]) <= half[:2]) and 0.0 <= p_IO[2] <= 2 * half[2]
                  and np.all(np.abs(p_IO[:2]) + reach[:2] <= half[:2] + wall)
                  and p_IO[2] - reach[2] >= -floor
                  and p_IO[2] + reach[2] <= 2 * half[2] + tolerance)
        if not inside:
            outside.append(name)
    return outside


def _add_container(plant: MultibodyPlant, name: str, config: ContainerConfig) -> None:
    """An open-top box of five slabs, welded to the world."""
    instance = plant.AddModelInstance(name)
    body = plant.AddRigidBody(name, instance, SpatialInertia.Zero())
    plant.WeldFrames(plant.world_frame(), body.body_frame(), config.X_WC.GetDeterministicValue())
    lx, ly, depth = config.inner_size
    t, f = config.wall_thickness, config.floor_thickness
    height = f + depth
    slabs = {
        "floor": ((0, 0, f / 2), (lx + 2 * t, ly + 2 * t, f)),
        "wall_+x": ((lx / 2 + t / 2, 0, height / 2), (t, ly + 2 * t, height)),
        "wall_-x": ((-lx / 2 - t / 2, 0, height / 2), (t, ly + 2 * t, height)),
        "wall_+y": ((0, ly / 2 + t / 2, height / 2), (lx, t, height)),
        "wall_-y": ((0, -ly / 2 - t / 2, height / 2), (lx, t, height)),
    }
    for slab, (center, size) in slabs.items():
        _add_fixed_geometry(plant, body, RigidTransform(center), Box(*size), f"{name}_{slab}",
                            config.color, config.friction)


def _add_floor(plant: MultibodyPlant, floor_size) -> None:
    thickness = 0.05
    _add_fixed_geometry(plant, plant.world_body(), RigidTransform([0, 0, -thickness / 2]),
                        Box(floor_size[0], floor_size[1], thickness), "floor", FLOOR, 0.6)


def _add_fixed_geometry(plant: MultibodyPlant, body: Body, X_BG: RigidTransform, shape: Shape,
                        name: str, color: Rgba, friction: float) -> None:
    properties = _contact_properties(friction)
    AddRigidHydroelasticProperties(properties)
    plant.RegisterCollisionGeometry(body, X_BG, shape, name, properties)
    plant.RegisterVisualGeometry(body, X_BG, shape, name, color.rgba)


def landing_speed(scenario) -> float:
    """The fastest an item lands in this cell (m/s): a free fall over the longest drop
    it makes (from the release point above the box to the box's floor, or from just
    above the bin's rim to its floor), with LANDING_SPEED_ALLOWANCE."""
    workcell, drop_height = scenario.workcell, scenario.sequencer.drop_height
    falls = [workcell.box.inner_size[2] + drop_height,
             workcell.bin.inner_size[2] + CLUTTER_DROP_CLEARANCE]
    return LANDING_SPEED_ALLOWANCE * float(np.sqrt(2 * GRAVITY * max(falls)))


def landing_margin(shape, time_step: float, speed: float) -> float:
    """The hydroelastic margin (m) an item needs so that, landing at `speed`, it is
    caught by a contact constraint before it passes its own mid-plane within one plant
    step: beyond that, hydroelastic pressure pushes it on through what it landed on (a
    1 cm envelope falling onto the floor at 10 ms steps), and a thin item pressed into
    a thin floor or wall gets forces of kilonewtons that throw it out of the box. Drake's
    margin starts the constraint that far out and adds no force at a distance; 0 when
    not needed."""
    return max(0.0, speed * time_step - float(extents(shape).min()) / 2)


def _check_landing(loaded: LoadedScenario, type_names: typing.Set[str]) -> None:
    """Refuses a plant time step too long for the items to land without passing into
    the cell's thinnest slab, naming the longest one that works."""
    scenario = loaded.scenario
    time_step, speed = scenario.plant_config.time_step, landing_speed(scenario)
    if time_step <= 0:
        return  # continuous plant: nothing is stepped over
    slab = min(min(c.wall_thickness, c.floor_thickness)
               for c in (scenario.workcell.bin, scenario.workcell.box))
    for name in sorted(type_names):
        shape = loaded.catalog.types[name].shape
        if landing_margin(shape, time_step, speed) >= MAX_MARGIN_SHARE_OF_SLAB * slab:
            longest = (MAX_MARGIN_SHARE_OF_SLAB * slab + float(extents(shape).min()) / 2) / speed
            raise RamoInputError(
                f"{loaded.source}: plant_config.time_step: {time_step:g} s is too long for "
                f"an item of type '{name}' landing at {speed:.2f} m/s: in one step it would "
                f"pass into the cell's {100 * slab:g} cm slabs; expected at most "
                f"{longest:.4g} s")


def _default_margin(scenario) -> float:
    return scenario.scene_graph_config.default_proximity_properties.margin or 0.0


def _contact_properties(friction: float) -> ProximityProperties:
    """Contact material: friction as given; point-contact stiffness and dissipation."""
    properties = ProximityProperties()
    properties.AddProperty("material", "coulomb_friction", CoulombFriction(friction, friction))
    properties.AddProperty("material", "point_contact_stiffness", POINT_CONTACT_STIFFNESS)
    properties.AddProperty("material", "hunt_crossley_dissipation", 20.0)
    return properties


def _exclude_self_collisions(plant: MultibodyPlant, scene_graph: SceneGraph,
                             instances: typing.List[ModelInstanceIndex]) -> None:
    """The arm and its tool never collide with themselves in this model."""
    geometries = [geometry for instance in instances for index in plant.GetBodyIndices(instance)
                  for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(index))]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(GeometrySet(geometries)))


def _add_model(parser: Parser, path, field: str, loaded: LoadedScenario) -> ModelInstanceIndex:
    try:
        instances = parser.AddModels(str(path))
    except RuntimeError as e:
        raise RamoInputError(f"{loaded.source}: {field}: cannot parse {path}: {e}") from None
    if len(instances) != 1:
        raise RamoInputError(
            f"{loaded.source}: {field}: expected one model in {path}, found {len(instances)}")
    return instances[0]


def _frame(plant: MultibodyPlant, name: str, instance: ModelInstanceIndex, field: str,
           loaded: LoadedScenario) -> Frame:
    if not plant.HasFrameNamed(name, instance):
        raise RamoInputError(
            f"{loaded.source}: {field}: no frame '{name}' in model "
            f"'{plant.GetModelInstanceName(instance)}'")
    return plant.GetFrameByName(name, instance)
