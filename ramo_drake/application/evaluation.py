"""Evaluation campaigns: one scenario run on many seeds, each seed a whole application
run in its own process, and the runs' reports summed up with honest intervals.

`run_campaign` runs the seeds in parallel, locally (a pool of processes, each pinned to
one thread for OpenMP, numba and BLAS) or as Ray tasks on a cluster, and writes
`DIR/seed_N.json` for each: the run report (`ramo_drake.application.report`), or for a seed that
crashed, hung past the time-out or was killed, its reason. `summarize` turns a
directory of them into `summary.json`, `summary.md` and plots; `compare` pairs two
directories by seed.
"""

from __future__ import annotations

import collections
import json
import os
import re
import subprocess
import sys
import time
import typing
from pathlib import Path

import numpy as np

from ramo_drake.application.statistics import (mcnemar_exact, median_p90,
                                               paired_bootstrap_interval, rate)
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.files import write_text_atomically
from ramo_drake.visualization.evaluation_plots import plot_campaign

# Every worker runs single-threaded: spinning worker threads of two runs on shared
# cores slow both far more than the cores must (NOTES.md: 0.85 ms against 3.5 to 5 ms
# median ticks).
PINNED_THREADS = {name: "1" for name in (
    "OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")}
# The outcomes of a run whose report is complete (`--resume` skips those seeds).
COMPLETE = ("completed", "time limit", "diverged")
SEED_FILE = re.compile(r"seed_(\d+)\.json$")


def parse_seeds(text: str) -> typing.List[int]:
    """'0:100' (0 to 99) or '3,7,11' -> the seeds, in order, without repeats."""
    try:
        if ":" in text:
            start, _, stop = text.partition(":")
            seeds = list(range(int(start), int(stop)))
        else:
            seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        seeds = []
    if not seeds:
        raise RamoInputError(f"--seeds {text}: expected a range A:B (A < B) or a list 3,7,11 "
                             f"of integers")
    return list(dict.fromkeys(seeds))


def seed_path(directory: Path, seed: int) -> Path:
    return Path(directory) / f"seed_{seed}.json"


def read_reports(directory: Path) -> typing.Dict[int, dict]:
    """The seed reports in `directory`, by seed (unreadable ones left out)."""
    reports = {}
    for path in sorted(Path(directory).glob("seed_*.json")):
        match = SEED_FILE.search(path.name)
        if not match:
            continue
        try:
            reports[int(match.group(1))] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
    return dict(sorted(reports.items()))


# --------------------------------------------------------------------------- running

def worker_command(scenario: Path, seed: int, report: Path,
                   assignments: typing.Sequence[str]) -> typing.List[str]:
    """The command line of one seed's run: `ramo-drake simulate` without a viewer."""
    command = [sys.executable, "-m", "ramo_drake.cli", "simulate", "--scenario", str(scenario),
               "--seed", str(seed), "--no-live", "--quiet", "--report", str(report)]
    for assignment in assignments:
        command += ["--set", assignment]
    return command


def pinned_environment() -> typing.Dict[str, str]:
    return {**os.environ, **PINNED_THREADS}


def _failed(seed: int, outcome: str, reason: str, wall_s: float) -> dict:
    """The record of a seed whose run left no report."""
    return {"seed": seed, "picks": [], "summary": {"outcome": outcome, "reason": reason,
                                                   "wall_s": wall_s}}


