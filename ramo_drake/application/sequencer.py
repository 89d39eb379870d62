"""The application's sequencing (the paper's section V): choose a target, approach it
reactively, touch it, seal the cup, depart to the box, place, release, and again, until
the bin is empty, a pick limit or a time limit; with recovery from a failed seal,
a lost item and an unreachable target.

`PickSequencer` is a LeafSystem whose plan (phase, target, the picks so far) is
abstract state, updated by a periodic event from what its inputs read
(`pick_transitions.PickTransitions`); it commands the reactive controller and the
suction cup and reports every pick.
"""

import typing

from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ramo_drake.application.cell_items import CellItems
from ramo_drake.application.drop_points import DropPoints
from ramo_drake.application.pick_plan import PickPlan, avoided_grasps, skipped_items
from ramo_drake.application.pick_transitions import PickTransitions, SequencerReading
from ramo_drake.cell.scene import Scene
from ramo_drake.config.sequencer import SequencerConfig
from ramo_drake.control.depart_plan import DepartSpin
from ramo_drake.control.memory import ControllerStatus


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
        - avoided_grasps
        - target_object
        - report
        - skipped
        - done

    ``task_command`` and ``target_object`` (str) go to the reactive controller and
    the pose estimator, ``suction_on`` (1-vector) to the suction gripper, ``drop_W``
    (3-vector) to the controller: where this pick's depart ends, the scenario's
    `drop_offsets` in turn, and then where its place lowers the item to;
    ``avoided_grasps`` (tuple of (surface name, features)) to the controller: the
    grasps of the target where its earlier motions failed (`PickPlan.avoided`), not
    to be aimed at again; ``report`` is the tuple of `PickRecord`s so far, ``skipped`` the (item, reason)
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
        self._drops = DropPoints(scene, loaded, config, depart_spin)
        self.transitions = PickTransitions(config, CellItems(scene, loaded), self._drops,
                                           scene.object_types, loaded.scenario.task.target)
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
        self.drop_output = self.DeclareVectorOutputPort("drop_W", 3, self._calc_drop, plan)
        self.avoided_grasps_output = self.DeclareAbstractOutputPort(
            "avoided_grasps", lambda: AbstractValue.Make(()), self._calc_avoided, plan)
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
        new = self.transitions.next(plan, self.reading(context))
        if new is not plan:
            state.get_mutable_abstract_state(self._plan).set_value(new)

    def reading(self, context: Context) -> SequencerReading:
        """What the sequencer's inputs say at `context`."""
        x = self.robot_state_input.Eval(context)
        return SequencerReading(
            t=context.get_time(), status=self.controller_status_input.Eval(context),
            held=self.held_object_input.Eval(context),
            estimated=self.estimated_object_input.Eval(context),
            X_WB=self.body_poses_input.Eval(context), q=x[:self._nq], qdot=x[self._nq:])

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

    def _calc_avoided(self, context: Context, value: AbstractValue) -> None:
        value.set_value(avoided_grasps(self._plan_of(context)))

    def _calc_target(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._plan_of(context).target)

    def _calc_report(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._plan_of(context).records)

    def _calc_skipped(self, context: Context, value: AbstractValue) -> None:
        value.set_value(skipped_items(self._plan_of(context)))

    def _calc_done(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([1.0 if self._plan_of(context).phase == "finished" else 0.0])
