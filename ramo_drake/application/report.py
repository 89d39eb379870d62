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

from ramo_drake.application.contact_log import ContactLog
from ramo_drake.application.pick_and_place import pick_and_place_commander
from ramo_drake.application.pick_plan import RELEASED_OUTSIDE, PickRecord
from ramo_drake.application.pipeline import controller_in
from ramo_drake.application.statistics import median_p90
from ramo_drake.cell.guard import SimulationDiverged
from ramo_drake.cell.intruder import IntruderClearance
from ramo_drake.cell.scene import Scene, container_interior, items_outside
from ramo_drake.cell.simulation import SimulationRun, build_simulation
from ramo_drake.config.files import write_text_atomically
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.geometry.primitives import grasp_surfaces


def run_pick_and_place(loaded: LoadedScenario, *, meshcat: typing.Optional[Meshcat] = None,
                       realtime: bool = False,
                       observer: typing.Optional[typing.Callable[[SimulationRun, float],
                                                                 None]] = None,
                       ) -> typing.Tuple[dict, SimulationRun]:
    """Runs the application until the sequencer is done, its time limit, or the
    plant's simulation diverges, and returns the report (see `write_report`) and the
    run. A divergence ends the run at once; the report says when, on which body and
    what was seen (summary.outcome "diverged", summary.diverged).

    `observer(run, t)`, if given, is called after every control tick at time t: to
    watch the run, or to change it (a fault injected into a Context)."""
    run = build_simulation(loaded, meshcat=meshcat,
                           commander=pick_and_place_commander(loaded))
    if not realtime:
        run.simulator.set_target_realtime_rate(0.0)
    sequencer = run.diagram.GetSubsystemByName("pick_sequencer")
    controller = controller_in(run.diagram)
    gripper = run.diagram.GetSubsystemByName("suction_gripper")
    estimator = run.diagram.GetSubsystemByName("object_pose_estimator")
    context = run.simulator.get_context()
    contexts = {system: system.GetMyContextFromRoot(context)
                for system in (sequencer, controller, gripper, estimator)}
    scene = run.station.scene
    period = loaded.scenario.controller.period
    limit = loaded.scenario.sequencer.time_limit
    contact_log = ContactLog(scene, sequencer, gripper, context)
    run.guard.after_step.append(contact_log.on_step)
    ticks: typing.List[typing.Tuple[float, bool]] = []  # (tick time, whether a QP was solved)
    slowest = {"ms": 0.0, "t": None, "phase": ""}  # the slowest tick after the first
    refreshes: typing.Dict[int, float] = {}  # the pose estimator's: number -> wall time
    choices: typing.Dict[int, float] = {}  # the grasp chooser's: number -> wall time
    chooser = (run.diagram.GetSubsystemByName("grasp_chooser")
               if run.diagram.HasSubsystemNamed("grasp_chooser") else None)
    chooser_context = chooser.GetMyContextFromRoot(context) if chooser is not None else None
    plans: typing.Dict[float, float] = {}  # the baseline's: when planned -> wall time
    # A scenario's intruder: its least distance to the arm and tool over the ticks.
    intruder = IntruderClearance(scene) if scene.intruder is not None else None
    intruder_clearance = math.inf
    query_port = run.station.diagram.GetOutputPort("query_object")
    station_context = run.station.diagram.GetMyContextFromRoot(context)
    if meshcat is not None:
        meshcat.StartRecording(set_visualizations_while_recording=realtime)
    run.simulator.Initialize()
    start = time.perf_counter()
    tick = 0
    diverged = None
    while True:
        tick += 1
        try:
            run.advance_to(tick * period)
        except SimulationDiverged as e:
            diverged = e.divergence
            break
        if observer is not None:
            observer(run, tick * period)
        status = controller.status_output.Eval(contexts[controller])
        ticks.append((status.tick_time_s, status.solve_time_s > 0))
        if len(ticks) > 1 and 1e3 * status.tick_time_s > slowest["ms"]:
            slowest = {"ms": 1e3 * status.tick_time_s, "t": round(tick * period, 4),
                       "phase": status.phase}
        if status.planning_time_s > 0:
            plans[dict(status.events).get("planned", 0.0)] = status.planning_time_s
        if intruder is not None:
            intruder_clearance = min(intruder_clearance,
                                     intruder(query_port.Eval(station_context)))
        count, seconds = estimator.refresh_stats_output.Eval(contexts[estimator])
        refreshes[int(count)] = seconds
        if chooser is not None:
            decision = chooser.grasp_decision_output.Eval(chooser_context)
            if decision.ready:
                choices[decision.count] = decision.choice_time_s
        if sequencer.done_output.Eval(contexts[sequencer])[0] > 0.5 or tick * period >= limit:
            break
    # Simulated time of the sequence (a divergence: up to the last whole tick).
    simulated = (tick - 1 if diverged else tick) * period
    if diverged is None:  # the last items let go may still roll: wait for them to rest
        diverged = _wait_for_rest(run, simulated)
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    records = list(sequencer.report_output.Eval(contexts[sequencer]))
    done = sequencer.done_output.Eval(contexts[sequencer])[0] > 0.5
    unfinished = sequencer.target_object_output.Eval(contexts[sequencer])
    # Why the sequence ended, if not because the bin was emptied.
    end = "the simulation diverged" if diverged else (
        "the time limit was reached" if not done else
        sequencer.end_reason(contexts[sequencer]) or "the sequencer found no more to pick")
    if unfinished:  # ended in the middle of a pick
        records.append(PickRecord(
            object=unfinished, type=scene.object_types.get(unfinished, ""), success=False,
            outcome="unfinished: " + end, start_s=sequencer.pick_start(contexts[sequencer])))
    settled = _settled_in_box(loaded, run, diverged)
    final = {name: X.translation() for name, X in run.object_poses().items()}
    picks = []
    for record in records:
        pick = dc.asdict(record)
        # Where the item is at the end of the run (world, m): in the box, or where not.
        pick["final_p_W"] = [round(float(x), 4) if math.isfinite(x) else None
                             for x in final[record.object]]
        pick["success"], pick["outcome"] = judged_at_end(
            record.success, record.outcome, settled.get(record.object, False))
        pick["grasp_features"] = dict(zip(_feature_names(scene, loaded, record),
                                          record.grasp_features))
        found = contact_log.contacts.get(record.object, {})
        pick["contacts"] = sorted(f"{a}-{b}" for a, b in found)
        pick["contact_phases"] = sorted(f"{phase}: {a}-{b}" for (a, b), phase in found.items())
        held = record.object + "::"
        pick["held_item_contacts"] = sum(1 for a, _ in found if a.startswith(held))
        pick["arm_tool_contacts"] = len(found) - pick["held_item_contacts"]
        pick["robot_contacts"] = len(found)
        picks.append({k: _json_number(v) for k, v in pick.items()})
    attempted = {record.object for record in records}
    skipped = dict(sequencer.skipped_output.Eval(contexts[sequencer]))
    outside = set(outside_bin(loaded, run.object_poses()))
    not_attempted = [{"object": name, "reason": skipped.get(name) or (
        OUTSIDE_BIN if name in outside else end)}
        for name in scene.objects if name not in attempted]
    for entry in not_attempted:  # an approach put aside may have touched something
        found = contact_log.contacts.get(entry["object"], {})
        if found:
            entry["contact_phases"] = sorted(f"{phase}: {a}-{b}"
                                             for (a, b), phase in found.items())
            entry["arm_tool_contacts"] = sum(1 for a, _ in found
                                             if not a.startswith(entry["object"] + "::"))
    summary = {
        # "completed" (the sequencer finished), "time limit" or "diverged".
        "outcome": "diverged" if diverged else "completed" if done else "time limit",
        "diverged": dc.asdict(diverged) if diverged else None,
        "items": len(scene.objects),
        "attempted": len(picks),
        "picked": sum(1 for p in picks if p["success"]),
        "not_attempted": not_attempted,
        "robot_contacts": sum(p["robot_contacts"] for p in picks) + sum(
            entry.get("arm_tool_contacts", 0) for entry in not_attempted),
        "arm_tool_contacts": sum(p["arm_tool_contacts"] for p in picks) + sum(
            entry.get("arm_tool_contacts", 0) for entry in not_attempted),
        "held_item_contacts": sum(p["held_item_contacts"] for p in picks),
        # With an intruder (a scenario's Intrusion): its contacts with the arm or tool,
        # and its least distance to them at any tick (m; negative: in contact).
        "intruder_contacts": sum(1 for found in contact_log.contacts.values()
                                 for _, other in found if other.startswith("intruder::")),
        "intruder_clearance_m": intruder_clearance if intruder is not None else None,
        # The scenario's scripted events that happened: kind, start, items moved.
        "events": _events_happened(run),
        "simulated_s": simulated,
        "wall_s": wall,
        "realtime_rate": simulated / wall,
        # Controller ticks: all of them, and those that solved a QP (a motion's ticks).
        "tick_ms": _tick_stats([t for t, _ in ticks[1:]]),
        "qp_tick_ms": _tick_stats([t for t, qp in ticks[1:] if qp]),
        # When the slowest of them was, and in which phase: to trace an outlier.
        "slowest_tick": slowest,
        # The pose estimator's refreshes (with fitted poses: segmenting, tracking and
        # fitting every seen item).
        "pose_refresh_ms": _tick_stats([t for n, t in sorted(refreshes.items())
                                        if n > 1 and not math.isnan(t)]),
        # The grasp chooser's choice of each approach's grasp, outside the tick (none
        # for the baseline, whose planning chooses it).
        "grasp_choice_ms": _tick_stats([t for _, t in sorted(choices.items())]),
        # The sense-plan-act baseline's planning of each motion (none for RAMo).
        "planning_ms": median_p90([1e3 * t for t in plans.values()]),
    }
    return {"picks": picks, "summary": summary}, run


