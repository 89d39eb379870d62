"""An eTaSL-like task specification (`TaskSpec`), compiled once into one QP solved per tick.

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

`TaskSpec` declares the groups and rows; `TaskSpec.compile` builds the program once
(`task.CompiledTask`; its numbers' layout in `task_layout`).
"""

from __future__ import annotations

import math
from typing import Literal, Mapping, Sequence

import numpy as np

from ramo_drake.config.errors import RamoInputError
from ramo_drake.control.task import DEFAULT_OSQP_OPTIONS, CompiledTask
from ramo_drake.control.task_layout import Monitor, RowGroup, RowKind, nonnegative, per_row

DEFAULT_REGULARIZATION = 1e-4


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
        self._rows: dict[str, RowGroup] = {}
        self._lower = np.full(self._nv, -np.inf)
        self._upper = np.full(self._nv, np.inf)
        self._regularization = np.full(self._nv, DEFAULT_REGULARIZATION)
        self._monitors: dict[str, Monitor] = {}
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
        self._rows[name] = RowGroup(
            name, kind, n, nonnegative(weight, n, f"row group {name!r} weight"),
            nonnegative(gain, n, f"row group {name!r} gain"), mask)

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
        self._limit_dampers[name] = (variable, nonnegative(
            gain, sl.stop - sl.start, f"limit damper {name!r} gain"))

    def set_variable_limits(self, name: str, lower, upper) -> None:
        """Hard bounds on a group (scalars or arrays); widened to contain 0 so that the
        stop is always feasible."""
        sl = self.slice(name)
        n = sl.stop - sl.start
        lo = per_row(lower, n, f"limits of {name!r} lower")
        hi = per_row(upper, n, f"limits of {name!r} upper")
        if np.any(np.isnan(lo) | np.isnan(hi)) or np.any(lo > hi):
            raise RamoInputError(
                f"TaskSpec: limits of {name!r}: expected lower <= upper without NaN, got "
                f"{lower} and {upper}")
        self._lower[sl], self._upper[sl] = np.minimum(lo, 0.0), np.maximum(hi, 0.0)

    def set_regularization(self, name: str, weight) -> None:
        """The weight eps of ``eps * ||v_group||^2`` (default 1e-4); keeps the QP strictly
        convex and picks the smallest motion among equally good ones."""
        sl = self.slice(name)
        self._regularization[sl] = nonnegative(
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
        self._monitors[name] = Monitor(name, float(threshold), direction)

    def compile(self, solver_options: Mapping[str, float | int] | None = None,
                solver: Literal["daqp", "osqp"] = "daqp") -> CompiledTask:
        """Builds the program (once), solved per tick by `solver`: DAQP (default) or
        OSQP, whose options `solver_options` override (DEFAULT_OSQP_OPTIONS)."""
        if solver not in ("daqp", "osqp"):
            raise RamoInputError(f"TaskSpec.compile: solver {solver!r}: expected 'daqp' or "
                                 f"'osqp'")
        options = dict(DEFAULT_OSQP_OPTIONS)
        options.update(solver_options or {})
        return CompiledTask(self._slices, self._rows, self._limit_dampers, self._lower,
                            self._upper, self._regularization, self._monitors, options,
                            solver)
