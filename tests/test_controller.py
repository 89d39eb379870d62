"""Systems-level tests of reactive approach motions in the simulated cell.

Each test runs the whole pipeline (station, point-cloud source, pose, controller) on a
scenario derived from `diagrams/approach.yaml`, samples the controller's status and
the plant's contacts at every control tick, and checks what the paper promises.
"""

import dataclasses as dc
import typing

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import LeafSystem

from ramo_drake.application.contact_log import ContactKinds
from ramo_drake.application.pipeline import controller_in, reactive_commander
from ramo_drake.cell.simulation import SimulationRun, build_simulation, settle
from ramo_drake.config.scenario import DEFAULT_SCENARIO, ObjectInstance, load_scenario
from ramo_drake.control.memory import ControllerStatus
from ramo_drake.perception.cloud_files import save_cloud_file

APPROACH = DEFAULT_SCENARIO.parent / "approach.yaml"
# The obstacle test puts a ball of points on the predicted path this far along s.
OBSTACLE_AT_S = 0.65
# The can of diagrams/approach.yaml: lying along x on the bin floor.
CAN_POSE = RigidTransform(RollPitchYaw(0, np.pi / 2, 0), [0.02, -0.52, 0.053])
# Items placed by hand come to rest before the approach (a can lying on the floor
# rolls onto a facet of its contact mesh first).
SETTLE_TIME = 3.0


@dc.dataclass
class Trace:
    """What happened at every control tick of a run."""

    run: SimulationRun
    statuses: typing.List[ControllerStatus]
    tool_positions: typing.List[np.ndarray]
    contacts: typing.List[typing.Tuple[str, str]]  # robot geometry, other geometry

    @property
    def final(self) -> ControllerStatus:
        return self.statuses[-1]

    def min_clearance(self) -> float:
        return min(s.min_clearance for s in self.statuses)


def _scenario(objects=None, **changes):
    """diagrams/approach.yaml with `objects` (default: its own) come to rest, and
    fields of its sections changed."""
    loaded = load_scenario(APPROACH)
    scenario = loaded.scenario
    if objects is not None:
        scenario = dc.replace(scenario, objects=list(objects))
    for section, fields in changes.items():
        scenario = dc.replace(scenario, **{section: dc.replace(getattr(scenario, section),
                                                               **fields)})
    return settle(dc.replace(loaded, scenario=scenario), duration=SETTLE_TIME)


def _item(name, type_name, X_WO: RigidTransform):
    return ObjectInstance(name=name, type=type_name, X_WO=Transform(X_WO))


def _approach(loaded, duration=6.0, during=None, commander=None) -> Trace:
    """Runs the approach tick by tick; `during(run, t)` may change the world."""
    run = build_simulation(loaded, commander=commander or reactive_commander(loaded))
    run.simulator.set_target_realtime_rate(0.0)
    run.simulator.Initialize()
    controller = controller_in(run.diagram)
    context = controller.GetMyContextFromRoot(run.simulator.get_context())
    scene = run.station.scene
    plant = scene.plant
    target = loaded.scenario.task.target
    trace = Trace(run, [], [], [])
    kinds = ContactKinds(scene)
    period = loaded.scenario.controller.period
    for tick in range(1, int(round(duration / period)) + 1):
        t = tick * period
        if during is not None:
            during(run, t)
        run.simulator.AdvanceTo(t)
        trace.statuses.append(controller.status_output.Eval(context))
        trace.tool_positions.append(run.tool_pose().translation())
        results = plant.get_contact_results_output_port().Eval(run.plant_context)
        trace.contacts += sorted(kinds.unwanted(results, target, held=""))
        if trace.final.phase in ("at_grasp", "stopped"):
            break
    return trace


def _lip_on_cylinder(trace: Trace, X_WO: RigidTransform, diameter: float = 0.066,
                     cup_diameter: float = 0.035):
    """How far the cup's rim is from the cylinder (its nearest rim point), the angle
    (deg) of the cup axis from the cylinder's normal under the cup, and the cup's
    position along the cylinder's axis (h)."""
    X_WT = trace.run.tool_pose()
    angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    rim_T = cup_diameter / 2 * np.vstack([np.cos(angles), np.sin(angles), 0 * angles])
    rim_O = X_WO.inverse().multiply(X_WT.multiply(rim_T))
    rim_distance = np.min(np.hypot(rim_O[0], rim_O[1]) - diameter / 2)
    p_O = X_WO.inverse().multiply(X_WT.translation())
    normal_W = X_WO.rotation().matrix() @ np.array([p_O[0], p_O[1], 0.0]) / np.hypot(
        p_O[0], p_O[1])
    cosine = np.clip(-X_WT.rotation().col(2) @ normal_W, -1, 1)
    return abs(rim_distance), np.degrees(np.arccos(cosine)), p_O[2]


def test_empty_bin_approach_ends_on_the_cylinder_along_its_normal():
    loaded = _scenario()
    trace = _approach(loaded)
    assert trace.final.phase == "at_grasp", trace.final
    distance, angle, h = _lip_on_cylinder(trace, trace.run.object_poses()["target_can"])
    assert distance < 2e-3 and angle < 2.0, (distance, angle)
    cup = trace.run.station.scene.tool_geometry.cup_diameter
    assert -0.06 + cup / 2 - 1e-3 <= h <= 0.06 - cup / 2 + 1e-3
    # The tool moves within the first four ticks (the first waits for the target's
    # distance field, the second for its grasp), while the endpoint still converges.
    moved = np.linalg.norm(trace.tool_positions[3] - trace.tool_positions[2])
    assert moved > 1e-5
    assert trace.statuses[3].grasp_features != trace.final.grasp_features
    events = dict(trace.final.events)
    assert 0 < events["end_reached"] < events["contact"]
    assert trace.contacts == []


def test_clutter_over_one_half_moves_the_grasp_point_away_collision_free():
    # An envelope lies across the can's +x end (x > 0.03), its ends on parcels on
    # both sides: the can's mid-height (x = 0.02) is under its edge.
    clutter = [
        _item("parcel_a", "parcel", RigidTransform([0.085, -0.44, 0.045])),
        _item("parcel_b", "parcel", RigidTransform([0.085, -0.60, 0.045])),
        _item("cover", "envelope", RigidTransform(RollPitchYaw(0, 0, np.pi / 2),
                                                  [0.085, -0.52, 0.097])),
    ]
    loaded = _scenario([_item("target_can", "can", CAN_POSE)] + clutter)
    free = _approach(_scenario())
    trace = _approach(loaded, duration=7.0)
    assert free.final.phase == trace.final.phase == "at_grasp", (free.final, trace.final)
    # Without clutter the grasp point stays near mid-height; with it, it slides away
    # from the cover (towards -x) by more than a centimetre.
    assert abs(free.final.grasp_features[1]) < 0.01
    x_free = free.run.tool_pose().translation()[0]
    x_grasp = trace.run.tool_pose().translation()[0]
    assert x_grasp < x_free - 0.01, (x_free, x_grasp)
    config = loaded.scenario.controller
    assert trace.min_clearance() > min(config.tool_clearance, config.robot_clearance) - 1e-3
    assert trace.contacts == []


