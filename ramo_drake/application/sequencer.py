"""The application's sequencing (the paper's section V): choose a target, approach it
reactively, touch it, seal the cup, depart to the box, place, release, and again, until
the bin is empty, a pick limit or a time limit; with recovery from a failed seal,
a lost item and an unreachable target.

`PickSequencer` is a LeafSystem whose plan (phase, target, the picks so far) is
abstract state, updated by a periodic event; it commands the reactive controller
and the suction cup and reports every pick.
"""

import dataclasses as dc
import typing

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ramo_drake.application.cell_items import CellItems
from ramo_drake.application.drop_points import DropPoints
from ramo_drake.application.pick_plan import (RELEASED_OUTSIDE, PickPlan, closed, excluded_now,
                                              put_aside, skipped_items, stalls, watch_progress)
from ramo_drake.cell.scene import Scene
from ramo_drake.config.sequencer import SequencerConfig
from ramo_drake.control.depart_plan import DepartSpin
from ramo_drake.control.limit_stall import DEPART_AT_LIMIT
from ramo_drake.control.memory import ControllerStatus

# The controller's faults at the start of an approach that put its target aside (it is
# tried again once another pick has changed the bin) instead of failing the pick.
DEFERRING_FAULTS = ("no_clear_grasp", "out_of_reach")
# An approach stopped because the arm fell too far behind its trajectory (the target
# moved faster than the motion could follow: a pushed envelope) is put aside like one
# that stalled, and tried again from home towards where the item is then.
LOST_TRACK = "lost_track"