def run_seed(scenario: Path, seed: int, assignments: typing.Sequence[str],
             timeout: typing.Optional[float], scratch: Path) -> dict:
    """Runs one seed in a new process and returns its record (the report with `seed`,
    or why there is none). Used by the local pool and by the Ray tasks alike."""
    report = Path(scratch) / f".seed_{seed}.{os.getpid()}.report.json"
    start = time.monotonic()
    process = subprocess.Popen(worker_command(scenario, seed, report, assignments),
                               env=pinned_environment(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    try:
        _, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        report.unlink(missing_ok=True)
        return _failed(seed, "timeout", f"still running after {timeout:g} s; killed",
                       time.monotonic() - start)
    wall = time.monotonic() - start
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    if report.is_file() and process.returncode in (0, 3):  # 3: diverged, report written
        record = json.loads(report.read_text())
        report.unlink()
        record["seed"] = seed
        record["summary"]["process_wall_s"] = wall
        return record
    report.unlink(missing_ok=True)
    if process.returncode < 0:
        return _failed(seed, "killed", f"killed by signal {-process.returncode}", wall)
    return _failed(seed, "crashed", f"exit code {process.returncode}: "
                                    f"{lines[-1] if lines else 'no message'}", wall)


def run_campaign(scenario: Path, seeds: typing.Sequence[int], directory: Path, *,
                 workers: typing.Optional[int] = None,
                 assignments: typing.Sequence[str] = (), resume: bool = False,
                 force: bool = False, timeout: typing.Optional[float] = None,
                 ray_address: typing.Optional[str] = None, quiet: bool = False) -> dict:
    """Runs `seeds` of `scenario` into `directory` and writes its summary; returns it.

    Existing seed reports are kept: with `resume` the complete ones are skipped, with
    `force` every seed is run again, and otherwise an existing report stops the
    campaign before anything runs. Every file is written to a new name, then renamed.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    existing = read_reports(directory)
    clash = [s for s in seeds if seed_path(directory, s).exists()]
    if clash and not (resume or force):
        raise RamoInputError(f"{directory}: has reports of seeds {clash[:5]}"
                             f"{'...' if len(clash) > 5 else ''}; pass --resume to run only "
                             f"what is missing, or --force to run them again")
    todo = [s for s in seeds if force or not (
        s in existing and existing[s].get("summary", {}).get("outcome") in COMPLETE)]
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise RamoInputError(f"--workers {workers}: expected 1 or more")
    progress = _Progress(len(seeds), len(seeds) - len(todo), quiet,
                         [existing[s] for s in seeds if s in existing and s not in todo])
    start = time.monotonic()
    runner = _ray_runner(ray_address) if ray_address else _local_runner(workers)
    for record in runner(scenario, todo, assignments, timeout, directory):
        write_text_atomically(seed_path(directory, record["seed"]),
                              json.dumps(record, indent=2) + "\n", overwrite=True)
        progress.update(record)
    progress.close()
    summary = summarize(directory, seeds=seeds)
    summary["campaign"] = {"scenario": str(scenario), "set": list(assignments),
                           "workers": workers if not ray_address else None,
                           "ray": ray_address, "wall_s": time.monotonic() - start,
                           "seeds_run": len(todo)}
    write_summary(directory, summary)
    return summary


def _local_runner(workers: int):
    """Runs the seeds `workers` at a time in local processes; yields their records as
    they finish."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    def run(scenario, seeds, assignments, timeout, scratch):
        # Threads only wait on their run's process; each run is a process of its own.
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(run_seed, scenario, s, assignments, timeout, scratch)
                       for s in seeds]
            for future in as_completed(futures):
                yield future.result()

    return run


def _ray_runner(address: str):
    """Runs the seeds as Ray tasks of one CPU each on the cluster at `address` ("auto":
    the one this machine belongs to). A task's report comes back through Ray, so the
    cluster's nodes need the project installed but no shared folder."""
    try:
        import ray
    except ImportError:
        raise RamoInputError("--ray: Ray is not installed; pip install -e '.[cluster]'") from None

    def run(scenario, seeds, assignments, timeout, scratch):
        if not ray.is_initialized():
            ray.init(address=address, log_to_driver=False)
        task = ray.remote(num_cpus=1)(_ray_seed)
        pending = [task.remote(str(Path(scenario).resolve()), s, list(assignments), timeout)
                   for s in seeds]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    return run


def _ray_seed(scenario: str, seed: int, assignments, timeout) -> dict:
    """One seed's run inside a Ray task, in the task's own scratch folder."""
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        return run_seed(Path(scenario), seed, assignments, timeout, Path(scratch))


class _Progress:
    """A progress bar (tqdm) with the ETA, the seeds done and the running success rate."""

    def __init__(self, total: int, done: int, quiet: bool, records: typing.List[dict]):
        self._picked = sum(r["summary"].get("picked", 0) for r in records)
        self._attempted = sum(r["summary"].get("attempted", 0) for r in records)
        self._bar = None
        if not quiet:
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=done, unit="seed", file=sys.stderr,
                             dynamic_ncols=True)

    def update(self, record: dict) -> None:
        self._picked += record["summary"].get("picked", 0)
        self._attempted += record["summary"].get("attempted", 0)
        if self._bar is not None:
            share = self._picked / self._attempted if self._attempted else 0.0
            self._bar.set_postfix_str(f"in the box {self._picked}/{self._attempted} "
                                      f"({100 * share:.1f}%)")
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


