"""Demonstrations of tool-point trajectories: the data the PPCA motion model learns from.

A demonstration is a timed trajectory of the tool point ``p_WT`` (optionally with the
tool orientation) as a user showed it, e.g. by kinesthetic teaching. This module reads
and writes them (CSV with header ``t,x,y,z[,qw,qx,qy,qz]``, or NPZ), refuses malformed
files with a message naming the file and the fault, resamples them to the path
variable ``s`` in [0, 1]. Synthetic sets for the shipped cell are
`ramo_drake.learning.synthetic_demos`.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Literal

import numpy as np

from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.files import write_file_atomically

POSITION_COLUMNS = ("t", "x", "y", "z")
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
_QUAT_NORM_TOLERANCE = 1e-3


# --------------------------------------------------------------------------------------
# The data type
# --------------------------------------------------------------------------------------


def _check_samples(
    t: np.ndarray,
    p_WT: np.ndarray,
    quat_WT: np.ndarray | None,
    where: str,
    row_name: Callable[[int], str],
) -> None:
    """Refuses sample arrays that are not a usable trajectory.

    Shared by `Demonstration` (rows named "sample i") and the file readers (rows named
    by their line in the file), so that every fault is reported in the caller's terms.
    """
    if t.ndim != 1:
        raise RamoInputError(f"{where}: t must be one-dimensional, got shape {t.shape}")
    n = t.shape[0]
    if p_WT.shape != (n, 3):
        raise RamoInputError(f"{where}: p_WT must have shape ({n}, 3), got {p_WT.shape}")
    if quat_WT is not None and quat_WT.shape != (n, 4):
        raise RamoInputError(
            f"{where}: quat_WT must have shape ({n}, 4), got {quat_WT.shape}"
        )
    if n < 2:
        raise RamoInputError(f"{where}: has {n} sample(s); a trajectory needs at least 2")
    columns = [t[:, None], p_WT] + ([] if quat_WT is None else [quat_WT])
    bad = ~np.isfinite(np.hstack(columns)).all(axis=1)
    if bad.any():
        raise RamoInputError(f"{where}: {row_name(int(np.argmax(bad)))} has a NaN or infinite value")
    not_increasing = np.diff(t) <= 0
    if not_increasing.any():
        i = int(np.argmax(not_increasing)) + 1
        raise RamoInputError(
            f"{where}: time is not strictly increasing at {row_name(i)} "
            f"(t={t[i]!r} after t={t[i - 1]!r})"
        )
    if quat_WT is not None:
        off = np.abs(np.linalg.norm(quat_WT, axis=1) - 1.0) > _QUAT_NORM_TOLERANCE
        if off.any():
            raise RamoInputError(
                f"{where}: quaternion at {row_name(int(np.argmax(off)))} is not unit length"
            )


def _frozen_array(values: object) -> np.ndarray:
    """A float64 copy that cannot be written to, so a frozen dataclass stays frozen."""
    array = np.array(values, dtype=np.float64)
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstrated trajectory of the tool point T in the world frame W.

    Immutable (its arrays are read-only); compared by identity, since element-wise
    array equality has no single truth value.

    Attributes:
        t: (T,) sample times in seconds, strictly increasing.
        p_WT: (T, 3) tool-point positions in metres.
        quat_WT: optional (T, 4) unit quaternions (w, x, y, z) of the tool frame.
        source: where it came from: a file path, "synthetic seed=.. corner=..", or
            "recorded from simulation"; used in every error message about it.
    """

    t: np.ndarray
    p_WT: np.ndarray
    quat_WT: np.ndarray | None = None
    source: str = "in-memory demonstration"

    def __post_init__(self) -> None:
        try:
            t = _frozen_array(self.t)
            p_WT = _frozen_array(self.p_WT)
            quat = None if self.quat_WT is None else _frozen_array(self.quat_WT)
        except (TypeError, ValueError) as e:
            raise RamoInputError(f"{self.source}: samples are not numeric arrays ({e})") from e
        _check_samples(t, p_WT, quat, self.source, lambda i: f"sample {i}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "p_WT", p_WT)
        object.__setattr__(self, "quat_WT", quat)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, in seconds."""
        return float(self.t[-1] - self.t[0])


def as_demonstration(item: Demonstration | np.ndarray, name: str = "array") -> Demonstration:
    """Accepts a `Demonstration` or a (T, 4) array of rows [t, x, y, z]."""
    if isinstance(item, Demonstration):
        return item
    array = np.asarray(item, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 4:
        raise RamoInputError(
            f"{name}: expected a Demonstration or an array of shape (T, 4) with rows "
            f"[t, x, y, z], got shape {array.shape}"
        )
    return Demonstration(t=array[:, 0], p_WT=array[:, 1:], source=name)


# --------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------


def _parse_csv(text: str, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Parses CSV text into a (T, 4) or (T, 8) array, naming the line of any fault."""
    lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise RamoInputError(f"{where}: file is empty")
    header = [c.strip() for c in lines[0].split(",")]
    allowed = (list(POSITION_COLUMNS), list(POSITION_COLUMNS + QUATERNION_COLUMNS))
    if header not in allowed:
        expected = POSITION_COLUMNS + (QUATERNION_COLUMNS if set(header) & set(QUATERNION_COLUMNS) else ())
        missing = [c for c in expected if c not in header]
        extra = [c for c in header if c not in expected]
        faults = ([f"missing column(s) {','.join(missing)}"] if missing else []) + (
            [f"unexpected column(s) {','.join(extra)}"] if extra else []
        )
        if not faults:
            faults = ["columns are out of order"]
        raise RamoInputError(
            f"{where}: bad header {lines[0].strip()!r}: {'; '.join(faults)} "
            f"(expected 't,x,y,z' optionally followed by ',qw,qx,qy,qz')"
        )
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(header):
            raise RamoInputError(
                f"{where}: line {number} has {len(cells)} values, the header has {len(header)}"
            )
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            column, cell = next((h, c) for h, c in zip(header, cells) if not _is_float(c))
            raise RamoInputError(
                f"{where}: line {number}, column {column}: {cell!r} is not a number"
            ) from None
        line_numbers.append(number)
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    quat = data[:, 4:8] if len(header) == 8 else None
    _check_samples(data[:, 0], data[:, 1:4], quat, where, lambda i: f"line {line_numbers[i]}")
    return data[:, :4], quat


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_csv(path: Path) -> Demonstration:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise RamoInputError(f"{path}: not a text (CSV) file") from None
    data, quat = _parse_csv(text, str(path))
    return Demonstration(t=data[:, 0], p_WT=data[:, 1:4], quat_WT=quat, source=str(path))


def _read_npz(path: Path) -> Demonstration:
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise RamoInputError(f"{path}: not a readable NPZ file ({e})") from None
    missing = [key for key in ("t", "p_WT") if key not in arrays]
    if missing:
        raise RamoInputError(f"{path}: NPZ is missing array(s) {', '.join(missing)}")
    return Demonstration(
        t=arrays["t"], p_WT=arrays["p_WT"], quat_WT=arrays.get("quat_WT"), source=str(path)
    )


_READERS: dict[str, Callable[[Path], Demonstration]] = {".csv": _read_csv, ".npz": _read_npz}


def _checked_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in _READERS:
        raise RamoInputError(
            f"{path}: unknown demonstration file type {path.suffix!r} (use .csv or .npz)"
        )
    return suffix


def load_demonstration(path: str | os.PathLike) -> Demonstration:
    """Reads one demonstration from a .csv or .npz file; refuses malformed files."""
    path = Path(path)
    suffix = _checked_suffix(path)
    if not path.is_file():
        raise RamoInputError(f"{path}: file not found")
    return _READERS[suffix](path)


def load_demonstrations(paths: Iterable[str | os.PathLike]) -> list[Demonstration]:
    """Reads several demonstration files (see `load_demonstration`)."""
    return [load_demonstration(p) for p in paths]


def _csv_text(demo: Demonstration) -> str:
    header = POSITION_COLUMNS + (QUATERNION_COLUMNS if demo.quat_WT is not None else ())
    columns = [demo.t[:, None], demo.p_WT] + ([] if demo.quat_WT is None else [demo.quat_WT])
    # repr() of a Python float is the shortest text that reads back bit-for-bit.
    body = "\n".join(",".join(map(repr, row)) for row in np.hstack(columns).tolist())
    return ",".join(header) + "\n" + body + "\n"


def save_demonstration(
    demo: Demonstration, path: str | os.PathLike, overwrite: bool = False
) -> Path:
    """Writes a demonstration as .csv or .npz (by suffix); values read back exactly.

    An existing file is refused unless `overwrite`; the write is atomic.
    """
    path = Path(path)
    suffix = _checked_suffix(path)
    if suffix == ".csv":
        data = _csv_text(demo).encode()
        return write_file_atomically(path, lambda f: f.write(data), overwrite)
    arrays = {"t": demo.t, "p_WT": demo.p_WT, "source": np.array(demo.source)}
    if demo.quat_WT is not None:
        arrays["quat_WT"] = demo.quat_WT
    return write_file_atomically(path, lambda f: np.savez(f, **arrays), overwrite)


# --------------------------------------------------------------------------------------
# Resampling to the path variable s
# --------------------------------------------------------------------------------------


def interpolate_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of the rows of `fp` (len(xp), d) at `x`, vectorised."""
    i = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, len(xp) - 2)
    w = ((x - xp[i]) / (xp[i + 1] - xp[i]))[:, None]
    return fp[i] * (1.0 - w) + fp[i + 1] * w


def resample(
    demo: Demonstration, n_samples: int = 100, by: Literal["time", "arc_length"] = "time"
) -> np.ndarray:
    """Positions (n_samples, 3) at s = linspace(0, 1, n_samples).

    `s` is the normalised time (the default: keeps the demonstrated speed profile, as
    the paper's f(s) along a path variable does) or the normalised arc length (keeps
    only the geometric path). Linear interpolation between the demonstrated samples,
    which are dense (~100 Hz) compared with the model's resolution.
    """
    if int(n_samples) != n_samples or n_samples < 2:
        raise RamoInputError(f"n_samples: must be an integer >= 2, got {n_samples!r}")
    s = np.linspace(0.0, 1.0, int(n_samples))
    if by == "time":
        tau = (demo.t - demo.t[0]) / (demo.t[-1] - demo.t[0])
        return interpolate_rows(s, tau, demo.p_WT)
    if by == "arc_length":
        length = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(demo.p_WT, axis=0), axis=1))))
        if length[-1] <= 0.0:
            raise RamoInputError(f"{demo.source}: has zero path length; cannot resample by arc length")
        moving = np.concatenate(([True], np.diff(length) > 0.0))  # drop standstills
        return interpolate_rows(s, length[moving] / length[-1], demo.p_WT[moving])
    raise RamoInputError(f"by: must be 'time' or 'arc_length', got {by!r}")
