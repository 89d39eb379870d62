"""The `ramo-drake` command: simulate | settle | diagram | learn.

The only place that parses arguments. A mistake of the user's (a bad scenario, a
missing file, a refused overwrite) ends with a one-line message and exit code 2.
"""

import argparse
import shutil
import subprocess
import sys
import typing
from pathlib import Path

from ramo_drake.errors import RamoInputError
from ramo_drake.scenario import DEFAULT_SCENARIO, LoadedScenario, load_scenario, with_seed

EXIT_USER_ERROR = 2


def main(argv: typing.Optional[typing.Sequence[str]] = None) -> int:
    """Runs the command line `argv` (default: sys.argv[1:]); returns the exit code."""
    parser = _make_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args) or 0
    except RamoInputError as e:
        print(f"ramo-drake: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR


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
    simulate.set_defaults(run=_simulate)

    settle = commands.add_parser(
        "settle", help="drop the scenario's clutter, let it settle, save a snapshot scenario")
    _add_scenario_arguments(settle)
    settle.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.yaml",
                        help="the snapshot scenario to write (never overwritten)")
    settle.set_defaults(run=_settle)

    diagram = commands.add_parser("diagram", help="render the scenario's system diagram")
    _add_scenario_arguments(diagram)
    diagram.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.svg")
    diagram.add_argument("--depth", type=int, default=1,
                         help="how many levels of subdiagrams to expand (default 1)")
    diagram.set_defaults(run=_diagram)
    return parser


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, metavar="FILE.yaml",
                        help=f"scenario file (default: {DEFAULT_SCENARIO.name})")
    parser.add_argument("--seed", type=int, help="seed of the random clutter")


def _load(args) -> LoadedScenario:
    loaded = load_scenario(args.scenario)
    return loaded if args.seed is None else with_seed(loaded, args.seed)


def _simulate(args) -> None:
    from pydrake.geometry import StartMeshcat

    from ramo_drake.simulation import simulate, write_replay

    loaded = _load(args)
    duration = loaded.scenario.simulation_duration if args.duration is None else args.duration
    if not duration > 0:
        raise RamoInputError(f"--duration: expected a positive number of seconds, got {duration}")
    meshcat = StartMeshcat() if (args.replay or not args.no_live) else None
    if meshcat is not None and not args.no_live:
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    run = simulate(loaded, duration, meshcat=meshcat, realtime=not args.no_live)
    print(f"Simulated {duration:g} s of {loaded.source}.")
    for name, X_WO in run.object_poses().items():
        print(f"  {name:14s} at {X_WO.translation().round(4)}")
    if args.replay:
        write_replay(meshcat, args.replay)
        print(f"Replay: {args.replay}")


def _settle(args) -> None:
    from ramo_drake.scene import items_not_in_bin
    from ramo_drake.simulation import settle
    from ramo_drake.yaml_io import dump_typed_yaml

    if args.output.exists():
        raise RamoInputError(f"{args.output}: exists already; choose another name or remove it")
    snapshot = settle(_load(args))
    dump_typed_yaml(snapshot.scenario, args.output)
    print(f"Snapshot of {len(snapshot.scenario.objects)} settled objects: {args.output}")
    poses = {o.name: o.X_WO.GetDeterministicValue() for o in snapshot.scenario.objects}
    for name in items_not_in_bin(snapshot, poses):
        print(f"warning: {name} came to rest reaching out of the bin (over a wall or "
              f"above the rim)", file=sys.stderr)


def _diagram(args) -> None:
    from ramo_drake.station import MakeRamoStation
    from ramo_drake.files import write_text_atomically

    dot = shutil.which("dot")
    if dot is None:
        raise RamoInputError("Graphviz 'dot' is not installed; the README's set-up installs it")
    diagram = MakeRamoStation(_load(args))
    svg = subprocess.run([dot, "-Tsvg"], input=diagram.GetGraphvizString(max_depth=args.depth),
                         capture_output=True, text=True, check=True).stdout
    write_text_atomically(args.output, svg)
    print(f"Diagram: {args.output}")


def main_entry() -> None:
    """The console script: exits with `main`'s code."""
    sys.exit(main())


if __name__ == "__main__":
    main_entry()
