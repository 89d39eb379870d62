"""Systems-level regression tests of the application on the paper's cases and on faults:
a can partly hidden under clutter (the paper's simulation), an envelope close to a
bin wall (its experiment, Fig. 7), a seal that fails once and an item that slips off
the cup while departing; a smoke run of the dense bin; and the worst seeds found in
the evaluations, from `ramo-drake settle` snapshots. Each runs the whole Diagram of a
scenario in `diagrams/`.
"""

import dataclasses as dc

import numpy as np
import pytest

from ramo_drake.application.report import run_pick_and_place
from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario

HIDDEN_CYLINDER = DEFAULT_SCENARIO.parent / "hidden_cylinder.yaml"
ENVELOPE_NEAR_WALL = DEFAULT_SCENARIO.parent / "envelope_near_wall.yaml"
WALL_Y = -0.67  # the bin's -y wall (inner face), next to the envelope


class Watcher:
    """An observer for `run_pick_and_place`: the tool's path in each sequencer phase
    (the latest time it was in it), and an optional fault `inject(watcher, phase, t)`
    that may change the vacuum."""

    def __init__(self, inject=None):
        self.inject = inject
        self.paths = {}
        self.phases = []

    def __call__(self, run, t):
        sequencer = run.diagram.GetSubsystemByName("pick_sequencer")
        root = run.simulator.get_mutable_context()
        phase = sequencer.phase(sequencer.GetMyContextFromRoot(root))
        if not self.phases or self.phases[-1][0] != phase:
            self.phases.append((phase, t))
            self.paths[phase] = []
        self.paths[phase].append(run.tool_pose().translation())
        if self.inject is not None:
            gripper = run.diagram.GetSubsystemByName("suction_gripper")
            self.inject(self, gripper, gripper.GetMyMutableContextFromRoot(root), phase, t)


def _with_picks(path, max_picks):
    loaded = load_scenario(path)
    sequencer = dc.replace(loaded.scenario.sequencer, max_picks=max_picks)
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, sequencer=sequencer))


def _in_box(run, loaded, name):
    from ramo_drake.cell.scene import container_interior

    X_WX, half = container_interior(loaded.scenario.workcell.box)
    p = X_WX.inverse().multiply(run.object_poses()[name].translation())
    return bool(np.all(np.abs(p[:2]) <= half[:2]) and 0 <= p[2] <= 2 * half[2])


def test_can_partly_hidden_under_clutter_is_picked():
    loaded = load_scenario(HIDDEN_CYLINDER)
    report, run = run_pick_and_place(loaded)
    (pick,) = report["picks"]
    assert pick["object"] == "target_can" and pick["success"], pick
    assert _in_box(run, loaded, "target_can")
    # The grasp point slid away from mid-height, out from under the envelope.
    assert abs(pick["grasp_features"]["h"]) > 0.01, pick["grasp_features"]
    robot = ("iiwa::", "suction_tool::")
    assert [c for c in pick["contacts"] if c.startswith(robot)] == []


def _pump_fails_first_seal(watcher, gripper, context, phase, t):
    seals = [p for p, _ in watcher.phases].count("seal")
    gripper.set_vacuum_pressure(context, 0.0 if seals == 1 else 90e3)


@pytest.fixture(scope="module")
def envelope_run():
    """The envelope by the wall, picked after its first seal fails (the pump is off)."""
    watcher = Watcher(_pump_fails_first_seal)
    loaded = load_scenario(ENVELOPE_NEAR_WALL)
    report, run = run_pick_and_place(loaded, observer=watcher)
    return loaded, report, run, watcher


@pytest.mark.xdist_group("envelope_run")
def test_envelope_near_a_wall_is_picked_without_touching_the_wall(envelope_run):
    loaded, report, run, _ = envelope_run
    (pick,) = report["picks"]
    assert pick["object"] == "envelope" and pick["success"], pick
    assert _in_box(run, loaded, "envelope")
    assert [c for c in pick["contacts"] if "wall" in c] == []