def test_obstacle_appearing_on_the_path_is_avoided(tmp_path):
    loaded = _scenario()
    # The predicted path of the plain approach, half-way through it.
    probe = _approach(loaded, duration=1.2)
    generator = probe.run.diagram.GetSubsystemByName("trajectory_generator")
    path = generator.trajectory_output.Eval(
        generator.GetMyContextFromRoot(probe.run.simulator.get_context()))
    ahead = path[:, int(OBSTACLE_AT_S * path.shape[1])]
    # Cloud files: the bin as sensed (geometry source's cloud now), then the same with
    # a ball of points (5 cm across) on the path from t = 1.2 s.
    source = probe.run.diagram.GetSubsystemByName("point_cloud_source")
    bin_cloud = source.GetOutputPort("point_cloud_W").Eval(
        source.GetMyContextFromRoot(probe.run.simulator.get_context())).xyzs()
    rng = np.random.default_rng(0)
    ball = rng.normal(size=(3, 400))
    ball = ahead[:, None] + 0.025 * ball / np.linalg.norm(ball, axis=0)
    save_cloud_file(tmp_path / "bin.npy", bin_cloud)
    save_cloud_file(tmp_path / "obstacle.npy", np.hstack([bin_cloud, ball]))
    perception = dc.replace(loaded.scenario.perception, source="file", file="",
                            file_sequence=[])
    scenario = dc.replace(loaded.scenario, perception=perception)
    from ramo_drake.config.perception import TimedCloudFile

    scenario.perception.file_sequence = [TimedCloudFile(0.0, str(tmp_path / "bin.npy")),
                                         TimedCloudFile(1.2, str(tmp_path / "obstacle.npy"))]
    trace = _approach(dc.replace(loaded, scenario=scenario), duration=12.0)
    assert trace.final.phase == "at_grasp", trace.final
    distances = [np.linalg.norm(p - ahead) for p in trace.tool_positions[120:]]
    tool_reach = 0.025 + 0.02  # ball radius + cup sphere
    assert min(distances) > tool_reach, min(distances)


def _pushed_3_cm_at_1_s(loaded, watch=None):
    """A `during` for `_approach`: the target can moved 3 cm along -y at t = 1 s, as if
    a neighbour's fall shoved it; `watch(run, t)` is called at every tick."""
    rest = {o.name: o.X_WO.GetDeterministicValue() for o in loaded.scenario.objects}
    moved = RigidTransform([0.0, -0.03, 0.0]) @ rest["target_can"]

    def push(run, t):
        if watch is not None:
            watch(run, t)
        if abs(t - 1.0) < 1e-9:
            plant = run.station.scene.plant
            plant.SetFreeBodyPose(run.plant_context, run.station.scene.objects["target_can"],
                                  moved)
    return push


def test_target_moved_during_the_approach_is_still_reached():
    loaded = _scenario()
    trace = _approach(loaded, duration=7.0, during=_pushed_3_cm_at_1_s(loaded))
    assert trace.final.phase == "at_grasp", trace.final
    X_WO = trace.run.object_poses()["target_can"]
    distance, angle, _ = _lip_on_cylinder(trace, X_WO)
    assert distance < 2e-3 and angle < 2.0


def test_a_fitted_target_pushed_3_cm_mid_approach_is_followed_onto_its_surface():
    # The can seen only by the cameras (2 mm depth noise, walls not sensed), its pose
    # fitted and tracked: the push makes the estimate jump by 3 cm, which the estimator
    # holds back for a few refreshes and then hands on, and the controller follows at
    # its target speed limit.
    loaded = _scenario(perception={"source": "cameras", "depth_noise_std": 0.002,
                                   "walls_sensed": False},
                       pose_estimation={"mode": "fit", "period": 0.1},
                       controller={"target_margin": 0.01})
    pose_statuses = []

    def watch(run, t):
        estimator = run.diagram.GetSubsystemByName("object_pose_estimator")
        pose_statuses.append(estimator.pose_status_output.Eval(
            estimator.GetMyContextFromRoot(run.simulator.get_context())))

    trace = _approach(loaded, duration=8.0, during=_pushed_3_cm_at_1_s(loaded, watch))
    assert trace.final.phase == "at_grasp", trace.final
    distance, angle, _ = _lip_on_cylinder(trace, trace.run.object_poses()["target_can"])
    assert distance < 2e-3 and angle < 2.0, (distance, angle)
    assert any(status.startswith("held (1 of 3): the new estimate moved")
               for status in pose_statuses), sorted(set(pose_statuses))
    assert trace.contacts == []


def _wall_clearance(run) -> float:
    """The controller's distance field's clearance of a point 2 cm inside the bin's
    -y wall (inner face at y = -0.67), 15 cm above its floor."""
    builder = run.diagram.GetSubsystemByName("obstacle_field_builder")
    field = builder.obstacle_field_output.Eval(
        builder.GetMyContextFromRoot(run.simulator.get_context()))
    return float(field.distance.query([[0.1, -0.65, 0.15]], 0.0)[0][0])


def test_walls_not_sensed_the_approach_never_touches_a_wall():
    near_wall = RigidTransform(RollPitchYaw(0, np.pi / 2, 0), [0.0, -0.62, 0.053])
    loaded = _scenario([_item("target_can", "can", near_wall)],
                       perception={"walls_sensed": False})
    trace = _approach(loaded)
    assert trace.final.phase == "at_grasp", trace.final
    assert trace.contacts == []
    # The cloud has no wall; the field has the cell's known walls.
    assert 0.017 < _wall_clearance(trace.run) < 0.021
    unknown = _scenario([_item("target_can", "can", near_wall)],
                        perception={"walls_sensed": False}, controller={"known_walls": False})
    run = build_simulation(unknown, commander=reactive_commander(unknown))
    run.simulator.Initialize()
    run.simulator.AdvanceTo(0.02)
    assert _wall_clearance(run) > 0.05


