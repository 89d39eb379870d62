"""The sequencer's plan (`PickPlan`: phase, target, picks so far, items put aside) and
its changes that need nothing but the plan: a pick closed with its record, an item
put aside, a motion's progress noted."""

import dataclasses as dc
import math
import typing

from ramo_drake.control.memory import ControllerStatus

# How much the path variable s must move to count as progress (see
# SequencerConfig.stall_time).
STALL_PROGRESS = 0.01
# A pick whose item was let go but lay outside the box `release_time` later (the
# report judges it again where the item rests at the end of the run).
RELEASED_OUTSIDE = "released outside the box"


@dc.dataclass(frozen=True)
class PickRecord:
    """What happened to one pick (times in s, distances in m)."""

    object: str
    type: str
    success: bool
    # "in the box", or why not ("seal failed", "lost during depart", a controller fault).
    outcome: str
    grasp_surface: str = ""
    grasp_features: typing.Tuple[float, ...] = ()
    approach_s: float = float("nan")
    depart_s: float = float("nan")
    # From the approach command to the first motion of the arm.
    first_motion_s: float = float("nan")
    min_clearance_m: float = float("inf")
    # Seals retried, and earlier motions of this item that failed (it was put aside: an
    # approach stalled, a depart over the bin stalled or lost it).
    retries: int = 0
    # When the pick began (its target chosen), in simulated time.
    start_s: float = float("nan")


@dc.dataclass(frozen=True)
class PickPlan:
    """The sequencer's state; a new instance at every change."""

    # choose, locate, approach, seal, depart, release, homing, finished
    phase: str = "choose"
    target: str = ""
    since: float = 0.0  # when the phase began
    pick_start: float = 0.0
    first_motion: float = float("nan")
    grasp_time: float = float("nan")
    depart_start: float = float("nan")
    sealed_since: float = float("nan")
    # The last time the motion's path variable had moved by STALL_PROGRESS, and to what.
    progress_time: float = 0.0
    progress_s: float = 0.0
    retries: int = 0
    min_clearance: float = float("inf")
    grasp: typing.Tuple[str, typing.Tuple[float, ...]] = ("", ())
    # Where this pick's depart ends (drop_W), chosen as the depart starts.
    drop: typing.Tuple[float, ...] = ()
    records: typing.Tuple[PickRecord, ...] = ()
    finished: typing.FrozenSet[str] = frozenset()
    # Items put aside: their approach was not started (the controller's fault is one
    # of `pick_transitions.DEFERRING_FAULTS`), or a motion of theirs failed for the
    # first time (an approach stalled, a depart over the bin stalled or lost the
    # item). Per item: the reason, how many picks had been recorded then, how many of
    # its motions failed, and whether the last put-aside was such a failure (not an
    # approach never started).
    # Each is tried again once another pick has changed the bin.
    deferred: typing.Tuple[typing.Tuple[str, str, int, int, bool], ...] = ()
    # Where the approach in progress first aimed (surface name, features), and per
    # item (item, surface name, features) the grasps its failed motions aimed at: an
    # approach that stalled (where it first aimed and where it stood) or stood at a
    # joint's limit, a depart the arm could not lift from there. An approach of the
    # item again aims elsewhere (`grasp_choice.AVOID_DISTANCE`).
    aimed: typing.Tuple[str, typing.Tuple[float, ...]] = ("", ())
    avoided: typing.Tuple[typing.Tuple[str, str, typing.Tuple[float, ...]], ...] = ()
    # The item of the pick in progress, or of the last one while the arm goes home:
    # what the robot's contacts are attributed to.
    last_target: str = ""
    # Why the sequence finished with items left in the bin ("": it did not).
    ended: str = ""

    def __deepcopy__(self, memo):
        return self  # immutable: Drake's copies of the state may share it




def watch_progress(plan: PickPlan, status: ControllerStatus, t: float) -> PickPlan:
    """Notes when the motion's path variable last moved by STALL_PROGRESS (either way:
    the status may still show the previous motion's s when a new one starts); a
    controller that is planning counts as making progress."""
    if status.planning or abs(status.s - plan.progress_s) >= STALL_PROGRESS:
        return dc.replace(plan, progress_time=t, progress_s=status.s)
    return plan


