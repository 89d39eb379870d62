"""The whole configuration of a run, as typed dataclasses loaded from one YAML file.

A `Scenario` composes Drake's config structs (plant, simulator, cameras,
visualization) with this project's own (robot, work cell, objects, clutter), in the
manner of Drake's `examples/hardware_sim`. `load_scenario` reads and checks it, so that
every mistake is reported before anything is built, naming the field or file.

Model files are named by ``package://ramo_drake/...`` URLs, served from the shipped
``models/`` folder, or by paths relative to the scenario file.
"""


import dataclasses as dc
import typing
from pathlib import Path

import numpy as np
from pydrake.common.schema import Transform
from pydrake.geometry import Rgba, SceneGraphConfig
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import PackageMap
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from ramo_drake.config.catalog import ObjectCatalog, load_object_catalog
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.events import SceneEventConfig, check_events
from ramo_drake.config.perception import (PerceptionConfig, PoseEstimationConfig,
                                          check_perception_config,
                                          check_pose_estimation_config)
from ramo_drake.config.suction import SuctionConfig, check_suction_config
from ramo_drake.config.yaml_io import load_typed_yaml

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "diagrams" / "bin_picking.yaml"


@dc.dataclass
class RobotConfig:
    """The arm, where it stands, its suction tool and its home configuration."""

    # The arm's model file (SDFormat or URDF).
    model: str = "package://ramo_drake/iiwa14_primitive.sdf"
    # The arm's frame that is welded to the world at X_WB.
    base_frame: str = "iiwa_link_0"
    # Pose of the base frame in the world.
    X_WB: Transform = dc.field(default_factory=Transform)
    # The tool's model file; its body frame is welded to `mount_frame`.
    tool_model: str = "package://ramo_drake/suction_tool.sdf"
    # The arm's frame that carries the tool.
    mount_frame: str = "flange"
    # The tool frame T in the tool model: at the cup lip, z along the cup axis.
    tool_frame: str = "T"
    # Joint positions in degrees, one per joint, that the robot starts at and holds.
    home_q_deg: typing.List[float] = dc.field(
        default_factory=lambda: [-90.0, -8.463, 0.0, -73.221, 0.0, 115.241, 0.0])


@dc.dataclass
class ContainerConfig:
    """An open-top rectangular container: the bin to pick from or the box to fill."""

    # Pose in the world of the centre of the container's underside.
    X_WC: Transform = dc.field(default_factory=Transform)
    # Interior length (x), width (y) and depth (z), in m.
    inner_size: typing.List[float] = dc.field(default_factory=lambda: [0.40, 0.30, 0.18])
    # Wall and floor thickness, in m.
    wall_thickness: float = 0.015
    floor_thickness: float = 0.02
    color: Rgba = dc.field(default_factory=lambda: Rgba(0.8, 0.1, 0.1, 1.0))
    # Coulomb friction coefficient of its surfaces.
    friction: float = 0.5


@dc.dataclass
class WorkcellConfig:
    """The fixed parts of the cell: the bin, the drop box and the floor they stand on."""

    bin: ContainerConfig = dc.field(default_factory=ContainerConfig)
    box: ContainerConfig = dc.field(default_factory=ContainerConfig)
    # Floor: a slab whose top face is the plane z = 0, of this length and width (m).
    floor_size: typing.List[float] = dc.field(default_factory=lambda: [3.0, 3.0])


@dc.dataclass
class ObjectInstance:
    """One item placed explicitly, for example from a saved snapshot."""

    name: str = ""
    # A type name from the object catalog.
    type: str = ""
    # Pose of the object frame in the world.
    X_WO: Transform = dc.field(default_factory=Transform)


@dc.dataclass
class ClutterConfig:
    """Random clutter: `count` items of the listed types dropped into the bin."""

    count: int = 5
    # Type names to draw from, uniformly.
    types: typing.List[str] = dc.field(default_factory=lambda: ["can"])
    # Seed of the random draw; the same seed gives the same settled poses.
    seed: int = 0
    # Simulated seconds for the dropped items to come to rest.
    settle_time: float = 2.0


@dc.dataclass
class MeshcatCameraConfig:
    """Where the Meshcat viewer (live and replay) looks from and at, in the world."""

    eye: typing.List[float] = dc.field(default_factory=lambda: [1.6, -1.2, 1.3])
    target: typing.List[float] = dc.field(default_factory=lambda: [0.0, -0.2, 0.3])