@pytest.mark.xdist_group("envelope_run")
def test_depart_first_moves_away_from_the_wall(envelope_run):
    _, _, _, watcher = envelope_run
    path = np.array(watcher.paths["depart"])
    start = path[0]
    # The retreat and the lift take the envelope straight up along the wall; the
    # learned depart then moves it away from the wall before it is at the rim's height
    # (the envelope lies 17 cm below it)...
    away = np.flatnonzero(path[:, 1] - start[1] > 0.01)
    assert len(away) and path[away[0], 2] - start[2] < 0.17, (start, path[away[:1]])
    # ...and while it is still low in the bin (the first 5 cm of rise), the tool never
    # moves towards the wall by more than the first retreat allows: straight out
    # along the cup's axis, which is aligned with the face only to the approach's
    # 1.5 degrees (0.8 mm over the retreat's 3 cm), and followed to a few tenths of a
    # millimetre.
    low = path[path[:, 2] < start[2] + 0.05]
    assert np.min(low[:, 1]) > start[1] - 2e-3


@pytest.mark.xdist_group("envelope_run")
def test_a_released_item_lands_in_the_box(envelope_run):
    loaded, report, run, watcher = envelope_run
    phases = [phase for phase, _ in watcher.phases]
    assert phases.index("depart") < phases.index("place") < phases.index("release")
    assert report["picks"][0]["outcome"] == "in the box"
    assert _in_box(run, loaded, "envelope")


@pytest.mark.xdist_group("envelope_run")
def test_a_held_item_is_placed_low_in_the_box_straight_down_and_the_arm_rises_before_homing(
        envelope_run):
    # Dropped from 27 cm above the rim, items fell 45 cm at 3 m/s and a few bounced out
    # of the box; placed, the envelope (lying flat on the cup) is let go 4 cm above the
    # box's floor, or as low as the tool may go (place_max_depth below the rim).
    from ramo_drake.cell.scene import container_interior

    loaded, _, _, watcher = envelope_run
    config = loaded.scenario.sequencer
    X_WX, half = container_interior(loaded.scenario.workcell.box)
    floor, rim = X_WX.translation()[2], X_WX.translation()[2] + 2 * half[2]
    # Straight down, to the few millimetres the joints' servos lag the command by
    # (up to 6 mm; the item hangs 2 cm or more clear of the walls).
    place = np.array(watcher.paths["place"])
    assert np.max(np.linalg.norm(place[:, :2] - place[0, :2], axis=1)) < 0.01
    released = np.array(watcher.paths["release"])[0]
    lowest = max(floor + 0.01 + config.place_clearance, rim - config.place_max_depth)
    # (The arm comes to rest up to a centimetre past its command as it slows.)
    assert released[2] == pytest.approx(lowest, abs=0.01), (released, lowest)
    # After the release the arm rises back out of the box before it turns home.
    homing = np.array(watcher.paths["homing"])
    out = np.flatnonzero(homing[:, 2] > place[0, 2] - 0.005)
    assert len(out), "the tool never rose back to where the place began"
    assert np.max(np.linalg.norm(homing[:out[0], :2] - released[:2], axis=1)) < 0.01


@pytest.mark.xdist_group("envelope_run")
def test_a_seal_that_fails_once_is_retried(envelope_run):
    _, report, _, watcher = envelope_run
    (pick,) = report["picks"]
    assert pick["retries"] == 1 and pick["success"], pick
    assert [phase for phase, _ in watcher.phases].count("seal") == 2, watcher.phases


def test_an_item_slipping_off_over_the_bin_is_put_aside_and_picked_after_the_next():
    loaded = _with_picks(ENVELOPE_NEAR_WALL, 2)
    loaded = dc.replace(loaded, scenario=dc.replace(loaded.scenario, sequencer=dc.replace(
        loaded.scenario.sequencer, time_limit=60.0)))
    departs = []

    def leak_during_first_depart(watcher, gripper, context, phase, t):
        if phase == "depart" and not departs:
            departs.append(t)
        leaking = departs and phase == "depart" and t > departs[0] + 1.0 and len(
            [p for p, _ in watcher.phases if p == "depart"]) == 1
        gripper.set_vacuum_pressure(context, 0.0 if leaking else 90e3)

    report, run = run_pick_and_place(loaded, observer=Watcher(leak_during_first_depart))
    # The envelope fell back into the bin 1 s into its depart: put aside, no record.
    # Another item is taken, then the envelope again, its failed depart counted.
    first, second = report["picks"]
    assert first["object"] != "envelope" and first["success"], first
    assert second["object"] == "envelope" and second["success"], second
    assert second["retries"] == 1, second
    assert _in_box(run, loaded, "envelope")


