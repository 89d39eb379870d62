"""The sequencer's plan from one tick to the next (`PickTransitions`): a function of the
plan and of what the sequencer reads at the tick (`SequencerReading`), nothing else.
Choose a target, locate it, approach, seal, depart, place, release, home; put an item
aside or fail its pick where a motion cannot go on (`PickSequencer` is the LeafSystem
that holds the plan and reads its inputs)."""

import dataclasses as dc
import typing

import numpy as np
from pydrake.math import RigidTransform

from ramo_drake.application.cell_items import CellItems
from ramo_drake.application.drop_points import DropPoints
from ramo_drake.application.pick_plan import (RELEASED_OUTSIDE, PickPlan, avoiding, closed,
                                              excluded_now, failed_at, put_aside, stalls,
                                              watch_aim, watch_progress)
from ramo_drake.config.sequencer import SequencerConfig
from ramo_drake.control.limit_stall import DEPART_AT_LIMIT
from ramo_drake.control.memory import ControllerStatus

# The controller's faults at the start of an approach that put its target aside (it is
# tried again once another pick has changed the bin) instead of failing the pick.
DEFERRING_FAULTS = ("no_clear_grasp", "out_of_reach")
# An approach stopped because the arm fell too far behind its trajectory (the target
# moved faster than the motion could follow: a pushed envelope) is put aside like one
# that stalled, and tried again from home towards where the item is then.
LOST_TRACK = "lost_track"


class SequencerReading(typing.NamedTuple):
    """What the sequencer reads at a tick: the time, the controller's status, the item
    the cup holds and the one the pose estimator follows ("": none), every body's pose
    (indexed by body index) and the arm's joint positions and velocities."""

    t: float
    status: ControllerStatus
    held: str
    estimated: str
    X_WB: typing.Sequence[RigidTransform]
    q: np.ndarray
    qdot: np.ndarray


