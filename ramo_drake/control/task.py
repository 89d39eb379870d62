"""An eTaSL-like task specification, compiled once into one QP solved by OSQP per tick.

A task is a set of scalar rows ``e(q, features)`` on a velocity vector ``v`` made of
named groups (joint rates, path speed, latent rates, surface-feature rates, cup spin;
DESIGN §4.2). Each row has a per-tick Jacobian J (d e / d v) and value e, and a gain K:

- soft equality ``J v = -K e``, penalised: ``w ||J v + K e||^2``;
- soft inequality ``e >= 0``: ``J v >= -K e`` up to a penalised slack ``sigma >= 0``;
- hard inequality ``e >= 0`` (a velocity damper): ``J v >= min(-K e, 0)``. The min
  keeps ``v = 0`` feasible even when the row is already violated (e < 0): the robot may
  then stand still, and is asked nothing impossible. A value e = +inf on an inequality
  row ("infinitely far on the safe side", e.g. no cloud point at all) makes the row
  inactive;
- limit damper: the hard inequalities ``x - x_lower >= 0`` and ``x_upper - x >= 0`` on
  the position x of one variable group itself (joint limits, the latent prior's box).
  Their Jacobian is the identity, so they are not rows at all but narrow that group's
  bounds: ``max(lower, min(-K e_lower, 0)) <= v_g <= min(upper, max(K e_upper, 0))``.

`TaskSpec` declares the groups and rows; `TaskSpec.compile` builds the program
once, with decision variables ``x = [v; sigma_eq; sigma_in]``:

- one `LinearEqualityConstraint` for all soft equality rows: ``J v - sigma_eq = -K e``;
- one `LinearConstraint` for all inequality rows:
  ``J v + S sigma_in >= lb`` (S selects the soft rows' slacks), ub = +inf;
- one `BoundingBoxConstraint`: v within its limits and its limit dampers,
  ``sigma_in >= 0``;
- one `QuadraticCost` with a diagonal Hessian:
  ``sum_groups eps_g ||v_g||^2 + sum_rows w_i sigma_i^2``.

The program is held twice over the same numbers: as an OSQP workspace (the osqp
module), set up once with a fixed sparsity pattern (each row group declares the
variable groups its Jacobian touches), and as a `MathematicalProgram` with the
constraints and the cost above. Per tick, `CompiledTask` writes the new numbers into
the workspace (the values of A and P, l and u) and solves, warm-started from the
previous primal and dual solution; this skips what a Drake `Solve` redoes on every
call (parsing the program, a new workspace, its setup), which was most of the solve
time of the controller's QP. The `MathematicalProgram` gets the same numbers
(`UpdateCoefficients`, `set_bounds`) only when it is used: by the interior-point
fallback, or when read through `CompiledTask.prog`. Non-finite inputs never raise on
this path: they are recorded and `solve` returns the stop solution ``v = 0`` with a
status that names the culprit; so does any solver failure. A returned `v` is never
NaN.

Monitors are thresholds on scalar signals (e.g. "s above 0.999") that fire once; they
are mutable state of the `CompiledTask`, like the warm start.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time
from typing import Literal, Mapping, Sequence

import daqp
import numpy as np
import osqp
import scipy.sparse
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.jit import kernel

DEFAULT_REGULARIZATION = 1e-4
# OSQP 1.x settings (the osqp module refuses unknown names). Polishing is off: it costs
# a second factorisation per solve. Data scaling is off: OSQP redoes its equilibration
# whenever A changes, which is every tick here, and that cost as much as the
# factorisation itself. Unscaled, the ADMM needs the tighter tolerance to land as close
# to the optimum on the regularised QP's nearly flat directions (eps = 1e-4): replayed
# ticks of the controller's QP were within 2e-3 of the exact solution with these
# settings, against 1.2e-2 scaled at 1e-5, and faster.
DEFAULT_OSQP_OPTIONS: dict[str, float | int] = {
    "eps_abs": 1e-6,
    "eps_rel": 1e-6,
    "scaling": 0,
    "max_iter": 4000,
    "polishing": 0,
    "warm_starting": 1,
    "verbose": 0,
}

# DAQP's iteration bound (active-set changes; a binding tick of the controller takes 2
# to 3), and what its failures mean.
DAQP_ITERATION_LIMIT = 1000
_DAQP_FAILURES = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
                  -5: "not convex", -6: "overdetermined initial active set"}

# OSQP statuses that count as solved (as Drake's OsqpSolver counts them).
_OSQP_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_OSQP_INFINITY = float(osqp.constant("OSQP_INFTY"))

RowKind = Literal["soft_equality", "soft_inequality", "hard_inequality"]


@dc.dataclass(frozen=True)
class _RowGroup:
    name: str
    kind: RowKind
    n_rows: int
    weight: np.ndarray  # (n_rows,), unused for hard rows
    gain: np.ndarray  # (n_rows,)
    columns: np.ndarray  # (nv,) bool: the entries of v its Jacobian may touch


@dc.dataclass(frozen=True)
class _Monitor:
    name: str
    threshold: float
    direction: Literal["below", "above"]


@dc.dataclass(frozen=True)
class WarmStart:
    """Where OSQP starts a solve: primal x (variables and slacks), dual y (one per row
    of the workspace) and its step size rho (which OSQP adapts during long solves). A
    controller keeps the last solve's in its Context, so that a tick's answer depends on
    the Context alone, not on the workspace's history."""

    x: np.ndarray
    y: np.ndarray
    rho: float