# --------------------------------------------------------------------------- summing up

def _outcome_kind(outcome: str) -> str:
    """An outcome without its numbers: 'stalled in depart at s = 0.93' -> 'stalled in
    depart'."""
    return re.sub(r"\s*(at s = [-\d.]+|\(.*\))\s*$", "", outcome).strip()


def _pick_succeeded(pick: dict) -> bool:
    return bool(pick.get("success"))


def summarize(directory: Path, seeds: typing.Optional[typing.Sequence[int]] = None) -> dict:
    """The statistics of the seed reports in `directory` (all of them, or `seeds`)."""
    reports = read_reports(directory)
    if seeds is not None:
        reports = {s: reports[s] for s in seeds if s in reports}
    picks = [p for r in reports.values() for p in r.get("picks", [])]
    runs = [r["summary"] for r in reports.values()]
    picked = sum(1 for p in picks if _pick_succeeded(p))
    items = sum(s.get("items", 0) for s in runs)

    def by(key: str) -> dict:
        groups = collections.defaultdict(list)
        for p in picks:
            groups[p.get(key) or "(none)"].append(p)
        return {name: {**rate(sum(1 for p in group if _pick_succeeded(p)), len(group)),
                       "outcomes": dict(collections.Counter(
                           _outcome_kind(p["outcome"]) for p in group))}
                for name, group in sorted(groups.items())}

    cycle, approach, depart = [], [], []
    for r in reports.values():
        starts = [p.get("start_s") for p in r.get("picks", [])]
        cycle += [b - a for a, b in zip(starts, starts[1:]) if a is not None and b is not None]
        approach += [p.get("approach_s") for p in r.get("picks", [])]
        depart += [p.get("depart_s") for p in r.get("picks", [])]
    simulated = sum(s.get("simulated_s", 0.0) for s in runs)
    wall = sum(s.get("wall_s", 0.0) for s in runs)
    contacts = collections.Counter(c.split(": ", 1)[-1] for p in picks
                                   for c in p.get("contact_phases", []))
    clearances = [s["intruder_clearance_m"] for s in runs
                  if s.get("intruder_clearance_m") is not None]
    return {
        "seeds": list(reports),
        "runs": dict(collections.Counter(s.get("outcome", "?") for s in runs)),
        "failed_runs": {str(seed): r["summary"].get("reason", "") for seed, r in reports.items()
                        if r["summary"].get("outcome") not in COMPLETE},
        "diverged_runs": {str(seed): r["summary"]["diverged"] for seed, r in reports.items()
                          if r["summary"].get("outcome") == "diverged"},
        "items": items,
        "attempted": len(picks),
        "in_box_of_attempted": rate(picked, len(picks)),
        "in_box_of_items": rate(picked, items),
        "by_type": by("type"),
        "by_surface": by("grasp_surface"),
        "failures": dict(collections.Counter(_outcome_kind(p["outcome"]) for p in picks
                                             if not _pick_succeeded(p)).most_common()),
        "not_attempted": sum(len(s.get("not_attempted", [])) for s in runs),
        # The robot's contacts in picks, and in approaches put aside that never became
        # one (their items not attempted).
        "arm_tool_contacts": sum(p.get("arm_tool_contacts", 0) for p in picks) + sum(
            entry.get("arm_tool_contacts", 0) for s in runs
            for entry in s.get("not_attempted", [])),
        "held_item_contacts": sum(p.get("held_item_contacts", 0) for p in picks),
        "contacts_touched": dict(contacts.most_common(20)),
        "picks_per_simulated_hour": 3600 * picked / simulated if simulated else None,
        "picks_per_wall_hour": 3600 * picked / wall if wall else None,
        "approach_s": median_p90(approach),
        "depart_s": median_p90(depart),
        "cycle_s": median_p90(cycle),
        "min_clearance_m": median_p90([p.get("min_clearance_m") for p in picks]),
        "tick_ms": _over_runs(runs, "tick_ms"),
        "qp_tick_ms": _over_runs(runs, "qp_tick_ms"),
        "pose_refresh_ms": _over_runs(runs, "pose_refresh_ms"),
        # The sense-plan-act baseline's planning per motion: median and p90 of the
        # runs' medians (none for RAMo).
        "planning_ms": median_p90([s["planning_ms"]["median"] for s in runs
                                   if s.get("planning_ms", {}).get("count")]),
        "realtime_rate": median_p90([s.get("realtime_rate") for s in runs]),
        # With an intruder: its contacts with the arm or tool, and each run's least
        # distance to them (m), with how many runs came closer than INTRUDER_SEPARATION.
        "intruder_contacts": sum(s.get("intruder_contacts", 0) for s in runs),
        "intruder_clearance_m": {
            **median_p90(clearances), "min": min(clearances, default=None),
            "runs_closer": sum(1 for c in clearances if c < INTRUDER_SEPARATION)},
    }


