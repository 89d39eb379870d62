"""The eTaSL-like task specification and its QP: solutions, robustness, build-once."""

import time

import numpy as np
import pytest

from ramo_drake.config.errors import RamoInputError
from ramo_drake.control.task_spec import TaskSpec

TOL = 1e-3  # OSQP without polishing: about eps_abs/eps_rel = 1e-5 relative, with margin


def _count(prog):
    return (len(prog.GetAllConstraints()), len(prog.GetAllCosts()),
            prog.num_vars())


def test_layout_and_sizes():
    spec = TaskSpec({"qdot": 7, "sdot": 1, "chidot": 3})
    assert spec.nv == 11
    assert spec.slice("sdot") == slice(7, 8)
    spec.add_soft_equality("track", 3, 1.0, 2.0)
    spec.add_soft_inequality("soft_limit", 2, 10.0, 1.0)
    spec.add_hard_inequality("collision", 4, 5.0)
    task = spec.compile()
    assert task.nv == 11 and task.num_slacks == 5 and task.num_rows == 9
    assert task.slack_slice("soft_limit") == slice(3, 5)
    # One equality, one inequality, one bounding box, one cost.
    assert _count(task.prog) == (3, 1, 16)
    with pytest.raises(KeyError, match="collision"):
        task.slack_slice("collision")
    with pytest.raises(KeyError, match="unknown row group 'nope'"):
        task.set_row("nope", np.zeros((1, 11)), [0.0])
    with pytest.raises(ValueError, match="expected J"):
        task.set_row("track", np.zeros((3, 10)), np.zeros(3))


def test_bad_specifications_are_refused():
    with pytest.raises(RamoInputError, match="'q'"):
        TaskSpec({"q": 0})
    spec = TaskSpec({"v": 2})
    spec.add_soft_equality("a", 1, 1.0, 1.0)
    with pytest.raises(RamoInputError, match="declared twice"):
        spec.add_hard_inequality("a", 1, 1.0)
    with pytest.raises(RamoInputError, match="weight"):
        spec.add_soft_equality("b", 1, -1.0, 1.0)
    with pytest.raises(RamoInputError, match="direction"):
        spec.add_monitor("m", 1.0, "sideways")
    with pytest.raises(RamoInputError, match="limits of 'v'"):
        spec.set_variable_limits("v", 1.0, -1.0)


def test_unconstrained_soft_equality_tracks_exactly():
    spec = TaskSpec({"v": 1})
    spec.add_soft_equality("track", 1, 1.0, 4.0)
    spec.set_regularization("v", 1e-8)
    task = spec.compile()
    J, e, K = 2.0, 0.3, 4.0
    task.set_row("track", [[J]], [e])
    sol = task.solve()
    assert sol.success and sol.status == "ok"
    assert sol.v[0] == pytest.approx(-K * e / J, abs=TOL)
    assert sol.slacks[0] == pytest.approx(0.0, abs=TOL)


def test_weights_trade_off_conflicting_soft_rows():
    # Row a wants v = 1, row b wants v = -1: the optimum is (w_a - w_b)/(w_a + w_b).
    spec = TaskSpec({"v": 1})
    spec.add_soft_equality("a", 1, 3.0, 1.0)
    spec.add_soft_equality("b", 1, 1.0, 1.0)
    spec.set_regularization("v", 0.0)
    task = spec.compile()
    task.set_row("a", [[1.0]], [-1.0])
    task.set_row("b", [[1.0]], [1.0])
    assert task.solve().v[0] == pytest.approx(0.5, abs=TOL)
    task.set_weight("a", 1.0)
    task.set_weight("b", 3.0)  # per-tick weight change updates the Hessian
    assert task.solve().v[0] == pytest.approx(-0.5, abs=TOL)
    task.set_gain("a", 3.0)  # now a wants v = 3: (1*3 + 3*(-1))/4 = 0
    assert task.solve().v[0] == pytest.approx(0.0, abs=TOL)


def test_hard_damper_limits_the_approach_and_allows_standing_still():
    # Tracking pulls v to -2; the damper J v >= -K e with e = 0.1, K = 5 allows -0.5.
    spec = TaskSpec({"v": 2})
    spec.add_soft_equality("track", 2, 1.0, 1.0)
    spec.add_hard_inequality("collision", 1, 5.0)
    task = spec.compile()
    task.set_row("track", np.eye(2), [2.0, 0.0])
    task.set_row("collision", [[1.0, 0.0]], [0.1])
    sol = task.solve()
    assert sol.success
    assert sol.v[0] >= -0.5 - 1e-4
    assert sol.v[0] == pytest.approx(-0.5, abs=TOL)
    assert sol.v[1] == pytest.approx(0.0, abs=TOL)
    # Without tracking, v = 0 (the stop) satisfies the damper when e >= 0.
    task.set_row("track", np.zeros((2, 2)), [0.0, 0.0])
    assert np.allclose(task.solve().v, 0.0, atol=TOL)