@dc.dataclass
class ControllerConfig:
    """Tuning of the reactive controller; the defaults suit the shipped cell."""

    # Control period in seconds (100 Hz).
    period: float = 0.01
    # Motion models (package URL, or path relative to the scenario file).
    approach_model: str = "package://ramo_drake/approach_model.npz"
    depart_model: str = "package://ramo_drake/depart_model.npz"
    # Margin m of the augmented surface: the approach ends this far out along n (m).
    approach_margin: float = 0.03
    # The depart first retreats straight out along the cup's axis by approach_margin,
    # to the pose the approach ended at (which the grasp choice found clear), before
    # its learned motion starts; off: the learned depart starts at the pick-up point,
    # where its virtual tools and the held item are amid the clutter.
    retreat_before_depart: bool = True
    # Speed of the last motion along -n onto the surface (m/s).
    contact_speed: float = 0.05
    # Nominal path speed (1/s): s goes 0 -> 1 in about 1 / nominal_sdot seconds.
    nominal_sdot: float = 0.35
    # Clearance kept to the point cloud by the virtual tools and by the arm (m).
    tool_clearance: float = 0.01
    robot_clearance: float = 0.01
    # A clearance damper is active only within this distance of the cloud (m): farther
    # out it would allow approach speeds beyond the arm's, and no search is needed.
    damper_influence_distance: float = 0.2
    # ...and by the tool at the grasp pose (lip on the surface), with this weight.
    grasp_clearance: float = 0.005
    grasp_clearance_weight: float = 10.0
    # An approach starts only towards a grasp whose tool, at the pre-grasp and the grasp
    # pose, is at least this clear of the cloud (m; `ramo_drake.control.grasp_choice`).
    min_grasp_clearance: float = 0.002
    # Where the virtual tools sit ahead of the current s.
    lookahead: typing.List[float] = dc.field(default_factory=lambda: [0.04, 0.12, 0.25, 0.45])
    # Cloud points within this distance of the target's primitive are the target (the
    # sensor's noise; clutter lying on the target must stay visible).
    target_margin: float = 0.004
    # While departing, points within this distance of the held item are taken to touch
    # it (what it lay on, what lies on it): they go with it, they are not obstacles.
    held_item_margin: float = 0.01
    # With the bin's walls not in the cloud (perception.walls_sensed: false), the
    # distance field holds them from the cell's model (`ramo_drake.perception.cell_model`):
    # the arm and the tool keep their clearances to walls the cameras do not show.
    known_walls: bool = True
    # Latent variables stay within this many standard deviations.
    chi_limit: float = 2.5
    # Ticks at the start of a motion in which only chi and the features move (arm frozen).
    init_ticks: int = 1
    # The approach has converged when the tool is this close to the end of the
    # trajectory in position (m) and orientation (deg).
    converged_distance: float = 0.003
    converged_angle_deg: float = 1.5
    # The contact motion stops with the cup's rim this close to the item (m).
    contact_tolerance: float = 0.001
    # Row gains (1/s) and weights.
    tracking_gain: float = 8.0
    endpoint_gain: float = 10.0
    damper_gain: float = 4.0
    limit_gain: float = 4.0
    tracking_weight: float = 100.0
    orientation_weight: float = 10.0
    endpoint_weight: float = 1000.0
    drop_weight: float = 10.0
    preferred_weight: float = 5.0
    prior_weight: float = 0.01
    virtual_tool_weight: float = 100.0
    # The held item's clearance (departs) weighs less than the path speed: where the
    # motion model can bend the path it keeps clear, but a held item that must lift what
    # lies on it (an envelope over one end) does, instead of stalling the depart.
    held_item_weight: float = 0.5
    speed_weight: float = 1.0
    # Joint limits are kept this far away (deg).
    joint_limit_margin_deg: float = 2.0
    # The arm stops if the tool falls this far behind the trajectory (m).
    max_tracking_error: float = 0.1
    # The arm stops where it is if a joint's measured position is this far from its
    # command (deg): the arm is blocked. Its PD joints lag by up to 1.3 deg where the
    # command's speed steps (the end of a homing move, joint speed limits in a depart).
    max_joint_deviation_deg: float = 2.0
    # Where the rows take the arm's kinematics: "command" (the joint positions the
    # controller commands; the measured ones are held to them by the bound above) or
    # "measured" (robot_state: the loop closed on the arm as it is). With "measured", a
    # cup pressed against a neighbour of the target stays short of the surface and the
    # contact motion waits (seen in the default scenario), where "command" ends it.
    kinematics_at: str = "command"
    # The QP solver of each tick: "daqp" (a dual active-set method; on the ticks where
    # the arm's dampers bind it took 2 to 3 iterations and 0.08 ms median) or "osqp"
    # (ADMM, warm-started from the last tick: up to its 4000 iterations there).
    qp_solver: str = "daqp"
    # Which motions: "reactive" (RAMo: the learned motions adapted every tick) or
    # "sense_plan_act" (the baseline: each motion planned once from the cloud and the
    # target pose at its start, by OMPL and Toppra, and executed open loop;
    # `ramo_drake.planning.sense_plan_act`).
    kind: str = "reactive"
    # The sense-plan-act baseline's budget for each joint path: the planner gives up
    # after this many validity checks (a count, not a time: plans do not depend on
    # how busy the machine is).
    planning_max_checks: int = 20000
    # The time (s) the baseline's arm waits for each validity check its plan made: its
    # planning time as the cycle time counts it, independent of how busy the machine
    # is (`ramo-drake bench planner` measured 0.25 ms a check on a machine shared with
    # a campaign, about half of it the kinematics; 0.1 ms is about what it takes alone).
    planning_check_cost: float = 1e-4
    # The approach follows a moving target estimate at most this fast (m/s, deg/s):
    # a jump of the estimate re-conditions the motion over several ticks.
    max_target_speed: float = 0.2
    max_target_turn_rate_deg: float = 90.0


