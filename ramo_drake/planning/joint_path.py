"""Joint paths planned once, as a sense-plan-act pipeline plans them
(`plan_joint_path`): OMPL's RRTConnect between two configurations, every state and
every edge (at `resolution` in joint space) checked by a validity function, the path
shortcut by OMPL's simplifier and sampled densely for timing.

OMPL draws its samples from one random number generator per process, seeded once
(`seed_planner`). The search stops after a number of validity checks, not after a
wall-clock time: on a busy machine a time limit fails plans that an idle one finds,
and the plans of a process are then the same from run to run. A time limit remains
as a safety net.
"""

import dataclasses as dc
import time
import typing

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ramo_drake.config.controller import ControllerConfig

# OMPL's log goes to stderr; only its warnings and errors are wanted.
ou.setLogLevel(ou.LOG_WARN)


# The seed OMPL's process-wide random numbers were given (`seed_planner`), if any.
_SEEDED: typing.List[int] = []


def seed_planner(seed: int) -> bool:
    """Seeds OMPL's random numbers, the first time it is called in a process (OMPL
    refuses a new seed once it has drawn: later calls change nothing). Whether this
    call seeded them."""
    if _SEEDED:
        return False
    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    _SEEDED.append(int(seed))
    return True


@dc.dataclass(frozen=True)
class JointPlan:
    """A planned path (n, nq) from start to goal (empty when there is none), why
    there is none ("" when there is), the planner's wall time (s) and how many
    validity checks it made."""

    path: np.ndarray
    problem: str
    planning_s: float
    checks: int

    @property
    def ok(self) -> bool:
        return self.problem == ""


def plan_joint_path(start: np.ndarray, goal: np.ndarray,
                    valid: typing.Callable[[np.ndarray], bool], lower: np.ndarray,
                    upper: np.ndarray, *,
                    max_checks: int = ControllerConfig.planning_max_checks,
                    step: float = ControllerConfig.planning_range,
                    time_limit: float = 600.0, resolution: float = 0.02,
                    samples: int = 100) -> JointPlan:
    """A path from `start` to `goal` (nq,) inside [lower, upper] whose states are all
    `valid`, or the reason there is none: a start or goal that is not valid is
    refused before planning, and a planner that finds no exact path within
    `max_checks` validity checks (or, at the latest, `time_limit` seconds) gives none
    (an approximate one is not executed). The time limit is only a backstop: were it
    reached before the budget on a busy machine, plans would depend on its load.
    `step` is the longest edge RRTConnect adds at once and `resolution` the longest
    step between two checks of an edge (rad, joint space); the path comes sampled at
    `samples` states."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    nq = len(start)
    begin = time.perf_counter()
    counted = [0]

    def check(q: np.ndarray) -> bool:
        counted[0] += 1
        return bool(valid(q))

    def result(path, problem):
        return JointPlan(np.asarray(path, dtype=float).reshape(-1, nq), problem,
                         time.perf_counter() - begin, counted[0])

    for name, q in (("start", start), ("goal", goal)):
        if not (np.all(q >= lower) and np.all(q <= upper)):
            return result([], f"the {name} configuration is outside the joint limits")
        if not check(q):
            return result([], f"the {name} configuration is in collision (closer to the "
                              f"cloud than the clearance)")
    space = ob.RealVectorStateSpace(nq)
    bounds = ob.RealVectorBounds(nq)
    for j in range(nq):
        bounds.setLow(j, float(lower[j]))
        bounds.setHigh(j, float(upper[j]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(lambda state: check(np.array([state[j] for j in range(nq)])))
    information = setup.getSpaceInformation()
    information.setStateValidityCheckingResolution(resolution / space.getMaximumExtent())
    ompl_start, ompl_goal = space.allocState(), space.allocState()
    for j in range(nq):
        ompl_start[j], ompl_goal[j] = float(start[j]), float(goal[j])
    setup.setStartAndGoalStates(ompl_start, ompl_goal)
    planner = og.RRTConnect(information)
    planner.setRange(float(step))
    setup.setPlanner(planner)
    budget = ob.PlannerTerminationCondition(lambda: counted[0] >= max_checks)
    status = setup.solve(ob.plannerOrTerminationCondition(
        budget, ob.timedPlannerTerminationCondition(float(time_limit))))
    if not setup.haveExactSolutionPath():
        return result([], f"no collision-free path found within {max_checks} validity "
                          f"checks ({status})")
    setup.simplifySolution()
    path = setup.getSolutionPath()
    path.interpolate(samples)
    states = [[path.getState(i)[j] for j in range(nq)] for i in range(path.getStateCount())]
    return result(states, "")
