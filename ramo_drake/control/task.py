"""A task's QP solved per tick (`CompiledTask`): its numbers (laid out by
`task_layout.TaskLayout`, set by `task_rows.TaskRows`) solved by DAQP (an active-set
method, the default) or OSQP, with an interior-point fallback, and one-shot monitors.

The program is held twice over the same numbers: in the solvers' own form (DAQP takes
the arrays as they are; an OSQP workspace is set up once with A's fixed sparsity
pattern, and per tick gets the new values of A and P, l and u and starts from the
previous primal and dual solution), and as a `MathematicalProgram`:

- one `LinearEqualityConstraint` for all soft equality rows: ``J v - sigma_eq = -K e``;
- one `LinearConstraint` for all inequality rows:
  ``J v + S sigma_in >= lb`` (S selects the soft rows' slacks), ub = +inf;
- one `BoundingBoxConstraint`: v within its limits and its limit dampers,
  ``sigma_in >= 0``;
- one `QuadraticCost` with a diagonal Hessian:
  ``sum_groups eps_g ||v_g||^2 + sum_rows w_i sigma_i^2``.

Solving from the arrays skips what a Drake `Solve` redoes on every call (parsing the
program, a new workspace, its setup), which was most of the solve time of the
controller's QP. The `MathematicalProgram` gets the same numbers (`UpdateCoefficients`,
`set_bounds`) only when it is used: by the interior-point fallback, or when read
through `CompiledTask.prog`. Non-finite inputs never raise on this path: they are
recorded and `solve` returns the stop solution ``v = 0`` with a status that names the
culprit; so does any solver failure. A returned `v` is never NaN.

Monitors are thresholds on scalar signals (e.g. "s above 0.999") that fire once; they
are mutable state of the `CompiledTask`, like the warm start.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time
from typing import Mapping

import daqp
import numpy as np
import osqp
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from ramo_drake.control.task_layout import Monitor, RowGroup
from ramo_drake.control.task_rows import TaskRows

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



class CompiledTask(TaskRows):
    """The task's QP, built once; per tick set rows, gains, weights, limits (`TaskRows`)
    and solve.

    Attributes:
        solver: "daqp" or "osqp".
        prog: the MathematicalProgram (do not add to it; the solvers solve the same QP
            from their own arrays).
    """

    def __init__(self, variables: Mapping[str, slice], groups: Mapping[str, RowGroup],
                 limit_dampers: Mapping[str, tuple[str, np.ndarray]], lower: np.ndarray,
                 upper: np.ndarray, regularization: np.ndarray,
                 monitors: Mapping[str, Monitor], osqp_options: Mapping[str, float | int],
                 solver: str = "daqp") -> None:
        """The QP of `TaskRows` (see `TaskLayout` for the layout's arguments), its `monitors`
        and the solver; built by `TaskSpec.compile`."""
        super().__init__(variables, groups, limit_dampers, lower, upper, regularization,
                         _OSQP_INFINITY)
        self.solver = solver
        self._monitor_specs = dict(monitors)
        self._fired: dict[str, float] = {}
        nx, n_eq, n_in = self._nx, self._n_eq, self._n_in

        self._osqp = osqp.OSQP()
        self._osqp.setup(self._P(), np.zeros(nx), self._sparse_A(), self._l, self._u,
                         **osqp_options)
        # Per tick, the extension's solver is called directly: the Python wrapper's
        # `update` and `solve` also keep a cache for derivatives and copy the solver's
        # information into a new namespace on every call, about 60 us a tick here.
        self._solver = self._osqp._solver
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

    @property
    def prog(self) -> MathematicalProgram:
        """The MathematicalProgram of the task, with the numbers set so far."""
        self._sync_prog()
        return self._prog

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