def test_an_approach_to_a_grasp_the_arm_cannot_take_stops_at_the_joint_limit_at_once():
    # A parcel on the floor 0.28 m in front of the base, between it and the bin: inside
    # the reach sphere, but its top face folds the elbow past its limit. The approach
    # slows as joint 4's limit damper closes; half a second after the path has all but
    # stopped there, the controller stops the arm as out of reach (the sequencer's
    # watchdog would have waited 5 s with nothing said).
    parcel = RigidTransform([0.0, -0.28, 0.025])
    loaded = _scenario([_item("target_can", "parcel", parcel)])
    trace = _approach(loaded, duration=6.0)
    final = trace.final
    assert final.phase == "stopped" and final.fault == "out_of_reach", final
    assert "joint 4 stands at its limit" in final.message, final.message
    s = np.array([status.s for status in trace.statuses])
    period = loaded.scenario.controller.period
    slow = np.flatnonzero(np.diff(s) < 0.1 * loaded.scenario.controller.nominal_sdot * period)
    moving_until = slow[slow > 10][0] * period  # past the features' first ticks
    assert len(s) * period - moving_until < 1.0, (moving_until, len(s) * period)
    assert trace.contacts == []


def test_a_depart_that_stands_at_a_joint_limit_is_stopped_half_a_second_after_it_stops():
    from ramo_drake.config.controller import ControllerConfig
    from ramo_drake.control.limit_stall import (DEPART_AT_LIMIT, LIMIT_STALL_TIME,
                                                limit_stall_since)
    from ramo_drake.control.memory import ControllerFault, ControllerMemory

    config = ControllerConfig()
    lower, upper = -np.ones(7), np.ones(7)
    q = np.zeros(7)
    q[3] = lower[3] + np.radians(0.5)  # joint 4 on its limit
    memory = ControllerMemory(phase="depart", q=q, qdot=np.zeros(7), s=0.13)
    slow = 0.05 * config.nominal_sdot
    since = limit_stall_since(memory, config, True, slow, 10.0, lower, upper)
    assert since == 10.0
    memory = dc.replace(memory, at_limit_since=since)
    assert limit_stall_since(memory, config, True, slow, 10.0 + LIMIT_STALL_TIME - 0.01,
                             lower, upper) == 10.0
    # Moving on, or away from the limit: not standing there.
    assert np.isnan(limit_stall_since(memory, config, True, config.nominal_sdot, 10.3,
                                      lower, upper))
    assert np.isnan(limit_stall_since(dc.replace(memory, q=np.zeros(7)), config, True, slow,
                                      10.3, lower, upper))
    with pytest.raises(ControllerFault) as fault:
        limit_stall_since(memory, config, True, slow, 10.0 + LIMIT_STALL_TIME, lower, upper)
    assert fault.value.code == DEPART_AT_LIMIT
    assert str(fault.value) == "stalled in depart at s = 0.13: joint 4 stands at its limit"


@pytest.mark.parametrize("case, expected, fault", [
    ("out_of_reach", "target out of reach", "out_of_reach"),
    ("unknown_type", "unknown object type 'teapot'", "fault"),
    ("empty_cloud", "the point cloud is empty", "fault"),
    ("nan_points", "non-finite points", "fault"),
    ("no_clear_grasp", "no clear grasp", "no_clear_grasp"),
    # The tool farther from its trajectory than a bound no motion keeps (1 um).
    ("lost_track", "the arm cannot follow the trajectory", "lost_track"),
])
def test_bad_situations_stop_the_arm_with_a_clear_status(tmp_path, case, expected, fault):
    from pydrake.common.value import AbstractValue
    from pydrake.perception import PointCloud
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from ramo_drake.cell.station import build_station
    from ramo_drake.control.reactive import AddReactiveController

    loaded = _scenario(**({"controller": {"max_tracking_error": 1e-6}}
                          if case == "lost_track" else {}))
    builder = DiagramBuilder()
    station = build_station(loaded)
    builder.AddSystem(station.diagram)
    control = AddReactiveController(builder, loaded)
    controller, field = control.controller, control.obstacle_field
    builder.Connect(station.diagram.GetOutputPort("robot_state"), controller.robot_state_input)
    builder.Connect(controller.desired_state_output,
                    station.diagram.GetInputPort("robot_desired_state"))
    cloud = PointCloud(100)
    cloud.mutable_xyzs()[:] = np.array([[0.0], [-0.52], [0.02]]) + 0.1 * np.random.default_rng(
        0).uniform(-1, 1, (3, 100))
    X_WO, type_name = CAN_POSE, "can"
    if case == "out_of_reach":
        X_WO = RigidTransform([1.6, 0.0, 0.1])
    if case == "unknown_type":
        type_name = "teapot"
    if case == "empty_cloud":
        cloud = PointCloud(0)
    if case == "nan_points":
        cloud.mutable_xyzs()[:, :5] = np.nan
    if case == "no_clear_grasp":  # a lid of points 2 cm over the lying can
        u, v = np.meshgrid(np.linspace(-0.15, 0.15, 61), np.linspace(-0.15, 0.15, 61))
        lid = np.vstack([u.ravel(), v.ravel(), np.full(u.size, 0.02)]) + X_WO.translation()[
            :, None] + np.array([[0.0], [0.0], [0.033]])
        cloud = PointCloud(lid.shape[1])
        cloud.mutable_xyzs()[:] = lid
    X_WO_ports, type_ports = zip(*control.target_inputs())
    for ports, value in [((field.point_cloud_input,), cloud), (X_WO_ports, X_WO),
                         (type_ports, type_name), (control.task_command_inputs(), "approach")]:
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(value)))
        for port in ports:
            builder.Connect(source.get_output_port(), port)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = simulator.get_context()
    plant = station.scene.plant
    q0 = plant.GetPositions(plant.GetMyContextFromRoot(context), station.scene.robot)
    simulator.AdvanceTo(0.5)
    status = controller.status_output.Eval(controller.GetMyContextFromRoot(context))
    assert status.phase == "stopped" and expected in status.message, status
    assert status.fault == fault
    desired = controller.desired_state_output.Eval(controller.GetMyContextFromRoot(context))
    assert np.all(np.isfinite(desired)) and np.allclose(desired[7:], 0.0)
    q = plant.GetPositions(plant.GetMyContextFromRoot(context), station.scene.robot)
    assert np.linalg.norm(q - q0) < 1e-3


class _DepartWhenGrasped(LeafSystem):
    """Test driver: commands "approach", then "depart" once the cup is on the item."""

    def __init__(self):
        super().__init__()
        self.status_input = self.DeclareAbstractInputPort("status", Value(ControllerStatus()))
        self._grasped = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(0.01, 0.0, self._update)
        self.DeclareAbstractOutputPort("task_command", lambda: Value("approach"), self._calc,
                                       {self.discrete_state_ticket(self._grasped)})

    def _update(self, context, state):
        if self.status_input.Eval(context).phase == "at_grasp":
            state.get_mutable_vector(self._grasped).SetFromVector([1.0])

    def _calc(self, context, value):
        value.set_value("depart" if context.get_discrete_state(self._grasped)[0] else "approach")