@dc.dataclass
class DropOffset:
    """Where an item is dropped, from the centre of the box in its x and y (m)."""

    x: float = 0.0
    y: float = 0.0


@dc.dataclass
class SequencerConfig:
    """Limits and waits of the pick-and-place sequence."""

    # The first pick waits this long (s), e.g. for dropped clutter to come to rest.
    start_after: float = 0.0
    # Items another item rests on (`ramo_drake.geometry.pile`) are taken after the others: a
    # held item with clutter on it is dragged, peeled off the cup or caught.
    uncovered_first: bool = True
    # Stop after this many attempted picks, or this many simulated seconds.
    max_picks: int = 10
    time_limit: float = 120.0
    # The seal must hold this long before the depart starts (s)...
    seal_time: float = 0.2
    # ...and is given up after this long (s).
    seal_timeout: float = 1.0
    # How long the cup stays off over the box before the next pick (s).
    release_time: float = 0.8
    # A failed seal is retried this many times before the item is skipped.
    max_retries: int = 1
    # An approach that stalls, or a depart that stalls or loses its item while over
    # the bin (the item falls back into it), puts its item aside this many times (it
    # is tried again once another pick has changed the bin) before it fails the pick.
    max_put_asides: int = 1
    # An approach or a depart whose path variable s has not grown by 0.01 in this long
    # (s) is given up as stalled (e.g. a held item caught under clutter); the cup lets
    # go of a held item, and the next target is taken.
    stall_time: float = 5.0
    # Items are dropped this high above the box's rim (m; the depart demonstrations'
    # drop height), at these (x, y) offsets from the box's centre in turn (m), so they
    # spread over the box instead of piling up (within the demonstrations' spread).
    drop_height: float = 0.27
    drop_offsets: typing.List[DropOffset] = dc.field(default_factory=lambda: [
        DropOffset(-0.06, -0.05), DropOffset(0.06, 0.05), DropOffset(-0.06, 0.05),
        DropOffset(0.06, -0.05)])
    # Seconds between plan updates.
    period: float = 0.01


@dc.dataclass
class DivergenceConfig:
    """When a simulation has left physics and is stopped (ramo_drake/cell/guard.py): a free
    body faster or spinning faster than any item moves in the cell, or outside it."""

    # Bounds on every item's speed (m/s) and angular speed (rad/s). Items land at
    # about 3 m/s and a rolling ball spins at up to about 100 rad/s.
    max_speed: float = 10.0
    max_angular_speed: float = 300.0
    # The cell's bounds: this far beyond the floor slab's sides (m), and between these
    # heights (m); the floor's top is z = 0.
    cell_margin: float = 0.5
    min_z: float = -0.1
    max_z: float = 3.0


TASK_COMMANDS = ("hold", "approach", "pick_and_place")


@dc.dataclass
class TaskConfig:
    """What the arm is asked to do in a run."""

    # "hold" (stay at home), "approach" (one reactive approach to the target),
    # "pick_and_place" (the whole application, until the bin is empty or a limit).
    command: str = "hold"
    # The item to approach, by name; "" lets the pose estimator's strategy choose.
    target: str = ""


