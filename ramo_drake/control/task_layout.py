"""The layout of a task's QP (`TaskLayout`), fixed once: where each row group's
Jacobian J and value e, the gains, weights, regularisation, variable limits and limit
dampers sit in the arrays of OSQP's form ``l <= A x <= u``, and A's sparsity pattern.
`task_rows.TaskRows` adds the per-tick setters and their checks.

The decision variables are ``x = [v; sigma_eq; sigma_in]`` (the velocities, then the
slacks of the soft equality and of the soft inequality rows), and A stacks:

- the soft equality rows: ``J v - sigma_eq = -K e``;
- the inequality rows: ``J v + S sigma_in >= lb`` (S selects the soft rows' slacks; a
  hard row's lb is ``min(-K e, 0)``), ub = +inf;
- x itself: v within its limits and its limit dampers, ``sigma_in >= 0``;

and the cost's Hessian is the diagonal ``2 [eps; w]`` (regularisation, slack weights).
Each group's J, e and K are views into these arrays, so a setter is one copy and a
tick's bounds one compiled pass over all rows (`task_bounds.push_bounds`). Each row
group names the variable groups its Jacobian touches, which fixes A's sparsity pattern
once.
"""

from __future__ import annotations

import dataclasses as dc
from typing import Literal, Mapping

import numpy as np
import scipy.sparse

from ramo_drake.config.errors import RamoInputError
from ramo_drake.control.task_bounds import gather_and_check, push_bounds

RowKind = Literal["soft_equality", "soft_inequality", "hard_inequality"]


@dc.dataclass(frozen=True)
class RowGroup:
    """A declared row group: its kind and size, its weight and gain per row, and the
    entries of v its Jacobian may touch."""

    name: str
    kind: RowKind
    n_rows: int
    weight: np.ndarray  # (n_rows,), unused for hard rows
    gain: np.ndarray  # (n_rows,)
    columns: np.ndarray  # (nv,) bool: the entries of v its Jacobian may touch



@dc.dataclass(frozen=True)
class Monitor:
    """A one-shot threshold on a scalar signal (`TaskSpec.add_monitor`)."""

    name: str
    threshold: float
    direction: Literal["below", "above"]



def per_row(value, n: int, what: str) -> np.ndarray:
    """A scalar or (n,) array as a float (n,) array (may contain non-finite values)."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return np.full(n, float(array))
    array = array.reshape(-1)
    if array.shape != (n,):
        raise ValueError(f"{what}: expected a scalar or {n} values, got {array.shape[0]}")
    return array.copy()


def nonnegative(value, n: int, what: str) -> np.ndarray:
    """`per_row`, refused unless every value is finite and >= 0."""
    array = per_row(value, n, what)
    if not np.all(np.isfinite(array) & (array >= 0)):
        raise RamoInputError(f"{what}: expected finite values >= 0, got {value}")
    return array


def nonnegative_finite(values: np.ndarray) -> bool:
    return bool(np.isfinite(values).all() and (values >= 0).all())


def _row_layout(groups) -> tuple[dict[str, slice], dict[str, slice], int, int]:
    """Where each of `groups` (RowGroups in declaration order) sits: its rows within
    its block (the soft equalities', then the inequalities'), its slacks within the
    slack vector (soft rows only: equalities first), and the two blocks' sizes."""
    eq = [g for g in groups if g.kind == "soft_equality"]
    ineq = [g for g in groups if g.kind != "soft_equality"]
    rows: dict[str, slice] = {}
    slacks: dict[str, slice] = {}
    row, slack = 0, 0
    for g in eq:
        rows[g.name] = slice(row, row + g.n_rows)
        slacks[g.name] = slice(slack, slack + g.n_rows)
        row, slack = row + g.n_rows, slack + g.n_rows
    n_eq, row = row, 0
    for g in ineq:
        rows[g.name] = slice(row, row + g.n_rows)
        if g.kind == "soft_inequality":
            slacks[g.name] = slice(slack, slack + g.n_rows)
            slack += g.n_rows
        row += g.n_rows
    return rows, slacks, n_eq, row