@pytest.mark.parametrize("retreat, lift", [(False, 0.0), (True, 0.0), (True, 0.05)],
                         ids=["learned_from_the_pick", "retreat_first", "retreat_and_lift"])
def test_depart_starts_at_the_pick_up_point_moves_away_from_the_wall_first_and_ends_at_the_drop(
        retreat, lift):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from ramo_drake.application.pipeline import AddReactivePipeline
    from ramo_drake.cell.station import build_station

    near_wall = RigidTransform(RollPitchYaw(0, np.pi / 2, 0), [0.0, -0.62, 0.053])
    loaded = _scenario([_item("target_can", "can", near_wall)],
                       controller={"retreat_before_depart": retreat,
                                   "depart_lift_max": lift})
    builder = DiagramBuilder()
    station = build_station(loaded)
    builder.AddSystem(station.diagram)
    systems = AddReactivePipeline(builder, station, loaded, sequenced=True)
    controller = systems.controller
    builder.Connect(controller.desired_state_output,
                    station.diagram.GetInputPort("robot_desired_state"))
    # A drop point in one corner of the box, within the depart demonstrations' spread.
    drop = np.array([0.06, 0.60, 0.50])
    builder.Connect(builder.AddSystem(ConstantVectorSource(drop)).get_output_port(),
                    controller.drop_input)
    driver = builder.AddSystem(_DepartWhenGrasped())
    builder.Connect(controller.status_output, driver.status_input)
    for port in systems.control.task_command_inputs():
        builder.Connect(driver.GetOutputPort("task_command"), port)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = controller.GetMyContextFromRoot(simulator.get_context())
    plant = station.scene.plant
    tool = station.scene.tool_frame
    path, phases, wrist, retreat_path = [], [], [], []
    for tick in range(1, 1401):
        simulator.AdvanceTo(tick * 0.01)
        status = controller.status_output.Eval(context)
        phases.append(status.phase)
        plant_context = plant.GetMyContextFromRoot(simulator.get_context())
        if status.phase in ("at_grasp", "retreat"):
            retreat_path.append(tool.CalcPoseInWorld(plant_context))
        if status.phase in ("depart", "departed"):
            path.append(tool.CalcPoseInWorld(plant_context).translation())
            wrist.append(plant.GetPositions(plant_context, station.scene.robot)[-1])
        if status.phase in ("departed", "stopped"):
            break
    assert status.phase == "departed", status
    assert ("retreat" in phases) == retreat
    if retreat:  # straight out along the cup's axis by the approach margin, then the depart
        X_pick = retreat_path[0]
        out = -X_pick.rotation().col(2)
        offsets = np.array([X.translation() - X_pick.translation() for X in retreat_path])
        margin = loaded.scenario.controller.approach_margin
        # The lift, straight up from where the first part ends: the wall beside the
        # can is higher than the lift allows, so it rises by all of it.
        up = np.clip(offsets[:, 2] - margin * out[2], 0.0, None) if lift else 0.0 * offsets[:, 2]
        offsets[:, 2] -= up
        along = np.clip(offsets @ out, None, margin)
        lateral = offsets - np.outer(along, out)
        # Within the arm's own sag under the held can (its PD joints, the seal's pull).
        assert np.linalg.norm(lateral, axis=1).max() < 5e-3
        assert margin - 2e-3 < offsets[-1] @ out < margin + 2e-3
        assert lift - 2e-3 < up[-1] < lift + 3e-3
        assert np.linalg.norm(path[0] - retreat_path[-1].translation()) < 2e-3
    path = np.array(path)
    # Lifted first, it starts 5 cm above where its demonstrations start: it ends
    # 10.5 mm from the drop point (the box is 34 by 30 cm).
    assert np.linalg.norm(path[-1] - drop) < (0.015 if lift else 0.01), path[-1]
    # It first moves away from the near (-y) wall, towards the bin's centre.
    assert path[min(60, len(path) - 1), 1] > path[0, 1] + 0.01
    # The swing to the box would turn the last joint by half a turn (to about 180 deg
    # from here) with the cup's spin held in the world; the depart spins the cup so
    # that it stays well inside its range (+-175 deg).
    wrist = np.degrees(wrist)
    assert abs(wrist[0]) < 10.0
    assert abs(wrist[-1]) < 90.0 and np.abs(wrist).max() < 150.0, (wrist[0], wrist[-1])



@pytest.mark.parametrize("neighbour_top, lift_max, expected", [
    (0.09, 0.08, 0.09 + 0.01 - 0.05),  # rises until the item clears its neighbour
    (0.09, 0.03, 0.03),  # by at most depart_lift_max
    (0.04, 0.08, 0.0),  # already above what is around it
], ids=["above_the_neighbour", "at_most_the_limit", "already_clear"])
def test_the_lift_raises_the_held_item_above_what_is_around_it(neighbour_top, lift_max,
                                                              expected):
    from ramo_drake.control.straight_motions import lift_height
    from ramo_drake.geometry.distance import CloudDistance

    loaded = load_scenario()
    config = dc.replace(loaded.scenario.controller, depart_lift_max=lift_max,
                        tool_clearance=0.01)
    size = loaded.catalog.types["parcel"].shape.size
    # A flat parcel whose bottom is at z = 0.05, turned about the vertical.
    X_WO = RigidTransform(RollPitchYaw(0.0, 0.0, 0.4), [0.0, -0.5, 0.05 + size[2] / 2])
    u, v = np.meshgrid(np.linspace(-0.02, 0.02, 5), np.linspace(-0.02, 0.02, 5))
    beside = np.column_stack([u.ravel() + size[0] / 2 + 0.015, v.ravel() - 0.5,
                              np.full(u.size, neighbour_top)])
    far_and_high = beside + [0.25, 0.0, 0.2]  # the bin's wall, beyond the footprint
    field = CloudDistance(np.vstack([beside, far_and_high]))
    assert lift_height(field, loaded.catalog.types["parcel"].shape, X_WO, config) == \
        pytest.approx(expected, abs=1e-9)