def test_violated_damper_stays_feasible_and_moves_back_to_safety():
    # e < 0 (already in collision): rhs min(-K e, 0) = 0 so v = 0 is feasible; the
    # tracking that pushes further in is refused, tracking out is allowed.
    spec = TaskSpec({"v": 1})
    spec.add_soft_equality("track", 1, 1.0, 1.0)
    spec.add_hard_inequality("collision", 1, 10.0)
    task = spec.compile()
    task.set_row("collision", [[1.0]], [-0.2])  # -K e = 2 would force v >= 2
    task.set_row("track", [[1.0]], [1.0])  # wants v = -1
    sol = task.solve()
    assert sol.success
    assert sol.v[0] == pytest.approx(0.0, abs=TOL)
    task.set_row("track", [[1.0]], [-1.0])  # wants v = +1: away from the obstacle
    assert task.solve().v[0] == pytest.approx(1.0, abs=TOL)


def test_infinite_distance_deactivates_an_inequality_row():
    spec = TaskSpec({"v": 1})
    spec.add_soft_equality("track", 1, 1.0, 1.0)
    spec.add_hard_inequality("collision", 1, 0.0)  # K = 0: 0 * inf must not be NaN
    task = spec.compile()
    task.set_row("track", [[1.0]], [1.0])
    task.set_row("collision", [[1.0]], [np.inf])
    sol = task.solve()
    assert sol.success and sol.v[0] == pytest.approx(-1.0, abs=TOL)


def test_soft_inequality_gives_way_by_its_weight():
    # Tracking wants v = -1 (weight 1), soft inequality v >= 0 (weight 3): v = -1/4.
    spec = TaskSpec({"v": 1})
    spec.add_soft_equality("track", 1, 1.0, 1.0)
    spec.add_soft_inequality("keep_out", 1, 3.0, 1.0)
    spec.set_regularization("v", 0.0)
    task = spec.compile()
    task.set_row("track", [[1.0]], [1.0])
    task.set_row("keep_out", [[1.0]], [0.0])
    sol = task.solve()
    assert sol.v[0] == pytest.approx(-0.25, abs=TOL)
    assert sol.slacks[task.slack_slice("keep_out")][0] == pytest.approx(0.25, abs=TOL)
    # Satisfied rows cost nothing: slack 0.
    task.set_row("keep_out", [[1.0]], [5.0])
    sol = task.solve()
    assert sol.v[0] == pytest.approx(-1.0, abs=TOL)
    assert sol.slacks[task.slack_slice("keep_out")][0] == pytest.approx(0.0, abs=TOL)


def test_variable_limits_are_respected_and_always_contain_zero():
    spec = TaskSpec({"a": 2, "b": 1})
    spec.add_soft_equality("track", 3, 1.0, 1.0)
    spec.set_variable_limits("a", -0.5, 0.5)
    spec.set_variable_limits("b", 0.2, 1.0)  # widened to [0, 1]
    task = spec.compile()
    task.set_row("track", np.eye(3), [-2.0, 2.0, 2.0])  # wants (2, -2, -2)
    sol = task.solve()
    np.testing.assert_allclose(sol.v, [0.5, -0.5, 0.0], atol=TOL)
    assert np.all(sol.v[:2] <= 0.5) and np.all(sol.v[:2] >= -0.5)  # exact: clipped
    task.set_variable_limits("b", [-1.0], [-0.3])  # per tick; widened to [-1, 0]
    task.set_variable_limits("a", [-0.1, -np.inf], [0.1, np.inf])
    sol = task.solve()
    np.testing.assert_allclose(sol.v, [0.1, -2.0, -1.0], atol=TOL)