@dc.dataclass
class Scenario:
    """Everything a run needs; see `diagrams/bin_picking.yaml` for a commented example."""

    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    workcell: WorkcellConfig = dc.field(default_factory=WorkcellConfig)
    # The object catalog file (type name -> shape primitive, mass, colour).
    object_catalog: str = "package://ramo_drake/object_types.yaml"
    # Items placed explicitly.
    objects: typing.List[ObjectInstance] = dc.field(default_factory=list)
    # Items dropped at random into the bin (in addition to `objects`), or none.
    clutter: typing.Optional[ClutterConfig] = None
    # Simulated seconds that `ramo-drake simulate` runs for.
    simulation_duration: float = 2.0
    plant_config: MultibodyPlantConfig = dc.field(
        default_factory=lambda: MultibodyPlantConfig(
            time_step=0.002, discrete_contact_approximation="lagged",
            contact_model="hydroelastic_with_fallback"))
    # Drake's scene graph settings; its default_proximity_properties fill in what the
    # geometries do not set themselves (e.g. the items' hydroelastic margin).
    scene_graph_config: SceneGraphConfig = dc.field(default_factory=SceneGraphConfig)
    # Mesh size (m) of the items' compliant hydroelastic geometry: that of the cans and
    # balls (a box's compliant mesh is made from its medial axis, whatever this is).
    item_mesh_resolution: float = 0.01
    simulator_config: SimulatorConfig = dc.field(
        default_factory=lambda: SimulatorConfig(target_realtime_rate=1.0))
    # Simulated depth cameras (Drake's RgbdSensor), by name.
    cameras: typing.List[CameraConfig] = dc.field(default_factory=list)
    visualization: VisualizationConfig = dc.field(default_factory=VisualizationConfig)
    meshcat_camera: MeshcatCameraConfig = dc.field(default_factory=MeshcatCameraConfig)
    # Where the controller's point cloud comes from, and the sensor's effects.
    perception: PerceptionConfig = dc.field(default_factory=PerceptionConfig)
    # How the target is chosen and its pose estimated.
    pose_estimation: PoseEstimationConfig = dc.field(default_factory=PoseEstimationConfig)
    # The reactive controller's tuning.
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    # The suction cup's model: vacuum, seal test, force fall-off.
    suction: SuctionConfig = dc.field(default_factory=SuctionConfig)
    # Limits and waits of the pick-and-place sequence.
    sequencer: SequencerConfig = dc.field(default_factory=SequencerConfig)
    task: TaskConfig = dc.field(default_factory=TaskConfig)
    # When a simulation is stopped as diverged.
    divergence: DivergenceConfig = dc.field(default_factory=DivergenceConfig)
    # Scripted changes of the bin during the run (`ramo_drake.config.events`).
    events: typing.List[SceneEventConfig] = dc.field(default_factory=list)


@dc.dataclass
class LoadedScenario:
    """A checked scenario with what it refers to already resolved."""

    scenario: Scenario
    # Where it came from (for messages).
    source: str
    # The object catalog it names, loaded and checked.
    catalog: ObjectCatalog
    # Resolves package URLs and relative paths to files.
    package_map: PackageMap
    base_dir: Path

    def resolve(self, url: str, field: str) -> Path:
        """The file that `url` names; a missing one is refused naming `field`."""
        return resolve_model_path(url, self.package_map, self.base_dir, self.source, field)


def make_package_map() -> PackageMap:
    """A package map that serves only the shipped models: nothing is ever downloaded."""
    package_map = PackageMap.MakeEmpty()
    package_map.AddPackageXml(str(MODELS_DIR / "package.xml"))
    return package_map


def resolve_model_path(url: str, package_map: PackageMap, base_dir: Path,
                       source: str, field: str) -> Path:
    """Turns a package URL or a path relative to `base_dir` into an existing file."""
    if url.startswith("package://"):
        package, _, rest = url[len("package://"):].partition("/")
        if not package_map.Contains(package):
            raise RamoInputError(
                f"{source}: {field}: unknown package '{package}' in '{url}'; "
                f"expected package://ramo_drake/FILE or a file path")
        path = Path(package_map.GetPath(package)) / rest
    else:
        path = Path(url) if Path(url).is_absolute() else base_dir / url
    if not path.is_file():
        raise RamoInputError(f"{source}: {field}: model file '{url}' not found (looked at {path})")
    return path


