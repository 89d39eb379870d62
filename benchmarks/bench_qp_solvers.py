"""The controller's QP on the ticks where the arm's dampers bind, by several solvers,
printing JSON: time per solve (median, p99, max), the largest error of the commanded
velocities against an interior-point answer (Clarabel, tight tolerances) and the
largest violation of a hard row, per solver.

The ticks are recorded from `ramo-drake bench controller --scene binding` (the same
motion, a ball of points where the arm passes). OSQP is run as the controller runs it
(its settings, warm-started from the previous tick's answer, as it
was until DAQP replaced it; here on a dense pattern, so its times are those of a larger
factorisation than the controller's, its iterations the same); DAQP (a dual active-set
method, as eTaSL's qpOASES is), ProxQP (proxsuite) and PIQP (proximal interior point)
from their own cold starts, on the same dense data.

    .venv/bin/python benchmarks/bench_qp_solvers.py [--repeats 5] [--json FILE]

Needs `daqp`, `proxsuite` and `piqp` (`.venv/bin/pip install daqp proxsuite piqp`); a
solver that is not installed is skipped.
"""

import argparse
import importlib
import json
import time

import numpy as np
import scipy.sparse

from ramo_drake.application.bench_controller import record_binding_ticks
from ramo_drake.config.scenario import load_scenario
from ramo_drake.control.task import DEFAULT_OSQP_OPTIONS

INFINITY = 1e20  # what counts as an unbounded side for the solvers that take one


def osqp_solver():
    import osqp

    state = {}

    def dense(M):  # every entry stored: the pattern stays as the values change
        rows, cols = M.shape
        return scipy.sparse.csc_matrix((M.ravel(order="F"), np.tile(np.arange(rows), cols),
                                        np.arange(0, rows * cols + 1, rows)), shape=M.shape)

    def solve(qp, previous):
        P = scipy.sparse.csc_matrix(np.diag(np.diag(qp.P)))
        if "m" not in state:
            m = osqp.OSQP()
            m.setup(P, np.zeros(len(qp.P)), dense(qp.A), qp.l, qp.u, **DEFAULT_OSQP_OPTIONS)
            state["m"] = m
        m = state["m"]
        m.update(Px=P.data, Ax=dense(qp.A).data, l=qp.l, u=qp.u)
        if previous is not None:
            m.warm_start(x=previous[0], y=previous[1])
        result = m.solve()
        return result.x, result.y, int(result.info.iter)
    return solve


def daqp_solver():
    import daqp

    def solve(qp, previous):
        x, _, exitflag, info = daqp.solve(qp.P, np.zeros(len(qp.P)), qp.A,
                                          np.minimum(qp.u, INFINITY),
                                          np.maximum(qp.l, -INFINITY),
                                          np.zeros(len(qp.l), dtype=np.intc))
        assert exitflag > 0, exitflag
        return x, None, int(info["iterations"])
    return solve


def proxqp_solver():
    import proxsuite

    def solve(qp, previous):
        n, m = qp.A.shape[1], qp.A.shape[0]
        solver = proxsuite.proxqp.dense.QP(n, 0, m)
        solver.settings.eps_abs = 1e-7
        solver.settings.eps_rel = 0.0
        solver.init(qp.P, np.zeros(n), None, None, qp.A, np.maximum(qp.l, -INFINITY),
                    np.minimum(qp.u, INFINITY))
        solver.solve()
        return solver.results.x.copy(), None, int(solver.results.info.iter)
    return solve


def piqp_solver():
    import piqp

    def solve(qp, previous):
        n = qp.A.shape[1]
        solver = piqp.DenseSolver()
        solver.settings.eps_abs = 1e-7
        solver.settings.eps_rel = 0.0
        equal = qp.l == qp.u
        rows = ~equal
        solver.setup(qp.P, np.zeros(n), qp.A[equal], qp.u[equal], qp.A[rows],
                     np.maximum(qp.l[rows], -INFINITY), np.minimum(qp.u[rows], INFINITY))
        solver.solve()
        return solver.result.x.copy(), None, int(solver.result.info.iter)
    return solve


SOLVERS = {"osqp": ("osqp", osqp_solver), "daqp": ("daqp", daqp_solver),
           "proxqp": ("proxsuite", proxqp_solver), "piqp": ("piqp", piqp_solver)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    ticks, nv = record_binding_ticks(load_scenario())
    references = [qp.interior_point_answer() for qp in ticks]
    out = {"ticks": len(ticks), "variables": int(ticks[0].P.shape[0]),
           "rows": int(ticks[0].A.shape[0]), "solvers": {}}
    for name, (module, make) in SOLVERS.items():
        try:
            importlib.import_module(module)
        except ImportError:
            out["solvers"][name] = "not installed"
            continue
        times, errors, violations, iterations = [], [], [], []
        for _ in range(args.repeats):
            solve, previous = make(), None
            for qp, x_ref in zip(ticks, references):
                start = time.perf_counter()
                x, y, its = solve(qp, previous)
                times.append(time.perf_counter() - start)
                previous = (x, y)
                errors.append(float(np.abs(x[:nv] - x_ref[:nv]).max()))
                hard = qp.hard_rows
                violations.append(float(max(0.0, (qp.l[hard] - qp.A[hard] @ x).max())))
                iterations.append(its)
        ms = 1e3 * np.array(times)
        out["solvers"][name] = {
            "solve_ms": {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                         "max": float(ms.max())},
            "iterations": {"mean": float(np.mean(iterations)), "max": int(max(iterations))},
            "max_velocity_error": max(errors), "max_hard_row_violation": max(violations)}
    text = json.dumps(out, indent=2)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
