"""Times what the reactive controller asks of the motion model each tick.

Evaluates f(s, chi), df/ds and W(s) at 20 look-ahead values of s with
`MotionModel.evaluate_all`, many times, and reports the median and 99th percentile in
microseconds as JSON (stdout, and `--json FILE` if given).

    .venv/bin/python benchmarks/bench_motion_model.py [--model models/approach_model.npz] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ramo_drake.learning.motion_model import MotionModel

REPO = Path(__file__).resolve().parents[1]


def bench(model: MotionModel, n_s: int = 20, repetitions: int = 20000, batch: int = 10) -> dict:
    """Median and p99 (us) of one evaluate_all call over `n_s` values of s.

    Each timing sample is the mean over `batch` calls, so that timer resolution and
    overhead do not dominate; s and chi change between samples as they do per tick.
    """
    rng = np.random.default_rng(0)
    samples = np.empty(repetitions)
    for r in range(repetitions):
        s = np.sort(rng.uniform(0.0, 1.0, n_s))
        chi = rng.standard_normal(model.n_components)
        start = time.perf_counter()
        for _ in range(batch):
            model.evaluate_all(s, chi)
        samples[r] = (time.perf_counter() - start) / batch
    us = 1e6 * samples[repetitions // 10:]  # drop warm-up
    return {
        f"eval_{n_s}_us": {"median": float(np.median(us)), "p99": float(np.percentile(us, 99))},
        "n_components": model.n_components,
        "n_samples": model.n_samples,
        "repetitions": repetitions,
        "calls_per_timing": batch,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=REPO / "models" / "approach_model.npz")
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    parser.add_argument("--repetitions", type=int, default=20000)
    args = parser.parse_args()
    result = {"model": str(args.model), **bench(MotionModel.load(args.model), repetitions=args.repetitions)}
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
