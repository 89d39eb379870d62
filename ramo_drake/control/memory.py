"""The reactive controller's state and report: `ControllerMemory` (its abstract state, a
new instance each tick), `ControllerStatus` (its status port), `ControllerFault` (a
reason to stop the arm) and the small helpers that make new states from old."""

import dataclasses as dc
import math
import typing

import numpy as np
from pydrake.math import RigidTransform

from ramo_drake.control.task import WarmStart
from ramo_drake.geometry.distance import CloudDistance
from ramo_drake.geometry.grasp_surface import GraspSurface

# The path damper slows s exponentially towards 1; this close counts as the end.
END_OF_PATH = 1e-3

@dc.dataclass(frozen=True)
class ControllerStatus:
    """What the controller reports each tick."""

    phase: str = "idle"
    solver_ok: bool = True
    message: str = ""
    s: float = 0.0
    # Distance of f(1, chi) from the augmented surface (approach), of f(0, chi) from
    # the pick-up point (depart), or of the cup lip from the surface (contact), in m.
    endpoint_distance: float = float("nan")
    # Smallest clearance of the virtual tools and the arm to the point cloud (m).
    min_clearance: float = float("inf")
    # The target's type, the surface of it the grasp point is on, and the point's features.
    target_type: str = ""
    grasp_surface: str = ""
    grasp_features: typing.Tuple[float, ...] = ()
    solve_time_s: float = 0.0
    # The last QP solver's iterations, and how many of its hard rows (the arm's
    # dampers) held at their bound: diagnostics.
    qp_iterations: int = 0
    binding_rows: int = 0
    # Wall-clock time of the last tick (s), a diagnostic only.
    tick_time_s: float = 0.0
    # Events of the current motion and when they happened (s): "end_reached" (the
    # tool at the end of the trajectory, aligned), "contact" (the rim on the item).
    events: typing.Tuple[typing.Tuple[str, float], ...] = ()
    # Whether the controller is planning its motion (the sense-plan-act baseline waits
    # at rest for as long as planning took): its path does not move, and is not stalled.
    planning: bool = False
    # The wall time (s) the current motion's plan took (sense-plan-act; 0: none).
    planning_time_s: float = 0.0
    # Why the arm stopped, for a sequencer to act on: "" (it did not), "no_clear_grasp"
    # (no allowable grasp point the tool can reach clear of the bin and the clutter),
    # "out_of_reach", "blocked" (a joint stayed behind its command: the arm stops where
    # it is), or "fault" (any other reason; `message` says which).
    fault: str = ""


@dc.dataclass(frozen=True)
class ControllerMemory:
    """The controller's discrete state; a new instance each tick."""

    phase: str
    q: np.ndarray  # commanded joint positions
    qdot: np.ndarray
    command: str = ""
    s: float = 0.0
    chi: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))
    features: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    # The features the preferred-point row pulls to: the grasp chosen at the start.
    preferred: np.ndarray = dc.field(default_factory=lambda: np.zeros(2))
    alpha: float = 0.0
    surface: typing.Optional[GraspSurface] = None
    R_start: np.ndarray = dc.field(default_factory=lambda: np.eye(3))  # tool at s = 0
    p_pick: np.ndarray = dc.field(default_factory=lambda: np.zeros(3))
    # Where the depart is to end (NaN: where the depart model's mean ends).
    p_drop: np.ndarray = dc.field(default_factory=lambda: np.full(3, np.nan))
    # While departing: the held item's catalog type ("": none) and its pose on the cup.
    held_type: str = ""
    X_TO: RigidTransform = dc.field(default_factory=RigidTransform)
    # The retreat's lift: where it starts, and the tool's height (world z) where it
    # ends (NaN: not started).
    p_lift: np.ndarray = dc.field(default_factory=lambda: np.full(3, np.nan))
    lift_to: float = math.nan
    # Where the place started (the depart's end over the box), whose height the rise
    # after it goes back up to (the rise's end, while it rises).
    p_place: np.ndarray = dc.field(default_factory=lambda: np.full(3, np.nan))
    # The target pose the approach and the contact follow (`ControllerInputs.followed`);
    # None before.
    X_WO_followed: typing.Optional[RigidTransform] = None
    # The task monitors' events of this motion: name -> time fired.
    events: typing.Dict[str, float] = dc.field(default_factory=dict)
    tick: int = 0
    status: ControllerStatus = dc.field(default_factory=ControllerStatus)
    # The distance field this tick's rows query (from the obstacle_field input).
    field: typing.Optional[CloudDistance] = None
    # Where this motion's next QP solve starts (None: from zero, a new motion).
    warm_start: typing.Optional[WarmStart] = None
    # Since when the approach has stood with a joint at its limit (NaN: it has not).
    at_limit_since: float = math.nan
    # A planned motion (sense-plan-act baseline): its timed joint trajectory, and the
    # time it starts (after the planning time has passed); None and NaN otherwise.
    plan: typing.Optional[object] = None
    plan_start: float = math.nan

    def __deepcopy__(self, memo):
        # Drake copies abstract state values; this one is never mutated in place (each
        # tick makes a new one), so a copy may share everything, the k-d tree included.
        return self


_FIELDS = {cls: frozenset(field.name for field in dc.fields(cls))
           for cls in (ControllerStatus, ControllerMemory)}


class ControllerFault(Exception):
    """A reason to stop the arm; reported on the status port, never raised out. Its
    `code` (`ControllerStatus.fault`) names the reasons a sequencer acts on."""

    def __init__(self, message: str, code: str = "fault"):
        super().__init__(message)
        self.code = code



def replaced(instance, **changes):
    """`dataclasses.replace` for the controller's frozen dataclasses, which have no
    `__post_init__`: a shallow copy with `changes`. The tick makes a few new states and
    statuses, and `dataclasses.replace` took 8 to 14 us for each (it goes through
    `__init__`, which sets each of the some twenty fields by `object.__setattr__`)."""
    if not _FIELDS[type(instance)].issuperset(changes):
        unknown = sorted(changes.keys() - _FIELDS[type(instance)])
        raise TypeError(f"{type(instance).__name__} has no fields {unknown}")
    new = object.__new__(type(instance))
    new.__dict__.update(instance.__dict__)
    new.__dict__.update(changes)
    return new


def path_variable(s: float) -> float:
    """s kept in [0, 1], snapped to 1 at the end of the path."""
    return 1.0 if s >= 1.0 - END_OF_PATH else max(0.0, s)


def holding(memory: ControllerMemory, phase: str, message: str) -> ControllerMemory:
    status = replaced(memory.status, phase=phase, message=message,
                       fault=memory.status.fault if phase == "stopped" else "")
    return replaced(memory, phase=phase, qdot=np.zeros_like(memory.qdot), status=status,
                     tick=memory.tick + 1)


def stopped(memory: ControllerMemory, message: str, solver_ok: bool = True,
             fault: str = "fault") -> ControllerMemory:
    status = replaced(memory.status, phase="stopped", message=message, solver_ok=solver_ok,
                       fault=fault)
    return replaced(memory, phase="stopped", qdot=np.zeros_like(memory.qdot), status=status,
                     tick=memory.tick + 1)