def test_program_is_built_once():
    spec = TaskSpec({"qdot": 7, "sdot": 1})
    spec.add_soft_equality("track", 3, 1.0, 1.0)
    spec.add_hard_inequality("collision", 5, 1.0)
    task = spec.compile()
    before = _count(task.prog)
    rng = np.random.default_rng(0)
    for _ in range(30):
        task.set_row("track", rng.normal(size=(3, 8)), rng.normal(size=3))
        task.set_row("collision", rng.normal(size=(5, 8)), rng.uniform(0, 1, 5))
        task.set_weight("track", rng.uniform(0.5, 2))
        task.set_variable_limits("qdot", -1.0, 1.0)
        assert task.solve().success
    assert _count(task.prog) == before


def test_non_finite_inputs_stop_with_a_status_and_no_exception():
    spec = TaskSpec({"v": 2})
    spec.add_soft_equality("track", 1, 1.0, 1.0)
    spec.add_hard_inequality("collision", 1, 1.0)
    task = spec.compile()
    task.set_row("track", [[1.0, 0.0]], [1.0])
    assert task.solve().success
    task.set_row("collision", [[np.nan, 0.0]], [0.1])
    sol = task.solve()
    assert not sol.success
    assert sol.status == "row 'collision' has non-finite values"
    np.testing.assert_array_equal(sol.v, [0.0, 0.0])
    assert np.isfinite(sol.slacks).all()
    # A finite row clears it.
    task.set_row("collision", [[1.0, 0.0]], [0.1])
    assert task.solve().success
    # -inf e, NaN limits, NaN weight, inf gain: all stops, none raise.
    pokes = [
        (lambda t: t.set_row("collision", [[1.0, 0.0]], [-np.inf]), "'collision'"),
        (lambda t: t.set_row("track", [[1.0, 0.0]], [np.inf]), "'track'"),
        (lambda t: t.set_variable_limits("v", [np.nan, 0.0], 1.0), "limits of 'v'"),
        (lambda t: t.set_weight("track", np.nan), "weight of 'track'"),
        (lambda t: t.set_gain("collision", np.inf), "gain of 'collision'"),
    ]
    for poke, culprit in pokes:
        fresh = spec.compile()
        fresh.set_row("track", [[1.0, 0.0]], [1.0])
        poke(fresh)
        sol = fresh.solve()
        assert not sol.success and culprit in sol.status, sol.status
        np.testing.assert_array_equal(sol.v, [0.0, 0.0])


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_when_the_solver_fails_the_interior_point_fallback_answers(solver, monkeypatch):
    import ramo_drake.control.task as task_module

    spec = TaskSpec({"v": 1})
    spec.add_soft_equality("track", 1, 1.0, 1.0)
    spec.add_hard_inequality("floor", 1, 1.0)
    # OSQP cannot converge in one iteration, nor DAQP in none.
    monkeypatch.setattr(task_module, "DAQP_ITERATION_LIMIT", 0)
    task = spec.compile({"max_iter": 1}, solver=solver)
    task.set_row("track", [[1.0]], [1.0])
    task.set_row("floor", [[1.0]], [0.5])  # v >= -0.5 binds
    sol = task.solve()
    assert sol.success and sol.status == "ok"
    np.testing.assert_allclose(sol.v, [-0.5], atol=1e-4)


def test_the_solvers_agree_on_a_program_with_every_kind_of_row():
    spec = TaskSpec({"a": 2, "b": 1})
    spec.add_soft_equality("track", 2, [1.0, 2.0], 1.0, columns=("a",))
    spec.add_soft_inequality("soft", 1, 5.0, 1.0)
    spec.add_hard_inequality("hard", 1, 2.0)
    spec.add_limit_damper("limits", "b", 1.0)
    spec.set_variable_limits("a", [-1.0, -1.0], [1.0, 1.0])
    answers = []
    for solver in ("daqp", "osqp"):
        task = spec.compile(solver=solver)
        task.set_row("track", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [2.0, -0.2])
        task.set_row("soft", [[1.0, 1.0, 1.0]], [-0.1])
        task.set_row("hard", [[0.0, 1.0, -1.0]], [0.05])
        lower, upper = task.limit_damper("limits")
        lower[:], upper[:] = 0.3, 0.02
        sol = task.solve()
        assert sol.success, sol.status
        answers.append(sol.v)
    np.testing.assert_allclose(answers[0], answers[1], atol=TOL)
    a0, a1, b = answers[0]
    assert a0 >= -1.0 - 1e-9 and a1 - b >= -0.1 - 1e-9 and -0.3 - 1e-9 <= b <= 0.02 + 1e-9