def _lone_controller(config, command: str):
    """A ReactiveController of `config` in a Simulator of its own, with the approach
    scenario's cloud (the can's field), the arm measured at home and `command`."""
    from pydrake.systems.analysis import Simulator

    from ramo_drake.application.bench_controller import bin_cloud
    from ramo_drake.control.controller import ReactiveController
    from ramo_drake.control.obstacle_field import build_obstacle_field
    from ramo_drake.control.trajectory_generator import TrajectoryGenerator

    loaded = load_scenario(APPROACH)
    generator = TrajectoryGenerator(loaded, config)
    dut = ReactiveController(loaded, generator.models, config)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.obstacle_field_input.FixValue(context, build_obstacle_field(
        bin_cloud(loaded, 5000), loaded.catalog, "can", CAN_POSE.GetAsMatrix4(),
        config.target_margin, departing=False))
    dut.robot_state_input.FixValue(context, np.concatenate([dut._kin.home_q, np.zeros(7)]))
    dut.X_WO_input.FixValue(context, CAN_POSE)
    dut.target_type_input.FixValue(context, "can")
    dut.task_command_input.FixValue(context, command)
    dut.motion_model_input.FixValue(context, generator.models["approach"])
    return dut, simulator, context


def test_the_arm_holds_still_while_the_grasp_features_initialise():
    # For controller.init_ticks ticks, the features settle on the surface and the arm
    # does not move; then it follows the trajectory.
    config = dc.replace(load_scenario(APPROACH).scenario.controller, init_ticks=3)
    dut, simulator, context = _lone_controller(config, "approach")
    home = dut._kin.home_q
    q, features = [], []
    for tick in range(5):
        simulator.AdvanceTo((tick + 1) * dut.config.period)
        q.append(dut.desired_state_output.Eval(context)[:7].copy())
        features.append(dut.status_output.Eval(context).grasp_features)
    assert dut.status_output.Eval(context).phase == "approach"
    # After k + 1 ticks (t = 0 to k periods): three ticks hold the arm, the fourth moves it.
    np.testing.assert_array_equal(q[2], home)
    assert features[0] != features[2]
    assert np.linalg.norm(q[3] - home) > 1e-5



def test_homing_starts_from_where_the_arm_is_not_from_where_it_was_pressed():
    # An approach the watchdog gave up may have the arm pressed against what stopped
    # it, the command 1.5 degrees beyond the measured joint (within the blocked-arm
    # bound). Homing starts from the measured joints: from the command, its first move
    # pressed further, the monitor stopped the arm and the run ended.
    config = load_scenario(APPROACH).scenario.controller
    dut, simulator, context = _lone_controller(config, "hold")
    home = dut._kin.home_q
    simulator.AdvanceTo(2 * config.period)
    # Held back: the arm 1.5 degrees short of its command at home.
    pressed = home + np.radians([0.0, 0.0, 0.0, 0.0, 1.5, 0.0, 0.0])
    dut.robot_state_input.FixValue(context, np.concatenate([pressed, np.zeros(7)]))
    simulator.AdvanceTo(3 * config.period)
    np.testing.assert_array_equal(dut.desired_state_output.Eval(context)[:7], home)
    dut.task_command_input.FixValue(context, "home")
    simulator.AdvanceTo(4 * config.period)
    status = dut.status_output.Eval(context)
    assert status.phase == "homing", status
    np.testing.assert_allclose(dut.desired_state_output.Eval(context)[:7], pressed)
    simulator.AdvanceTo(20 * config.period)
    status = dut.status_output.Eval(context)
    assert status.phase in ("homing", "home") and status.fault == "", status
    q = dut.desired_state_output.Eval(context)[:7]
    assert abs(q[4] - home[4]) < abs(pressed[4] - home[4])


def test_a_place_moves_the_tool_level_then_down_to_the_drop_point_and_home_rises_first():
    # The place: from where the depart ended level to over drop_W, then straight down
    # to it, orientation held; "home" after it first rises straight up to the height
    # the place began at.
    config = load_scenario(APPROACH).scenario.controller
    dut, simulator, context = _lone_controller(config, "hold")
    simulator.AdvanceTo(2 * config.period)

    def tool():
        dut._kin.set_positions(dut.desired_state_output.Eval(context)[:7])
        return dut._kin.tool_pose()

    def follow():  # the arm where it was commanded
        dut.robot_state_input.FixValue(context, np.concatenate(
            [dut.desired_state_output.Eval(context)[:7], np.zeros(7)]))

    X_start = tool()
    p_place = X_start.translation() - [0.03, 0.0, 0.10]
    dut.drop_input.FixValue(context, p_place)
    dut.task_command_input.FixValue(context, "place")
    path, t0 = [], simulator.get_context().get_time()
    t = t0
    while dut.status_output.Eval(context).phase != "placed" and t < 3.0:
        follow()
        t += config.period
        simulator.AdvanceTo(t)
        path.append(tool().translation())
    assert dut.status_output.Eval(context).phase == "placed", dut.status_output.Eval(context)
    X_placed = tool()
    np.testing.assert_allclose(X_placed.translation(), p_place, atol=0.003)
    # Level, then down: within a millimetre of the two lines; the cup not turned.
    path = np.array(path)
    level = np.linalg.norm(path[:, :2] - p_place[:2], axis=1) > 1e-3
    assert level[0] and not level[-1]
    assert np.abs(path[level, 2] - X_start.translation()[2]).max() < 1e-3
    assert np.abs(path[level, 1] - X_start.translation()[1]).max() < 1e-3
    assert np.linalg.norm(path[~level, :2] - p_place[:2], axis=1).max() < 1e-3
    np.testing.assert_allclose(X_placed.rotation().matrix(), X_start.rotation().matrix(),
                               atol=1e-3)
    # 3 and 10 cm at place_speed, each speeding up and slowing down at
    # place_acceleration.
    assert t - t0 < 0.13 / config.place_speed \
        + 2 * config.place_speed / config.place_acceleration + 0.1, t - t0
    # The move home: up to the start first, then homing (no joint moves sideways
    # while the tool is still in the box).
    follow()
    dut.task_command_input.FixValue(context, "home")
    simulator.AdvanceTo(t + config.period)
    assert dut.status_output.Eval(context).phase == "rise"
    risen = None
    while dut.status_output.Eval(context).phase == "rise" and t < 6.0:
        risen = tool().translation()
        assert np.linalg.norm(risen[:2] - p_place[:2]) < 1e-3
        follow()
        t += config.period
        simulator.AdvanceTo(t)
    assert dut.status_output.Eval(context).phase in ("homing", "home")
    assert risen[2] > X_start.translation()[2] - 0.003, risen[2] - X_start.translation()[2]


