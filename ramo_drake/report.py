"""Running the whole application and reporting it: every pick, the robot's unwanted
contacts, the real-time rate and the controller's tick times, as one JSON report.
"""

import dataclasses as dc
import json
import math
import time
import typing
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat

from ramo_drake.files import write_text_atomically
from ramo_drake.scenario import LoadedScenario
from ramo_drake.scene import Scene
from ramo_drake.simulation import SimulationRun, build_simulation


def contact_pairs(scene: Scene, results) -> typing.Set[typing.Tuple[int, int]]:
    """The pairs of geometries in contact (point and hydroelastic contacts), by id."""
    pairs = set()
    for i in range(results.num_point_pair_contacts()):
        pair = results.point_pair_contact_info(i).point_pair()
        pairs.add((pair.id_A, pair.id_B))
    for i in range(results.num_hydroelastic_contacts()):
        surface = results.hydroelastic_contact_info(i).contact_surface()
        pairs.add((surface.id_M(), surface.id_N()))
    return pairs


def unwanted_contacts(scene: Scene, results, target: str, held: str,
                      geometries: typing.Optional[typing.Dict] = None) -> typing.Set[
        typing.Tuple[str, str]]:
    """Contacts of the robot (arm and tool) with anything but the target, and of the
    held item with the walls of the bin or the box or with other items, as pairs of
    geometry names. (The held item leaving the floor it rested on is not one.)

    `geometries`, a dict kept by the caller across calls, holds what each geometry id
    stands for once it has been looked up: this runs at every controller tick."""
    geometries = {} if geometries is None else geometries
    found = set()
    for a, b in contact_pairs(scene, results):
        info = {g: geometries.get(g) or geometries.setdefault(g, _geometry_info(scene, g))
                for g in (a, b)}
        for mine, other in ((a, b), (b, a)):
            (mine_body, mine_robot, mine_name, _), (other_body, other_robot, other_name,
                                                    other_wall) = info[mine], info[other]
            if other_robot:
                continue
            if mine_robot:
                counts = other_body != target
            else:
                counts = mine_body == held and (other_body in scene.objects or other_wall)
            if counts:
                found.add((mine_name, other_name))
    return found


def _geometry_info(scene: Scene, geometry) -> typing.Tuple[str, bool, str, bool]:
    """(body name, whether the body is the robot's or the tool's, geometry name,
    whether the geometry is a wall)."""
    plant = scene.plant
    inspector = scene.scene_graph.model_inspector()
    body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry))
    name = inspector.GetName(geometry)
    return (body.name(), body.model_instance() in (scene.robot, scene.tool), name,
            "wall" in name)


def run_pick_and_place(loaded: LoadedScenario, *, meshcat: typing.Optional[Meshcat] = None,
                       realtime: bool = False,
                       observer: typing.Optional[typing.Callable[[SimulationRun, float],
                                                                 None]] = None,
                       ) -> typing.Tuple[dict, SimulationRun]:
    """Runs the application until the sequencer is done (or its time limit) and
    returns the report (see `write_report`) and the run.

    `observer(run, t)`, if given, is called after every control tick at time t: to
    watch the run, or to change it (a fault injected into a Context)."""
    from ramo_drake.application import pick_and_place_commander

    run = build_simulation(loaded, meshcat=meshcat,
                           commander=pick_and_place_commander(loaded))
    if not realtime:
        run.simulator.set_target_realtime_rate(0.0)
    sequencer = run.diagram.GetSubsystemByName("pick_sequencer")
    controller = run.diagram.GetSubsystemByName("reactive_controller")
    gripper = run.diagram.GetSubsystemByName("suction_gripper")
    context = run.simulator.get_context()
    contexts = {system: system.GetMyContextFromRoot(context)
                for system in (sequencer, controller, gripper)}
    scene = run.station.scene
    plant_context = run.plant_context
    period = loaded.scenario.controller.period
    limit = loaded.scenario.sequencer.time_limit
    contacts: typing.Dict[str, typing.Set] = {}
    # The held item's contacts at the moment it is picked up (it may rest against a
    # wall or another item): not caused by the robot, so not counted.
    resting: typing.Dict[str, typing.Set] = {}
    ticks: typing.List[float] = []
    geometries: typing.Dict = {}  # what each geometry id stands for (unwanted_contacts)
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=realtime)
    run.simulator.Initialize()
    start = time.perf_counter()
    tick = 0
    while True:
        tick += 1
        run.simulator.AdvanceTo(tick * period)
        if observer is not None:
            observer(run, tick * period)
        status = controller.status_output.Eval(contexts[controller])
        ticks.append(status.tick_time_s)
        target = sequencer.target_object_output.Eval(contexts[sequencer])
        held = gripper.GetOutputPort("held_object").Eval(contexts[gripper])
        if target:
            results = scene.plant.get_contact_results_output_port().Eval(plant_context)
            found = unwanted_contacts(scene, results, target, held, geometries)
            if held and held not in resting:  # what it touched as it was picked up
                resting[held] = {pair for pair in found if pair[0].startswith(held)}
            contacts.setdefault(target, set()).update(found - resting.get(held, set()))
        if sequencer.done_output.Eval(contexts[sequencer])[0] > 0.5 or tick * period >= limit:
            break
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    records = sequencer.report_output.Eval(contexts[sequencer])
    picks = []
    for record in records:
        pick = dc.asdict(record)
        pick["grasp_features"] = dict(zip(_feature_names(scene, loaded, record),
                                          record.grasp_features))
        pick["robot_contacts"] = len(contacts.get(record.object, ()))
        pick["contacts"] = sorted(f"{a}-{b}" for a, b in contacts.get(record.object, ()))
        picks.append({k: _json_number(v) for k, v in pick.items()})
    tick_ms = 1e3 * np.asarray(ticks[1:] or [0.0])
    summary = {
        "attempted": len(picks),
        "picked": sum(1 for p in picks if p["success"]),
        "robot_contacts": sum(p["robot_contacts"] for p in picks),
        "simulated_s": tick * period,
        "realtime_rate": tick * period / wall,
        "tick_ms": {"median": float(np.median(tick_ms)),
                    "p99": float(np.percentile(tick_ms, 99))},
    }
    return {"picks": picks, "summary": summary}, run


def write_report(report: dict, path: Path) -> None:
    """Writes the report as JSON to a new file that is then renamed over `path`, so an
    earlier report is never left half-overwritten."""
    write_text_atomically(Path(path), json.dumps(report, indent=2) + "\n")


def _feature_names(scene: Scene, loaded: LoadedScenario, record) -> typing.Sequence[str]:
    from ramo_drake.primitives import grasp_surfaces

    shape = loaded.catalog.types[record.type].shape if record.type else None
    if shape is None or not record.grasp_surface:
        return [f"f{i}" for i in range(len(record.grasp_features))]
    for surface in grasp_surfaces(shape, loaded.scenario.controller.cup_diameter):
        if surface.name == record.grasp_surface:
            return list(surface.feature_names)
    return [f"f{i}" for i in range(len(record.grasp_features))]


def _json_number(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no NaN or infinity
    if isinstance(value, tuple):
        return list(value)
    return value

