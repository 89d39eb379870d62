"""The `ramo-drake` sub-commands other than simulate: evaluate, teleop,
synthesize-demos, bench, learn, settle and diagram. Each loads only what it needs."""

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from ramo_drake.cli import common
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import load_scenario


def run_evaluate(args) -> None:
    from ramo_drake.application import campaign_results, evaluation

    if args.compare:
        if len(args.compare) != 3 or args.compare[0] != "compare":
            raise RamoInputError(f"evaluate {' '.join(args.compare)}: expected "
                                 f"'evaluate compare DIR_A DIR_B' or options only")
        from ramo_drake.visualization.evaluation_plots import plot_comparison

        _, a, b = args.compare
        for directory in (a, b):
            if not Path(directory).is_dir():
                raise RamoInputError(f"{directory}: no such campaign directory")
        result = campaign_results.compare(Path(a), Path(b))
        table = campaign_results.compare_markdown(result)
        if args.output:
            import json

            from ramo_drake.config.files import write_text_atomically

            args.output.mkdir(parents=True, exist_ok=True)
            write_text_atomically(args.output / "compare.json", json.dumps(result, indent=2))
            write_text_atomically(args.output / "compare.md", table)
            plot_comparison(result, args.output / "compare.png")
        print(table)
        return
    if args.output is None:
        raise RamoInputError("evaluate: -o DIR is required (where the seed reports go)")
    seeds = evaluation.parse_seeds(args.seeds)
    loaded = common.load(argparse.Namespace(scenario=args.scenario, set=args.set, seed=None))
    if loaded.scenario.clutter is None:
        raise RamoInputError(f"{args.scenario}: has no clutter; a seed changes nothing")
    if loaded.scenario.task.command != "pick_and_place":
        raise RamoInputError(f"{args.scenario}: task.command: expected pick_and_place, got "
                             f"'{loaded.scenario.task.command}'")
    summary = evaluation.run_campaign(
        args.scenario, seeds, args.output, workers=args.workers, assignments=args.set,
        resume=args.resume, force=args.force, timeout=args.timeout, ray_address=args.ray,
        quiet=args.quiet)
    print(f"{args.output / 'summary.md'}:")
    print(campaign_results.summary_markdown(summary))


def run_teleop(args) -> None:
    from pydrake.geometry import StartMeshcat

    from ramo_drake.application.recording import STOP_BUTTON, teleoperate

    loaded = common.load(args)
    common.require_positive_duration(args.duration)
    common.refuse_existing(args.record_demo)
    meshcat = StartMeshcat()
    print(f"Meshcat: {meshcat.web_url()}\nDrive the tool with the sliders (or keys Q/E, A/D, "
          f"S/W for x, y, z); press '{STOP_BUTTON}' when done.", flush=True)
    run = teleoperate(loaded, meshcat, args.duration, common.RECORD_PERIOD)
    common.save_demo(run, args.record_demo, f"taught by teleoperation in {loaded.source}")


def run_synthesize(args) -> None:
    from ramo_drake.application.recording import cell_demo_geometry
    from ramo_drake.learning.synthetic_demos import write_synthetic_demo_set

    if args.per_corner < 1:
        raise RamoInputError(f"--per-corner: expected 1 or more, got {args.per_corner}")
    loaded = load_scenario(args.scenario)
    paths = write_synthetic_demo_set(args.output, args.kind, seed=args.seed,
                                     per_corner=args.per_corner,
                                     geometry=cell_demo_geometry(loaded))
    print(f"{len(paths)} {args.kind} demonstrations for the cell of {loaded.source}: "
          f"{args.output}")


def run_bench(args) -> None:
    import json

    from ramo_drake.config.files import write_text_atomically

    loaded = load_scenario(args.scenario)
    if args.name == "perception":
        from ramo_drake.application.bench_perception import (benchmark_perception,
                                                             benchmark_pose_estimation)

        result = benchmark_perception(loaded)
        result["pose_estimation"] = benchmark_pose_estimation(loaded)
    elif args.name == "planner":
        from ramo_drake.application.bench_planner import benchmark_planner

        result = benchmark_planner()
    else:
        from ramo_drake.application.bench_controller import benchmark_controller

        if args.cloud_refresh < 0 or args.load < 0:
            raise RamoInputError("bench controller: --cloud-refresh and --load must not be "
                                 "negative")
        result = benchmark_controller(loaded, cloud_refresh_hz=args.cloud_refresh,
                                      load=args.load, scene=args.scene)
    text = json.dumps(result, indent=2)
    if args.json:  # first: a measurement is not lost with a closed stdout
        write_text_atomically(args.json, text + "\n")
    print(text)


def run_learn(args) -> None:
    from ramo_drake.learning.demonstrations import load_demonstrations
    from ramo_drake.learning.motion_model import MotionModel

    if not args.force:
        common.refuse_existing(args.output, args.plot, hint=" (or pass --force)")
    demos = load_demonstrations(args.demos)
    model = MotionModel.fit(demos, n_components=args.components,
                            explained_variance=args.explained_variance,
                            n_samples=args.samples, by=args.by,
                            kind=args.kind or args.output.stem.removesuffix("_model"))
    model.save(args.output, overwrite=args.force)
    print(f"Learned {model.n_components} components from {len(demos)} demonstrations "
          f"(explained variance {model.explained_variance_ratio.sum():.3f}, noise sigma "
          f"{1000 * model.noise_variance ** 0.5:.1f} mm): {args.output}")
    if args.plot:
        from ramo_drake.application.recording import cell_demo_geometry
        from ramo_drake.learning.model_plot import plot_motion_model

        plot_motion_model(model, args.plot, cell_demo_geometry(load_scenario(args.scenario)),
                          overwrite=args.force)
        print(f"Plot: {args.plot}")


def run_settle(args) -> None:
    from ramo_drake.cell.scene import items_not_in_bin
    from ramo_drake.cell.simulation import settle
    from ramo_drake.config.yaml_io import dump_typed_yaml

    common.refuse_existing(args.output)
    snapshot = settle(common.load(args))
    dump_typed_yaml(snapshot.scenario, args.output)
    print(f"Snapshot of {len(snapshot.scenario.objects)} settled objects: {args.output}")
    poses = {o.name: o.X_WO.GetDeterministicValue() for o in snapshot.scenario.objects}
    for name in items_not_in_bin(snapshot, poses):
        print(f"warning: {name} came to rest reaching out of the bin (over a wall or "
              f"above the rim)", file=sys.stderr)


def run_diagram(args) -> None:
    from ramo_drake.application.commanders import MakeRamoStation
    from ramo_drake.config.files import write_text_atomically

    dot = shutil.which("dot")
    if dot is None:
        raise RamoInputError("Graphviz 'dot' is not installed; the README's set-up installs it")
    loaded = common.load(args)
    diagram = MakeRamoStation(loaded)
    svg = subprocess.run([dot, "-Tsvg"], input=diagram.GetGraphvizString(max_depth=args.depth),
                         capture_output=True, text=True, check=True).stdout
    write_text_atomically(args.output, svg)
    print(f"Diagram: {args.output}")
