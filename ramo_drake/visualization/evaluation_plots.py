"""The plots of an evaluation campaign (PNG, matplotlib without a display): outcomes by
object type and by grasp surface, cycle times, minimum clearances, tick times per run;
and the paired comparison of two campaigns."""

from __future__ import annotations

import collections
import typing
from pathlib import Path

import numpy as np

from ramo_drake.config.files import write_file_atomically


def _figure(columns: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(1, columns, figsize=(6.4 * columns, 4.2), squeeze=False)


def _save(figure, path: Path) -> None:
    import matplotlib.pyplot as plt

    figure.tight_layout()
    write_file_atomically(path, lambda f: figure.savefig(f, format="png", dpi=110),
                          overwrite=True)
    plt.close(figure)


def plot_campaign(directory: Path, summary: dict, reports: typing.Dict[int, dict]) -> None:
    """outcomes.png, cycle_time.png, clearance.png and ticks.png in `directory`."""
    directory = Path(directory)
    figure, axes = _figure(2)
    for ax, key, title in ((axes[0, 0], "by_type", "object type"),
                           (axes[0, 1], "by_surface", "grasp surface")):
        groups = summary[key]
        kinds = sorted({k for g in groups.values() for k in g["outcomes"]},
                       key=lambda k: (k != "in the box", k))
        bottom = np.zeros(len(groups))
        for kind in kinds:
            counts = np.array([g["outcomes"].get(kind, 0) for g in groups.values()])
            ax.bar(list(groups), counts, bottom=bottom, label=kind)
            bottom += counts
        ax.set_title(f"Outcomes by {title}")
        ax.set_ylabel("picks")
        ax.tick_params(axis="x", rotation=30)
        ax.legend(fontsize=7)
    _save(figure, directory / "outcomes.png")

    picks = [p for r in reports.values() for p in r.get("picks", [])]
    cycles = []
    for r in reports.values():
        starts = [p["start_s"] for p in r.get("picks", []) if p.get("start_s") is not None]
        cycles += list(np.diff(starts))
    figure, axes = _figure(2)
    axes[0, 0].hist(cycles or [0], bins=30, color="tab:blue")
    axes[0, 0].set(title="Cycle time (start of one pick to the next)", xlabel="s",
                   ylabel="picks")
    clearance = [1000 * p["min_clearance_m"] for p in picks
                 if p.get("min_clearance_m") is not None]
    axes[0, 1].hist(clearance or [0], bins=30, color="tab:green")
    axes[0, 1].set(title="Minimum clearance to the cloud during approaches", xlabel="mm",
                   ylabel="picks")
    _save(figure, directory / "cycle_and_clearance.png")

    figure, axes = _figure(1)
    seeds = [s for s, r in reports.items() if "qp_tick_ms" in r["summary"]]
    for key, marker in (("median", "o"), ("p99", "^"), ("max", "x")):
        axes[0, 0].plot(seeds, [reports[s]["summary"]["qp_tick_ms"].get(key) for s in seeds],
                        marker, label=f"QP ticks, {key}")
    axes[0, 0].set(title="Controller tick time per run", xlabel="seed", ylabel="ms",
                   yscale="log")
    axes[0, 0].legend(fontsize=8)
    _save(figure, directory / "ticks.png")


def plot_comparison(result: dict, path: Path) -> None:
    """A and B side by side: the share of items in the box with its 95% interval, the
    per-seed difference B - A, and with an intruder each seed's least clearance to it."""
    clearances = result.get("per_seed_intruder_clearance_m") or {}
    figure, axes = _figure(3 if clearances else 2)
    names = [Path(result["a"]).name or "A", Path(result["b"]).name or "B"]
    rates = [result["in_box_a"], result["in_box_b"]]
    values = [100 * (r["rate"] or 0) for r in rates]
    errors = [[max(0.0, 100 * ((r["rate"] or 0) - r["ci95"][0])) for r in rates],
              [max(0.0, 100 * (r["ci95"][1] - (r["rate"] or 0))) for r in rates]]
    labels = [f"{ab}: " + "\n".join(name[i:i + 26] for i in range(0, len(name), 26))
              for ab, name in zip("AB", names)]
    axes[0, 0].bar(labels, values, yerr=errors, capsize=6, color=["tab:gray", "tab:blue"])
    axes[0, 0].tick_params(axis="x", labelsize=7)
    axes[0, 0].set(title=f"Items in the box ({result['items']} items, 95% CI)", ylabel="%",
                   ylim=(0, 105))
    diffs = result["per_seed_in_box_difference"]
    counts = collections.Counter(round(100 * d) for d in diffs.values())
    axes[0, 1].bar([str(k) for k in sorted(counts)], [counts[k] for k in sorted(counts)])
    axes[0, 1].set(title=f"B - A per seed ({len(diffs)} seeds; McNemar "
                         f"p = {result['mcnemar_p']:.3g})",
                   xlabel="difference (percentage points of the seed's items)", ylabel="seeds")
    if clearances:
        seeds = sorted(clearances, key=int)
        for k, (name, marker, color) in enumerate(zip(names, ("s", "o"),
                                                       ("tab:gray", "tab:blue"))):
            axes[0, 2].plot([int(s) for s in seeds],
                            [100 * c[k] if c[k] is not None else np.nan
                             for c in (clearances[s] for s in seeds)], marker, color=color,
                            label=name)
        axes[0, 2].axhline(3.0, color="tab:red", linewidth=1, label="3 cm")
        axes[0, 2].set(title="Least clearance to the intruder per run", xlabel="seed",
                       ylabel="cm")
        axes[0, 2].legend(fontsize=8)
    _save(figure, Path(path))
