"""Evaluation campaigns: one scenario run on many seeds, each seed a whole application
run in its own process, and the runs' reports summed up with honest intervals.

`run_campaign` runs the seeds in parallel, locally (a pool of processes, each pinned to
one thread for OpenMP, numba and BLAS) or as Ray tasks on a cluster, and writes
`DIR/seed_N.json` for each: the run report (`ramo_drake.application.report`), or for
a seed that crashed, hung past the time-out or was killed, its reason; then its summary
(`ramo_drake.application.campaign_results`, which also pairs two campaigns by seed).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import typing
from pathlib import Path

from ramo_drake.application.campaign_results import (COMPLETE, read_reports, seed_path,
                                                     summarize, write_summary)
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.files import write_text_atomically

# Every worker runs single-threaded: spinning worker threads of two runs on shared
# cores slow both far more than the cores must (NOTES.md: 0.85 ms against 3.5 to 5 ms
# median ticks).
PINNED_THREADS = {name: "1" for name in (
    "OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")}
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