class PickSequencer(LeafSystem):
    """Sequences pick and place over the items in the bin.

    .. pydrake_system::

        name: pick_sequencer
        input_ports:
        - controller_status
        - robot_state
        - seal
        - held_object
        - estimated_object
        - body_poses
        output_ports:
        - task_command
        - suction_on
        - drop_W
        - target_object
        - report
        - skipped
        - done

    ``task_command`` and ``target_object`` (str) go to the reactive controller and
    the pose estimator, ``suction_on`` (1-vector) to the suction gripper, ``drop_W``
    (3-vector) to the controller: where this pick's depart ends, the scenario's
    `drop_offsets` in turn, and then where its place lowers the item to;
    ``report`` is the tuple of `PickRecord`s so far, ``skipped`` the (item, reason)
    pairs of the items put aside and not attempted since (no clear grasp, out of
    reach), and ``done`` (1-vector) is 1 once the bin is empty or a limit is reached.
    """

    def __init__(self, scene: Scene, loaded, config: typing.Optional[SequencerConfig] = None,
                 depart_spin: typing.Optional[DepartSpin] = None):
        config = config if config is not None else SequencerConfig()
        depart_spin = depart_spin if depart_spin is not None else DepartSpin(0.0, 0.0)
        super().__init__()
        self.set_name("pick_sequencer")
        self._config = config
        self._scene = scene
        self._types = dict(scene.object_types)
        self._items = CellItems(scene, loaded)
        self._shapes, self._bodies = self._items.shapes, self._items.bodies
        self._first = loaded.scenario.task.target  # picked first when named
        nq = scene.plant.num_positions(scene.robot)
        self._nq = nq
        self.controller_status_input = self.DeclareAbstractInputPort(
            "controller_status", Value(ControllerStatus()))
        self.robot_state_input = self.DeclareVectorInputPort("robot_state", 2 * nq)
        self.seal_input = self.DeclareVectorInputPort("seal", 1)
        self.held_object_input = self.DeclareAbstractInputPort("held_object", Value(""))
        self.estimated_object_input = self.DeclareAbstractInputPort("estimated_object",
                                                                    Value(""))
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", Value([RigidTransform()] * scene.plant.num_bodies()))
        self._plan = self.DeclareAbstractState(Value(PickPlan()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._update)
        plan = {self.abstract_state_ticket(self._plan)}
        self.task_command_output = self.DeclareAbstractOutputPort(
            "task_command", lambda: Value("hold"), self._calc_command, plan)
        self.suction_on_output = self.DeclareVectorOutputPort(
            "suction_on", 1, self._calc_suction, plan)
        self._drops = DropPoints(scene, loaded, config, depart_spin)
        self.drop_output = self.DeclareVectorOutputPort("drop_W", 3, self._calc_drop, plan)
        self.target_object_output = self.DeclareAbstractOutputPort(
            "target_object", lambda: Value(""), self._calc_target, plan)
        self.report_output = self.DeclareAbstractOutputPort(
            "report", lambda: AbstractValue.Make(()), self._calc_report, plan)
        self.skipped_output = self.DeclareAbstractOutputPort(
            "skipped", lambda: AbstractValue.Make(()), self._calc_skipped, plan)
        self.done_output = self.DeclareVectorOutputPort("done", 1, self._calc_done, plan)

    # ------------------------------------------------------------------ the plan

    def _update(self, context: Context, state: State) -> None:
        plan: PickPlan = context.get_abstract_state(self._plan).get_value()
        new = self._next(context, plan)
        if new is not plan:
            state.get_mutable_abstract_state(self._plan).set_value(new)

    def _next(self, context: Context, plan: PickPlan) -> PickPlan:
        c = self._config
        t = context.get_time()
        status: ControllerStatus = self.controller_status_input.Eval(context)
        held = self.held_object_input.Eval(context)
        if plan.phase == "finished":
            return plan
        if plan.phase == "choose":
            if t < c.start_after:
                return plan
            if len(plan.records) >= c.max_picks or t >= c.time_limit:
                return dc.replace(plan, phase="finished", since=t)
            target = self._choose(context, plan)
            if not target:
                return dc.replace(plan, phase="finished", since=t)
            return dc.replace(plan, phase="locate", target=target, since=t, pick_start=t,
                              first_motion=float("nan"), min_clearance=float("inf"),
                              last_target=target)
        if plan.phase == "locate":  # until the pose estimator reports the new target
            if self.estimated_object_input.Eval(context) == plan.target:
                return dc.replace(plan, phase="approach", since=t, progress_time=t,
                                  progress_s=0.0)
            if t - plan.since > c.stall_time:  # the cameras do not see it
                return self._close(plan, t, False, "not located by the pose estimator")
            return plan
        if plan.phase == "approach":
            plan = self._watch_motion(context, plan, status, t)
            if status.phase == "stopped" and status.fault in DEFERRING_FAULTS:
                return put_aside(plan, t, status.message)
            if (status.phase == "stopped" and status.fault == LOST_TRACK
                    and stalls(plan, plan.target) < c.max_put_asides):
                return put_aside(plan, t, status.message, stalled=True)
            if status.phase == "stopped":
                return self._close(plan, t, False, status.message or "controller stopped")
            plan = watch_progress(plan, status, t)
            if t - plan.progress_time > c.stall_time:
                outcome = f"stalled in approach at s = {status.s:.2f}"
                # Where it was aiming (the record's grasp is otherwise set at the grasp).
                plan = dc.replace(plan, grasp=(status.grasp_surface, status.grasp_features))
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
                                      drop=self._drop_point(context, plan))
                return dc.replace(plan, sealed_since=since) if since != plan.sealed_since \
                    else plan
            if t - plan.since >= c.seal_timeout:
                if plan.retries < c.max_retries:  # back home, then approach it again
                    return dc.replace(plan, phase="homing", since=t, retries=plan.retries + 1,
                                      grasp_time=float("nan"))
                return self._close(plan, t, False, "seal failed")
            return plan
        if plan.phase == "depart":
            if held != plan.target:
                return self._failed_depart(context, plan, t, "lost during depart")
            if status.phase == "stopped" and status.fault == DEPART_AT_LIMIT:
                return self._failed_depart(context, plan, t, status.message)
            if status.phase == "stopped":
                return self._close(plan, t, False, status.message or "controller stopped")
            plan = watch_progress(plan, status, t)
            if t - plan.progress_time > c.stall_time:
                return self._failed_depart(context, plan, t,
                                           f"stalled in depart at s = {status.s:.2f}")
            if status.phase == "departed":
                if c.place:
                    return dc.replace(plan, phase="place", since=t,
                                      drop=self._place_point(context, plan))
                return dc.replace(plan, phase="release", since=t)
            return plan
        if plan.phase == "place":  # lowered into the box; let go where it stops
            if (held != plan.target or status.phase in ("placed", "stopped")
                    or t - plan.since > c.stall_time):
                return dc.replace(plan, phase="release", since=t)
            return plan
        if plan.phase == "release":
            if t - plan.since >= c.release_time:
                inside = self._in_box(context, plan.target)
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

    def _watch_motion(self, context, plan: PickPlan, status: ControllerStatus, t: float) -> PickPlan:
        """Notes the first motion of the arm and the smallest clearance."""
        first = plan.first_motion
        if not np.isfinite(first):
            qdot = self.robot_state_input.Eval(context)[self._nq:]
            if np.linalg.norm(qdot) > 1e-3:
                first = t
        clearance = min(plan.min_clearance, status.min_clearance)
        if first == plan.first_motion and clearance == plan.min_clearance:
            return plan
        return dc.replace(plan, first_motion=first, min_clearance=clearance)

    def _close(self, plan: PickPlan, t: float, success: bool, outcome: str) -> PickPlan:
        """Closes the pick with its record (`pick_plan.closed`)."""
        return closed(plan, t, success, outcome, self._types.get(plan.target, ""))

    def _failed_depart(self, context: Context, plan: PickPlan, t: float, outcome: str) -> PickPlan:
        """A held item lost or stuck while it is still over the bin falls back into it
        (the cup lets go): it is put aside like an item whose approach stalled, and
        tried again once (`SequencerConfig.max_put_asides`). Elsewhere the pick fails."""
        if (stalls(plan, plan.target) < self._config.max_put_asides
                and self._over_bin(context, plan.target)):
            return put_aside(plan, t, outcome, stalled=True)
        return self._close(plan, t, False, outcome)

    def _choose(self, context: Context, plan: PickPlan) -> str:
        """The scenario's task.target first, if named; then the highest item still in
        the bin, not yet attempted, and not put aside since the last pick. When only
        items put aside since are left, those whose approach stalled are tried once
        more (a second stall fails the pick); an approach that was not started would
        not start in the same bin."""
        first, second = excluded_now(plan)
        return self._highest(context, first) or self._highest(context, second)

    def _highest(self, context: Context, excluded: typing.AbstractSet[str]) -> str:
        """`CellItems.highest`: the scenario's task.target first, if named."""
        return self._items.highest(self.body_poses_input.Eval(context), excluded, self._first,
                                   self._config.uncovered_first)

    def _drop_point(self, context: Context, plan: PickPlan) -> typing.Tuple[float, ...]:
        """Where this pick lets go of its held item (`DropPoints.for_item`)."""
        return self._drops.for_item(len(plan.records), self.body_poses_input.Eval(context),
                                    self._bodies[plan.target], self._shapes[plan.target],
                                    self.robot_state_input.Eval(context)[self._nq - 1])

    def _place_point(self, context: Context, plan: PickPlan) -> typing.Tuple[float, ...]:
        """Where this pick's place lowers the held item to (`DropPoints.place_point`),
        over what the box holds."""
        X_WB = self.body_poses_input.Eval(context)
        return self._drops.place_point(X_WB, self._bodies[plan.target],
                                       self._shapes[plan.target],
                                       self._items.box_contents(X_WB, plan.target))

    def _over_bin(self, context: Context, name: str) -> bool:
        return self._items.over_bin(self.body_poses_input.Eval(context), name)

    def _in_box(self, context: Context, name: str) -> bool:
        return self._items.in_box(self.body_poses_input.Eval(context), name)

    # ------------------------------------------------------------------ outputs

    def _plan_of(self, context: Context) -> PickPlan:
        return context.get_abstract_state(self._plan).get_value()

    def attributed_item(self, context: Context) -> str:
        """The item of the pick in progress, or of the last one while the arm goes home
        after it ("" before the first)."""
        return self._plan_of(context).last_target

    def pick_start(self, context: Context) -> float:
        """When the pick in progress in `context` began (s)."""
        return self._plan_of(context).pick_start

    def end_reason(self, context: Context) -> str:
        """Why the sequence in `context` finished with items left to pick ("" if it has
        not, or ran out of items it would take)."""
        return self._plan_of(context).ended

    def phase(self, context: Context) -> str:
        """The plan's phase in `context`: choose, locate, approach, seal, depart,
        place, release, homing or finished."""
        return self._plan_of(context).phase

    def _calc_command(self, context: Context, value: AbstractValue) -> None:
        phase = self._plan_of(context).phase
        released = "place" if self._config.place else "hold"  # (the arm stays placed)
        value.set_value({"approach": "approach", "seal": "approach", "depart": "depart",
                         "place": "place", "release": released,
                         "homing": "home"}.get(phase, "hold"))

    def _calc_suction(self, context: Context, output: BasicVector) -> None:
        held_on = ("seal", "depart", "place")
        output.SetFromVector([1.0 if self._plan_of(context).phase in held_on else 0.0])

    def _calc_drop(self, context: Context, output: BasicVector) -> None:
        plan = self._plan_of(context)
        output.SetFromVector(plan.drop if plan.drop else
                             self._drops.nominal_for(len(plan.records)))

    def _calc_target(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._plan_of(context).target)

    def _calc_report(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._plan_of(context).records)

    def _calc_skipped(self, context: Context, value: AbstractValue) -> None:
        value.set_value(skipped_items(self._plan_of(context)))

    def _calc_done(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([1.0 if self._plan_of(context).phase == "finished" else 0.0])