_FIRST_TICKS = """
import json
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from ramo_drake.geometry import jit
from ramo_drake.application.bench_controller import bin_cloud
from ramo_drake.control.reactive import AddReactiveController
from ramo_drake.config.scenario import load_scenario
from ramo_drake.cell.scene import container_interior

loaded = load_scenario()
builder = DiagramBuilder()
control = AddReactiveController(builder, loaded)
dut, field = control.controller, control.obstacle_field
builder.Connect(dut.desired_state_output, dut.robot_state_input)
ports = [field.point_cloud_input, field.X_WO_input, field.target_type_input,
         field.task_command_input]
for port in ports:
    builder.ExportInput(port, port.get_name())
for port in sum(control.target_inputs(), control.task_command_inputs()):
    if port.get_system() is not field:  # the chooser's, the controller's, the generator's
        builder.ConnectInput(port.get_name(), port)
simulator = Simulator(builder.Build())
context = simulator.get_mutable_context()
cloud = PointCloud(5000)
cloud.mutable_xyzs()[:] = bin_cloud(loaded, 5000)
X_WI, _ = container_interior(loaded.scenario.workcell.bin)
X_WO = X_WI @ RigidTransform(RollPitchYaw(np.pi / 2, 0, 0.3), [0.08, 0.0, 0.033])
diagram = simulator.get_system()
for port, value in zip(ports, [cloud, X_WO, "can", "approach"]):
    diagram.GetInputPort(port.get_name()).FixValue(context, value)
built = jit.loaded_kernels()
simulator.AdvanceTo(0.5)
approach = dut.status_output.Eval(dut.GetMyContextFromRoot(context))
diagram.GetInputPort("task_command").FixValue(context, "depart")
simulator.AdvanceTo(1.8)  # the retreat (0.6 s), then the learned depart
depart = dut.status_output.Eval(dut.GetMyContextFromRoot(context))
diagram.GetInputPort("task_command").FixValue(context, "home")
simulator.AdvanceTo(2.0)
home = dut.status_output.Eval(dut.GetMyContextFromRoot(context))
print(json.dumps({"built": built, "after": jit.loaded_kernels(),
                  "phases": [approach.phase, depart.phase, home.phase],
                  "s": [approach.s, depart.s]}))
"""


def test_the_ticks_load_no_compiled_code_the_controller_has_not_loaded_when_built():
    # In a new process (kernels load once per process): the controller loads its
    # kernels when it is built, so that its first tick does not wait for them.
    import json
    import subprocess
    import sys
    result = subprocess.run([sys.executable, "-c", _FIRST_TICKS], capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr
    answer = json.loads(result.stdout.strip().splitlines()[-1])
    assert answer["phases"] == ["approach", "depart", "homing"] and min(answer["s"]) > 0.05
    assert any(answer["built"].values())
    assert answer["after"] == answer["built"]


def test_the_depart_spin_brings_the_last_joint_back_towards_the_middle_of_its_range():
    from ramo_drake.cell.kinematics import RobotKinematics
    from ramo_drake.control.depart_plan import MAX_DEPART_SPIN, DepartSpin
    from ramo_drake.learning.motion_model import MotionModel

    loaded = load_scenario(DEFAULT_SCENARIO)
    kin = RobotKinematics(loaded)
    depart = MotionModel.load(loaded.resolve(loaded.scenario.controller.depart_model, "depart"))
    rule = DepartSpin.of(kin, depart)
    # The shipped cell: the arm swings half a turn from the bin to the box, and the last
    # joint spins the cup.
    assert 150.0 < abs(np.degrees(rule.wrist_turn)) < 210.0 and abs(rule.sign) == 1.0
    for q_last in np.radians([-170.0, -90.0, 0.0, 30.0, 120.0, 170.0]):
        spin = rule.spin(q_last)
        assert abs(spin) <= MAX_DEPART_SPIN + 1e-12
        without, with_spin = q_last + rule.wrist_turn, q_last + rule.wrist_turn + rule.sign * spin
        assert abs(with_spin) <= max(abs(without) - MAX_DEPART_SPIN, 0.0) + 1e-9
    assert DepartSpin(0.0, 0.0).spin(1.0) == 0.0  # a last joint that does not spin the cup


def test_a_joint_may_be_farther_from_its_command_while_it_moves_fast_not_while_it_stands():
    from ramo_drake.control.inputs import joint_off_command

    bound, lag_time = np.radians(2.0), 0.02
    q = np.zeros(7)
    speed = np.zeros(7)
    speed[2] = np.radians(100.0)  # joint 3 at its speed limit, as in a fast depart

    def off(measured, measured_speed=speed, lag=lag_time):
        return joint_off_command(q, measured, measured_speed, bound, lag)

    measured = q.copy()
    measured[2] = -np.radians(3.5)  # 3.5 deg behind: within 2 + 0.02 * 100 deg
    assert off(measured) is None
    measured[2] = np.radians(3.5)  # or ahead (it overshoots a command that slows down)
    assert off(measured) is None
    measured[2] = -np.radians(4.5)
    joint, deviation = off(measured)
    assert joint == 2 and np.degrees(deviation) == pytest.approx(4.5)
    # A joint that stands is held to 2 deg, even where a moving one is farther off...
    measured[2] = -np.radians(3.5)
    measured[5] = np.radians(2.5)
    joint, deviation = off(measured)
    assert joint == 5 and np.degrees(deviation) == pytest.approx(2.5)
    # ... and so is one held still while its command moves on: its command's speed
    # buys it nothing.
    assert off(measured, measured_speed=np.zeros(7))[0] == 2
    assert off(q + np.radians(1.9), lag=0.0) is None


def test_an_arm_blocked_by_what_the_cloud_does_not_show_is_stopped_within_a_tenth_of_a_second():
    # From t = 1 s the arm is held where it is (its joints put back at every tick, as
    # by something the cloud does not show); its command goes on. The controller sees
    # the measured joints stay behind and stops the arm where it is, saying why.
    loaded = _scenario()
    held = {}

    def hold(run, t):
        plant, robot = run.station.scene.plant, run.station.scene.robot
        if t > 1.0 + 1e-9:
            held.setdefault("q", plant.GetPositions(run.plant_context, robot))
            plant.SetPositions(run.plant_context, robot, held["q"])
            plant.SetVelocities(run.plant_context, robot, np.zeros(7))

    trace = _approach(loaded, duration=2.0, during=hold)
    stops = [k for k, s in enumerate(trace.statuses) if s.phase == "stopped"]
    assert stops, trace.final
    assert trace.final.fault == "blocked" and "does not follow its command" in trace.final.message
    stopped_at = (stops[0] + 1) * loaded.scenario.controller.period
    assert stopped_at - 1.0 <= 0.1 + 1e-9, stopped_at
    controller = trace.run.diagram.GetSubsystemByName("reactive_controller")
    desired = controller.desired_state_output.Eval(
        controller.GetMyContextFromRoot(trace.run.simulator.get_context()))
    np.testing.assert_allclose(desired[:7], held["q"], atol=1e-6)
    np.testing.assert_array_equal(desired[7:], 0.0)


@pytest.mark.parametrize("kinematics_at", ["measured", "command"])
def test_kinematics_at_the_measured_state_put_the_cup_where_it_aims_with_an_offset_servo(
        kinematics_at):
    # The servo of the base joint is off by 1 degree (the arm sits 1 degree from every
    # set-point: about 1 cm at the tool, along the can's axis). Kinematics at the
    # measured joints put the cup where the controller aims, on the can; kinematics at
    # the command put it 1 cm from there.
    from pydrake.systems.primitives import Adder, ConstantVectorSource

    loaded = _scenario(controller={"kinematics_at": kinematics_at})
    offset = np.zeros(14)
    offset[0] = np.radians(1.0)

    def commander(builder, station, meshcat):
        desired = reactive_commander(loaded)(builder, station, meshcat)
        adder = builder.AddSystem(Adder(2, 14))
        builder.Connect(desired, adder.get_input_port(0))
        builder.Connect(builder.AddSystem(ConstantVectorSource(offset)).get_output_port(),
                        adder.get_input_port(1))
        return adder.get_output_port()

    trace = _approach(loaded, commander=commander)
    assert trace.final.phase == "at_grasp", trace.final
    controller = trace.run.diagram.GetSubsystemByName("reactive_controller")
    aimed = controller.X_WT_target_output.Eval(
        controller.GetMyContextFromRoot(trace.run.simulator.get_context()))
    miss = np.linalg.norm(trace.run.tool_pose().translation() - aimed.translation())
    if kinematics_at == "measured":
        assert miss < 3e-3, miss
    else:
        assert 6e-3 < miss < 12e-3, miss


def test_a_tick_depends_on_its_context_alone_not_on_the_solver_history():
    # The QP's warm start is in the Context: a run resumed from a copy of its context
    # repeats the same ticks exactly, though the solver object has solved others since.
    from pydrake.systems.analysis import InitializeParams, Simulator
    from pydrake.systems.framework import DiagramBuilder

    from ramo_drake.application.bench_controller import _Fixed, bin_cloud
    from ramo_drake.control.reactive import AddReactiveController
    from ramo_drake.perception.cloud_source import make_point_cloud

    loaded = load_scenario(APPROACH)
    builder = DiagramBuilder()
    control = AddReactiveController(builder, loaded)
    dut, field = control.controller, control.obstacle_field
    builder.Connect(dut.desired_state_output, dut.robot_state_input)
    X_WO_ports, type_ports = zip(*control.target_inputs())
    for value, ports in [(make_point_cloud(bin_cloud(loaded, 5000)), (field.point_cloud_input,)),
                         (CAN_POSE, X_WO_ports), ("can", type_ports),
                         ("approach", control.task_command_inputs())]:
        source = builder.AddSystem(_Fixed(value))
        for port in ports:
            builder.Connect(source.get_output_port(), port)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.3)
    saved = simulator.get_context().Clone()

    def desired_after(ticks):
        simulator.AdvanceTo(simulator.get_context().get_time() + ticks * 0.01)
        return dut.desired_state_output.Eval(
            dut.GetMyContextFromRoot(simulator.get_context())).copy()

    first = desired_after(20)
    desired_after(30)  # the solver goes on from elsewhere
    simulator.reset_context(saved)
    simulator.Initialize(InitializeParams(suppress_initialization_events=True))
    # The same ticks, to OSQP's tolerance (1e-6; its results differ by 2e-8 with
    # equal data, warm start and step size, from some other state of the workspace).
    np.testing.assert_allclose(desired_after(20), first, rtol=0, atol=1e-7)