def test_monitors_fire_once_on_crossing():
    spec = TaskSpec({"v": 1})
    spec.add_monitor("arrived", 0.99, "above")
    spec.add_monitor("close", 0.01, "below")
    task = spec.compile()
    fired = [task.update_monitor("arrived", s, t) for t, s in
             enumerate([0.5, 0.98, np.nan, 0.995, 1.0, 0.3, 1.0])]
    assert fired == [False, False, False, True, False, False, False]
    assert task.monitors() == {"arrived": 3.0}
    assert task.update_monitor("close", 0.005, 7.5)
    assert task.monitors() == {"arrived": 3.0, "close": 7.5}
    task.reset_monitors()
    assert task.monitors() == {} and task.update_monitor("close", 0.0, 9.0)
    with pytest.raises(KeyError, match="unknown monitor"):
        task.update_monitor("nope", 0.0, 0.0)


def test_benchmark_like_solve_time():
    """~14 variables and ~40 rows, like the approach task; prints the median time."""
    groups = {"qdot": 7, "sdot": 1, "chidot": 3, "fdot": 2, "alphadot": 1}
    spec = TaskSpec(groups)
    spec.add_soft_equality("position", 3, 10.0, 5.0)
    spec.add_soft_equality("orientation", 3, 10.0, 5.0)
    spec.add_soft_equality("endpoint", 3, 100.0, 5.0)
    spec.add_soft_equality("preferred", 2, 0.01, 1.0)
    spec.add_soft_equality("speed", 1, 1.0, 1.0)
    spec.add_hard_inequality("grasp_limits", 4, 5.0)
    spec.add_hard_inequality("latent", 6, 1.0)
    spec.add_hard_inequality("collision", 18, 5.0)
    spec.set_variable_limits("qdot", -1.5, 1.5)
    task = spec.compile()
    nv = task.nv
    assert nv == 14 and task.num_rows == 40
    rng = np.random.default_rng(0)
    rows = {name: g.n_rows for name, g in task._groups.items()}
    J = {name: rng.normal(size=(n, nv)) for name, n in rows.items()}
    times, iterations, failures = [], [], 0
    for tick in range(200):
        for name, n in rows.items():
            J[name] += 0.01 * rng.normal(size=J[name].shape)  # a slowly changing task
            e = (rng.uniform(0.0, 0.3, n) if name in ("collision", "latent", "grasp_limits")
                 else 0.1 * np.sin(0.05 * tick + np.arange(n)))
            task.set_row(name, J[name], e)
        sol = task.solve()
        failures += not sol.success
        times.append(sol.solve_time_s)
        iterations.append(sol.iterations)
    print(f"\nQP 14 vars x 40 rows: median solve {1e3 * np.median(times):.3f} ms, "
          f"p95 {1e3 * np.percentile(times, 95):.3f} ms, median iterations "
          f"{np.median(iterations):.0f}, failures {failures}/200")
    assert failures == 0
    # Python overhead of a per-tick update (not asserted as a time, just printed).
    start = time.perf_counter()
    for name in rows:
        task.set_row(name, J[name], np.zeros(rows[name]))
    print(f"set_row for all groups: {1e6 * (time.perf_counter() - start):.0f} us")


def test_declared_columns_give_the_same_solution_and_refuse_others():
    # The same task with and without declared columns (the QP's sparsity pattern).
    def compiled(columns):
        spec = TaskSpec({"a": 2, "b": 1})
        spec.add_soft_equality("track", 2, 1.0, 1.0, columns=columns and ("a",))
        spec.add_hard_inequality("limit", 1, 1.0, columns=columns and ("b",))
        spec.add_soft_equality("pull", 1, 1.0, 1.0, columns=columns and ("b",))
        task = spec.compile()
        task.set_row("track", [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], [1.0, -1.0])
        task.set_row("limit", [[0.0, 0.0, -1.0]], [0.2])  # b <= 0.2
        task.set_row("pull", [[0.0, 0.0, 1.0]], [-1.0])  # wants b = 1
        return task

    dense, sparse = compiled(None).solve(), compiled(True).solve()
    assert sparse.success
    np.testing.assert_allclose(sparse.v, dense.v, atol=1e-6)
    np.testing.assert_allclose(sparse.v, [-1.0, 0.5, 0.2], atol=TOL)
    task = compiled(True)
    task.set_row("limit", [[1.0, 0.0, -1.0]], [0.2])  # touches "a": not declared
    sol = task.solve()
    assert not sol.success and sol.status == "row 'limit' is nonzero outside its columns"
    task.set_row("limit", [[0.0, 0.0, -1.0]], [0.2])
    assert task.solve().success


