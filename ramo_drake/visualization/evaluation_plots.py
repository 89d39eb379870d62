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
    """Per seed, the share of items in the box in B minus that in A."""
    figure, axes = _figure(1)
    diffs = result["per_seed_in_box_difference"]
    counts = collections.Counter(round(100 * d) for d in diffs.values())
    axes[0, 0].bar([str(k) for k in sorted(counts)], [counts[k] for k in sorted(counts)])
    axes[0, 0].set(title=f"Items in the box, B - A per seed ({len(diffs)} seeds; McNemar "
                         f"p = {result['mcnemar_p']:.3g})",
                   xlabel="difference (percentage points of the seed's items)", ylabel="seeds")
    _save(figure, Path(path))