class TaskLayout:
    """The arrays of a task's QP in their fixed layout, and the passes over all of them
    at once (the base of `TaskRows`, which sets them, and of `CompiledTask`, which solves
    them).

    Attributes:
        nv: size of v.
        num_slacks: number of slack variables (one per soft row).
        num_rows: total number of constraint rows (soft equality + inequality).
    """

    def __init__(self, variables: Mapping[str, slice], groups: Mapping[str, RowGroup],
                 limit_dampers: Mapping[str, tuple[str, np.ndarray]], lower: np.ndarray,
                 upper: np.ndarray, regularization: np.ndarray, infinity: float) -> None:
        """The layout of `groups` on v (`variables`: each group's slice); `lower`,
        `upper` and `regularization` per entry of v; `limit_dampers` name -> (variable
        group, gain per entry); `infinity` is what an unbounded side of l or u is
        clipped to in `_l_osqp`, `_u_osqp`."""
        self.nv = max(sl.stop for sl in variables.values())
        self._var_slices = dict(variables)
        self._groups = dict(groups)
        self._infinity = float(infinity)

        # Row layout: equality block and inequality block, each in declaration order;
        # each group's rows within its block and its slacks within the slack vector.
        self._row_slice, self._slack_slice, self._n_eq, self._n_in = _row_layout(
            self._groups.values())
        self.num_slacks = sum(sl.stop - sl.start for sl in self._slack_slice.values())
        self.num_rows = self._n_eq + self._n_in
        self._nx = self.nv + self.num_slacks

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
        self._b_eq = self._u[:n_eq]  # l = u there (`task_bounds.push_bounds`)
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
        self._lower = np.array(lower, dtype=float)
        self._upper = np.array(upper, dtype=float)
        # The limit dampers' e (+inf: inactive) and gains, per entry of v.
        self._dampers = {name: self._var_slices[group]
                         for name, (group, _) in limit_dampers.items()}
        self._damper_gain = np.ones(nv)  # (where no damper is, e stays +inf)
        for name, (group, gain) in limit_dampers.items():
            self._damper_gain[self._var_slices[group]] = gain
        self._regularization = np.array(regularization, dtype=float)
        self._bad: dict[str, str] = {}  # what setters found non-finite -> message
        # The bounds of v in l and u; the slacks' after them are fixed: free for the
        # equality rows, >= 0 for the soft inequalities.
        self._v_bounds = slice(n_eq + n_in, n_eq + n_in + nv)
        self._l[n_eq + n_in:], self._u[n_eq + n_in:] = -np.inf, np.inf
        self._l[n_eq + n_in + nv + n_eq:] = 0.0
        # l and u as OSQP takes them, with +-inf clipped to its infinity.
        self._l_osqp, self._u_osqp = np.empty_like(self._l), np.empty_like(self._u)
        self._push_numbers()

        self._init_sparsity()
        # The hard rows' indices in A (the dampers whose binding a solution reports).
        self._hard_rows = n_eq + np.flatnonzero(self._hard_in)
        self._dirty_rows = True
        # Views handed out (`row`, `limit_damper`): the numbers may change unseen.
        self._in_place = False
        self._dirty_cost = False
        self._dirty_box = False

    def _init_sparsity(self) -> None:
        """The fixed sparsity pattern of A: each row's J where its group's columns are;
        slacks and bounds are identities. Column-major (CSC) order, as OSQP stores it.
        Flat indices into A: where the rows' J must stay 0 (outside their groups'
        columns), and OSQP's values in CSC order (`_Ax`, gathered per tick)."""
        nv, n_eq, n_in = self.nv, self._n_eq, self._n_in
        pattern = self._A != 0
        for name, g in self._groups.items():
            first = self._row_slice[name].start + (0 if g.kind == "soft_equality" else n_eq)
            pattern[first:first + g.n_rows, :nv] = g.columns
        outside = np.zeros_like(pattern)
        outside[:n_eq + n_in, :nv] = ~pattern[:n_eq + n_in, :nv]
        self._outside = np.flatnonzero(outside)
        cols, rows = np.nonzero(pattern.T)
        self._pattern = np.ravel_multi_index((rows, cols), self._A.shape)
        self._Ax = self._A.take(self._pattern)
        self._A_flat = self._A.reshape(-1)  # a view
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=self._nx))])
        self._A_indices = rows, indptr  # the CSC structure (`_sparse_A`)

    # ----- layout --------------------------------------------------------------------
    def slice(self, name: str) -> slice:
        """The indices of variable group `name` in v."""
        if name not in self._var_slices:
            raise KeyError(f"unknown variable group {name!r}; "
                           f"groups: {list(self._var_slices)}")
        return self._var_slices[name]

    def slack_slice(self, name: str) -> slice:
        """Indices of a soft row group's slacks in `TaskSolution.slacks`."""
        self._group(name)
        if name not in self._slack_slice:
            raise KeyError(f"row group {name!r} is hard and has no slacks")
        return self._slack_slice[name]

    def row_names(self) -> tuple[str, ...]:
        return tuple(self._groups)

    def _group(self, name: str) -> RowGroup:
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

    def _rows_fine(self) -> bool:
        """The quick check that no row is at fault (`gather_and_check`), which also
        gathers this tick's values of A into OSQP's order."""
        return gather_and_check(self._A_flat, self._pattern, self._Ax, self._outside,
                                 self._e_eq, self._e_one_sided)

    def _push_numbers(self) -> None:
        """The bounds l and u from this tick's e and K and the limits (`push_bounds`)."""
        push_bounds(self._e_eq, self._gain_eq, self._e_in, self._gain_in, self._hard_in,
                     self._damper_gain, self._damper_e_lower, self._damper_e_upper,
                     self._lower, self._upper, self._l, self._u, self._l_osqp, self._u_osqp,
                     self._infinity)

    def _sparse_A(self) -> scipy.sparse.csc_matrix:
        """A in its fixed sparsity pattern, with this tick's values (`_Ax`)."""
        rows, indptr = self._A_indices
        return scipy.sparse.csc_matrix((self._Ax, rows, indptr), shape=self._A.shape)