@dc.dataclass(frozen=True)
class QPData:
    """One tick's QP: minimise x'Px/2 subject to l <= Ax <= u (dense; OSQP's infinity
    for an unbounded side), the rows of A that are hard inequalities, and the answer x
    the tick took (NaN if it stopped)."""

    P: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    hard_rows: np.ndarray
    x: np.ndarray

    def interior_point_answer(self, tolerance: float = 1e-10) -> np.ndarray:
        """x by Clarabel at tight tolerances: the standard a solver is held to."""
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(len(self.P), "x")
        prog.AddQuadraticCost(self.P, np.zeros(len(self.P)), x, is_convex=True)
        big = 0.5 * _OSQP_INFINITY
        prog.AddLinearConstraint(self.A, np.where(self.l <= -big, -np.inf, self.l),
                                 np.where(self.u >= big, np.inf, self.u), x)
        options = SolverOptions()
        for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            options.SetOption(ClarabelSolver.id(), name, tolerance)
        result = ClarabelSolver().Solve(prog, None, options)
        if not result.is_success():
            raise RuntimeError(f"Clarabel: {result.get_solution_result()}")
        return result.GetSolution(x)


@dc.dataclass(frozen=True)
class TaskSolution:
    """The result of one tick.

    Attributes:
        v: (nv,) the commanded velocities; all zeros (the stop) unless success.
        slacks: (num_slacks,) [sigma_eq; sigma_in] in `CompiledTask.slack_slice` order;
            zeros on a stop.
        success: the solver converged and everything was finite.
        status: "ok", or why this is a stop.
        solve_time_s: wall time of `solve` (coefficient updates and OSQP).
        cost: the optimal cost, inf on a stop.
        iterations: OSQP's iteration count (0 when it was not called).
        warm_start: where the next solve of the same program may start (zeros after a
            stop or an interior-point answer's dual).
        binding: how many hard inequality rows (velocity dampers) the answer holds at
            their bound (within 1e-6): the ticks where a damper decides the motion.
    """

    v: np.ndarray
    slacks: np.ndarray
    success: bool
    status: str
    solve_time_s: float
    cost: float
    iterations: int = 0
    warm_start: WarmStart | None = None
    binding: int = 0


