"""The `ramo-drake` command: simulate | settle | diagram | teleop | synthesize-demos |
learn | bench.

The only place that parses arguments. A mistake of the user's (a bad scenario, a
missing file, a refused overwrite) ends with a one-line message and exit code 2.
"""

import argparse
import shutil
import subprocess
import sys
import typing
from pathlib import Path

import numpy as np

from ramo_drake.cell.guard import EXIT_DIVERGED, Divergence, SimulationDiverged
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import (DEFAULT_SCENARIO, LoadedScenario, load_scenario,
                                        with_seed)

EXIT_USER_ERROR = 2
# Recorded tool trajectories are sampled at this period (s).
RECORD_PERIOD = 0.01


def main(argv: typing.Optional[typing.Sequence[str]] = None) -> int:
    """Runs the command line `argv` (default: sys.argv[1:]); returns the exit code."""
    parser = _make_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args) or 0
    except RamoInputError as e:
        print(f"ramo-drake: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    except SimulationDiverged as e:
        print(f"ramo-drake: stopped: {e}", file=sys.stderr)
        return EXIT_DIVERGED


def _make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ramo-drake",
        description="Reactive Approach Motions for suction bin picking, on Drake.")
    commands = parser.add_subparsers(required=True, metavar="COMMAND")

    simulate = commands.add_parser(
        "simulate", help="run a scenario's Diagram, live in Meshcat, and save a replay")
    _add_scenario_arguments(simulate)
    simulate.add_argument("--duration", type=float,
                          help="simulated seconds (default: the scenario's simulation_duration)")
    simulate.add_argument("--replay", type=Path, metavar="FILE.html",
                          help="write the run as a self-contained Meshcat replay")
    simulate.add_argument("--no-live", action="store_true",
                          help="no live viewer: run as fast as possible")
    simulate.add_argument("--report", type=Path, metavar="FILE.json",
                          help="write the run report (pick-and-place scenarios)")
    simulate.add_argument("--quiet", action="store_true",
                          help="no progress bar (shown with --no-live on a terminal)")
    _add_set_argument(simulate)
    _add_record_argument(simulate, required=False)
    simulate.set_defaults(run=_simulate)

    evaluate = commands.add_parser(
        "evaluate", help="run a scenario on many seeds in parallel and sum up the reports; "
                         "'evaluate compare DIR_A DIR_B' pairs two campaigns by seed")
    evaluate.add_argument("compare", nargs="*", metavar="compare DIR_A DIR_B",
                          help="compare two campaign directories instead of running one")
    evaluate.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE.yaml")
    evaluate.add_argument("--seeds", default="0:20", help="a range A:B or a list 3,7,11 "
                                                          "(default 0:20)")
    evaluate.add_argument("-o", "--output", type=Path, metavar="DIR",
                          help="campaign directory (seed_N.json, summary.json, summary.md, "
                               "plots); for compare, where its table and plot go")
    evaluate.add_argument("--workers", type=int,
                          help="runs at a time on this machine (default: the number of cores)")
    evaluate.add_argument("--ray", metavar="ADDRESS",
                          help="run the seeds as Ray tasks on this cluster ('auto' or host:port)")
    _add_set_argument(evaluate)
    evaluate.add_argument("--resume", action="store_true",
                          help="run only the seeds without a complete report")
    evaluate.add_argument("--force", action="store_true", help="run every seed again")
    evaluate.add_argument("--timeout", type=float, metavar="S",
                          help="a seed still running after S seconds is killed and recorded")
    evaluate.add_argument("--quiet", action="store_true", help="no progress bar")
    evaluate.set_defaults(run=_evaluate)

    teleop = commands.add_parser(
        "teleop", help="drive the tool from Meshcat and record it as a demonstration")
    _add_scenario_arguments(teleop)
    _add_record_argument(teleop, required=True)
    teleop.add_argument("--duration", type=float, default=300.0,
                        help="stop after this many simulated seconds (default 300)")
    teleop.set_defaults(run=_teleop)

    synthesize = commands.add_parser(
        "synthesize-demos",
        help="write seeded, human-like demonstrations for the scenario's cell "
             "(approaches to or departs from the bin's 8 corners)")
    synthesize.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO,
                            metavar="FILE.yaml", help="the cell (default: the default scenario)")
    synthesize.add_argument("--seed", type=int,
                            help="seed of the variability (default 0 for approach, 1 for depart)")
    synthesize.add_argument("--kind", choices=["approach", "depart"], required=True)
    synthesize.add_argument("--per-corner", type=int, default=2,
                            help="demonstrations per bin corner (default 2)")
    synthesize.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                            help="folder for KIND_cCORNER_I.csv files (never overwritten)")
    synthesize.set_defaults(run=_synthesize)

    bench = commands.add_parser(
        "bench", help="measure a per-tick path on this machine and print JSON")
    bench.add_argument("name", choices=["perception", "controller", "planner"])
    bench.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE.yaml")
    bench.add_argument("--json", type=Path, metavar="FILE", help="also write the JSON here")
    bench.add_argument("--cloud-refresh", type=float, default=10.0, metavar="HZ",
                       help="controller: how often the bench's cloud changes (0: never; "
                            "default 10)")
    bench.add_argument("--load", type=int, default=0, metavar="N",
                       help="controller: N busy processes on the machine during the bench")
    bench.add_argument("--scene", choices=["free", "binding"], default="free",
                       help="controller: 'binding' puts points where the arm passes, so "
                            "that its dampers bind")
    bench.set_defaults(run=_bench)

    learn = commands.add_parser(
        "learn", help="learn a PPCA motion model from demonstrations (CSV or NPZ)")
    learn.add_argument("demos", nargs="+", type=Path, metavar="DEMO")
    size = learn.add_mutually_exclusive_group()
    size.add_argument("-k", "--components", type=int,
                      help="number of principal components (latent variables)")
    size.add_argument("--explained-variance", type=float, default=0.98,
                      help="keep the fewest components explaining this share of the "
                           "variance (default 0.98)")
    learn.add_argument("--samples", type=int, default=100,
                       help="samples of the path variable s per demonstration (default 100)")
    learn.add_argument("--by", choices=["time", "arc_length"], default="time",
                       help="what s normalizes (default time)")
    learn.add_argument("-o", "--output", type=Path, required=True, metavar="MODEL.npz")
    learn.add_argument("--kind", help="what the model is of, stored in it (default: the "
                                      "output's name without '_model', e.g. approach)")
    learn.add_argument("--plot", type=Path, metavar="FILE.png",
                       help="also plot the model (mean and +-0.5, +-1 sigma per component)")
    learn.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE.yaml",
                       help="the cell drawn in the plot (default: the default scenario)")
    learn.add_argument("--force", action="store_true", help="replace existing output files")
    learn.set_defaults(run=_learn)

    settle = commands.add_parser(
        "settle", help="drop the scenario's clutter, let it settle, save a snapshot scenario")
    _add_scenario_arguments(settle)
    settle.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.yaml",
                        help="the snapshot scenario to write (never overwritten)")
    settle.set_defaults(run=_settle)

    diagram = commands.add_parser("diagram", help="render the scenario's system diagram")
    _add_scenario_arguments(diagram)
    diagram.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.svg")
    diagram.add_argument("--depth", type=int, default=2,
                         help="how many levels of subdiagrams to expand (default 2)")
    diagram.set_defaults(run=_diagram)
    return parser


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE.yaml",
                        help=f"scenario file (default: {DEFAULT_SCENARIO.name})")
    parser.add_argument("--seed", type=int, help="seed of the random clutter")