# An item moving slower than this (m/s) at the end of a run is at rest.
AT_REST_SPEED = 0.02
# After the sequence, the items are given up to this long (simulated s) to come to
# rest before the report judges where they are: the last item let go lands 0.8 s
# (`sequencer.release_time`) before the sequence ends, and a can may still roll.
MAX_REST_WAIT = 3.0


def _wait_for_rest(run: SimulationRun, t: float):
    """Advances the simulation until every item is at rest, or MAX_REST_WAIT; returns
    the divergence met on the way, if any."""
    bodies = list(run.station.scene.objects.values())
    end = t + MAX_REST_WAIT
    while t < end - 1e-9:
        if all(np.linalg.norm(body.EvalSpatialVelocityInWorld(run.plant_context)
                              .translational()) < AT_REST_SPEED for body in bodies):
            return None
        t = min(end, t + 0.1)
        try:
            run.advance_to(t)
        except SimulationDiverged as e:
            return e.divergence
    return None


# A pick whose item lay outside the box `release_time` after its release and rests in
# it at the end of the run: a success.
ROLLED_IN = "rolled into the box after its release"
# Why an item was never attempted, when it lies outside the bin (it fell out as the
# clutter was dropped, or was knocked out): the sequencer picks from the bin only.
OUTSIDE_BIN = "it lies outside the bin"


