"""The two compiled passes over a task's QP numbers each tick (`task_layout.TaskLayout`):
gathering A's values in OSQP's order while checking that the tick's numbers can be
solved (`gather_and_check`), and the bounds l <= A x <= u of the tick's e
(`push_bounds`)."""

import math

import numpy as np

from ramo_drake.geometry.jit import kernel


@kernel
def gather_and_check(A: np.ndarray, pattern: np.ndarray, Ax: np.ndarray, outside: np.ndarray,
                      e_eq: np.ndarray, e_one_sided: np.ndarray) -> bool:
    """A's values (flat) at `pattern` into Ax, OSQP's values in CSC order; and whether
    this tick's numbers can be solved: J finite and 0 at `outside` (its group's other
    columns), e of the equality rows finite, e of the inequality rows and limit
    dampers never NaN or -inf (+inf: inactive)."""
    fine = True
    for i in range(pattern.shape[0]):
        Ax[i] = A[pattern[i]]
        fine &= math.isfinite(Ax[i])
    for i in range(outside.shape[0]):
        fine &= A[outside[i]] == 0.0
    for i in range(e_eq.shape[0]):
        fine &= math.isfinite(e_eq[i])
    for i in range(e_one_sided.shape[0]):
        fine &= e_one_sided[i] > -np.inf
    return fine


@kernel
def push_bounds(e_eq: np.ndarray, gain_eq: np.ndarray, e_in: np.ndarray, gain_in: np.ndarray,
                 hard_in: np.ndarray, damper_gain: np.ndarray, e_lower: np.ndarray,
                 e_upper: np.ndarray, lower: np.ndarray, upper: np.ndarray, l: np.ndarray,
                 u: np.ndarray, l_osqp: np.ndarray, u_osqp: np.ndarray,
                 infinity: float) -> None:
    """The bounds l <= A x <= u of this tick's e, in the rows' order (equality rows,
    inequality rows, then x):

    - equality rows J v - slack = -K e;
    - inequality rows J v (+ slack) >= -K e, hard ones >= min(-K e, 0) so that v = 0
      is always feasible;
    - v within its limits and its limit dampers' min(-K e_lower, 0) <= v <=
      max(K e_upper, 0) (the slacks' bounds after them stay as they are).

    e = +inf (safe, far away) makes a row inactive, also where K = 0 (0 * inf is not
    computed). l_osqp and u_osqp are l and u clipped to OSQP's infinity."""
    n_eq, n_in = e_eq.shape[0], e_in.shape[0]
    for i in range(n_eq):
        l[i] = u[i] = -gain_eq[i] * e_eq[i]
    for i in range(n_in):
        rhs = -np.inf if e_in[i] == np.inf else -gain_in[i] * e_in[i]
        l[n_eq + i] = min(rhs, 0.0) if hard_in[i] else rhs
    first = n_eq + n_in
    for j in range(lower.shape[0]):
        rhs_lower = -np.inf if e_lower[j] == np.inf else min(-damper_gain[j] * e_lower[j], 0.0)
        rhs_upper = np.inf if e_upper[j] == np.inf else max(damper_gain[j] * e_upper[j], 0.0)
        l[first + j] = max(lower[j], rhs_lower)
        u[first + j] = min(upper[j], rhs_upper)
    for i in range(l.shape[0]):
        l_osqp[i] = min(max(l[i], -infinity), infinity)
        u_osqp[i] = min(max(u[i], -infinity), infinity)
