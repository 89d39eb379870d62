"""`kernel`: numba's compiler for the small-array arithmetic of a controller tick.

A tick works on arrays of a few dozen numbers: each numpy operation on them costs
about a microsecond of dispatch and does nanoseconds of arithmetic, and a tick made
of some three hundred of them missed its 1 ms budget. The loops that do that
arithmetic are compiled instead, in the module whose math they are, and are the only
implementation of it (the tests check them through their modules' functions).

Compiled code is cached next to the sources (`__pycache__`), so only the first run
after an install or a change pays the compilation (about a second per kernel); numba
falls back to a per-user cache directory where the package is not writable. A
process loads each kernel from the cache at its first call with given argument
types, about 0.1 s for all of a tick's: `ReactiveController` makes those calls when
it is built (`KERNELS` lets a test check that its ticks then load nothing). Division
by zero gives inf or NaN as in numpy, rather than an exception.
"""

import typing

import numba

# Every kernel, in the order they were defined.
KERNELS: typing.List[typing.Any] = []


def kernel(function):
    """`function` compiled in nopython mode: its arguments must be numpy arrays and
    numbers, and it must not call Python."""
    compiled = numba.njit(cache=True, nogil=True, error_model="numpy")(function)
    KERNELS.append(compiled)
    return compiled


def loaded_kernels() -> typing.Dict[str, int]:
    """How many argument-type specialisations of each kernel this process has
    compiled or loaded, by qualified name."""
    return {f"{k.py_func.__module__}.{k.py_func.__qualname__}": len(k.signatures)
            for k in KERNELS}