def outside_bin(loaded: LoadedScenario, poses) -> typing.List[str]:
    """The items whose centre lies outside the bin's walls (fallen out of it: the
    sequencer picks from the bin only) and not in the box."""
    X_WI, half = container_interior(loaded.scenario.workcell.bin)
    in_box = set(poses) - set(items_outside(loaded, loaded.scenario.workcell.box, poses))
    return [name for name, X_WO in poses.items() if name not in in_box and np.any(
        np.abs(X_WI.inverse().multiply(X_WO.translation())[:2]) > half[:2])]


def judged_at_end(success: bool, outcome: str, rests_in_box: bool) -> typing.Tuple[bool, str]:
    """A pick's success and outcome once the run is over. A release is judged by where
    the item rests at the end, both ways: one that bounced out of the box (or still
    rolls) failed; one that rolled over the rim into the box after the sequencer looked
    (`release_time` after letting go) is in it (`ROLLED_IN`). Other picks stand as
    they ended."""
    if success and not rests_in_box:
        return False, "left the box after its release"
    if outcome == RELEASED_OUTSIDE and rests_in_box:
        return True, ROLLED_IN
    return success, outcome


def _settled_in_box(loaded: LoadedScenario, run: SimulationRun,
                    diverged=None) -> typing.Dict[str, bool]:
    """Whether each item lies wholly inside the box's interior and is at rest. After a
    divergence, the body it diverged on is lost (its state is not physical) and the
    others are judged where they lie, not asked to be at rest (the step that diverged
    may have shaken them); with no body named (the whole state not finite), none is."""
    if diverged is not None and not diverged.body:
        return {}
    outside = set(items_outside(loaded, loaded.scenario.workcell.box, run.object_poses()))
    context = run.plant_context
    return {name: name not in outside and (
        name != diverged.body if diverged is not None else
        np.linalg.norm(body.EvalSpatialVelocityInWorld(context).translational()) < AT_REST_SPEED)
        for name, body in run.station.scene.objects.items()}


def _events_happened(run: SimulationRun) -> typing.List[dict]:
    station = run.station.diagram
    if not station.HasSubsystemNamed("scene_events"):
        return []
    events = station.GetSubsystemByName("scene_events")
    return events.happened(events.GetMyContextFromRoot(run.simulator.get_context()))


def _tick_stats(ticks_s: typing.Sequence[float]) -> typing.Dict[str, float]:
    ms = 1e3 * np.asarray(ticks_s or [0.0])
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max()), "count": len(ticks_s)}


def write_report(report: dict, path: Path) -> None:
    """Writes the report as JSON to a new file that is then renamed over `path`, so an
    earlier report is never left half-overwritten."""
    write_text_atomically(Path(path), json.dumps(report, indent=2) + "\n")


def _feature_names(scene: Scene, loaded: LoadedScenario, record) -> typing.Sequence[str]:
    shape = loaded.catalog.types[record.type].shape if record.type else None
    if shape is None or not record.grasp_surface:
        return [f"f{i}" for i in range(len(record.grasp_features))]
    for surface in grasp_surfaces(shape, scene.tool_geometry.cup_diameter):
        if surface.name == record.grasp_surface:
            return list(surface.feature_names)
    return [f"f{i}" for i in range(len(record.grasp_features))]


def _json_number(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no NaN or infinity
    if isinstance(value, tuple):
        return list(value)
    return value