def _tracking_task(limits: str):
    """v (3) pulled to (2, -2, -0.5), with dampers on the position x of v: x in
    [-1, 1]^3 at x = (0.9, -0.95, 0.0), gain 5, as two rows each ("rows") or as a
    limit damper ("damper")."""
    spec = TaskSpec({"v": 3, "w": 1})
    spec.add_soft_equality("track", 3, 1.0, 1.0, columns=("v",))
    if limits == "rows":
        spec.add_hard_inequality("limits", 6, 5.0, columns=("v",))
    else:
        spec.add_limit_damper("limits", "v", 5.0)
    task = spec.compile()
    task.set_row("track", np.hstack([np.eye(3), np.zeros((3, 1))]), [-2.0, 2.0, 0.5])
    x = np.array([0.9, -0.95, 0.0])
    if limits == "rows":
        task.set_row("limits", np.hstack([np.vstack([np.eye(3), -np.eye(3)]), np.zeros((6, 1))]),
                     np.concatenate([x + 1.0, 1.0 - x]))
    else:
        task.set_values("limits", np.concatenate([x + 1.0, 1.0 - x]))
    return task


def test_a_limit_damper_bounds_like_its_rows_without_adding_rows():
    rows, damper = _tracking_task("rows"), _tracking_task("damper")
    assert damper.num_rows == rows.num_rows - 6
    expected, sol = rows.solve(), damper.solve()
    assert sol.success
    np.testing.assert_allclose(sol.v, expected.v, atol=1e-5)
    # v <= K (1 - x) = 0.5 and v >= -K (x + 1) = -0.25; the third is free.
    np.testing.assert_allclose(sol.v, [0.5, -0.25, -0.5, 0.0], atol=TOL)
    # A violated limit lets v stand still or move back, never further out; +inf is
    # no limit at all.
    damper.set_values("limits", [np.inf, np.inf, np.inf, -0.1, np.inf, np.inf])
    np.testing.assert_allclose(damper.solve().v, [0.0, -2.0, -0.5, 0.0], atol=TOL)


def test_a_bad_limit_damper_is_refused_or_stops_the_solve():
    spec = TaskSpec({"v": 2, "w": 1})
    with pytest.raises(RamoInputError, match="gain"):
        spec.add_limit_damper("other", "w", -1.0)
    spec.add_limit_damper("limits", "v", 1.0)
    with pytest.raises(RamoInputError, match="declared twice"):
        spec.add_soft_equality("limits", 1, 1.0, 1.0)
    with pytest.raises(RamoInputError, match="'v' already has one"):
        spec.add_limit_damper("more_limits", "v", 1.0)
    task = spec.compile()
    with pytest.raises(ValueError, match=r"expected e \(4,\)"):
        task.set_values("limits", [1.0, 1.0])
    task.set_values("limits", [1.0, np.nan, 1.0, 1.0])
    sol = task.solve()
    assert not sol.success and sol.status == "limit damper 'limits' has non-finite values"
    task.set_values("limits", [1.0, 1.0, 1.0, 1.0])
    assert task.solve().success


def test_rows_written_in_place_are_solved_and_checked():
    by_copy, in_place = (_tracking_task("rows") for _ in range(2))
    J, e = in_place.row("track")
    J[:, :3] = 2.0 * np.eye(3)  # the same rows, written where the program keeps them
    e[:] = [-1.0, 1.0, 0.25]
    by_copy.set_row("track", np.hstack([2.0 * np.eye(3), np.zeros((3, 1))]), [-1.0, 1.0, 0.25])
    np.testing.assert_allclose(in_place.solve().v, by_copy.solve().v, atol=1e-6)
    J[0, 3] = 1.0  # outside the declared columns: the next solve is a stop
    sol = in_place.solve()
    assert not sol.success and sol.status == "row 'track' is nonzero outside its columns"
    J[0, 3], e[1] = 0.0, np.nan
    assert in_place.solve().status == "row 'track' has non-finite values"


def test_limit_dampers_written_in_place_are_solved_and_checked():
    task = _tracking_task("damper")
    lower, upper = task.limit_damper("limits")
    upper[0] = 0.02  # v_0 <= K e = 0.1
    np.testing.assert_allclose(task.solve().v, [0.1, -0.25, -0.5, 0.0], atol=TOL)
    lower[2] = np.nan
    assert task.solve().status == "limit damper 'limits' has non-finite values"
    with pytest.raises(KeyError, match="unknown limit damper 'track'"):
        task.limit_damper("track")