def test_the_dense_bin_settles_twelve_items_in_the_bin_and_its_first_pick_is_in_the_box():
    # A smoke run of diagrams/dense_bin.yaml, seed 0: the clutter dropped and settled
    # (`ramo-drake settle`'s snapshot), then the first pick from the snapshot.
    from ramo_drake.cell.scene import container_interior, items_not_in_bin
    from ramo_drake.cell.simulation import settle

    loaded = load_scenario(DEFAULT_SCENARIO.parent / "dense_bin.yaml")
    assert loaded.scenario.sequencer.max_picks >= 12
    snapshot = settle(loaded)
    objects = snapshot.scenario.objects
    assert len(objects) == 12
    assert {o.type for o in objects} == {"can", "parcel", "envelope", "ball"}
    poses = {o.name: o.X_WO.GetDeterministicValue() for o in objects}
    # Settled: every item within the bin's footprint, none fallen out of it.
    X_WI, half = container_interior(loaded.scenario.workcell.bin)
    for name, X_WO in poses.items():
        p = X_WI.inverse().multiply(X_WO.translation())
        assert np.all(np.abs(p[:2]) < half[:2]) and 0 < p[2] < 2 * half[2], name
    assert len(items_not_in_bin(snapshot, poses)) <= 2  # a few may lean over a wall

    # (Settled already: the first pick starts at once.)
    snapshot = dc.replace(snapshot, scenario=dc.replace(snapshot.scenario, sequencer=dc.replace(
        snapshot.scenario.sequencer, max_picks=1, start_after=0.0)))
    report, run = run_pick_and_place(snapshot)
    (pick,) = report["picks"]
    assert report["summary"]["items"] == 12
    assert pick["success"] and _in_box(run, snapshot, pick["object"]), pick
    assert pick["arm_tool_contacts"] == 0, pick["contacts"]


CASES = DEFAULT_SCENARIO.parent / "cases"


def _first_pick(path, target):
    """The scene of a `ramo-drake settle` snapshot, one pick of `target`."""
    loaded = _with_picks(path, 1)
    task = dc.replace(loaded.scenario.task, target=target)
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, task=task))


def test_a_can_taken_by_its_side_beside_a_parcel_keeps_the_cup_off_the_parcel():
    # Seed 338 of the default scenario: can_2 lies beside parcel_4 and is taken by its
    # side. With the grasp pose 5 mm clear of the cloud the cup's rim came down on the
    # parcel's edge, which reaches up to 3.5 mm beyond its outermost points at 5 mm
    # spacing, and pressed it with 3 N; 8 mm clear, the rim stays off it.
    loaded = _first_pick(CASES / "seed_338_settled.yaml", "can_2")
    report, run = run_pick_and_place(loaded)
    (pick,) = report["picks"]
    assert pick["object"] == "can_2" and pick["success"], pick
    assert pick["grasp_surface"] == "side"
    assert pick["arm_tool_contacts"] == 0, pick["contacts"]


def test_a_can_leaning_into_a_corner_of_the_bin_is_taken_by_its_side():
    # Seed 230 of the default scenario: can_3 leans 38 degrees into the bin's +x, -y
    # corner, its bottom cap facing the corner. Aimed at that cap (the surface facing
    # up most squarely), the tube crossed both walls and the approach stalled at s =
    # 0.34; its side is as far from vertical and clear.
    loaded = _first_pick(CASES / "seed_230_settled.yaml", "can_3")
    report, run = run_pick_and_place(loaded)
    (pick,) = report["picks"]
    assert pick["grasp_surface"] == "side", pick
    assert pick["success"], pick
    assert pick["arm_tool_contacts"] == 0, pick["contacts"]


def test_a_depart_that_swings_the_wrist_past_its_limit_spins_the_cup_instead():
    # Seed 221: can_1 taken by its side with the last joint at +27 degrees; holding the
    # cup's spin over the half-turn swing to the box took that joint to its limit (173
    # degrees, with the margin) at s = 0.89, and the depart stalled there.
    loaded = _first_pick(CASES / "seed_221_settled.yaml", "can_1")
    wrist = []

    def watch(run, t):
        plant = run.station.scene.plant
        wrist.append(plant.GetPositions(run.plant_context, run.station.scene.robot)[-1])

    report, run = run_pick_and_place(loaded, observer=watch)
    (pick,) = report["picks"]
    assert pick["success"], pick
    assert np.degrees(np.abs(wrist)).max() < 160.0


