"""The per-tick numbers of a task's QP (`TaskRows`): the setters of each row group's
Jacobian J and value e, its gain and weight, the regularisation, the variable limits
and the limit dampers, writing into the arrays of `task_layout.TaskLayout`, and the
checks that name what cannot be solved.

Setters never raise on non-finite numbers (a controller's tick must not): what is not
finite is recorded, and `TaskRows._faults` names it so that the solve can stop.
"""

from __future__ import annotations

import numpy as np

from ramo_drake.control.task_layout import TaskLayout, nonnegative_finite, per_row


class TaskRows(TaskLayout):
    """The per-tick numbers of a task's QP in their fixed layout, with their setters and
    checks (the base of `CompiledTask`, which solves them)."""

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
        self._gain[name][:] = per_row(gain, g.n_rows, f"gain of {name!r}")
        self._check(f"gain:{name}", self._gain[name], f"gain of {name!r}")
        self._dirty_rows = True

    def set_weight(self, name: str, weight) -> None:
        """This tick's weight of a soft row group (scalar or per row, >= 0)."""
        g = self._group(name)
        if g.kind == "hard_inequality":
            raise KeyError(f"row group {name!r} is hard and has no weight")
        self._weight[name][:] = per_row(weight, g.n_rows, f"weight of {name!r}")
        self._check(f"weight:{name}", self._weight[name], f"weight of {name!r}")
        self._dirty_cost = True

    def set_regularization(self, name: str, weight) -> None:
        """This tick's regularisation weight of a variable group (>= 0)."""
        sl = self.slice(name)
        self._regularization[sl] = per_row(weight, sl.stop - sl.start,
                                            f"regularization of {name!r}")
        self._check(f"regularization:{name}", self._regularization[sl],
                    f"regularization of {name!r}")
        self._dirty_cost = True

    def set_variable_limits(self, name: str, lower, upper) -> None:
        """This tick's bounds on a variable group, widened to contain 0 (+-inf allowed;
        NaN makes the next solve a stop)."""
        sl = self.slice(name)
        n = sl.stop - sl.start
        lo = per_row(lower, n, f"limits of {name!r} lower")
        hi = per_row(upper, n, f"limits of {name!r} upper")
        key = f"limits:{name}"
        if np.isnan(lo).any() or np.isnan(hi).any():
            self._bad[key] = f"limits of {name!r} have NaN values"
            return
        self._bad.pop(key, None)
        self._lower[sl], self._upper[sl] = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        self._dirty_box = True

    def _check(self, key: str, values: np.ndarray, what: str) -> None:
        if nonnegative_finite(values):
            self._bad.pop(key, None)
        else:
            self._bad[key] = f"{what} is not finite and >= 0"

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
