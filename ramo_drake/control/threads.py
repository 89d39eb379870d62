"""The control loop's threads: one per library, fixed by the controller.

A controller tick is a few hundred microseconds of work on small arrays. The
libraries it calls would parallelise it by default: the k-d tree's search (pykdtree)
over OpenMP, numpy's BLAS over its own pool, one thread per core each. On a quiet
machine that costs little; on a busy one a parallel region waits for a thread that
is descheduled, and a 0.5 ms tick became 8 ms (the controller issue, measured with
one other process busy on both cores). So the thread counts are not left to the
environment (`OMP_NUM_THREADS` and the like): `pin_to_one_thread` sets every OpenMP
and BLAS pool loaded in the process to one thread, through threadpoolctl (the
library scikit-learn uses for this), when a `ReactiveController` is built.

This is process-wide, which is what a control loop wants: a Drake `Simulator` runs
every system on one thread, so nothing else in the process would use the pools in
parallel with the tick. The compiled kernels (`ramo_drake.geometry.jit`) are serial numba
functions, which start no threads of their own.
"""

import os
import typing

import pykdtree.kdtree  # noqa: F401 -- its OpenMP runtime must be loaded to be pinned
from threadpoolctl import threadpool_info, threadpool_limits


def pin_to_one_thread() -> typing.Dict[str, int]:
    """Sets every OpenMP and BLAS thread pool loaded in this process to one thread;
    returns the pools' thread counts after (see `thread_counts`)."""
    threadpool_limits(limits=1, user_api=None)
    return thread_counts()


def thread_counts() -> typing.Dict[str, int]:
    """The thread count of each OpenMP and BLAS pool loaded in this process, by the
    library's file name (e.g. ``libgomp-870cb1d0.so.1.0.0 (openmp)``)."""
    return {f"{os.path.basename(pool['filepath'])} ({pool['user_api']})": pool["num_threads"]
            for pool in threadpool_info()}
