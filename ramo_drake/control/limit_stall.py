"""A learned motion that stands at a joint's limit (`limit_stall_since`). An approach
there aims at a grasp the arm cannot take, a depart lifts an item from where the arm
cannot lift it (the elbow folded onto its limit by a grasp tilted towards the robot):
each stops at once (an approach as out of reach), instead of standing there until the
sequencer's watchdog (5 s) gives it up; so does an approach at the path's end that a
joint's limit keeps from reaching it."""

import math

import numpy as np

from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.memory import END_OF_PATH, ControllerFault, ControllerMemory

# An approach whose path speed has fallen below LIMIT_STALL_SDOT of what it would be
# (the nominal, or the path-end damper's bound near s = 1) while a joint is within
# LIMIT_STALL_MARGIN of its limit, for LIMIT_STALL_TIME, stands at the limit.
LIMIT_STALL_MARGIN = math.radians(1.0)
LIMIT_STALL_SDOT = 0.1
LIMIT_STALL_TIME = 0.5
# The fault code of a depart that stands at a joint's limit.
DEPART_AT_LIMIT = "depart_at_limit"


def limit_stall_since(memory: ControllerMemory, config: ControllerConfig, watched: bool,
                      sdot: float, t: float, q_lower: np.ndarray, q_upper: np.ndarray) -> float:
    """Since when the motion has stood at a joint limit of [q_lower, q_upper] (NaN:
    not now, or not `watched`), or the out-of-reach fault once it has for
    `LIMIT_STALL_TIME`."""
    q = memory.q
    near = np.minimum(q - q_lower, q_upper - q) < LIMIT_STALL_MARGIN
    # The speed s would have: the nominal, or less near the end (the path-end damper).
    # At the path's end s stands still anyway: there the motion stands at the limit
    # while it does not reach its end (the caller's "end_reached" changes the phase):
    # the tool a centimetre off the pre-grasp, the elbow folded onto its limit.
    expected = min(config.nominal_sdot, config.limit_gain * (1.0 - memory.s))
    at_end = memory.s >= 1.0 - END_OF_PATH
    slowed = memory.phase == "approach" if at_end else sdot < LIMIT_STALL_SDOT * expected
    if not (watched and near.any() and slowed):
        return math.nan
    since = t if math.isnan(memory.at_limit_since) else memory.at_limit_since
    if t - since >= LIMIT_STALL_TIME:
        joint = int(np.argmax(near)) + 1
        if memory.phase == "depart":
            raise ControllerFault(f"stalled in depart at s = {memory.s:.2f}: joint {joint} "
                                  f"stands at its limit", code=DEPART_AT_LIMIT)
        raise ControllerFault(f"target out of reach: joint {joint} stands at its limit "
                              f"at s = {memory.s:.2f} (the way to this grasp needs the arm beyond it)",
                              code="out_of_reach")
    return since