def _per_row(value, n: int, what: str) -> np.ndarray:
    """A scalar or (n,) array as a float (n,) array (may contain non-finite values)."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return np.full(n, float(array))
    array = array.reshape(-1)
    if array.shape != (n,):
        raise ValueError(f"{what}: expected a scalar or {n} values, got {array.shape[0]}")
    return array.copy()


def _nonnegative(value, n: int, what: str) -> np.ndarray:
    array = _per_row(value, n, what)
    if not np.all(np.isfinite(array) & (array >= 0)):
        raise RamoInputError(f"{what}: expected finite values >= 0, got {value}")
    return array


@kernel
def _gather_and_check(A: np.ndarray, pattern: np.ndarray, Ax: np.ndarray, outside: np.ndarray,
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
def _push_bounds(e_eq: np.ndarray, gain_eq: np.ndarray, e_in: np.ndarray, gain_in: np.ndarray,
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


def _nonnegative_finite(values: np.ndarray) -> bool:
    return bool(np.isfinite(values).all() and (values >= 0).all())


class TaskSpec:
    """Declares the velocity groups, rows, limits, regularisation and monitors of a task.

    Args:
        variables: ordered groups of the velocity vector v and their sizes, e.g.
            {"qdot": 7, "sdot": 1, "chidot": 3, "fdot": 2, "alphadot": 1}.
    """

    def __init__(self, variables: Mapping[str, int]) -> None:
        if not variables:
            raise RamoInputError("TaskSpec: expected at least one variable group")
        self._slices: dict[str, slice] = {}
        start = 0
        for name, size in variables.items():
            if int(size) != size or size < 1:
                raise RamoInputError(
                    f"TaskSpec: variable group {name!r}: expected a positive integer size, "
                    f"got {size}")
            self._slices[name] = slice(start, start + int(size))
            start += int(size)
        self._nv = start
        self._rows: dict[str, _RowGroup] = {}
        self._lower = np.full(self._nv, -np.inf)
        self._upper = np.full(self._nv, np.inf)
        self._regularization = np.full(self._nv, DEFAULT_REGULARIZATION)
        self._monitors: dict[str, _Monitor] = {}
        # Limit dampers: name -> (variable group, gain per entry).
        self._limit_dampers: dict[str, tuple[str, np.ndarray]] = {}

    @property
    def nv(self) -> int:
        return self._nv

    @property
    def variable_names(self) -> tuple[str, ...]:
        return tuple(self._slices)

    def slice(self, name: str) -> slice:
        """The indices of group `name` in v."""
        if name not in self._slices:
            raise KeyError(f"unknown variable group {name!r}; groups: {list(self._slices)}")
        return self._slices[name]

    def _check_new_name(self, name: str) -> None:
        if name in self._rows or name in self._limit_dampers:
            raise RamoInputError(f"TaskSpec: row group {name!r} is declared twice")

    def _add_rows(self, name: str, kind: RowKind, n_rows: int, weight, gain,
                  columns: Sequence[str] | None) -> None:
        self._check_new_name(name)
        if int(n_rows) != n_rows or n_rows < 1:
            raise RamoInputError(
                f"TaskSpec: row group {name!r}: expected a positive number of rows, got "
                f"{n_rows}")
        n = int(n_rows)
        mask = np.zeros(self._nv, dtype=bool)
        for group in self._slices if columns is None else columns:
            mask[self.slice(group)] = True
        self._rows[name] = _RowGroup(
            name, kind, n, _nonnegative(weight, n, f"row group {name!r} weight"),
            _nonnegative(gain, n, f"row group {name!r} gain"), mask)

    # `columns` names the variable groups a row group's Jacobian may touch (default:
    # all). Only those entries are in the QP's sparsity pattern: fewer nonzeros make
    # OSQP's factorisation and iterations cheaper. A J nonzero elsewhere makes the next
    # `solve` a stop that names the group.
    def add_soft_equality(self, name: str, n_rows: int, weight, gain,
                          columns: Sequence[str] | None = None) -> None:
        """Rows penalised by ``weight * ||J v + gain * e||^2`` (slack sigma = J v + K e)."""
        self._add_rows(name, "soft_equality", n_rows, weight, gain, columns)

    def add_soft_inequality(self, name: str, n_rows: int, weight, gain,
                            columns: Sequence[str] | None = None) -> None:
        """Rows ``J v + sigma >= -gain * e``, sigma >= 0, penalised by weight * sigma^2."""
        self._add_rows(name, "soft_inequality", n_rows, weight, gain, columns)

    def add_hard_inequality(self, name: str, n_rows: int, gain,
                            columns: Sequence[str] | None = None) -> None:
        """Velocity-damper rows ``J v >= min(-gain * e, 0)``; e >= 0 is the safe side."""
        self._add_rows(name, "hard_inequality", n_rows, 0.0, gain, columns)

    def add_limit_damper(self, name: str, variable: str, gain) -> None:
        """Hard velocity dampers on the position x of variable group `variable` itself.

        Per tick, `CompiledTask.set_values(name, e)` gives e = [x - x_lower; x_upper - x]
        (2 n values; +inf where a side has no limit), and the group's velocities are held
        to ``min(-K e_lower, 0) <= v <= max(K e_upper, 0)``. The rows' Jacobian would be
        the identity, so they narrow the group's bounds instead: the QP gets no rows for
        them."""
        self._check_new_name(name)
        sl = self.slice(variable)
        for other, (group, _) in self._limit_dampers.items():
            if group == variable:
                raise RamoInputError(
                    f"TaskSpec: limit damper {name!r}: variable group {variable!r} already "
                    f"has one ({other!r})")
        self._limit_dampers[name] = (variable, _nonnegative(
            gain, sl.stop - sl.start, f"limit damper {name!r} gain"))

    def set_variable_limits(self, name: str, lower, upper) -> None:
        """Hard bounds on a group (scalars or arrays); widened to contain 0 so that the
        stop is always feasible."""
        sl = self.slice(name)
        n = sl.stop - sl.start
        lo = _per_row(lower, n, f"limits of {name!r} lower")
        hi = _per_row(upper, n, f"limits of {name!r} upper")
        if np.any(np.isnan(lo) | np.isnan(hi)) or np.any(lo > hi):
            raise RamoInputError(
                f"TaskSpec: limits of {name!r}: expected lower <= upper without NaN, got "
                f"{lower} and {upper}")
        self._lower[sl], self._upper[sl] = np.minimum(lo, 0.0), np.maximum(hi, 0.0)

    def set_regularization(self, name: str, weight) -> None:
        """The weight eps of ``eps * ||v_group||^2`` (default 1e-4); keeps the QP strictly
        convex and picks the smallest motion among equally good ones."""
        sl = self.slice(name)
        self._regularization[sl] = _nonnegative(
            weight, sl.stop - sl.start, f"regularization of {name!r}")

    def add_monitor(self, name: str, threshold: float,
                    direction: Literal["below", "above"]) -> None:
        """A one-shot event: fires the first time the monitored value is strictly
        below (or above) `threshold`."""
        if name in self._monitors:
            raise RamoInputError(f"TaskSpec: monitor {name!r} is declared twice")
        if direction not in ("below", "above"):
            raise RamoInputError(
                f"TaskSpec: monitor {name!r}: direction must be 'below' or 'above', got "
                f"{direction!r}")
        if not math.isfinite(threshold):
            raise RamoInputError(f"TaskSpec: monitor {name!r}: threshold must be finite")
        self._monitors[name] = _Monitor(name, float(threshold), direction)

    def compile(self, solver_options: Mapping[str, float | int] | None = None,
                solver: Literal["daqp", "osqp"] = "daqp") -> CompiledTask:
        """Builds the program (once), solved per tick by `solver`: DAQP (default) or
        OSQP, whose options `solver_options` override (DEFAULT_OSQP_OPTIONS)."""
        if solver not in ("daqp", "osqp"):
            raise RamoInputError(f"TaskSpec.compile: solver {solver!r}: expected 'daqp' or "
                                 f"'osqp'")
        options = dict(DEFAULT_OSQP_OPTIONS)
        options.update(solver_options or {})
        return CompiledTask(self, options, solver)


class CompiledTask:
    """The task's QP, built once; per tick set rows, gains, weights, limits and solve.

    Attributes:
        nv: size of v.
        num_slacks: number of slack variables (one per soft row).
        num_rows: total number of constraint rows (soft equality + inequality).
        prog: the MathematicalProgram (do not add to it; OSQP solves the same QP from
            its own workspace).
    """

    def __init__(self, spec: TaskSpec, osqp_options: Mapping[str, float | int],
                 solver: str = "daqp") -> None:
        self.nv = spec.nv
        self.solver = solver
        self._var_slices = dict(spec._slices)
        self._groups = dict(spec._rows)
        self._monitor_specs = dict(spec._monitors)
        self._fired: dict[str, float] = {}

        # Row layout: equality block and inequality block, each in declaration order.
        eq = [g for g in self._groups.values() if g.kind == "soft_equality"]
        ineq = [g for g in self._groups.values() if g.kind != "soft_equality"]
        self._n_eq = sum(g.n_rows for g in eq)
        self._n_in = sum(g.n_rows for g in ineq)
        n_soft_in = sum(g.n_rows for g in ineq if g.kind == "soft_inequality")
        self.num_slacks = self._n_eq + n_soft_in
        self.num_rows = self._n_eq + self._n_in
        self._nx = self.nv + self.num_slacks

        self._row_slice: dict[str, slice] = {}  # rows within its block
        self._slack_slice: dict[str, slice] = {}  # within the slack vector
        row, slack = 0, 0
        for g in eq:
            self._row_slice[g.name] = slice(row, row + g.n_rows)
            self._slack_slice[g.name] = slice(slack, slack + g.n_rows)
            row, slack = row + g.n_rows, slack + g.n_rows
        row = 0
        for g in ineq:
            self._row_slice[g.name] = slice(row, row + g.n_rows)
            if g.kind == "soft_inequality":
                self._slack_slice[g.name] = slice(slack, slack + g.n_rows)
                slack += g.n_rows
            row += g.n_rows

        # Per-tick numbers (rows not set yet: J = 0, e = 0, i.e. trivially satisfied),
        # stored where the QP's coefficients are. OSQP's ``l <= A x <= u`` stacks the
        # equality rows, the inequality rows and the variable bounds; the blocks of A,
        # l, u and each group's J, e, K are views into single arrays, so `set_row` is
        # one copy and `_push_numbers` one compiled pass over all rows.
        nv, n_eq, n_in, nx = self.nv, self._n_eq, self._n_in, self._nx
        self._A = np.zeros((n_eq + n_in + nx, nx))
        self._l = np.zeros(n_eq + n_in + nx)
        self._u = np.zeros(n_eq + n_in + nx)
        self._A_eq, self._A_in = self._A[:n_eq], self._A[n_eq:n_eq + n_in]
        self._b_eq = self._u[:n_eq]  # l = u there (`_push_bounds`)
        self._lb_in, self._ub_in = self._l[n_eq:n_eq + n_in], self._u[n_eq:n_eq + n_in]
        self._ub_in[:] = np.inf
        self._A_eq[:, nv:nv + n_eq] = -np.eye(n_eq)
        for name, sl in self._slack_slice.items():
            if self._groups[name].kind == "soft_inequality":
                rows = self._row_slice[name]
                self._A_in[rows, nv + sl.start:nv + sl.stop] = np.eye(sl.stop - sl.start)
        self._A[n_eq + n_in:] = np.eye(nx)
        # e of the equality rows; and of the inequality rows, then the limit dampers'
        # lower and upper sides (which may be +inf), in one array.
        self._e_eq = np.zeros(n_eq)
        self._e_one_sided = np.concatenate([np.zeros(n_in), np.full(2 * nv, np.inf)])
        self._e_in = self._e_one_sided[:n_in]
        self._damper_e_lower = self._e_one_sided[n_in:n_in + nv]
        self._damper_e_upper = self._e_one_sided[n_in + nv:]
        self._gain_eq, self._gain_in = np.zeros(n_eq), np.zeros(n_in)
        self._hard_in = np.zeros(n_in, dtype=bool)
        self._slack_weight = np.zeros(self.num_slacks)
        self._J, self._e, self._gain, self._weight = {}, {}, {}, {}
        for name, g in self._groups.items():
            rows = self._row_slice[name]
            eq = g.kind == "soft_equality"
            self._J[name] = (self._A_eq if eq else self._A_in)[rows, :nv]
            self._e[name] = (self._e_eq if eq else self._e_in)[rows]
            self._gain[name] = (self._gain_eq if eq else self._gain_in)[rows]
            self._gain[name][:] = g.gain
            if g.kind == "hard_inequality":
                self._hard_in[rows] = True
            else:
                self._weight[name] = self._slack_weight[self._slack_slice[name]]
                self._weight[name][:] = g.weight
        self._lower = spec._lower.copy()
        self._upper = spec._upper.copy()
        # The limit dampers' e (+inf: inactive) and gains, per entry of v.
        self._dampers = {name: self._var_slices[group]
                         for name, (group, _) in spec._limit_dampers.items()}
        self._damper_gain = np.ones(nv)  # (where no damper is, e stays +inf)
        for name, (group, gain) in spec._limit_dampers.items():
            self._damper_gain[self._var_slices[group]] = gain
        self._regularization = spec._regularization.copy()
        self._bad: dict[str, str] = {}  # what setters found non-finite -> message
        # The bounds of v in l and u; the slacks' after them are fixed: free for the
        # equality rows, >= 0 for the soft inequalities.
        self._v_bounds = slice(n_eq + n_in, n_eq + n_in + nv)
        self._l[n_eq + n_in:], self._u[n_eq + n_in:] = -np.inf, np.inf
        self._l[n_eq + n_in + nv + n_eq:] = 0.0
        # l and u as OSQP takes them, with +-inf clipped to its infinity.
        self._l_osqp, self._u_osqp = np.empty_like(self._l), np.empty_like(self._u)
        self._push_numbers()

        # The fixed sparsity pattern of A: each row's J where its group's columns are;
        # slacks and bounds are identities. Column-major (CSC) order, as OSQP stores it.
        pattern = self._A != 0
        for name, g in self._groups.items():
            first = self._row_slice[name].start + (0 if g.kind == "soft_equality" else n_eq)
            pattern[first:first + g.n_rows, :nv] = g.columns
        # Flat indices into A: where the rows' J must stay 0 (outside their groups'
        # columns), and OSQP's values in CSC order (`_Ax`, gathered per tick).
        outside = np.zeros_like(pattern)
        outside[:n_eq + n_in, :nv] = ~pattern[:n_eq + n_in, :nv]
        self._outside = np.flatnonzero(outside)
        cols, rows = np.nonzero(pattern.T)
        self._pattern = np.ravel_multi_index((rows, cols), self._A.shape)
        self._Ax = self._A.take(self._pattern)
        self._A_flat = self._A.reshape(-1)  # a view
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=nx))])
        A = scipy.sparse.csc_matrix((self._Ax, rows, indptr), shape=self._A.shape)
        self._osqp = osqp.OSQP()
        self._osqp.setup(self._P(), np.zeros(nx), A, self._l, self._u, **osqp_options)
        # Per tick, the extension's solver is called directly: the Python wrapper's
        # `update` and `solve` also keep a cache for derivatives and copy the solver's
        # information into a new namespace on every call, about 60 us a tick here.
        self._solver = self._osqp._solver
        # The hard rows' indices in A (the dampers whose binding a solution reports).
        self._hard_rows = n_eq + np.flatnonzero(self._hard_in)
        # DAQP takes the bounds on x first, then the rows; the soft equality rows are
        # equalities (ACTIVE | IMMUTABLE), the others two-sided inequalities.
        self._A_rows = self._A[:n_eq + n_in]  # a view
        self._daqp_sense = np.zeros(nx + n_eq + n_in, dtype=np.intc)
        self._daqp_sense[nx:nx + n_eq] = 5
        self._daqp_H = self._hessian()
        self._zeros_x = np.zeros(nx)
        self._last_x = np.full(nx, np.nan)
        # OSQP's step size now (it adapts it in long solves), and where it starts.
        self._rho0 = self._rho = float(self._solver.get_settings().rho)

        # The same program as a MathematicalProgram, from the same arrays: the
        # interior-point fallback solves it, and `prog` shows it. Its coefficients are
        # written from those arrays only when it is used (`_sync_prog`).
        prog = MathematicalProgram()
        self._x = prog.NewContinuousVariables(nx, "x")
        self._eq = (prog.AddLinearEqualityConstraint(self._A_eq, self._b_eq, self._x)
                    if n_eq else None)
        self._in = (prog.AddLinearConstraint(self._A_in, self._lb_in, self._ub_in, self._x)
                    if n_in else None)
        self._box = prog.AddBoundingBoxConstraint(self._l[n_eq + n_in:], self._u[n_eq + n_in:],
                                                  self._x)
        self._cost = prog.AddQuadraticCost(self._hessian(), np.zeros(nx), self._x,
                                           is_convex=True)
        self._prog = prog
        self._fallback = ClarabelSolver()
        self._dirty_rows = True
        self._in_place = False  # views handed out (`row`, `limit_damper`): numbers change unseen
        self._dirty_cost = False
        self._dirty_box = False

    @property
    def prog(self) -> MathematicalProgram:
        """The MathematicalProgram of the task, with the numbers set so far."""
        self._sync_prog()
        return self._prog

    # ----- layout --------------------------------------------------------------------
    def slice(self, name: str) -> slice:
        """The indices of variable group `name` in v."""
        if name not in self._var_slices:
            raise KeyError(f"unknown variable group {name!r}; groups: {list(self._var_slices)}")
        return self._var_slices[name]

    def slack_slice(self, name: str) -> slice:
        """Indices of a soft row group's slacks in `TaskSolution.slacks`."""
        self._group(name)
        if name not in self._slack_slice:
            raise KeyError(f"row group {name!r} is hard and has no slacks")
        return self._slack_slice[name]

    def row_names(self) -> tuple[str, ...]:
        return tuple(self._groups)

    def _group(self, name: str) -> _RowGroup:
        if name not in self._groups:
            raise KeyError(f"unknown row group {name!r}; groups: {list(self._groups)}")
        return self._groups[name]

    def _hessian_diagonal(self) -> np.ndarray:
        return 2.0 * np.concatenate([self._regularization, self._slack_weight])

    def _hessian(self) -> np.ndarray:
        return np.diag(self._hessian_diagonal())

    def _P(self) -> scipy.sparse.csc_matrix:
        """The Hessian for OSQP: its upper triangle, here the (full) diagonal."""
        index = np.arange(self._nx)
        return scipy.sparse.csc_matrix((self._hessian_diagonal(), index,
                                        np.arange(self._nx + 1)), shape=(self._nx, self._nx))

    # ----- per-tick inputs (never raise on non-finite numbers) ----------------------
    # Rows are stored as given and checked by `_faults` when solving, in one compiled
    # pass over all of them instead of a check per call; the other setters (seldom
    # called) check their numbers at once.
    def set_row(self, name: str, J, e) -> None:
        """This tick's Jacobian J (n_rows, nv) and value e (n_rows,) of a row group.

        Non-finite J or e (other than e = +inf on an inequality row) make the next
        `solve` a stop that names this group, until finite values are set again."""
        g = self._group(name)
        J = np.asarray(J, dtype=float)
        e = np.asarray(e, dtype=float).reshape(-1)
        if J.ndim == 1 and g.n_rows == 1:
            J = J.reshape(1, -1)
        if J.shape != (g.n_rows, self.nv) or e.shape != (g.n_rows,):
            raise ValueError(
                f"set_row({name!r}): expected J {(g.n_rows, self.nv)} and e "
                f"({g.n_rows},), got J {J.shape} and e {e.shape}")
        self._J[name][:] = J
        self._e[name][:] = e
        self._dirty_rows = True

    def row(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The Jacobian J (n_rows, nv) and value e (n_rows,) of a row group as writable
        views of the program's own arrays, for a caller that fills them in place each
        tick (no copies, no shape checks): from then on every `solve` reads all rows
        anew, and checks them as it checks `set_row`'s (non-finite values, J nonzero
        outside the group's columns). Entries not written keep their last values."""
        self._group(name)
        self._in_place = True
        return self._J[name], self._e[name]

    def limit_damper(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """e_lower and e_upper (n,) of a limit damper as writable views, like `row`:
        from then on every `solve` reads (and checks) them anew."""
        if name not in self._dampers:
            raise KeyError(f"unknown limit damper {name!r}; limit dampers: {list(self._dampers)}")
        self._in_place = True
        sl = self._dampers[name]
        return self._damper_e_lower[sl], self._damper_e_upper[sl]

    def set_values(self, name: str, e) -> None:
        """This tick's value e (n_rows,) of a row group whose Jacobian stays as last set
        (rows with a constant Jacobian, e.g. a prior, set it once), or of a limit damper
        (2 n values: the lower sides, then the upper ones)."""
        if name in self._dampers:
            sl = self._dampers[name]
            n = sl.stop - sl.start
            e = np.asarray(e, dtype=float).reshape(-1)
            if e.shape != (2 * n,):
                raise ValueError(f"set_values({name!r}): expected e ({2 * n},), got {e.shape}")
            self._damper_e_lower[sl], self._damper_e_upper[sl] = e[:n], e[n:]
            self._dirty_box = True
            return
        g = self._group(name)
        e = np.asarray(e, dtype=float).reshape(-1)
        if e.shape != (g.n_rows,):
            raise ValueError(f"set_values({name!r}): expected e ({g.n_rows},), got {e.shape}")
        self._e[name][:] = e
        self._dirty_rows = True

    def set_gain(self, name: str, gain) -> None:
        """This tick's gain K of a row group (scalar or per row, >= 0)."""
        g = self._group(name)
        self._gain[name][:] = _per_row(gain, g.n_rows, f"gain of {name!r}")
        self._check(f"gain:{name}", self._gain[name], f"gain of {name!r}")
        self._dirty_rows = True

    def set_weight(self, name: str, weight) -> None:
        """This tick's weight of a soft row group (scalar or per row, >= 0)."""
        g = self._group(name)
        if g.kind == "hard_inequality":
            raise KeyError(f"row group {name!r} is hard and has no weight")
        self._weight[name][:] = _per_row(weight, g.n_rows, f"weight of {name!r}")
        self._check(f"weight:{name}", self._weight[name], f"weight of {name!r}")
        self._dirty_cost = True

    def set_regularization(self, name: str, weight) -> None:
        """This tick's regularisation weight of a variable group (>= 0)."""
        sl = self.slice(name)
        self._regularization[sl] = _per_row(weight, sl.stop - sl.start,
                                            f"regularization of {name!r}")
        self._check(f"regularization:{name}", self._regularization[sl],
                    f"regularization of {name!r}")
        self._dirty_cost = True

    def set_variable_limits(self, name: str, lower, upper) -> None:
        """This tick's bounds on a variable group, widened to contain 0 (+-inf allowed;
        NaN makes the next solve a stop)."""
        sl = self.slice(name)
        n = sl.stop - sl.start
        lo = _per_row(lower, n, f"limits of {name!r} lower")
        hi = _per_row(upper, n, f"limits of {name!r} upper")
        key = f"limits:{name}"
        if np.isnan(lo).any() or np.isnan(hi).any():
            self._bad[key] = f"limits of {name!r} have NaN values"
            return
        self._bad.pop(key, None)
        self._lower[sl], self._upper[sl] = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        self._dirty_box = True

    def _check(self, key: str, values: np.ndarray, what: str) -> None:
        if _nonnegative_finite(values):
            self._bad.pop(key, None)
        else:
            self._bad[key] = f"{what} is not finite and >= 0"

    def _rows_fine(self) -> bool:
        """The quick check that no row is at fault (`_gather_and_check`), which also
        gathers this tick's values of A into OSQP's order."""
        return _gather_and_check(self._A_flat, self._pattern, self._Ax, self._outside,
                                 self._e_eq, self._e_one_sided)

    def _faults(self) -> str:
        """Why this tick's numbers cannot be solved ("" when they can): the groups with
        non-finite rows or rows outside their columns (checked here, all rows at once),
        and the non-finite or negative gains, weights or regularisation and NaN limits
        that their setters recorded."""
        faults = set(self._bad.values())
        if not self._rows_fine():
            for name, g in self._groups.items():
                e = self._e[name]
                e_ok = (np.isfinite(e) if g.kind == "soft_equality"
                        else ~np.isnan(e) & (e > -np.inf))
                if not (np.isfinite(self._J[name]).all() and e_ok.all()):
                    faults.add(f"row {name!r} has non-finite values")
                elif self._J[name][:, ~g.columns].any():
                    faults.add(f"row {name!r} is nonzero outside its columns")
            for name, sl in self._dampers.items():
                e = np.concatenate([self._damper_e_lower[sl], self._damper_e_upper[sl]])
                if (np.isnan(e) | (e == -np.inf)).any():
                    faults.add(f"limit damper {name!r} has non-finite values")
        return "; ".join(sorted(faults))

    # ----- solve ---------------------------------------------------------------------
    def _stop(self, status: str, start: float, iterations: int = 0) -> TaskSolution:
        self.reset_warm_start()
        self._last_x = np.full(self._nx, np.nan)
        return TaskSolution(np.zeros(self.nv), np.zeros(self.num_slacks), False, status,
                            time.perf_counter() - start, math.inf, iterations,
                            self.cold_start)

    @property
    def cold_start(self) -> WarmStart:
        """The start from x = 0, y = 0, as before any solve."""
        return WarmStart(np.zeros(self._nx), np.zeros(len(self._l)), self._rho0)

    def _push_numbers(self) -> None:
        """The bounds l and u from this tick's e and K and the limits (`_push_bounds`)."""
        _push_bounds(self._e_eq, self._gain_eq, self._e_in, self._gain_in, self._hard_in,
                     self._damper_gain, self._damper_e_lower, self._damper_e_upper,
                     self._lower, self._upper, self._l, self._u, self._l_osqp, self._u_osqp,
                     _OSQP_INFINITY)

    def _sync_prog(self) -> None:
        """Writes the current numbers into the MathematicalProgram (only for the
        fallback and `prog`: the ticks that OSQP solves never need it)."""
        self._push_numbers()
        n_rows = self._n_eq + self._n_in
        if self._eq is not None:
            self._eq.evaluator().UpdateCoefficients(self._A_eq, self._b_eq)
        if self._in is not None:
            self._in.evaluator().UpdateCoefficients(self._A_in, self._lb_in, self._ub_in)
        self._box.evaluator().set_bounds(self._l[n_rows:], self._u[n_rows:])
        self._cost.evaluator().UpdateCoefficients(self._hessian(), np.zeros(self._nx), 0.0,
                                                  is_convex=True)

    def _update_osqp(self) -> None:
        """This tick's changed numbers into OSQP's workspace (same sparsity)."""
        if self._dirty_rows or self._dirty_box:
            self._push_numbers()
            self._solver.update_data_vec(q=None, l=self._l_osqp, u=self._u_osqp)
        if self._dirty_rows or self._dirty_cost:
            self._solver.update_data_mat(
                P_x=self._P().data if self._dirty_cost else None, P_i=None,
                A_x=self._Ax if self._dirty_rows else None, A_i=None)
        self._dirty_rows = self._dirty_cost = self._dirty_box = False

    def _fallback_solve(self) -> tuple[np.ndarray, float] | str:
        """(x, cost) by the interior-point solver on the MathematicalProgram, or why not."""
        self._sync_prog()
        result = self._fallback.Solve(self._prog)
        if not result.is_success():
            return f"solver failed: {result.get_solution_result().name}"
        return np.asarray(result.GetSolution(self._x), dtype=float), result.get_optimal_cost()

    def _daqp_solve(self) -> tuple[np.ndarray, float, int] | tuple[None, str, int]:
        """(x, cost, iterations) by DAQP on this tick's numbers; (None, why, iterations)
        when it found no solution."""
        if self._dirty_cost:
            self._daqp_H = self._hessian()
        self._push_numbers()
        self._dirty_rows = self._dirty_cost = self._dirty_box = False
        n_rows = self._n_eq + self._n_in
        upper = np.concatenate((self._u_osqp[n_rows:], self._u_osqp[:n_rows]))
        lower = np.concatenate((self._l_osqp[n_rows:], self._l_osqp[:n_rows]))
        x, cost, exitflag, info = daqp.solve(self._daqp_H, self._zeros_x, self._A_rows, upper,
                                             lower, self._daqp_sense,
                                             iter_limit=DAQP_ITERATION_LIMIT)
        iterations = int(info["iterations"])
        if exitflag <= 0:
            return None, _DAQP_FAILURES.get(exitflag, f"exit flag {exitflag}"), iterations
        return x, cost, iterations

    def solve(self, warm_start: WarmStart | None = None) -> TaskSolution:
        """Solves this tick's QP; the stop (v = 0, success False) on any failure. DAQP
        solves from scratch (an active-set method: its answer is a function of this
        tick's numbers alone); OSQP starts from `warm_start`, or from the last solve's
        answer when it is None."""
        start = time.perf_counter()
        if self.solver == "daqp":
            warm_start = None
        if warm_start is not None:
            if warm_start.rho != self._rho:  # a refactorisation: only where it changed
                self._solver.update_rho(warm_start.rho)
                self._rho = warm_start.rho
            self._solver.warm_start(warm_start.x, warm_start.y)
        if self._in_place:
            self._dirty_rows = self._dirty_box = True
        faults = self._faults()
        if faults:
            return self._stop(faults, start)
        iterations = 0
        y = None
        try:
            if self.solver == "daqp":
                x, cost, iterations = self._daqp_solve()
                if x is None:
                    # An interior-point solver answers where the active set fails.
                    answer = self._fallback_solve()
                    if isinstance(answer, str):
                        return self._stop(f"DAQP: {cost}; {answer}", start, iterations)
                    x, cost = answer
            else:
                x, cost, y, iterations = self._osqp_solve()
                if x is None:
                    return self._stop(cost, start, iterations)
        except Exception as error:  # noqa: BLE001 -- a controller must not crash on it
            return self._stop(f"solver raised: {error}", start, iterations)
        return self._solution(x, cost, y, iterations, start)

    def _osqp_solve(self):
        """(x, cost, y, iterations) by OSQP from its workspace, or by the interior-point
        fallback where it does not converge; (None, why, None, iterations) on failure."""
        self._update_osqp()
        self._solver.solve()
        info = self._solver.info
        iterations = int(info.iter)
        if info.rho_updates:
            self._rho = float(self._solver.get_settings().rho)
        if info.status_val in _OSQP_SOLVED:
            x, cost = self._solver.solution.x, info.obj_val
            y = np.array(self._solver.solution.y, dtype=float)
        else:
            # OSQP (first-order) can stall on a badly conditioned tick; an
            # interior-point solver then still answers, in about half a millisecond.
            answer = self._fallback_solve()
            if isinstance(answer, str):
                return None, answer, None, iterations
            x, cost = answer
            y = np.zeros(len(self._l))
            self._solver.warm_start(x, y)
        return x, cost, y, iterations

    def _solution(self, x, cost, y, iterations: int, start: float) -> TaskSolution:
        """The solution of x (solver's answer) once it is checked and clipped."""
        x, cost = np.array(x, dtype=float), float(cost)
        self._last_x = x
        if not (np.isfinite(x).all() and math.isfinite(cost)):
            return self._stop("solver returned non-finite values", start, iterations)
        # OSQP meets bounds to its tolerance only; the commanded v meets them exactly.
        v = np.clip(x[:self.nv], self._l[self._v_bounds], self._u[self._v_bounds])
        hard = self._hard_rows
        lower = self._l[hard]
        binding = int(np.count_nonzero(
            (self._A[hard] @ x - lower <= 1e-6 * (1.0 + np.abs(lower))) & np.isfinite(lower)))
        return TaskSolution(v, x[self.nv:], True, "ok", time.perf_counter() - start,
                            cost, iterations,
                            None if y is None else WarmStart(x, y, self._rho), binding)

    def qp(self) -> "QPData":
        """This tick's QP as it was last solved (copies): for benchmarks of solvers on
        recorded ticks, and tests that compare answers."""
        P = self._P().toarray()
        return QPData(P, self._A.copy(), self._l_osqp.copy(), self._u_osqp.copy(),
                      self._hard_rows.copy(), self._last_x.copy())

    # ----- monitors ------------------------------------------------------------------
    def update_monitor(self, name: str, value: float, time: float) -> bool:
        """True exactly once: on the first update where value is strictly beyond the
        monitor's threshold in its direction (NaN never fires)."""
        if name not in self._monitor_specs:
            raise KeyError(f"unknown monitor {name!r}; monitors: {list(self._monitor_specs)}")
        if name in self._fired:
            return False
        m = self._monitor_specs[name]
        value = float(value)
        crossed = value < m.threshold if m.direction == "below" else value > m.threshold
        if crossed:
            self._fired[name] = float(time)
        return crossed

    def monitors(self) -> dict[str, float]:
        """The monitors that have fired, with the time they fired."""
        return dict(self._fired)

    def reset_monitors(self, fired: Mapping[str, float] | None = None) -> None:
        """Forgets fired monitors (or restores a `monitors()` snapshot, e.g. from a
        Drake Context)."""
        self._fired = dict(fired or {})

    def reset_warm_start(self) -> None:
        """Starts the next solve from x = 0, y = 0 instead of the previous solution."""
        self._solver.warm_start(np.zeros(self._nx), np.zeros(len(self._l)))
