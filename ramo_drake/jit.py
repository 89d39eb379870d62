"""`kernel`: numba's compiler for the small-array arithmetic of a controller tick.

A tick works on arrays of a few dozen numbers: each numpy operation on them costs
about a microsecond of dispatch and does nanoseconds of arithmetic, and a tick made
of some three hundred of them missed its 1 ms budget. The loops that do that
arithmetic are compiled instead, in the module whose math they are, and are the only
implementation of it (the tests check them through their modules' functions).

Compiled code is cached next to the sources (`__pycache__`), so only the first run
after an install or a change pays the compilation (about a second per kernel); numba
falls back to a per-user cache directory where the package is not writable. A
process loads each kernel from the cache at its first call: the first approach tick
of a process takes about 0.15 s instead of 1 ms (with the arm at rest, as when the
k-d tree of a new cloud is built). Division by zero gives inf or NaN as in numpy,
rather than an exception.
"""

import numba


def kernel(function):
    """`function` compiled in nopython mode: its arguments must be numpy arrays and
    numbers, and it must not call Python."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(function)