# The separation from a person's hand and forearm a run is to keep at every tick (m).
INTRUDER_SEPARATION = 0.03


def _over_runs(runs: typing.List[dict], key: str) -> dict:
    """Each run's tick median, p99 and max, summed up over runs (median of the medians,
    the largest p99 and max)."""
    stats = [s[key] for s in runs if key in s and s[key].get("count", 1)]
    if not stats:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median([s["median"] for s in stats])),
            "p99": float(max(s["p99"] for s in stats)),
            "max": float(max(s.get("max", s["p99"]) for s in stats))}


def write_summary(directory: Path, summary: dict) -> None:
    """summary.json, summary.md and the plots, each written to a new name first."""
    directory = Path(directory)
    write_text_atomically(directory / "summary.json", json.dumps(summary, indent=2) + "\n",
                          overwrite=True)
    write_text_atomically(directory / "summary.md", summary_markdown(summary), overwrite=True)

    plot_campaign(directory, summary, read_reports(directory))


def _pct(r: dict) -> str:
    if r["rate"] is None:
        return "-"
    low, high = r["ci95"]
    return (f"{r['successes']}/{r['trials']} = {100 * r['rate']:.1f}% "
            f"(95% CI {100 * low:.1f} to {100 * high:.1f}%)")


def _fmt(stats: dict, unit: str = "") -> str:
    if stats.get("median") is None:
        return "-"
    second = "p90" if "p90" in stats else "p99"
    return f"{stats['median']:.3g}{unit} median, {stats[second]:.3g}{unit} {second}"