def _add_set_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="change a scenario field by its dotted path, e.g. "
                             "controller.nominal_sdot=0.5 (repeatable)")


def _add_record_argument(parser: argparse.ArgumentParser, required: bool) -> None:
    parser.add_argument("--record-demo", type=Path, required=required, metavar="FILE.csv",
                        help="record the tool trajectory as a demonstration (CSV or NPZ; "
                             "never overwritten)")


def _refuse_existing(*paths: typing.Optional[Path], hint: str = "") -> None:
    """Stops before any work if an output would replace a file the user has."""
    for path in paths:
        if path is not None and path.exists():
            raise RamoInputError(
                f"{path}: exists already; choose another name or remove it{hint}")


def _load(args) -> LoadedScenario:
    from ramo_drake.config.overrides import with_overrides

    loaded = with_overrides(load_scenario(args.scenario), getattr(args, "set", []))
    return loaded if args.seed is None else with_seed(loaded, args.seed)


def _simulate(args) -> None:
    from pydrake.geometry import StartMeshcat

    from ramo_drake.application.commanders import commander_for
    from ramo_drake.cell.simulation import simulate, write_replay

    loaded = _load(args)
    duration = loaded.scenario.simulation_duration if args.duration is None else args.duration
    _require_positive_duration(duration)
    _refuse_existing(args.record_demo)
    if args.record_demo and loaded.scenario.task.command == "pick_and_place":
        raise RamoInputError("--record-demo: not available for pick_and_place scenarios")
    meshcat = StartMeshcat() if (args.replay or not args.no_live) else None
    if meshcat is not None and not args.no_live:
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    if loaded.scenario.task.command == "pick_and_place":
        return _pick_and_place(args, loaded, meshcat)
    if args.report:
        raise RamoInputError("--report: the scenario's task is not pick_and_place; "
                             "set task.command: pick_and_place")
    run = simulate(loaded, duration, meshcat=meshcat, realtime=not args.no_live,
                   commander=commander_for(loaded),
                   record_tool_period=RECORD_PERIOD if args.record_demo else None)
    print(f"Simulated {duration:g} s of {loaded.source}.")
    if loaded.scenario.task.command == "approach":
        from ramo_drake.application.pipeline import controller_in

        controller = controller_in(run.diagram)
        status = controller.status_output.Eval(controller.GetMyContextFromRoot(
            run.simulator.get_context()))
        print(f"  controller: {status.phase} {status.message}".rstrip())
        print(f"  grasp point on {status.target_type} {status.grasp_surface}: features "
              f"{np.round(status.grasp_features, 4).tolist()}, clearance to the cloud "
              f"{1000 * status.min_clearance:.1f} mm")
    for name, X_WO in run.object_poses().items():
        print(f"  {name:14s} at {X_WO.translation().round(4)}")
    if args.replay:
        write_replay(meshcat, args.replay)
        print(f"Replay: {args.replay}")
    if args.record_demo:
        _save_demo(run, args.record_demo, f"recorded from simulation of {loaded.source}")