class PickTransitions:
    """The phases of a pick and what moves the plan from one to the next (the paper's
    section V), with the scenario's sequencer settings."""

    def __init__(self, config: SequencerConfig, items: CellItems, drops: DropPoints,
                 types: typing.Mapping[str, str], first: str):
        """`types`: each item's catalog type; `first`: the item picked first ("":
        none named)."""
        self._config = config
        self.items = items
        self._drops = drops
        self._types = dict(types)
        self._shapes, self._bodies = items.shapes, items.bodies
        self._first = first

    def next(self, plan: PickPlan, now: SequencerReading) -> PickPlan:
        """The plan after this tick: `plan`, or a new one."""
        c = self._config
        t, status, held = now.t, now.status, now.held
        if plan.phase == "finished":
            return plan
        if plan.phase == "choose":
            if t < c.start_after:
                return plan
            if len(plan.records) >= c.max_picks or t >= c.time_limit:
                return dc.replace(plan, phase="finished", since=t)
            target = self._choose(plan, now)
            if not target:
                return dc.replace(plan, phase="finished", since=t)
            return dc.replace(plan, phase="locate", target=target, since=t, pick_start=t,
                              first_motion=float("nan"), min_clearance=float("inf"),
                              last_target=target)
        if plan.phase == "locate":  # until the pose estimator reports the new target
            if now.estimated == plan.target:
                return dc.replace(plan, phase="approach", since=t, progress_time=t,
                                  progress_s=0.0)
            if t - plan.since > c.stall_time:  # the cameras do not see it
                return self._close(plan, t, False, "not located by the pose estimator")
            return plan
        if plan.phase == "approach":
            plan = self._watch_motion(plan, now)
            if status.phase == "stopped" and status.fault in DEFERRING_FAULTS:
                # Out of reach where the arm went (a joint stood at its limit): that
                # grasp is not aimed at again.
                if status.fault == "out_of_reach" and plan.aimed[0]:
                    plan = failed_at(plan, status)
                return put_aside(plan, t, status.message)
            if (status.phase == "stopped" and status.fault == LOST_TRACK
                    and stalls(plan, plan.target) < c.max_put_asides):
                return put_aside(plan, t, status.message, stalled=True)
            if status.phase == "stopped":
                return self._close(plan, t, False, status.message or "controller stopped")
            plan = watch_aim(watch_progress(plan, status, t), status)
            still = t - plan.progress_time
            stuck = still > c.stuck_time and status.phase == "approach" \
                and status.binding_rows > 0
            if stuck or still > c.stall_time:
                how = "stuck" if stuck else "stalled"
                outcome = f"{how} in approach at s = {status.s:.2f}"
                plan = failed_at(plan, status)
                if stalls(plan, plan.target) < c.max_put_asides:
                    return put_aside(plan, t, outcome, stalled=True)
                return self._close(plan, t, False, outcome)
            if status.phase == "at_grasp":
                return dc.replace(plan, phase="seal", since=t, sealed_since=float("nan"),
                                  grasp_time=t,
                                  grasp=(status.grasp_surface, status.grasp_features))
            return plan
        if plan.phase == "seal":
            if held == plan.target:
                since = plan.sealed_since if np.isfinite(plan.sealed_since) else t
                if t - since >= c.seal_time:
                    return dc.replace(plan, phase="depart", since=t, depart_start=t,
                                      progress_time=t, progress_s=0.0,
                                      drop=self.drop_point(plan, now))
                return dc.replace(plan, sealed_since=since) if since != plan.sealed_since \
                    else plan
            if t - plan.since >= c.seal_timeout:
                if plan.retries < c.max_retries:  # back home, then approach it again
                    return dc.replace(plan, phase="homing", since=t, retries=plan.retries + 1,
                                      grasp_time=float("nan"), aimed=("", ()))
                return self._close(plan, t, False, "seal failed")
            return plan
        if plan.phase == "depart":
            if held != plan.target:
                return self._failed_depart(plan, now, "lost during depart")
            if status.phase == "stopped" and status.fault == DEPART_AT_LIMIT:
                # The arm cannot lift the item from that grasp: not taken there again.
                return self._failed_depart(avoiding(plan, (plan.grasp,)), now,
                                           status.message)
            if status.phase == "stopped":
                return self._close(plan, t, False, status.message or "controller stopped")
            plan = watch_progress(plan, status, t)
            if t - plan.progress_time > c.stall_time:
                return self._failed_depart(plan, now,
                                           f"stalled in depart at s = {status.s:.2f}")
            if status.phase == "departed":
                if c.place:
                    return dc.replace(plan, phase="place", since=t,
                                      drop=self.place_point(plan, now))
                return dc.replace(plan, phase="release", since=t)
            return plan
        if plan.phase == "place":  # lowered into the box; let go where it stops
            if (held != plan.target or status.phase in ("placed", "stopped")
                    or t - plan.since > c.stall_time):
                return dc.replace(plan, phase="release", since=t)
            return plan
        if plan.phase == "release":
            if t - plan.since >= c.release_time:
                inside = self.items.in_box(now.X_WB, plan.target)
                return self._close(plan, t, inside,
                                    "in the box" if inside else RELEASED_OUTSIDE)
            return plan
        if plan.phase == "homing":  # back to where the approaches start
            if status.phase == "home":  # a retry keeps its target
                return dc.replace(plan, phase="locate" if plan.target else "choose", since=t)
            # Stopped while homing (not in what came before: the controller has taken
            # the "home" command within two ticks): it cannot get home, the run ends.
            if status.phase == "stopped" and t - plan.since > 5 * c.period:
                return dc.replace(plan, phase="finished", since=t, ended=(
                    "the arm could not get home: " + (status.message or "controller stopped")))
            return plan
        raise AssertionError(plan.phase)

    def _watch_motion(self, plan: PickPlan, now: SequencerReading) -> PickPlan:
        """Notes the first motion of the arm and the smallest clearance."""
        first = plan.first_motion
        if not np.isfinite(first) and np.linalg.norm(now.qdot) > 1e-3:
            first = now.t
        clearance = min(plan.min_clearance, now.status.min_clearance)
        if first == plan.first_motion and clearance == plan.min_clearance:
            return plan
        return dc.replace(plan, first_motion=first, min_clearance=clearance)

    def _close(self, plan: PickPlan, t: float, success: bool, outcome: str) -> PickPlan:
        """Closes the pick with its record (`pick_plan.closed`)."""
        return closed(plan, t, success, outcome, self._types.get(plan.target, ""))

    def _failed_depart(self, plan: PickPlan, now: SequencerReading, outcome: str) -> PickPlan:
        """A held item lost or stuck while it is still over the bin falls back into it
        (the cup lets go): it is put aside like an item whose approach stalled, and
        tried again once (`SequencerConfig.max_put_asides`). Elsewhere the pick fails."""
        if (stalls(plan, plan.target) < self._config.max_put_asides
                and self.items.over_bin(now.X_WB, plan.target)):
            return put_aside(plan, now.t, outcome, stalled=True)
        return self._close(plan, now.t, False, outcome)

    def _choose(self, plan: PickPlan, now: SequencerReading) -> str:
        """The scenario's task.target first, if named; then the highest item still in
        the bin, not yet attempted, and not put aside since the last pick. When only
        items put aside since are left, those whose approach stalled are tried once
        more (a second stall fails the pick); an approach that was not started would
        not start in the same bin."""
        first, second = excluded_now(plan)
        return self._highest(now, first) or self._highest(now, second)

    def _highest(self, now: SequencerReading, excluded: typing.AbstractSet[str]) -> str:
        """`CellItems.highest`: the scenario's task.target first, if named."""
        return self.items.highest(now.X_WB, excluded, self._first,
                                   self._config.uncovered_first)

    def drop_point(self, plan: PickPlan, now: SequencerReading) -> typing.Tuple[float, ...]:
        """Where this pick lets go of its held item (`DropPoints.for_item`), over what
        the box holds."""
        return self._drops.for_item(len(plan.records), now.X_WB, self._bodies[plan.target],
                                    self._shapes[plan.target], now.q[-1],
                                    self.items.box_contents(now.X_WB, plan.target))

    def place_point(self, plan: PickPlan, now: SequencerReading) -> typing.Tuple[float, ...]:
        """Where this pick's place lowers the held item to (`DropPoints.place_point`),
        over what the box holds."""
        return self._drops.place_point(now.X_WB, self._bodies[plan.target],
                                       self._shapes[plan.target],
                                       self.items.box_contents(now.X_WB, plan.target))