def load_scenario(path: typing.Union[Path, str] = DEFAULT_SCENARIO) -> LoadedScenario:
    """Reads, checks and resolves a scenario file."""
    path = Path(path)
    scenario = load_typed_yaml(path, Scenario)
    return check_scenario(scenario, source=str(path), base_dir=path.parent)


def check_scenario(scenario: Scenario, *, source: str, base_dir: Path) -> LoadedScenario:
    """Refuses a scenario that cannot run, naming the field; loads its catalog."""
    _refuse_non_finite(scenario, "", source)
    package_map = make_package_map()
    for field in ("model", "tool_model"):
        resolve_model_path(getattr(scenario.robot, field), package_map, base_dir, source,
                           f"robot.{field}")
    catalog_path = resolve_model_path(
        scenario.object_catalog, package_map, base_dir, source, "object_catalog")
    catalog = load_object_catalog(catalog_path)
    known = sorted(catalog.types)

    for name in ("bin", "box"):
        container = getattr(scenario.workcell, name)
        where = f"{source}: workcell.{name}"
        _require_positive(container.inner_size, 3, f"{where}.inner_size", "edge lengths in m")
        for field in ("wall_thickness", "floor_thickness", "friction"):
            _require_positive([getattr(container, field)], 1, f"{where}.{field}", "value")
    _require_positive(scenario.workcell.floor_size, 2, f"{source}: workcell.floor_size",
                      "edge lengths in m")

    names = set()
    for i, obj in enumerate(scenario.objects):
        where = f"{source}: objects[{i}]"
        if not obj.name:
            raise RamoInputError(f"{where}.name: expected a non-empty name")
        if obj.name in names:
            raise RamoInputError(f"{where}.name: '{obj.name}' is used twice; names must be unique")
        names.add(obj.name)
        if obj.type not in catalog.types:
            raise RamoInputError(
                f"{where}.type: unknown object type '{obj.type}'; expected one of {known}")
    if scenario.clutter is not None:
        clutter = scenario.clutter
        if clutter.count < 0:
            raise RamoInputError(
                f"{source}: clutter.count: expected 0 or more items, got {clutter.count}")
        if not clutter.types:
            raise RamoInputError(f"{source}: clutter.types: expected at least one type")
        for i, type_name in enumerate(clutter.types):
            if type_name not in catalog.types:
                raise RamoInputError(
                    f"{source}: clutter.types[{i}]: unknown object type '{type_name}'; "
                    f"expected one of {known}")
        if not clutter.settle_time >= 0:
            raise RamoInputError(
                f"{source}: clutter.settle_time: expected 0 or more seconds, "
                f"got {clutter.settle_time}")
    if not (np.isfinite(scenario.item_mesh_resolution) and scenario.item_mesh_resolution > 0):
        raise RamoInputError(f"{source}: item_mesh_resolution: expected a positive number "
                             f"of metres, got {scenario.item_mesh_resolution}")
    if not scenario.simulation_duration > 0:
        raise RamoInputError(
            f"{source}: simulation_duration: expected a positive number of seconds, "
            f"got {scenario.simulation_duration}")
    if len(scenario.meshcat_camera.eye) != 3 or len(scenario.meshcat_camera.target) != 3:
        raise RamoInputError(f"{source}: meshcat_camera: expected eye and target as [x, y, z]")
    check_perception_config(scenario.perception, f"{source}: perception")
    check_pose_estimation_config(scenario.pose_estimation, f"{source}: pose_estimation")
    check_suction_config(scenario.suction, f"{source}: suction")
    _check_controller(scenario.controller, package_map, base_dir, source)
    if not scenario.sequencer.stall_time > 0:
        raise RamoInputError(f"{source}: sequencer.stall_time: expected a positive number of "
                             f"seconds, got {scenario.sequencer.stall_time}")
    offsets = scenario.sequencer.drop_offsets
    if not offsets:
        raise RamoInputError(f"{source}: sequencer.drop_offsets: expected one or more "
                             f"offsets {{x: ..., y: ...}} in m")
    box_half = np.asarray(scenario.workcell.box.inner_size[:2]) / 2
    for i, offset in enumerate(offsets):
        if np.any(np.abs([offset.x, offset.y]) >= box_half):
            raise RamoInputError(f"{source}: sequencer.drop_offsets[{i}]: ({offset.x}, "
                                 f"{offset.y}) is outside the box (inner half size "
                                 f"{box_half.tolist()})")
    divergence = scenario.divergence
    for field in ("max_speed", "max_angular_speed", "cell_margin"):
        value = getattr(divergence, field)
        if not (np.isfinite(value) and value > 0):
            raise RamoInputError(f"{source}: divergence.{field}: expected a positive number, "
                                 f"got {value}")
    if not (np.isfinite(divergence.min_z) and np.isfinite(divergence.max_z)
            and divergence.min_z < 0 < divergence.max_z):
        raise RamoInputError(f"{source}: divergence.min_z, max_z: expected min_z < 0 < max_z "
                             f"(m), got {divergence.min_z}, {divergence.max_z}")
    if scenario.task.command not in TASK_COMMANDS:
        raise RamoInputError(f"{source}: task.command: unknown command "
                             f"'{scenario.task.command}'; expected one of {list(TASK_COMMANDS)}")
    check_events(scenario.events, catalog.types, names, source)
    return LoadedScenario(scenario=scenario, source=source, catalog=catalog,
                          package_map=package_map, base_dir=base_dir)


