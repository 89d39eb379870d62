"""The interval and test arithmetic of evaluation campaigns: Wilson score intervals for
rates, the exact McNemar test for paired outcomes, and a paired bootstrap interval."""

from __future__ import annotations

import math
import typing

import numpy as np

# The normal quantile of a two-sided 95% interval.
Z_95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> typing.Tuple[float, float]:
    """The Wilson score interval of a rate (Wilson 1927): honest near 0 and 1 and for
    few trials, unlike the normal approximation. (0, 1) for no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def rate(successes: int, trials: int) -> dict:
    """A rate with its Wilson 95% interval, as the summaries write it."""
    low, high = wilson_interval(successes, trials)
    return {"successes": successes, "trials": trials,
            "rate": successes / trials if trials else None, "ci95": [low, high]}


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value for paired binary outcomes: `only_a` pairs
    succeed in A alone, `only_b` in B alone; under the null hypothesis each discordant
    pair is a fair coin (a binomial test with n = only_a + only_b, p = 1/2)."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2 * tail)


def paired_bootstrap_interval(differences: typing.Sequence[float], *, resamples: int = 10_000,
                              seed: int = 0) -> typing.Tuple[float, float]:
    """The 95% percentile-bootstrap interval of the mean of paired differences (one per
    seed), resampling the seeds; seeded, so the same data give the same interval."""
    d = np.asarray([x for x in differences if np.isfinite(x)], dtype=float)
    if d.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = d[rng.integers(d.size, size=(resamples, d.size))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def median_p90(values: typing.Sequence[float]) -> dict:
    """Median and 90th percentile (None without values)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"median": None, "p90": None, "count": 0}
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "count": int(v.size)}


def percentiles_ms(samples_s: typing.Sequence[float]) -> typing.Dict[str, typing.Optional[float]]:
    """Median, 99th percentile and maximum of durations given in seconds, in ms (None
    for no samples): how the benchmarks report a cost."""
    ms = 1e3 * np.asarray(samples_s)
    if len(ms) == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max())}
