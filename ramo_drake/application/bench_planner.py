"""`ramo-drake bench planner`: what the sense-plan-act baseline's planning costs on
this machine, for the default scene's approaches.

Each settled default scene of `diagrams/cases/` (a bin of five items come to rest),
each item in turn the target, the arm at home: the cloud as the scenario's source
makes it, the target's points cut out as the controller's field cuts them, then
`plan_approach` (grasp choice, inverse kinematics, an RRTConnect path to the
pre-grasp, Toppra timing). Benchmarks print numbers (JSON); tests never call them.
"""

import collections
import typing
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ramo_drake.application.statistics import median_p90
from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.cell.station import build_station
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario
from ramo_drake.control.obstacle_field import build_obstacle_field
from ramo_drake.control.reach import ReachCheck
from ramo_drake.geometry.tool import virtual_tool_spheres
from ramo_drake.perception.sources import AddPointCloudSource
from ramo_drake.planning.approach_plan import plan_approach
from ramo_drake.planning.joint_path import seed_planner


def _ms(samples_s) -> typing.Optional[dict]:
    """Median, 90th percentile and maximum of durations (s), in ms; None for none."""
    if len(samples_s) == 0:
        return None
    ms = [1e3 * t for t in samples_s]
    return {**median_p90(ms), "max": max(ms)}


CASES = sorted((DEFAULT_SCENARIO.parent / "cases").glob("seed_*_settled.yaml"))


def _scene_cloud(loaded) -> typing.Tuple[np.ndarray, dict]:
    """The scenario's cloud (3, N) with the arm at home, and the items' poses."""
    station = build_station(loaded)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    home = np.concatenate([station.scene.home_q, np.zeros(len(station.scene.home_q))])
    builder.Connect(builder.AddSystem(ConstantVectorSource(home)).get_output_port(),
                    station.diagram.GetInputPort("robot_desired_state"))
    source = AddPointCloudSource(builder, station, loaded, loaded.scenario.perception)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = source.GetMyContextFromRoot(simulator.get_context())
    xyzs = np.array(source.GetOutputPort("point_cloud_W").Eval(context).xyzs(), dtype=float)
    plant = station.scene.plant
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    poses = {name: plant.EvalBodyPoseInWorld(plant_context, body)
             for name, body in station.scene.objects.items()}
    return xyzs, {name: (station.scene.object_types[name], X) for name, X in poses.items()}


def benchmark_planner(cases: typing.Sequence[Path] = tuple(CASES), *,
                      max_checks: int = ControllerConfig.planning_max_checks,
                      seed: int = 0) -> dict:
    """Plans every item's approach from home in each scene of `cases`; the planning
    time (all of it: grasp choice, inverse kinematics, path, timing) and its path
    part, the plans found and why the others were not."""
    seed_planner(seed)
    planning, path_s, checks, problems = [], [], [], collections.Counter()
    durations = []
    for case in cases:
        loaded = load_scenario(case)
        config = loaded.scenario.controller
        kin = RobotKinematics(loaded)
        reach = ReachCheck(kin, config.joint_limit_margin_deg)
        spheres = virtual_tool_spheres(kin.tool)
        xyzs, items = _scene_cloud(loaded)
        for name, (type_name, X_WO) in sorted(items.items()):
            field = build_obstacle_field(xyzs, loaded.catalog, type_name, X_WO.GetAsMatrix4(),
                                         config.target_margin, False).distance
            plan = plan_approach(kin, reach, config, field, spheres,
                                 loaded.catalog.types[type_name], X_WO, kin.home_q,
                                 max_checks=max_checks)
            planning.append(plan.planning_s)
            if plan.path is not None:
                path_s.append(plan.path.planning_s)
                checks.append(plan.path.checks)
            if plan.ok:
                durations.append(plan.trajectory.end_time() - plan.trajectory.start_time())
            else:
                problems[plan.problem.split(":")[0]] += 1
    return {
        "scenes": [str(Path(case).name) for case in cases],
        "approaches": len(planning),
        "planned": len(planning) - sum(problems.values()),
        "not_planned": dict(problems),
        "planning_ms": _ms(planning),
        "path_planning_ms": _ms(path_s),
        "validity_checks": {"median": float(np.median(checks))} if checks else None,
        "motion_s": ({"median": float(np.median(durations)), "max": float(max(durations))}
                     if durations else None),
        "max_checks": max_checks,
        "seed": seed,
    }
