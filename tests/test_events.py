"""Scripted scene events: each does what it says in the plant and in the point cloud,
starts at its trigger, and bad event fields are refused naming the field."""

import dataclasses as dc

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed

from ramo_drake.application.report import run_pick_and_place
from ramo_drake.cell.events import MotionPhase, SceneEvents
from ramo_drake.cell.intruder import intruder_park
from ramo_drake.cell.scene import items_not_in_bin
from ramo_drake.cell.simulation import build_simulation
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.events import (Drop, EventTrigger, Intrusion, Push, SceneEventConfig,
                                      Shift)
from ramo_drake.config.scenario import check_scenario, load_scenario
from ramo_drake.perception.sources import GeometryPointCloudSource


def _with_events(loaded, events):
    return check_scenario(dc.replace(loaded.scenario, events=events), source="test",
                          base_dir=loaded.base_dir)


@pytest.fixture(scope="module")
def approach_scenario():
    return load_scenario("diagrams/approach.yaml")


class _Run:
    """A station run with the arm at home, and the cloud the sampled-geometry source
    would give at any moment."""

    def __init__(self, loaded):
        self.run = build_simulation(loaded)
        self.run.simulator.set_target_realtime_rate(0.0)
        self.run.simulator.Initialize()
        scene = self.run.station.scene
        self.scene = scene
        self.source = GeometryPointCloudSource(scene, loaded, loaded.scenario.perception)
        self.source_context = self.source.CreateDefaultContext()

    def advance_to(self, t):
        self.run.advance_to(t)

    def cloud(self):
        poses = self.run.station.diagram.GetOutputPort("body_poses").Eval(
            self.run.station.diagram.GetMyContextFromRoot(self.run.simulator.get_context()))
        self.source.body_poses_input.FixValue(self.source_context, poses)
        return self.source._measure_now(self.source_context, np.random.default_rng(0))

    def position(self, body):
        return body.EvalPoseInWorld(self.run.plant_context).translation()


@pytest.fixture(scope="module")
def timed_events(approach_scenario):
    """The approach scene with a push of its can at 0.3 s, a can dropped from 0.2 s
    and an intrusion from 0.1 s, recorded at a few moments."""
    name = approach_scenario.scenario.objects[0].name
    loaded = _with_events(approach_scenario, [
        SceneEventConfig(at=EventTrigger(time=[0.3]),
                         event=Push(item=name, distance=[0.05], heading_deg=[90.0])),
        SceneEventConfig(at=EventTrigger(time=[0.2]), event=Drop(type="can")),
        SceneEventConfig(at=EventTrigger(time=[0.1]),
                         event=Intrusion(aim="random", height=[0.1], dwell=[1.0]))])
    run = _Run(loaded)
    scene = run.scene
    can, dropped = scene.objects[name], scene.objects["dropped_can"]
    seen = {}
    for t in (0.05, 1.25, 7.5):
        run.advance_to(t)
        seen[t] = dict(can=run.position(can), dropped=run.position(dropped),
                       hand=run.position(scene.intruder), cloud=run.cloud(),
                       poses=run.run.object_poses())
    return loaded, seen


def test_a_push_moves_its_item_by_its_distance_along_its_heading(timed_events):
    _, seen = timed_events
    moved = seen[7.5]["can"] - seen[0.05]["can"]
    # Heading 90 degrees in the bin's frame (aligned with the world's): +y.
    assert moved[1] == pytest.approx(0.05, abs=0.015)
    assert abs(moved[0]) < 0.01 and abs(moved[2]) < 0.005


