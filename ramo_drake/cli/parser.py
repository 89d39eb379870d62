"""The `ramo-drake` command line's parser: every sub-command and its options."""

import argparse
from pathlib import Path

from ramo_drake.cli import commands as sub_commands
from ramo_drake.cli import simulate as simulate_command
from ramo_drake.config.scenario import DEFAULT_SCENARIO


def make_parser() -> argparse.ArgumentParser:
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
    simulate.set_defaults(run=simulate_command.run_simulate)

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
    evaluate.set_defaults(run=sub_commands.run_evaluate)

    teleop = commands.add_parser(
        "teleop", help="drive the tool from Meshcat and record it as a demonstration")
    _add_scenario_arguments(teleop)
    _add_record_argument(teleop, required=True)
    teleop.add_argument("--duration", type=float, default=300.0,
                        help="stop after this many simulated seconds (default 300)")
    teleop.set_defaults(run=sub_commands.run_teleop)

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
    synthesize.set_defaults(run=sub_commands.run_synthesize)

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
    bench.set_defaults(run=sub_commands.run_bench)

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
    learn.set_defaults(run=sub_commands.run_learn)

    settle = commands.add_parser(
        "settle", help="drop the scenario's clutter, let it settle, save a snapshot scenario")
    _add_scenario_arguments(settle)
    settle.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.yaml",
                        help="the snapshot scenario to write (never overwritten)")
    settle.set_defaults(run=sub_commands.run_settle)

    diagram = commands.add_parser("diagram", help="render the scenario's system diagram")
    _add_scenario_arguments(diagram)
    diagram.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.svg")
    diagram.add_argument("--depth", type=int, default=2,
                         help="how many levels of subdiagrams to expand (default 2)")
    diagram.set_defaults(run=sub_commands.run_diagram)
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
