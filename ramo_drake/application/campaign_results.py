"""A campaign's results: its seed reports (`DIR/seed_N.json`) read and summed up with
honest intervals (`summarize`), written as `summary.json`, `summary.md` and plots
(`write_summary`), and two campaigns paired by seed (`compare`): success rates with
Wilson intervals, McNemar's exact test on the items both attempted, paired bootstrap
intervals of the differences in cycle time and clearance."""

from __future__ import annotations

import collections
import json
import re
import typing
from pathlib import Path

import numpy as np

from ramo_drake.application.statistics import (mcnemar_exact, median_p90,
                                               paired_bootstrap_interval, rate)
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.files import write_text_atomically
from ramo_drake.visualization.evaluation_plots import plot_campaign

# The outcomes of a run whose report is complete (`--resume` skips those seeds).
COMPLETE = ("completed", "time limit", "diverged")
SEED_FILE = re.compile(r"seed_(\d+)\.json$")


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
        "grasp_choice_ms": _over_runs(runs, "grasp_choice_ms"),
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
    choice = summary.get("grasp_choice_ms") or {"median": None}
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
             f"| grasp choice, outside the tick | {_fmt(choice, ' ms')}, "
             f"max {choice.get('max') or 0:.3g} ms |",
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
