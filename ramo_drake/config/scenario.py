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
from ramo_drake.config.controller import ControllerConfig, check_controller_config
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.events import SceneEventConfig, check_events
from ramo_drake.config.perception import (PerceptionConfig, PoseEstimationConfig,
                                          check_perception_config,
                                          check_pose_estimation_config)
from ramo_drake.config.sequencer import SequencerConfig, check_sequencer_config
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
    check_controller_config(
        scenario.controller,
        lambda url, field: resolve_model_path(url, package_map, base_dir, source, field), source)
    check_sequencer_config(scenario.sequencer, scenario.workcell.box.inner_size, source)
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