def test_a_dropped_item_waits_outside_the_cloud_then_lands_in_the_bin(timed_events):
    loaded, seen = timed_events
    before, after = seen[0.05], seen[7.5]
    assert "dropped_can" in items_not_in_bin(loaded, before["poses"])
    assert before["dropped"][2] < 0.1  # on the cell floor
    # Across the bin from the robot (at the origin; the bin's far wall at y = -0.685).
    assert before["dropped"][1] < -0.685 - 0.3 and abs(before["dropped"][0]) < 0.05
    assert "dropped_can" not in items_not_in_bin(loaded, after["poses"])
    # Let go away from the arm, which waits at home over the bin's near (+y) wall.
    assert after["dropped"][1] < -0.52, after["dropped"]

    def near(cloud, p, radius):
        return np.sum(np.linalg.norm(cloud - p[:, None], axis=0) < radius)

    assert near(before["cloud"], before["dropped"], 0.05) == 0
    assert near(after["cloud"], after["dropped"], 0.05) > 20


def test_an_intruder_reaches_into_the_cloud_and_leaves_it(timed_events):
    loaded, seen = timed_events
    park = intruder_park(loaded)[:3]
    rim = loaded.scenario.workcell.bin.floor_thickness + loaded.scenario.workcell.bin.inner_size[2]
    assert np.linalg.norm(seen[0.05]["hand"] - park) < 0.01
    # Mid-dwell: 10 cm above the rim, over the bin, and seen there.
    hand = seen[1.25]["hand"]
    assert hand[2] == pytest.approx(rim + 0.1, abs=0.01)
    assert abs(hand[0]) < 0.2 and abs(hand[1] + 0.52) < 0.15
    cloud = seen[1.25]["cloud"]
    assert np.sum(np.linalg.norm(cloud - hand[:, None], axis=0) < 0.06) > 20
    assert np.linalg.norm(seen[7.5]["hand"] - park) < 0.01
    assert np.sum(np.linalg.norm(seen[7.5]["cloud"] - hand[:, None], axis=0) < 0.06) == 0


def test_a_shift_moves_everything_in_the_bin_together(approach_scenario):
    loaded = _with_events(approach_scenario, [SceneEventConfig(
        at=EventTrigger(time=[0.2]), event=Shift(distance=[0.03], heading_deg=[180.0]))])
    run = _Run(loaded)
    run.advance_to(0.1)
    before = {name: X.translation() for name, X in run.run.object_poses().items()}
    run.advance_to(1.5)
    for name, X in run.run.object_poses().items():
        moved = X.translation() - before[name]
        assert moved[0] == pytest.approx(-0.03, abs=0.01), name


def test_a_motion_trigger_waits_for_its_motion_and_pick(approach_scenario):
    """A push at s = 0.5 of the second approach starts then, on the pick's target."""
    name = approach_scenario.scenario.objects[0].name
    loaded = _with_events(approach_scenario, [SceneEventConfig(
        at=EventTrigger(motion="approach", s=[0.5], pick=2), event=Push(item="target"))])
    run = build_simulation(loaded)
    events: SceneEvents = run.station.diagram.GetSubsystemByName("scene_events")
    context = events.GetMyMutableContextFromRoot(run.simulator.get_mutable_context())
    port = events.motion_phase_input
    state = lambda: context.get_abstract_state(0).get_value()  # noqa: E731
    run.simulator.Initialize()
    t = 0.0
    for motion, s, due in (("approach", 0.9, False), ("depart", 0.5, False),
                           ("approach", 0.4, False), ("approach", 0.6, True)):
        port.FixValue(context, MotionPhase(motion=motion, s=s, target=name))
        t += 0.01
        run.simulator.AdvanceTo(t)
        assert (state().started[0] is not None) == due, (motion, s)
    assert state().started[0].bodies == (int(run.station.scene.objects[name].index()),)