def test_an_item_the_arm_cannot_take_is_put_aside_at_the_joint_limit_not_by_the_watchdog():
    # Seed 315: ball_3 lies between two items by the bin's wall on the robot's side. Its
    # clear grasp points need the cup tilted 45 degrees towards the robot, which folds
    # the elbow past its limit: the approach stood at s = 0.77 until the sequencer's
    # watchdog put it aside, 5 s later, and the next pick started at 14.3 s. Now the
    # controller stops it half a second after the path stops at the limit, saying why.
    # (The run ends at 10 s, in the next pick.)
    loaded = _first_pick(CASES / "seed_315_settled.yaml", "ball_3")
    loaded = dc.replace(loaded, scenario=dc.replace(loaded.scenario, sequencer=dc.replace(
        loaded.scenario.sequencer, time_limit=10.0)))
    report, run = run_pick_and_place(loaded)
    (pick,) = report["picks"]
    assert pick["object"] != "ball_3" and pick["start_s"] < 10.0, pick
    reasons = {entry["object"]: entry["reason"]
               for entry in report["summary"]["not_attempted"]}
    assert "target out of reach: joint 4 stands at its limit" in reasons["ball_3"], reasons


def _first_pick_until(path, target, time_limit):
    loaded = _first_pick(path, target)
    return dc.replace(loaded, scenario=dc.replace(loaded.scenario, sequencer=dc.replace(
        loaded.scenario.sequencer, time_limit=time_limit)))


def _skipped(report):
    return {entry["object"]: entry["reason"] for entry in report["summary"]["not_attempted"]}


def test_a_contact_a_joint_limit_stops_just_short_of_the_item_seals_across_the_gap():
    # Seed 371, after its first pick: parcel_1 is taken by its -x face with the elbow
    # on its limit. The contact's rates could bring the cup no nearer than 1.5 mm;
    # waiting for the 1 mm it asked, it stood there until the watchdog, twice. Within
    # the lip's reach, the contact ends there and the cup seals.
    loaded = _first_pick(CASES / "seed_371_after_1_pick.yaml", "parcel_1")
    report, run = run_pick_and_place(loaded)
    (pick,) = report["picks"]
    assert pick["object"] == "parcel_1" and pick["success"], pick
    assert pick["retries"] == 0 and pick["approach_s"] < 6.0, pick
    assert pick["arm_tool_contacts"] == 0, pick["contacts"]
    assert _in_box(run, loaded, "parcel_1")


def test_an_approach_its_clearance_rows_hold_still_is_given_up_before_the_watchdog():
    # Seed 371, after its first two picks: envelope_3's approach crept to s = 0.81
    # against two binding clearance rows, 2 mm from the clutter, and stood there until
    # the watchdog, 5 s later; taken again, it aimed at the same grasp and stood there
    # again. Now it is given up a second after it stops (the run ends at 6 s, before
    # the watchdog could have), and its next approach is to aim elsewhere.
    loaded = _first_pick_until(CASES / "seed_371_after_2_picks.yaml", "envelope_3", 6.0)
    report, _ = run_pick_and_place(loaded)
    assert _skipped(report)["envelope_3"].startswith("stuck in approach at s = 0.8"), report


def test_an_approach_a_joint_limit_keeps_from_its_end_is_put_aside_at_once():
    # Seed 388, after its first two picks: envelope_3's approach reached s = 1 with
    # the elbow on its limit, the tool a centimetre off its end, and stood there until
    # the watchdog, twice. Now it is put aside as out of reach half a second later
    # (the run ends at 6 s), and taken again elsewhere after the next pick.
    loaded = _first_pick_until(CASES / "seed_388_after_2_picks.yaml", "envelope_3", 6.0)
    report, _ = run_pick_and_place(loaded)
    assert "joint 4 stands at its limit at s = 1.00" in _skipped(report)["envelope_3"], report