def _pick_and_place(args, loaded, meshcat) -> typing.Optional[int]:
    import dataclasses as dc

    from ramo_drake.application.report import run_pick_and_place, write_report
    from ramo_drake.cell.simulation import write_replay

    if args.duration is not None:
        loaded = dc.replace(loaded, scenario=dc.replace(loaded.scenario, sequencer=dc.replace(
            loaded.scenario.sequencer, time_limit=args.duration)))
    show = args.no_live and not args.quiet and sys.stderr.isatty()
    with _RunProgress(loaded, show) as progress:
        report, _ = run_pick_and_place(loaded, meshcat=meshcat, realtime=not args.no_live,
                                       observer=progress.observe)
    summary = report["summary"]
    if args.report:  # first: what was measured is kept, however the run ended
        write_report(report, args.report)
    if args.replay:
        write_replay(meshcat, args.replay)
    if summary["diverged"]:
        print(f"ramo-drake: stopped: {Divergence(**summary['diverged']).message()} (after "
              f"{summary['picked']} of {summary['attempted']} picks"
              f"{'; report: ' + str(args.report) if args.report else ''})", file=sys.stderr)
        return EXIT_DIVERGED
    if args.quiet:
        return None
    print(f"Picked {summary['picked']} of {summary['attempted']} attempted in "
          f"{summary['simulated_s']:.1f} s simulated ({summary['realtime_rate']:.2f} x real "
          f"time); arm or tool contacts: {summary['arm_tool_contacts']}, held-item contacts: "
          f"{summary['held_item_contacts']}; controller tick "
          f"{summary['tick_ms']['median']:.2f} ms median.")
    for pick in report["picks"]:
        print(f"  {pick['object']:12s} {pick['outcome']}")
    for item in summary["not_attempted"]:
        print(f"  {item['object']:12s} not attempted: {item['reason']}")
    if args.report:
        print(f"Report: {args.report}")
    if args.replay:
        print(f"Replay: {args.replay}")
    return None