@pytest.mark.parametrize("event, at, message", [
    (Push(item="target"), EventTrigger(time=[1.0]), "needs a pick in progress"),
    (Push(item="nothing"), EventTrigger(time=[1.0]), "no item 'nothing'"),
    (Push(distance=[0.08, 0.03]), EventTrigger(motion="approach"), "lo <= hi"),
    (Shift(distance=[0.0]), EventTrigger(time=[1.0]), "positive distances"),
    (Drop(type="anvil"), EventTrigger(time=[1.0]), "unknown object type 'anvil'"),
    (Drop(release_height=[0.7]), EventTrigger(time=[1.0]), "release_height"),
    (Intrusion(aim="somewhere"), EventTrigger(motion="approach"), "aim"),
    (Intrusion(), EventTrigger(motion="homing"), "at.motion"),
    (Intrusion(aim="random"), EventTrigger(motion="approach", s=[1.5]), "at.s"),
])
def test_bad_events_are_refused_naming_the_field(approach_scenario, event, at, message):
    with pytest.raises(RamoInputError, match="events\\[0\\]") as error:
        _with_events(approach_scenario, [SceneEventConfig(at=at, event=event)])
    assert message in str(error.value)


def test_an_unknown_event_tag_is_refused(tmp_path):
    text = open("diagrams/dynamic/push.yaml").read().replace("!Push", "!Shove")
    path = tmp_path / "shove.yaml"
    path.write_text(text)
    with pytest.raises(RamoInputError, match="unknown type tag '!Shove'"):
        load_scenario(path)


@pytest.mark.parametrize("name", ["push", "drop", "intrusion", "shift"])
def test_the_dynamic_scenarios_are_the_default_one_with_events(name, default_scenario):
    """...and, where people or items come in above the bin, the separation from them."""
    loaded = load_scenario(f"diagrams/dynamic/{name}.yaml")
    assert loaded.scenario.events
    separation = loaded.scenario.controller.separation_above_rim
    assert separation == (0.03 if name in ("intrusion", "drop") else 0.0)
    plain = dc.replace(loaded.scenario, events=[], controller=dc.replace(
        loaded.scenario.controller, separation_above_rim=0.0))
    # (Drake's config structs compare by identity: compare what they write.)
    assert yaml_dump_typed(plain) == yaml_dump_typed(default_scenario.scenario)


@pytest.fixture(scope="module")
def hand_over_the_can(approach_scenario):
    """The approach scene's can picked and placed, while a hand reaches to 5 cm above
    the bin's rim over it as the approach starts and stays there for a second."""
    loaded = _with_events(approach_scenario, [SceneEventConfig(
        at=EventTrigger(motion="approach", s=[0.0]),
        event=Intrusion(aim="target", height=[0.05], dwell=[1.0]))])
    scenario = dc.replace(loaded.scenario, task=dc.replace(loaded.scenario.task,
                                                           command="pick_and_place", target=""),
                          sequencer=dc.replace(loaded.scenario.sequencer, time_limit=40.0))
    return check_scenario(scenario, source="test", base_dir=loaded.base_dir)


def _report(loaded, kind):
    scenario = dc.replace(loaded.scenario,
                          controller=dc.replace(loaded.scenario.controller, kind=kind))
    report, _ = run_pick_and_place(check_scenario(scenario, source="test",
                                                  base_dir=loaded.base_dir))
    return report


@pytest.mark.xdist_group("intrusion")
def test_an_intrusion_during_a_reactive_approach_keeps_its_distance(hand_over_the_can):
    report = _report(hand_over_the_can, "reactive")
    summary = report["summary"]
    assert summary["intruder_clearance_m"] >= 0.03
    assert summary["intruder_contacts"] == 0 and summary["arm_tool_contacts"] == 0
    assert summary["picked"] == 1, report["picks"]
    (event,) = summary["events"]
    # It started as the approach did (at s = 0).
    assert event["event"] == "Intrusion"
    assert event["start_s"] == pytest.approx(report["picks"][0]["start_s"], abs=0.05)


@pytest.mark.xdist_group("intrusion")
def test_the_same_intrusion_during_a_planned_approach_is_a_contact_or_a_stop(
        hand_over_the_can):
    report = _report(hand_over_the_can, "sense_plan_act")
    summary = report["summary"]
    stopped = any("blocked" in p["outcome"] or "stopped" in p["outcome"]
                  for p in report["picks"])
    assert summary["intruder_contacts"] > 0 or stopped, report["picks"]
    assert summary["intruder_clearance_m"] < 0.03
