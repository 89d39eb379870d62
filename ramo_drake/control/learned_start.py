"""How a learned motion begins (`LearnedStart`): its initial chi, conditioned on the
tool's pose now and on where the motion must end, and for an approach the grasp it
aims at (`grasp_choice`: the surface's preferred point, else the nearest clear one
the arm reaches), as the `GraspChooser` chose it outside the tick, or chosen in the
tick where none is connected."""

import math
import typing

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.depart_plan import DepartSpin
from ramo_drake.control.grasp_chooser import GraspPicker
from ramo_drake.control.memory import (ControllerFault, ControllerMemory, ControllerStatus,
                                       replaced)
from ramo_drake.geometry.grasp_surface import augmented_point


class LearnedStart:
    """The memory a new approach or depart starts from."""

    def __init__(self, kin: RobotKinematics, inputs, config: ControllerConfig,
                 depart_spin: DepartSpin):
        self._kin = kin
        self._inputs = inputs
        self._config = config
        self._picker = GraspPicker(kin, config)
        self._depart_spin = depart_spin

    def __call__(self, context: Context, memory: ControllerMemory, command: str,
                 held: typing.Optional[typing.Tuple[str, RigidTransform]] = None
                 ) -> ControllerMemory:
        """Initial chi (and grasp point) of a new motion from the current tool pose; a
        depart after a retreat is given the held item as it was taken (`held`)."""
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        model = self._inputs.model(context, command)
        if command == "depart":
            return self._depart(context, memory, model, X_WT, held)
        return self._approach(context, memory, model, X_WT)

    def _depart(self, context: Context, memory: ControllerMemory, model, X_WT: RigidTransform,
                held: typing.Optional[typing.Tuple[str, RigidTransform]]) -> ControllerMemory:
        """From the pick-up point, through the drop point at s = 1 when one is given."""
        p = X_WT.translation()
        held_type, X_TO = held if held is not None else self._inputs.held_item(context, X_WT)
        p_drop = np.full(3, np.nan)
        chi = model.condition_on_endpoint(p, s=0.0)
        if self._inputs.drop_input.HasValue(context):
            p_drop = np.array(self._inputs.drop_input.Eval(context), dtype=float)
            if not np.all(np.isfinite(p_drop)):
                raise ControllerFault(f"the drop point {p_drop} is not finite")
            chi = model.condition_on_points(np.array([0.0, 1.0]), np.vstack([p, p_drop]))
        return replaced(memory, phase="depart", s=0.0, tick=0, events={}, warm_start=None,
                        at_limit_since=math.nan,
                        R_start=X_WT.rotation().matrix(), chi=chi, p_pick=p.copy(),
                        alpha=self._depart_spin.spin(memory.q[-1]),
                        p_drop=p_drop, surface=None, held_type=held_type, X_TO=X_TO,
                        status=ControllerStatus(phase="depart"))

    def _approach(self, context: Context, memory: ControllerMemory, model,
                  X_WT: RigidTransform) -> ControllerMemory:
        """To the chosen grasp's point on the augmented surface at s = 1."""
        object_type, X_WO = self._inputs.target(context)
        c = self._config
        memory = replaced(memory, field=self._inputs.field(context, False))
        decision = self._inputs.grasp_decision(context)
        if decision is not None:  # chosen outside the tick (`grasp_chooser`)
            choice, problem = decision.choice, decision.problem
        else:
            choice, problem = self._picker.choose(
                memory.field, object_type, X_WO, self._inputs.kinematics_q(context, memory),
                memory.q, self._inputs.avoided_grasps(context))
        if problem:
            raise ControllerFault(problem, code="no_clear_grasp")
        # Where inverse kinematics reaches none of the candidates asked, the approach
        # still aims at the first: its grasp point slides as it goes, and may end
        # where the arm reaches (a lying can's side, 26 degrees round); where it does
        # not, a joint stops at its limit and `limit_stall` says so.
        surface, features = choice.surface, choice.features
        p_end = X_WO.multiply(augmented_point(surface, features, c.approach_margin))
        if np.linalg.norm(p_end - self._kin.shoulder) > self._kin.reach:
            raise ControllerFault(f"target out of reach: its grasp point is "
                                  f"{np.linalg.norm(p_end - self._kin.shoulder):.2f} m from "
                                  f"the shoulder, the arm reaches {self._kin.reach:.2f} m",
                                  code="out_of_reach")
        return replaced(memory, phase="approach", s=0.0, tick=0, events={}, warm_start=None,
                        at_limit_since=math.nan,
                        R_start=X_WT.rotation().matrix(), held_type="", X_WO_followed=X_WO,
                        chi=model.condition_on_endpoint(p_end, s=1.0),
                        features=np.array(features, dtype=float), alpha=0.0,
                        preferred=np.array(features, dtype=float),
                        surface=surface, status=ControllerStatus(phase="approach"))