def test_an_envelope_with_another_lying_on_it_is_taken_after_that_one():
    # Seed 302: envelope_3 is the highest item, but envelope_4 lies across it. Taken
    # first, envelope_3 dragged envelope_4 along as the depart lifted it, and stalled
    # at s = 0.01. Now the one on top goes first, and the one it lay on stays where it
    # was, clear to be taken next.
    loaded = _with_picks(CASES / "seed_302_settled.yaml", 1)
    before = {item.name: np.array(item.X_WO.translation)
              for item in loaded.scenario.objects}
    report, run = run_pick_and_place(loaded)
    (first,) = report["picks"]
    assert first["object"] == "envelope_4" and first["success"], first
    assert first["arm_tool_contacts"] == 0, first["contacts"]
    assert _in_box(run, loaded, "envelope_4")
    # (Relieved of envelope_4's weight it settles flatter, a centimetre lower.)
    moved = run.object_poses()["envelope_3"].translation() - before["envelope_3"]
    assert np.linalg.norm(moved[:2]) < 0.01, moved


def test_a_ball_rolling_under_the_cup_by_a_wall_keeps_the_tube_off_the_wall():
    # Seed 388: ball_4 lies by the bin's -y wall. As the cup pressed on it, it rolled,
    # and its cap, turning with the ball's frame, tilted the tube 11 degrees onto the
    # wall's rim. A ball's grasp now goes where the ball goes, not as it turns.
    loaded = _with_picks(CASES / "seed_388_settled.yaml", 1)
    report, run = run_pick_and_place(loaded)
    (first,) = report["picks"]
    assert first["object"] == "ball_4" and first["success"], first
    assert first["arm_tool_contacts"] == 0, first["contacts"]
    assert _in_box(run, loaded, "ball_4")


def test_the_baselines_depart_lifts_a_parcel_out_from_among_its_neighbours():
    # Seed 327: parcel_0, lifted from between its neighbours, cannot rise without
    # coming nearer them. The baseline found no depart path in 50,000 checks: its held
    # item could not come nearer, and RRTConnect's steps of 2.8 rad (OMPL's own range)
    # never grew a tree out of the pocket the arm started in. Now the held item may
    # touch within `planning_held_contact_lift` of the start, in steps of 0.5 rad.
    loaded = _first_pick(CASES / "seed_327_settled.yaml", "parcel_0")
    controller = dc.replace(loaded.scenario.controller, kind="sense_plan_act")
    loaded = dc.replace(loaded, scenario=dc.replace(loaded.scenario, controller=controller))
    report, run = run_pick_and_place(loaded)
    (pick,) = report["picks"]
    assert pick["object"] == "parcel_0" and pick["success"], pick
    assert _in_box(run, loaded, "parcel_0")
    assert pick["arm_tool_contacts"] == 0, pick["contacts"]


def test_a_target_pushed_in_its_approach_keeps_the_arm_off_the_walls_and_the_run_goes_on():
    # Push scene, seed 329: envelope_1, the first target, was pushed against the bin's
    # -x wall during its approach. The wall's points beside it were cut from the field
    # with it, the cup went onto the wall, and homing from the pressed command blocked
    # the arm: the run ended with 4 items never attempted. Now the wall stays in the
    # field and homing starts from where the arm is. Since 5a57ee5 envelope_1 is put
    # aside at first (at the grasps the arm reaches, its links would touch the
    # clutter); envelope_2's approach stalls and ball_4 is picked. The scene's second
    # push comes in the third approach, envelope_1's again: pushed 6.5 cm, it is put
    # aside stuck, with no contact, and the next item, can_0, is put in the box.
    from ramo_drake.config.scenario import with_seed

    loaded = with_seed(_with_picks(DEFAULT_SCENARIO.parent / "dynamic" / "push.yaml", 2), 329)
    report, run = run_pick_and_place(loaded)
    summary = report["summary"]
    pushed = [event for event in summary["events"] if event["event"] == "Push"]
    assert pushed and pushed[0]["items"] == ["envelope_1"], summary["events"]
    assert summary["arm_tool_contacts"] == 0, (report["picks"], summary["not_attempted"])
    assert not any("could not get home" in entry["reason"]
                   for entry in summary["not_attempted"]), summary["not_attempted"]
    after = [pick for pick in report["picks"] if pick["start_s"] > pushed[0]["start_s"]]
    assert after and all(pick["success"] for pick in after), report["picks"]
    assert all(_in_box(run, loaded, pick["object"]) for pick in after)