def _refuse_non_finite(value, where: str, source: str) -> None:
    """Refuses a NaN or infinite number anywhere in the scenario, Drake's own config
    structs included (Drake would abort on some of them, e.g. a NaN time step)."""
    if isinstance(value, float):
        if not np.isfinite(value):
            raise RamoInputError(f"{source}: {where}: expected a finite number, got {value}")
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _refuse_non_finite(item, f"{where}[{i}]", source)
        return
    if isinstance(value, dict):
        for key, item in value.items():
            _refuse_non_finite(item, f"{where}.{key}" if where else str(key), source)
        return
    if dc.is_dataclass(value):
        names = [f.name for f in dc.fields(value)]
    elif hasattr(type(value), "__fields__"):  # Drake's bound config structs
        names = [f.name for f in type(value).__fields__]
    else:
        return
    for name in names:
        _refuse_non_finite(getattr(value, name), f"{where}.{name}" if where else name, source)


def _check_controller(config: ControllerConfig, package_map: PackageMap, base_dir: Path,
                      source: str) -> None:
    for field in ("approach_model", "depart_model"):
        resolve_model_path(getattr(config, field), package_map, base_dir, source,
                           f"controller.{field}")
    for field in dc.fields(config):
        value = getattr(config, field.name)
        if isinstance(value, float) and not (np.isfinite(value) and value > 0):
            raise RamoInputError(f"{source}: controller.{field.name}: expected a positive "
                                 f"number, got {value}")
    if not config.lookahead or not all(0 < x <= 1 for x in config.lookahead):
        raise RamoInputError(f"{source}: controller.lookahead: expected values of s in (0, 1], "
                             f"got {config.lookahead}")
    if config.init_ticks < 0:
        raise RamoInputError(f"{source}: controller.init_ticks: expected 0 or more")
    if config.qp_solver not in ("daqp", "osqp"):
        raise RamoInputError(f"{source}: controller.qp_solver: expected 'daqp' or 'osqp', "
                             f"got {config.qp_solver!r}")
    if config.kind not in ("reactive", "sense_plan_act"):
        raise RamoInputError(f"{source}: controller.kind: expected 'reactive' or "
                             f"'sense_plan_act', got {config.kind!r}")
    if config.kinematics_at not in ("command", "measured"):
        raise RamoInputError(f"{source}: controller.kinematics_at: expected 'command' or "
                             f"'measured', got {config.kinematics_at!r}")


def with_seed(loaded: LoadedScenario, seed: int) -> LoadedScenario:
    """A copy whose clutter, and the sensor's noise and dropouts, use `seed` (one seed
    names a whole scene); refused when the scenario has no clutter."""
    if loaded.scenario.clutter is None:
        raise RamoInputError(f"{loaded.source}: --seed given, but the scenario has no clutter")
    clutter = dc.replace(loaded.scenario.clutter, seed=seed)
    perception = dc.replace(loaded.scenario.perception, seed=seed)
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, clutter=clutter,
                                                  perception=perception))


def container_interior(config: ContainerConfig):
    """The interior of a container: its pose X_WI (at the centre of the inner floor)
    and its half sizes; the rim is at z = half[2] * 2 in I."""
    X_WC = config.X_WC.GetDeterministicValue()
    X_WI = X_WC @ RigidTransform([0, 0, config.floor_thickness])
    return X_WI, np.asarray(config.inner_size) / 2


def _require_positive(values, count: int, where: str, what: str) -> None:
    values = np.asarray(values, dtype=float)
    if values.shape != (count,) or not np.all(np.isfinite(values) & (values > 0)):
        raise RamoInputError(f"{where}: expected {count} positive {what}, got {list(values)}")
