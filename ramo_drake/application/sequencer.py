"""The application's sequencing (the paper's section V): choose a target, approach it
reactively, touch it, seal the cup, depart to the box, release, and again, until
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

from ramo_drake.application.drop_points import DropPoints
from ramo_drake.cell.scene import Scene, container_interior
from ramo_drake.config.sequencer import SequencerConfig
from ramo_drake.control.depart_plan import DepartSpin
from ramo_drake.control.memory import ControllerStatus
from ramo_drake.geometry.pile import Pile

# How much the path variable s must move to count as progress (see
# SequencerConfig.stall_time).
STALL_PROGRESS = 0.01
# The controller's faults at the start of an approach that put its target aside (it is
# tried again once another pick has changed the bin) instead of failing the pick.
DEFERRING_FAULTS = ("no_clear_grasp", "out_of_reach")
# An approach stopped because the arm fell too far behind its trajectory (the target
# moved faster than the motion could follow: a pushed envelope) is put aside like one
# that stalled, and tried again from home towards where the item is then.
LOST_TRACK = "lost_track"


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
class _Plan:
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
    # of DEFERRING_FAULTS), or a motion of theirs failed for the first time (an
    # approach stalled, a depart over the bin stalled or lost the item). Per item: the
    # reason, how many picks had been recorded then, and how many of its motions failed.
    # Each is tried again once another pick has changed the bin.
    deferred: typing.Tuple[typing.Tuple[str, str, int, int], ...] = ()
    # The item of the pick in progress, or of the last one while the arm goes home:
    # what the robot's contacts are attributed to.
    last_target: str = ""
    # Why the sequence finished with items left in the bin ("": it did not).
    ended: str = ""

    def __deepcopy__(self, memo):
        return self  # immutable: Drake's copies of the state may share it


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
    `drop_offsets` in turn;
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
        self._shapes = {name: loaded.catalog.types[t].shape for name, t in self._types.items()}
        self._bodies = {name: int(body.index()) for name, body in scene.objects.items()}
        self._pile = Pile(self._shapes)
        self._first = loaded.scenario.task.target  # picked first when named
        self._bin = container_interior(loaded.scenario.workcell.bin)
        self._box = container_interior(loaded.scenario.workcell.box)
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
        self._plan = self.DeclareAbstractState(Value(_Plan()))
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
        plan: _Plan = context.get_abstract_state(self._plan).get_value()
        new = self._next(context, plan)
        if new is not plan:
            state.get_mutable_abstract_state(self._plan).set_value(new)

    def _next(self, context: Context, plan: _Plan) -> _Plan:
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
                return self._record(plan, t, False, "not located by the pose estimator")
            return plan
        if plan.phase == "approach":
            plan = self._watch_motion(context, plan, status, t)
            if status.phase == "stopped" and status.fault in DEFERRING_FAULTS:
                return self._defer(plan, t, status.message)
            if (status.phase == "stopped" and status.fault == LOST_TRACK
                    and self._stalls(plan, plan.target) < c.max_put_asides):
                return self._defer(plan, t, status.message, stalled=True)
            if status.phase == "stopped":
                return self._record(plan, t, False, status.message or "controller stopped")
            plan = self._watch_progress(plan, status, t)
            if t - plan.progress_time > c.stall_time:
                outcome = f"stalled in approach at s = {status.s:.2f}"
                # Where it was aiming (the record's grasp is otherwise set at the grasp).
                plan = dc.replace(plan, grasp=(status.grasp_surface, status.grasp_features))
                if self._stalls(plan, plan.target) < c.max_put_asides:
                    return self._defer(plan, t, outcome, stalled=True)
                return self._record(plan, t, False, outcome)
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
                return self._record(plan, t, False, "seal failed")
            return plan
        if plan.phase == "depart":
            if held != plan.target:
                return self._failed_depart(context, plan, t, "lost during depart")
            if status.phase == "stopped":
                return self._record(plan, t, False, status.message or "controller stopped")
            plan = self._watch_progress(plan, status, t)
            if t - plan.progress_time > c.stall_time:
                return self._failed_depart(context, plan, t,
                                           f"stalled in depart at s = {status.s:.2f}")
            if status.phase == "departed":
                return dc.replace(plan, phase="release", since=t)
            return plan
        if plan.phase == "release":
            if t - plan.since >= c.release_time:
                inside = self._in_box(context, plan.target)
                return self._record(plan, t, inside,
                                    "in the box" if inside else "released outside the box")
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

    def _watch_motion(self, context, plan: _Plan, status: ControllerStatus, t: float) -> _Plan:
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

    @staticmethod
    def _watch_progress(plan: _Plan, status: ControllerStatus, t: float) -> _Plan:
        """Notes when the motion's path variable last moved by STALL_PROGRESS (either way:
        the status may still show the previous motion's s when a new one starts); a
        controller that is planning counts as making progress."""
        if status.planning or abs(status.s - plan.progress_s) >= STALL_PROGRESS:
            return dc.replace(plan, progress_time=t, progress_s=status.s)
        return plan

    def _record(self, plan: _Plan, t: float, success: bool, outcome: str) -> _Plan:
        """Closes the pick with its record; the arm goes home for the next one."""
        end_of_approach = plan.grasp_time if np.isfinite(plan.grasp_time) else t
        depart_s = t - plan.depart_start if np.isfinite(plan.depart_start) else float("nan")
        record = PickRecord(
            object=plan.target, type=self._types.get(plan.target, ""), success=success,
            outcome=outcome, grasp_surface=plan.grasp[0], grasp_features=plan.grasp[1],
            approach_s=end_of_approach - plan.pick_start, depart_s=depart_s,
            first_motion_s=plan.first_motion - plan.pick_start,
            min_clearance_m=plan.min_clearance,
            retries=plan.retries + self._stalls(plan, plan.target), start_s=plan.pick_start)
        return dc.replace(plan, phase="homing", since=t, target="", retries=0, drop=(),
                          depart_start=float("nan"), grasp_time=float("nan"),
                          records=plan.records + (record,),
                          finished=plan.finished | {plan.target}, grasp=("", ()))

    def _failed_depart(self, context: Context, plan: _Plan, t: float, outcome: str) -> _Plan:
        """A held item lost or stuck while it is still over the bin falls back into it
        (the cup lets go): it is put aside like an item whose approach stalled, and
        tried again once (`SequencerConfig.max_put_asides`). Elsewhere the pick fails."""
        if (self._stalls(plan, plan.target) < self._config.max_put_asides
                and self._over_bin(context, plan.target)):
            return self._defer(plan, t, outcome, stalled=True)
        return self._record(plan, t, False, outcome)

    def _defer(self, plan: _Plan, t: float, reason: str, stalled: bool = False) -> _Plan:
        """Puts the target aside without a record; the arm goes home (the cup off) and
        the next target is chosen."""
        stalls = self._stalls(plan, plan.target) + int(stalled)
        deferred = tuple(entry for entry in plan.deferred if entry[0] != plan.target)
        return dc.replace(plan, phase="homing", since=t, target="", retries=0,
                          grasp_time=float("nan"), grasp=("", ()), drop=(),
                          depart_start=float("nan"),
                          deferred=deferred + ((plan.target, reason, len(plan.records),
                                                stalls),))

    @staticmethod
    def _stalls(plan: _Plan, name: str) -> int:
        return next((stalls for other, _, _, stalls in plan.deferred if other == name), 0)

    def _choose(self, context: Context, plan: _Plan) -> str:
        """The scenario's task.target first, if named; then the highest item still in
        the bin, not yet attempted, and not put aside since the last pick. When only
        items put aside since are left, those whose approach stalled are tried once
        more (a second stall fails the pick); an approach that was not started would
        not start in the same bin."""
        waiting = {name for name, _, picks, _ in plan.deferred if picks == len(plan.records)}
        stalled = {name for name, _, _, stalls in plan.deferred if stalls > 0}
        return (self._highest(context, plan.finished | waiting)
                or self._highest(context, plan.finished | (waiting - stalled)))

    def _highest(self, context: Context, excluded: typing.AbstractSet[str]) -> str:
        """The scenario's task.target if it is in the bin and not excluded; else the
        highest item in the bin and not excluded, among those nothing rests on when
        there are any (`SequencerConfig.uncovered_first`); "" for none."""
        X_WB = self.body_poses_input.Eval(context)
        in_bin = {name: self._position_in(self._bin, X_WB, name) for name in self._bodies}
        in_bin = {name: p_I for name, p_I in in_bin.items()
                  if _inside(p_I, self._bin[1])}
        candidates = [name for name in in_bin if name not in excluded]
        if self._first in candidates:
            return self._first
        if self._config.uncovered_first:
            covered = self._pile.covered({name: X_WB[self._bodies[name]] for name in in_bin})
            candidates = [name for name in candidates if name not in covered] or candidates
        heights = [in_bin[name][2] for name in candidates]
        return candidates[int(np.argmax(heights))] if candidates else ""

    def _drop_point(self, context: Context, plan: _Plan) -> typing.Tuple[float, ...]:
        """Where this pick lets go of its held item (`DropPoints.for_item`)."""
        return self._drops.for_item(len(plan.records), self.body_poses_input.Eval(context),
                                    self._bodies[plan.target], self._shapes[plan.target],
                                    self.robot_state_input.Eval(context)[self._nq - 1])

    def _position_in(self, container, X_WB, name: str) -> np.ndarray:
        """The item's position in the frame of a container's interior (`_bin`, `_box`)."""
        return container[0].inverse().multiply(X_WB[self._bodies[name]].translation())

    def _over_bin(self, context: Context, name: str) -> bool:
        """Whether the item is inside the bin's walls, at any height."""
        p = self._position_in(self._bin, self.body_poses_input.Eval(context), name)
        return bool(np.all(np.abs(p[:2]) <= self._bin[1][:2]))

    def _in_box(self, context: Context, name: str) -> bool:
        return _inside(self._position_in(self._box, self.body_poses_input.Eval(context),
                                         name), self._box[1])

    # ------------------------------------------------------------------ outputs

    def _plan_of(self, context: Context) -> _Plan:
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
        release, homing or finished."""
        return self._plan_of(context).phase

    def _calc_command(self, context: Context, value: AbstractValue) -> None:
        phase = self._plan_of(context).phase
        value.set_value({"approach": "approach", "seal": "approach", "depart": "depart",
                         "homing": "home"}.get(phase, "hold"))

    def _calc_suction(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([1.0 if self._plan_of(context).phase in ("seal", "depart")
                              else 0.0])

    def _calc_drop(self, context: Context, output: BasicVector) -> None:
        plan = self._plan_of(context)
        output.SetFromVector(plan.drop if plan.drop else
                             self._drops.nominal_for(len(plan.records)))

    def _calc_target(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._plan_of(context).target)

    def _calc_report(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._plan_of(context).records)

    def _calc_skipped(self, context: Context, value: AbstractValue) -> None:
        plan = self._plan_of(context)
        value.set_value(tuple((name, reason) for name, reason, _, _ in plan.deferred
                              if name not in plan.finished and name != plan.target))

    def _calc_done(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([1.0 if self._plan_of(context).phase == "finished" else 0.0])


def _inside(p_I: np.ndarray, half: np.ndarray) -> bool:
    """Whether a position in a container's interior frame lies within its walls, from
    1 cm below its floor up to twice its height."""
    return bool(np.all(np.abs(p_I[:2]) <= half[:2]) and -0.01 <= p_I[2] <= 2 * half[2])