def summary_markdown(summary: dict) -> str:
    """The summary's tables as Markdown."""
    refresh = summary.get("pose_refresh_ms") or {"median": None}  # older summaries: none
    lines = [f"# Evaluation of {len(summary['seeds'])} seeds", "",
             "| measure | value |", "| --- | --- |",
             f"| runs | {', '.join(f'{k}: {v}' for k, v in summary['runs'].items())} |",
             f"| items in the box / attempted | {_pct(summary['in_box_of_attempted'])} |",
             f"| items in the box / items in the bin | {_pct(summary['in_box_of_items'])} |",
             f"| items never attempted | {summary['not_attempted']} |",
             f"| arm or tool contacts | {summary['arm_tool_contacts']} |",
             f"| held-item contacts | {summary['held_item_contacts']} |",
             f"| picks per simulated hour | {summary['picks_per_simulated_hour'] or 0:.0f} |",
             f"| picks per wall hour (per worker) | {summary['picks_per_wall_hour'] or 0:.0f} |",
             f"| approach time | {_fmt(summary['approach_s'], ' s')} |",
             f"| depart time | {_fmt(summary['depart_s'], ' s')} |",
             f"| cycle time | {_fmt(summary['cycle_s'], ' s')} |",
             f"| minimum clearance | {_fmt(summary['min_clearance_m'], ' m')} |",
             f"| controller tick, QP ticks | {_fmt(summary['qp_tick_ms'], ' ms')}, "
             f"max {summary['qp_tick_ms']['max'] or 0:.3g} ms |",
             f"| controller tick, all ticks | {_fmt(summary['tick_ms'], ' ms')}, "
             f"max {summary['tick_ms']['max'] or 0:.3g} ms |",
             f"| pose estimator refresh | {_fmt(refresh, ' ms')}, "
             f"max {refresh.get('max') or 0:.3g} ms |",
             f"| real-time rate | {_fmt(summary['realtime_rate'])} |", ""]
    for title, key in (("By object type", "by_type"), ("By grasp surface", "by_surface")):
        lines += [f"## {title}", "", "| | in the box / attempted | outcomes |",
                  "| --- | --- | --- |"]
        for name, r in summary[key].items():
            outcomes = ", ".join(f"{k}: {v}" for k, v in r["outcomes"].items())
            lines.append(f"| {name} | {_pct(r)} | {outcomes} |")
        lines.append("")
    lines += ["## Failures", "", "| outcome | picks |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in summary["failures"].items()] or ["| none | 0 |"]
    if summary["failed_runs"] or summary["diverged_runs"]:
        lines += ["", "## Runs that did not complete", ""]
        lines += [f"- seed {s}: {reason}" for s, reason in summary["failed_runs"].items()]
        lines += [f"- seed {s}: diverged at t = {d['time']:.3f} s on {d['body']}: {d['what']}"
                  for s, d in summary["diverged_runs"].items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- comparing

def _item_outcomes(report: dict) -> typing.Dict[str, bool]:
    """Every item of a run: whether it ended in the box (items never attempted: no)."""
    outcomes = {p["object"]: _pick_succeeded(p) for p in report.get("picks", [])}
    for item in report["summary"].get("not_attempted", []):
        outcomes.setdefault(item["object"], False)
    return outcomes


def _run_cycle(report: dict) -> float:
    starts = [p.get("start_s") for p in report.get("picks", []) if p.get("start_s") is not None]
    return float(np.median(np.diff(starts))) if len(starts) > 1 else float("nan")


def compare(directory_a: Path, directory_b: Path) -> dict:
    """B against A, paired by seed (the seeds both have): the difference in the share of
    items in the box with an exact McNemar test over the paired items and a bootstrap
    interval over seeds, and the same intervals for contacts and cycle time."""
    a, b = read_reports(directory_a), read_reports(directory_b)
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise RamoInputError(f"{directory_a}, {directory_b}: no seed in common")
    only_a = only_b = both = neither = 0
    success_diff, contact_diff, cycle_diff = [], [], []
    for seed in seeds:
        oa, ob = _item_outcomes(a[seed]), _item_outcomes(b[seed])
        for item in sorted(set(oa) | set(ob)):
            x, y = oa.get(item, False), ob.get(item, False)
            only_a += x and not y
            only_b += y and not x
            both += x and y
            neither += not (x or y)
        n = max(len(set(oa) | set(ob)), 1)
        success_diff.append((sum(ob.values()) - sum(oa.values())) / n)
        contact_diff.append(b[seed]["summary"].get("arm_tool_contacts", 0)
                            - a[seed]["summary"].get("arm_tool_contacts", 0))
        cycle_diff.append(_run_cycle(b[seed]) - _run_cycle(a[seed]))
    items = only_a + only_b + both + neither
    sa, sb = summarize(directory_a, seeds), summarize(directory_b, seeds)
    return {
        "seeds": seeds, "a": str(directory_a), "b": str(directory_b),
        "items": items,
        "in_box_a": rate(only_a + both, items), "in_box_b": rate(only_b + both, items),
        "in_box_difference": (only_b - only_a) / items if items else None,
        "in_box_difference_ci95": list(paired_bootstrap_interval(success_diff)),
        "discordant": {"only_a": only_a, "only_b": only_b},
        "mcnemar_p": mcnemar_exact(only_a, only_b),
        "arm_tool_contacts": {"a": sa["arm_tool_contacts"], "b": sb["arm_tool_contacts"],
                              "difference_per_seed_ci95": list(
                                  paired_bootstrap_interval(contact_diff))},
        "held_item_contacts": {"a": sa["held_item_contacts"], "b": sb["held_item_contacts"]},
        "cycle_s": {"a": sa["cycle_s"], "b": sb["cycle_s"],
                    "difference_ci95": list(paired_bootstrap_interval(cycle_diff))},
        **{key: {"a": sa[key], "b": sb[key]}
           for key in ("approach_s", "depart_s", "planning_ms", "intruder_contacts",
                       "intruder_clearance_m")},
        "per_seed_in_box_difference": dict(zip(map(str, seeds), success_diff)),
        "per_seed_intruder_clearance_m": {
            str(seed): [a[seed]["summary"].get("intruder_clearance_m"),
                        b[seed]["summary"].get("intruder_clearance_m")] for seed in seeds
            if a[seed]["summary"].get("intruder_clearance_m") is not None
            or b[seed]["summary"].get("intruder_clearance_m") is not None},
    }


def compare_markdown(result: dict) -> str:
    low, high = result["in_box_difference_ci95"]
    cycle = result["cycle_s"]
    return "\n".join([
        f"# {result['b']} against {result['a']}, {len(result['seeds'])} seeds paired", "",
        "| measure | A | B | B - A (95% CI) |", "| --- | --- | --- | --- |",
        f"| items in the box | {_pct(result['in_box_a'])} | {_pct(result['in_box_b'])} | "
        f"{100 * (result['in_box_difference'] or 0):+.1f} points ({100 * low:+.1f} to "
        f"{100 * high:+.1f}); McNemar p = {result['mcnemar_p']:.3g} "
        f"({result['discordant']['only_a']} items only in A, "
        f"{result['discordant']['only_b']} only in B) |",
        f"| arm or tool contacts | {result['arm_tool_contacts']['a']} | "
        f"{result['arm_tool_contacts']['b']} | per seed "
        f"{result['arm_tool_contacts']['difference_per_seed_ci95'][0]:+.2f} to "
        f"{result['arm_tool_contacts']['difference_per_seed_ci95'][1]:+.2f} |",
        f"| held-item contacts | {result['held_item_contacts']['a']} | "
        f"{result['held_item_contacts']['b']} | |",
        f"| cycle time | {_fmt(cycle['a'], ' s')} | {_fmt(cycle['b'], ' s')} | "
        f"{cycle['difference_ci95'][0]:+.2f} to {cycle['difference_ci95'][1]:+.2f} s |",
        *[f"| {name} | {_fmt(part['a'], unit)} | {_fmt(part['b'], unit)} | |"
          for name, part, unit in (("approach time", result.get("approach_s"), " s"),
                                   ("depart time", result.get("depart_s"), " s"),
                                   ("planning per motion", result.get("planning_ms"), " ms"))
          if part is not None],
        *_intruder_rows(result),
        ""])


def _intruder_rows(result: dict) -> typing.List[str]:
    """The intruder's rows of a comparison, when either campaign had one."""
    clearance = result.get("intruder_clearance_m")
    if not clearance or not (clearance["a"]["count"] or clearance["b"]["count"]):
        return []

    def least(c: dict) -> str:
        if not c["count"]:
            return "-"
        return (f"{100 * c['min']:.1f} cm least, {100 * c['median']:.1f} cm median; "
                f"{c['runs_closer']} of {c['count']} runs closer than "
                f"{100 * INTRUDER_SEPARATION:.0f} cm")

    contacts = result["intruder_contacts"]
    return [f"| contacts with the intruder | {contacts['a']} | {contacts['b']} | |",
            f"| clearance to the intruder | {least(clearance['a'])} | "
            f"{least(clearance['b'])} | |"]
