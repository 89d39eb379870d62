"""`ramo-drake simulate`: a scenario's Diagram run once, live in Meshcat or not; a
pick-and-place scenario with its report and replay."""

import sys
import typing

import numpy as np

from ramo_drake.cell.guard import EXIT_DIVERGED, Divergence
from ramo_drake.cli import common
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import LoadedScenario


def run_simulate(args) -> None:
    from pydrake.geometry import StartMeshcat

    from ramo_drake.application.commanders import commander_for
    from ramo_drake.cell.simulation import simulate, write_replay

    loaded = common.load(args)
    duration = loaded.scenario.simulation_duration if args.duration is None else args.duration
    common.require_positive_duration(duration)
    common.refuse_existing(args.record_demo)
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
                   record_tool_period=common.RECORD_PERIOD if args.record_demo else None)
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
        common.save_demo(run, args.record_demo, f"recorded from simulation of {loaded.source}")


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
