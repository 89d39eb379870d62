"""What running seeds side by side costs: a campaign of N seeds with 2 workers against
the same seeds one after another, printing JSON (the campaigns' wall times, and each
run's controller tick median and p99 in both).

    .venv/bin/python benchmarks/bench_evaluate.py [--seeds 300:308] [--json FILE]

Pinned threads (ramo_drake.application.evaluation.PINNED_THREADS) should keep the parallel runs'
ticks within 2x of the sequential ones. Takes about 15 minutes for 8 seeds.
"""

import argparse
import json
import tempfile
from pathlib import Path

from ramo_drake.application.campaign_results import read_reports
from ramo_drake.application.evaluation import parse_seeds, run_campaign
from ramo_drake.config.files import write_text_atomically
from ramo_drake.config.scenario import DEFAULT_SCENARIO


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--seeds", default="300:308")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    seeds = parse_seeds(args.seeds)
    result = {"seeds": seeds}
    with tempfile.TemporaryDirectory() as scratch:
        for name, workers in (("parallel", 2), ("sequential", 1)):
            directory = Path(scratch) / name
            summary = run_campaign(args.scenario, seeds, directory, workers=workers,
                                   quiet=True)
            runs = read_reports(directory)
            result[name] = {
                "workers": workers, "wall_s": summary["campaign"]["wall_s"],
                "qp_tick_ms": {str(s): {k: r["summary"]["qp_tick_ms"][k]
                                        for k in ("median", "p99", "max")}
                               for s, r in runs.items() if "qp_tick_ms" in r["summary"]}}
    par, seq = result["parallel"]["qp_tick_ms"], result["sequential"]["qp_tick_ms"]
    common = sorted(set(par) & set(seq))
    result["p99_ratio_parallel_to_sequential"] = {
        s: par[s]["p99"] / seq[s]["p99"] for s in common}
    result["speedup"] = result["sequential"]["wall_s"] / result["parallel"]["wall_s"]
    text = json.dumps(result, indent=2)
    if args.json:
        write_text_atomically(args.json, text + "\n")
    print(text)


if __name__ == "__main__":
    main()
