"""Joint rates for a tool twist within the arm's joint limits (`joint_rates`): the
straight motions' resolved rates."""

import typing

import numpy as np


class JointRates(typing.NamedTuple):
    """The joint rates of a twist and what the limits did to them."""

    qdot: np.ndarray
    # The twist the rates make (J qdot): less than asked where a limit held a joint.
    twist: np.ndarray
    # Joints held at a position limit (their columns taken out of the solve).
    clamped: typing.Tuple[int, ...]


def joint_rates(J: np.ndarray, twist: np.ndarray, q: np.ndarray, q_lower: np.ndarray,
                q_upper: np.ndarray, v_upper: np.ndarray, period: float) -> JointRates:
    """The least-squares joint rates for `twist` (the tool's [w; v]) at `q` that keep
    every joint within [q_lower, q_upper] after `period` and within its speed limit.

    A joint that would pass its position limit is held there (its rate the one that
    reaches the limit, its column out of the solve) and the others make up for it: the
    arm has a joint to spare. The speed limits scale the whole rate vector, so the
    tool keeps its direction (a joint clipped on its own would bend the path, and a
    straight line is what these motions are for)."""
    nq = len(q)
    qdot = np.zeros(nq)
    free = np.ones(nq, dtype=bool)
    clamped: typing.List[int] = []
    for _ in range(nq):
        if not free.any():
            break
        fixed = J[:, ~free] @ qdot[~free]
        qdot[free] = np.linalg.lstsq(J[:, free], twist - fixed, rcond=1e-6)[0]
        q_next = q + period * qdot
        over = free & ((q_next > q_upper) | (q_next < q_lower))
        if not over.any():
            break
        for joint in np.flatnonzero(over):
            limit = q_upper[joint] if q_next[joint] > q_upper[joint] else q_lower[joint]
            qdot[joint] = np.clip((limit - q[joint]) / period, -v_upper[joint], v_upper[joint])
            free[joint] = False
            clamped.append(int(joint))
    ratio = float(np.max(np.abs(qdot) / v_upper))
    if ratio > 1.0:
        qdot = qdot / ratio
    return JointRates(qdot, J @ qdot, tuple(clamped))