def _approach_with(grasp_chooser: bool, duration: float):
    """The approach scenario's can approached in the bench's cloud, the arm following
    its command: each tick's status, the chooser's decisions (if one is added), and
    the commanded joint positions at the end."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from ramo_drake.application.bench_controller import _Fixed, bin_cloud
    from ramo_drake.control.reactive import AddReactiveController
    from ramo_drake.perception.cloud_source import make_point_cloud

    loaded = load_scenario(APPROACH)
    builder = DiagramBuilder()
    control = AddReactiveController(builder, loaded, grasp_chooser=grasp_chooser)
    dut, field = control.controller, control.obstacle_field
    for port in control.robot_state_inputs():
        builder.Connect(dut.desired_state_output, port)
    X_WO_ports, type_ports = zip(*control.target_inputs())
    cloud = make_point_cloud(bin_cloud(loaded, 5000))
    for value, ports in [(cloud, (field.point_cloud_input,)), (CAN_POSE, X_WO_ports),
                         ("can", type_ports), ("approach", control.task_command_inputs())]:
        source = builder.AddSystem(_Fixed(value))
        for port in ports:
            builder.Connect(source.get_output_port(), port)
    simulator = Simulator(builder.Build())
    root = simulator.get_context()
    statuses, decisions = [], []
    for tick in range(1, round(duration / 0.01) + 1):
        simulator.AdvanceTo(tick * 0.01)
        statuses.append(dut.status_output.Eval(dut.GetMyContextFromRoot(root)))
        if control.chooser is not None:
            decisions.append(control.chooser.grasp_decision_output.Eval(
                control.chooser.GetMyContextFromRoot(root)))
    q = dut.desired_state_output.Eval(dut.GetMyContextFromRoot(root))[:7].copy()
    return statuses, decisions, q


def test_the_grasp_chosen_outside_the_tick_is_the_one_the_tick_would_choose():
    # The chooser takes the grasp choice (up to 0.4 s) out of the control tick. The
    # approach waits a tick for it, as it waits a tick for its field, and aims where
    # a tick choosing it itself aims; the arm is where it would be, a tick behind.
    inline, _, q_inline = _approach_with(False, 1.0)
    chosen, decisions, q_chosen = _approach_with(True, 1.01)
    first = next(i for i, status in enumerate(chosen) if status.phase == "approach")
    assert chosen[first - 1].message == "waiting for the grasp choice"
    start = next(i for i, status in enumerate(inline) if status.phase == "approach")
    assert first == start + 1
    assert chosen[first].grasp_surface == inline[start].grasp_surface
    np.testing.assert_allclose(chosen[first].grasp_features, inline[start].grasp_features,
                               atol=1e-9)
    assert decisions[-1].ready and decisions[-1].count == 1  # once per approach
    assert decisions[-1].problem == "" and decisions[-1].choice_time_s > 0
    np.testing.assert_allclose(q_chosen, q_inline, atol=1e-6)


def test_homing_from_the_box_keeps_clear_of_a_tall_obstacle_on_the_way_to_the_bin():
    # The arm goes home from above the box (the home configuration turned half a turn
    # about the base) past a column of cloud points standing on its way, as high as
    # the cup's lip there: the joint-space line home runs through the column; the move
    # home keeps the arm's clearance to it (lifting the tool over it), and arrives.
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from ramo_drake.application.bench_controller import _Fixed, bin_cloud
    from ramo_drake.cell.kinematics import RobotKinematics
    from ramo_drake.control.memory import ControllerMemory
    from ramo_drake.control.reactive import AddReactiveController
    from ramo_drake.perception.cloud_source import make_point_cloud

    loaded = load_scenario(DEFAULT_SCENARIO)
    config = loaded.scenario.controller
    kin = RobotKinematics(loaded)
    home = kin.home_q.copy()
    start = home.copy()
    start[0] += np.pi  # above the box, at +y
    # The column: 10 cm across, up to the cup's lip where the line home has the tool
    # half-way (at +x, joint 1 = 0).
    kin.set_positions((home + start) / 2)
    p_mid = kin.tool_pose().translation()
    rng = np.random.default_rng(0)
    angle, height = rng.uniform(0, 2 * np.pi, 4000), rng.uniform(0, p_mid[2], 4000)
    column = np.vstack([p_mid[0] + 0.05 * np.cos(angle), p_mid[1] + 0.05 * np.sin(angle),
                        height])
    points = np.hstack([bin_cloud(loaded, 5000), column])

    def clearance_to_column(q):
        kin.set_positions(q)
        centers, _, _ = kin.sphere_kinematics()
        gaps = np.linalg.norm(centers[:, None, :] - column.T[None], axis=2) - kin.sphere_radii[
            :, None]
        return gaps.min()

    line = [clearance_to_column(start + a * (home - start)) for a in np.linspace(0, 1, 41)]
    assert min(line) < 0.0  # the joint-space line home goes through the column

    builder = DiagramBuilder()
    control = AddReactiveController(builder, loaded)
    dut, field = control.controller, control.obstacle_field
    builder.Connect(dut.desired_state_output, dut.robot_state_input)
    X_WO_ports, type_ports = zip(*control.target_inputs())
    for value, ports in [(make_point_cloud(points), (field.point_cloud_input,)),
                         (RigidTransform(), X_WO_ports), ("", type_ports),
                         ("home", control.task_command_inputs())]:
        source = builder.AddSystem(_Fixed(value))
        for port in ports:
            builder.Connect(source.get_output_port(), port)
    simulator = Simulator(builder.Build())
    context = dut.GetMyContextFromRoot(simulator.get_mutable_context())
    context.get_mutable_abstract_state(0).set_value(
        ControllerMemory(phase="idle", q=start, qdot=np.zeros(7)))
    simulator.Initialize()
    clearances, phase = [], ""
    for tick in range(1, 1001):
        simulator.AdvanceTo(tick * config.period)
        status = dut.status_output.Eval(context)
        phase = status.phase
        clearances.append(clearance_to_column(dut.desired_state_output.Eval(context)[:7]))
        if phase in ("home", "stopped"):
            break
    assert phase == "home", status
    assert min(clearances) > config.robot_clearance - 2e-3, min(clearances)


def test_where_the_arms_dampers_bind_the_answer_meets_them_and_agrees_with_interior_point():
    # The ticks of `bench controller --scene binding` (a ball of points where the arm
    # passes) where a hard row binds: each tick's answer meets its rows within 1e-5
    # and its velocities are within 1e-3 of Clarabel's at tight tolerances.
    from ramo_drake.application.bench_controller import record_binding_ticks

    ticks, nv = record_binding_ticks(load_scenario(), n_points=5000, ticks=200)
    assert len(ticks) >= 20, len(ticks)
    for qp in ticks[::4]:
        Ax = qp.A @ qp.x
        assert (Ax[qp.hard_rows] - qp.l[qp.hard_rows]).min() >= -1e-5
        assert (Ax >= qp.l - 1e-5).all() and (Ax <= qp.u + 1e-5).all()
        np.testing.assert_allclose(qp.x[:nv], qp.interior_point_answer()[:nv], atol=1e-3)


def test_the_sense_plan_act_baseline_reaches_the_can_of_the_approach_scenario_clear():
    # The baseline (controller.kind: sense_plan_act): the approach planned once and
    # executed open loop, then the same contact motion; it waits at rest while it plans.
    loaded = _scenario(controller={"kind": "sense_plan_act"})
    trace = _approach(loaded, duration=8.0)
    assert trace.final.phase == "at_grasp", trace.final
    distance, angle, _ = _lip_on_cylinder(trace, trace.run.object_poses()["target_can"])
    # The pre-grasp comes from inverse kinematics (the cup's axis within 1 degree) by a
    # path that depends on the OMPL draws the process made before (the tests' order):
    # the short contact motion that follows does not always close the last degree.
    assert distance < 2e-3 and angle < 3.0, (distance, angle)
    assert trace.contacts == []
    events = dict(trace.final.events)
    assert events["contact"] > events["end_reached"] > events["planned"]
    planned = [status for status in trace.statuses if status.planning_time_s > 0]
    assert planned and planned[0].message.startswith("planned with"), "its time is reported"
    assert planned[0].planning and not trace.final.planning


def test_the_baseline_sent_home_from_home_is_home_at_once():
    # After an approach put aside before it moved (no clear grasp), the sequencer sends
    # the arm home: from home there is no path to plan (it failed in Toppra, and the
    # run ended as if the arm could not get home).
    loaded = _scenario(controller={"kind": "sense_plan_act"})
    trace = _approach(loaded, duration=0.3, commander=reactive_commander(loaded, "home"))
    assert trace.final.phase == "home" and not trace.final.message, trace.final
    moved = np.linalg.norm(np.array(trace.tool_positions) - trace.tool_positions[0], axis=1)
    assert moved.max() < 1e-4


def test_the_baseline_reports_a_grasp_it_cannot_plan_and_does_not_move():
    # The parcel the reactive approach runs into a joint limit for (above): the
    # baseline's inverse kinematics finds no grasp configuration, it plans once more,
    # and it stops with the reason before it moves.
    parcel = RigidTransform([0.0, -0.28, 0.025])
    loaded = _scenario([_item("target_can", "parcel", parcel)],
                       controller={"kind": "sense_plan_act"})
    trace = _approach(loaded, duration=2.0)
    final = trace.final
    assert final.phase == "stopped" and final.fault == "out_of_reach", final
    assert final.message.startswith("no plan: out of reach"), final.message
    moved = np.linalg.norm(np.array(trace.tool_positions) - trace.tool_positions[0], axis=1)
    assert moved.max() < 1e-3