def watch_aim(plan: PickPlan, status: ControllerStatus) -> PickPlan:
    """Notes where the approach aims as the controller first reports it."""
    if plan.aimed[0] or status.phase != "approach" or not status.grasp_surface:
        return plan
    return dc.replace(plan, aimed=(status.grasp_surface, tuple(status.grasp_features)))


def failed_at(plan: PickPlan, status: ControllerStatus) -> PickPlan:
    """The plan with the grasps of an approach that stalled, or stood at a joint's
    limit, where it first aimed and where it stood, to be avoided by the item's next
    approach; the record's grasp is where it stood (it is otherwise set at the
    grasp)."""
    stood = (status.grasp_surface, tuple(status.grasp_features))
    return dc.replace(avoiding(plan, (plan.aimed, stood)), grasp=stood)


def avoiding(plan: PickPlan, grasps) -> PickPlan:
    """The plan with the target's `grasps` ((surface name, features); those without a
    surface left out) to be avoided by its next approach."""
    new = sorted({(plan.target,) + tuple(grasp) for grasp in grasps if grasp[0]})
    return dc.replace(plan, avoided=plan.avoided + tuple(new))


def avoided_grasps(plan: PickPlan) -> typing.Tuple[typing.Tuple[str, typing.Tuple[float, ...]],
                                                     ...]:
    """(surface name, features) of the current target's grasps to avoid (`avoided`)."""
    return tuple((surface, features) for name, surface, features in plan.avoided
                 if name == plan.target and plan.target)


def stalls(plan: PickPlan, name: str) -> int:
    """How many of the item's motions failed so far (it was put aside for them)."""
    return next((count for other, _, _, count, _ in plan.deferred if other == name), 0)


def closed(plan: PickPlan, t: float, success: bool, outcome: str, type_name: str) -> PickPlan:
    """The pick closed with its record (the target of catalog type `type_name`); the
    arm goes home for the next one."""
    end_of_approach = plan.grasp_time if math.isfinite(plan.grasp_time) else t
    depart_s = t - plan.depart_start if math.isfinite(plan.depart_start) else float("nan")
    record = PickRecord(
        object=plan.target, type=type_name, success=success,
        outcome=outcome, grasp_surface=plan.grasp[0], grasp_features=plan.grasp[1],
        approach_s=end_of_approach - plan.pick_start, depart_s=depart_s,
        first_motion_s=plan.first_motion - plan.pick_start,
        min_clearance_m=plan.min_clearance,
        retries=plan.retries + stalls(plan, plan.target), start_s=plan.pick_start)
    return dc.replace(plan, phase="homing", since=t, target="", retries=0, drop=(),
                      depart_start=float("nan"), grasp_time=float("nan"),
                      records=plan.records + (record,),
                      finished=plan.finished | {plan.target}, grasp=("", ()), aimed=("", ()))


def put_aside(plan: PickPlan, t: float, reason: str, stalled: bool = False) -> PickPlan:
    """The target put aside without a record; the arm goes home (the cup off) and the
    next target is chosen."""
    count = stalls(plan, plan.target) + int(stalled)
    deferred = tuple(entry for entry in plan.deferred if entry[0] != plan.target)
    return dc.replace(plan, phase="homing", since=t, target="", retries=0,
                      grasp_time=float("nan"), grasp=("", ()), aimed=("", ()), drop=(),
                      depart_start=float("nan"),
                      deferred=deferred + ((plan.target, reason, len(plan.records), count,
                                            stalled),))


def excluded_now(plan: PickPlan) -> typing.Tuple[typing.FrozenSet[str], typing.FrozenSet[str]]:
    """The items not to choose next: (first choice) those finished and those put aside
    since the last pick; (else) those finished and those put aside since whose
    approach was last not started (it would not start in the same bin: an item that
    had stalled once, taken again and not started, was taken again at once, and again,
    until the time limit)."""
    waiting = {name for name, _, picks, _, _ in plan.deferred if picks == len(plan.records)}
    stalled = {name for name, _, _, _, last_stalled in plan.deferred if last_stalled}
    return frozenset(plan.finished | waiting), frozenset(plan.finished | (waiting - stalled))


def skipped_items(plan: PickPlan) -> typing.Tuple[typing.Tuple[str, str], ...]:
    """(item, reason) of the items put aside and not attempted since."""
    return tuple((name, reason) for name, reason, _, _, _ in plan.deferred
                 if name not in plan.finished and name != plan.target)
