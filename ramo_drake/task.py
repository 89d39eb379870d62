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
  inactive.

`TaskSpec` declares the groups and rows; `TaskSpec.compile` builds the
`MathematicalProgram` once, with decision variables ``x = [v; sigma_eq; sigma_in]``:

- one `LinearEqualityConstraint` for all soft equality rows: ``J v - sigma_eq = -K e``;
- one `LinearConstraint` for all inequality rows:
  ``J v + S sigma_in >= lb`` (S selects the soft rows' slacks), ub = +inf;
- one `BoundingBoxConstraint`: v within its limits, ``sigma_in >= 0``;
- one `QuadraticCost` with a diagonal Hessian:
  ``sum_groups eps_g ||v_g||^2 + sum_rows w_i sigma_i^2``.

Per tick, `CompiledTask` only writes numbers into these handles (`UpdateCoefficients`,
`set_bounds`) and calls OSQP with the previous solution as the initial
guess. Non-finite inputs never raise on this path: they are recorded and `solve`
returns the stop solution ``v = 0`` with a status that names the culprit; so does any
solver failure. A returned `v` is never NaN.

Monitors are thresholds on scalar signals (e.g. "s above 0.999") that fire once; they
are mutable state of the `CompiledTask`, like the warm start.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time
from typing import Literal, Mapping

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from ramo_drake.errors import RamoInputError

DEFAULT_REGULARIZATION = 1e-4
# OSQP 1.x option names (Drake refuses unknown names). Polishing is off: it costs a
# second factorisation per solve, and 1e-5 ADMM accuracy is plenty for velocities
# integrated over one tick.
DEFAULT_OSQP_OPTIONS: dict[str, float | int] = {
    "eps_abs": 1e-5,
    "eps_rel": 1e-5,
    "max_iter": 4000,
    "polishing": 0,
    "warm_starting": 1,
    "verbose": 0,
}

RowKind = Literal["soft_equality", "soft_inequality", "hard_inequality"]


@dc.dataclass(frozen=True)
class _RowGroup:
    name: str
    kind: RowKind
    n_rows: int
    weight: np.ndarray  # (n_rows,), unused for hard rows
    gain: np.ndarray  # (n_rows,)


@dc.dataclass(frozen=True)
class _Monitor:
    name: str
    threshold: float
    direction: Literal["below", "above"]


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
    """

    v: np.ndarray
    slacks: np.ndarray
    success: bool
    status: str
    solve_time_s: float
    cost: float
    iterations: int = 0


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


def _limits_including_zero(lower, upper, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    lo = _per_row(lower, n, f"{what} lower")
    hi = _per_row(upper, n, f"{what} upper")
    return np.minimum(lo, 0.0), np.maximum(hi, 0.0)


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

    def _add_rows(self, name: str, kind: RowKind, n_rows: int, weight, gain) -> None:
        if name in self._rows:
            raise RamoInputError(f"TaskSpec: row group {name!r} is declared twice")
        if int(n_rows) != n_rows or n_rows < 1:
            raise RamoInputError(
                f"TaskSpec: row group {name!r}: expected a positive number of rows, got "
                f"{n_rows}")
        n = int(n_rows)
        self._rows[name] = _RowGroup(
            name, kind, n, _nonnegative(weight, n, f"row group {name!r} weight"),
            _nonnegative(gain, n, f"row group {name!r} gain"))

    def add_soft_equality(self, name: str, n_rows: int, weight, gain) -> None:
        """Rows penalised by ``weight * ||J v + gain * e||^2`` (slack sigma = J v + K e)."""
        self._add_rows(name, "soft_equality", n_rows, weight, gain)

    def add_soft_inequality(self, name: str, n_rows: int, weight, gain) -> None:
        """Rows ``J v + sigma >= -gain * e``, sigma >= 0, penalised by weight * sigma^2."""
        self._add_rows(name, "soft_inequality", n_rows, weight, gain)

    def add_hard_inequality(self, name: str, n_rows: int, gain) -> None:
        """Velocity-damper rows ``J v >= min(-gain * e, 0)``; e >= 0 is the safe side."""
        self._add_rows(name, "hard_inequality", n_rows, 0.0, gain)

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

    def compile(self, solver_options: Mapping[str, float | int] | None = None) -> CompiledTask:
        """Builds the program (once). `solver_options` override DEFAULT_OSQP_OPTIONS."""
        options = dict(DEFAULT_OSQP_OPTIONS)
        options.update(solver_options or {})
        return CompiledTask(self, options)


class CompiledTask:
    """The task's QP, built once; per tick set rows, gains, weights, limits and solve.

    Attributes:
        nv: size of v.
        num_slacks: number of slack variables (one per soft row).
        num_rows: total number of constraint rows (soft equality + inequality).
        prog: the MathematicalProgram (do not add to it).
    """

    def __init__(self, spec: TaskSpec, osqp_options: Mapping[str, float | int]) -> None:
        self.nv = spec.nv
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

        # Per-tick numbers (rows not set yet: J = 0, e = 0, i.e. trivially satisfied).
        self._J = {name: np.zeros((g.n_rows, self.nv)) for name, g in self._groups.items()}
        self._e = {name: np.zeros(g.n_rows) for name, g in self._groups.items()}
        self._gain = {name: g.gain.copy() for name, g in self._groups.items()}
        self._weight = {name: g.weight.copy() for name, g in self._groups.items()}
        self._lower = spec._lower.copy()
        self._upper = spec._upper.copy()
        self._regularization = spec._regularization.copy()
        self._bad: dict[str, str] = {}  # what is non-finite -> message

        self._A_eq = np.zeros((self._n_eq, self._nx))
        self._A_eq[:, self.nv:self.nv + self._n_eq] = -np.eye(self._n_eq)
        self._b_eq = np.zeros(self._n_eq)
        self._A_in = np.zeros((self._n_in, self._nx))
        for name, sl in self._slack_slice.items():
            if self._groups[name].kind == "soft_inequality":
                rows = self._row_slice[name]
                self._A_in[rows, self.nv + sl.start:self.nv + sl.stop] = np.eye(sl.stop - sl.start)
        self._lb_in = np.zeros(self._n_in)
        self._ub_in = np.full(self._n_in, np.inf)

        prog = MathematicalProgram()
        self._x = prog.NewContinuousVariables(self._nx, "x")
        self._eq = (prog.AddLinearEqualityConstraint(self._A_eq, self._b_eq, self._x)
                    if self._n_eq else None)
        self._in = (prog.AddLinearConstraint(self._A_in, self._lb_in, self._ub_in, self._x)
                    if self._n_in else None)
        self._box = prog.AddBoundingBoxConstraint(*self._box_bounds(), self._x)
        self._cost = prog.AddQuadraticCost(self._hessian(), np.zeros(self._nx), self._x,
                                           is_convex=True)
        self.prog = prog
        self._solver = OsqpSolver()
        self._fallback = ClarabelSolver()
        self._options = SolverOptions()
        for key, value in osqp_options.items():
            self._options.SetOption(self._solver.solver_id(), key, value)
        self._guess = np.zeros(self._nx)
        self._dirty_rows = True
        self._dirty_cost = False
        self._dirty_box = False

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

    def _hessian(self) -> np.ndarray:
        diag = np.zeros(self._nx)
        diag[:self.nv] = 2.0 * self._regularization
        for name, sl in self._slack_slice.items():
            diag[self.nv + sl.start:self.nv + sl.stop] = 2.0 * self._weight[name]
        return np.diag(diag)

    def _box_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lb = np.full(self._nx, -np.inf)
        ub = np.full(self._nx, np.inf)
        lb[:self.nv], ub[:self.nv] = self._lower, self._upper
        lb[self.nv + self._n_eq:] = 0.0  # soft-inequality slacks
        return lb, ub

    # ----- per-tick inputs (never raise on non-finite numbers) ----------------------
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
        if g.kind == "soft_equality":
            e_ok = np.isfinite(e)
        else:
            e_ok = ~np.isnan(e) & (e > -np.inf)
        key = f"row:{name}"
        if np.isfinite(J).all() and e_ok.all():
            self._bad.pop(key, None)
        else:
            self._bad[key] = f"row {name!r} has non-finite values"
        self._J[name][:] = J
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
        if np.all(np.isfinite(values) & (values >= 0)):
            self._bad.pop(key, None)
        else:
            self._bad[key] = f"{what} is not finite and >= 0"

    # ----- solve ---------------------------------------------------------------------
    def _stop(self, status: str, start: float, iterations: int = 0) -> TaskSolution:
        self._guess[:] = 0.0
        return TaskSolution(np.zeros(self.nv), np.zeros(self.num_slacks), False, status,
                            time.perf_counter() - start, math.inf, iterations)

    def _push_rows(self) -> None:
        nv = self.nv
        for name, g in self._groups.items():
            rows = self._row_slice[name]
            with np.errstate(invalid="ignore", over="ignore"):
                Ke = self._gain[name] * self._e[name]
            if g.kind == "soft_equality":
                self._A_eq[rows, :nv] = self._J[name]
                self._b_eq[rows] = -Ke
                continue
            self._A_in[rows, :nv] = self._J[name]
            # e = +inf (safe, far away) -> inactive row, also when K = 0.
            rhs = np.where(np.isposinf(self._e[name]), -np.inf, -np.nan_to_num(Ke))
            self._lb_in[rows] = np.minimum(rhs, 0.0) if g.kind == "hard_inequality" else rhs
        if self._eq is not None:
            self._eq.evaluator().UpdateCoefficients(self._A_eq, self._b_eq)
        if self._in is not None:
            self._in.evaluator().UpdateCoefficients(self._A_in, self._lb_in, self._ub_in)

    def solve(self) -> TaskSolution:
        """Solves this tick's QP; the stop (v = 0, success False) on any failure."""
        start = time.perf_counter()
        if self._bad:
            return self._stop("; ".join(sorted(set(self._bad.values()))), start)
        if self._dirty_rows:
            self._push_rows()
            self._dirty_rows = False
        if self._dirty_cost:
            self._cost.evaluator().UpdateCoefficients(self._hessian(), np.zeros(self._nx),
                                                      0.0, is_convex=True)
            self._dirty_cost = False
        if self._dirty_box:
            self._box.evaluator().set_bounds(*self._box_bounds())
            self._dirty_box = False
        try:
            result = self._solver.Solve(self.prog, self._guess, self._options)
            if not result.is_success():
                # OSQP (first-order) can stall on a badly conditioned tick; an
                # interior-point solver then still answers, in about half a millisecond.
                result = self._fallback.Solve(self.prog, self._guess, None)
        except Exception as error:  # noqa: BLE001 -- a controller must not crash on it
            return self._stop(f"solver raised: {error}", start)
        iterations = 0
        try:
            iterations = int(result.get_solver_details().iter)
        except Exception:  # noqa: BLE001 -- details are informative only
            pass
        if not result.is_success():
            return self._stop(f"solver failed: {result.get_solution_result().name}", start,
                              iterations)
        x = np.asarray(result.GetSolution(self._x), dtype=float)
        cost = float(result.get_optimal_cost())
        if not (np.isfinite(x).all() and math.isfinite(cost)):
            return self._stop("solver returned non-finite values", start, iterations)
        self._guess[:] = x
        # OSQP meets bounds to its tolerance only; the commanded v meets them exactly.
        v = np.clip(x[:self.nv], self._lower, self._upper)
        return TaskSolution(v, x[self.nv:].copy(), True, "ok", time.perf_counter() - start,
                            cost, iterations)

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
        """Starts the next solve from x = 0 instead of the previous solution."""
        self._guess[:] = 0.0