class _RunProgress:
    """A progress bar of a pick-and-place run: simulated time and picks so far."""

    def __init__(self, loaded: LoadedScenario, show: bool):
        self._bar = None
        self._next = 0.0
        if show:
            from tqdm import tqdm

            self._bar = tqdm(total=loaded.scenario.sequencer.time_limit, unit="sim s",
                             file=sys.stderr, dynamic_ncols=True,
                             bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}"
                                        "<{remaining}{postfix}]")

    def observe(self, run, t: float) -> None:
        if self._bar is None or t < self._next:
            return
        self._next = t + 1.0
        sequencer = run.diagram.GetSubsystemByName("pick_sequencer")
        records = sequencer.report_output.Eval(
            sequencer.GetMyContextFromRoot(run.simulator.get_context()))
        self._bar.set_postfix_str(f"{sum(r.success for r in records)} of {len(records)} "
                                  f"in the box")
        self._bar.update(t - self._bar.n)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.close()


def _evaluate(args) -> None:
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
    loaded = _load(argparse.Namespace(scenario=args.scenario, set=args.set, seed=None))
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


def _teleop(args) -> None:
    from pydrake.geometry import StartMeshcat

    from ramo_drake.application.recording import STOP_BUTTON, teleoperate

    loaded = _load(args)
    _require_positive_duration(args.duration)
    _refuse_existing(args.record_demo)
    meshcat = StartMeshcat()
    print(f"Meshcat: {meshcat.web_url()}\nDrive the tool with the sliders (or keys Q/E, A/D, "
          f"S/W for x, y, z); press '{STOP_BUTTON}' when done.", flush=True)
    run = teleoperate(loaded, meshcat, args.duration, RECORD_PERIOD)
    _save_demo(run, args.record_demo, f"taught by teleoperation in {loaded.source}")


def _save_demo(run, path: Path, source: str) -> None:
    from ramo_drake.learning.demonstrations import save_demonstration

    demo = run.recorded_demonstration(source)
    save_demonstration(demo, path)
    print(f"Demonstration of {demo.duration:.2f} s ({len(demo.t)} samples): {path}")


def _require_positive_duration(duration: float) -> None:
    if not duration > 0:
        raise RamoInputError(f"--duration: expected a positive number of seconds, got {duration}")


def _synthesize(args) -> None:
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


def _bench(args) -> None:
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


def _learn(args) -> None:
    from ramo_drake.learning.demonstrations import load_demonstrations
    from ramo_drake.learning.motion_model import MotionModel

    if not args.force:
        _refuse_existing(args.output, args.plot, hint=" (or pass --force)")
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


def _settle(args) -> None:
    from ramo_drake.cell.scene import items_not_in_bin
    from ramo_drake.cell.simulation import settle
    from ramo_drake.config.yaml_io import dump_typed_yaml

    _refuse_existing(args.output)
    snapshot = settle(_load(args))
    dump_typed_yaml(snapshot.scenario, args.output)
    print(f"Snapshot of {len(snapshot.scenario.objects)} settled objects: {args.output}")
    poses = {o.name: o.X_WO.GetDeterministicValue() for o in snapshot.scenario.objects}
    for name in items_not_in_bin(snapshot, poses):
        print(f"warning: {name} came to rest reaching out of the bin (over a wall or "
              f"above the rim)", file=sys.stderr)


def _diagram(args) -> None:
    from ramo_drake.application.commanders import MakeRamoStation
    from ramo_drake.config.files import write_text_atomically

    dot = shutil.which("dot")
    if dot is None:
        raise RamoInputError("Graphviz 'dot' is not installed; the README's set-up installs it")
    loaded = _load(args)
    diagram = MakeRamoStation(loaded)
    svg = subprocess.run([dot, "-Tsvg"], input=diagram.GetGraphvizString(max_depth=args.depth),
                         capture_output=True, text=True, check=True).stdout
    write_text_atomically(args.output, svg)
    print(f"Diagram: {args.output}")


def main_entry() -> None:
    """The console script: exits with `main`'s code."""
    sys.exit(main())


if __name__ == "__main__":
    main_entry()
