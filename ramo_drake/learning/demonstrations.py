"""Demonstrations of tool-point trajectories: the data the PPCA motion model learns from.

A demonstration is a timed trajectory of the tool point ``p_WT`` (optionally with the
tool orientation) as a user showed it, e.g. by kinesthetic teaching. This module reads
and writes them (CSV with header ``t,x,y,z[,qw,qx,qy,qz]``, or NPZ), refuses malformed
files with a message naming the file and the fault, resamples them to the path
variable ``s`` in [0, 1], and synthesises human-like demonstration sets for the
shipped bin-picking cell (the paper's Fig. 4: approaches to the 8 corners of the bin,
departs from the 8 corners to drop points spread over the box).
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Literal, Sequence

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


# --------------------------------------------------------------------------------------
# Synthetic demonstrations for the shipped cell
# --------------------------------------------------------------------------------------

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class DemoGeometry:
    """The cell geometry the synthetic demonstrations are shaped by (world frame, m).

    Defaults are the shipped scene: floor top at z=0, robot base at the origin, red bin
    in front-right (-y), cardboard box at +y. Corner targets are inset from the walls so
    that a suction tool there does not touch the bin.
    """

    bin_floor_center: Vec3 = (0.0, -0.52, 0.02)  # centre of the bin's interior floor
    bin_interior_size: Vec3 = (0.40, 0.30, 0.18)  # interior x, y, z extent
    box_floor_center: Vec3 = (0.0, 0.55, 0.01)  # centre of the box's interior floor
    box_interior_size: Vec3 = (0.34, 0.30, 0.22)
    approach_start: Vec3 = (0.0, -0.30, 0.65)  # where every approach starts: the home tool position
    drop_point: Vec3 = (0.0, 0.55, 0.50)  # where the departs end, above the box...
    drop_spread: float = 0.07  # ...anywhere within this much of it in x and y
    depart_via: Vec3 = (0.40, 0.0, 0.55)  # departs arc through here, in front of the robot
    wall_inset: float = 0.06  # corner targets' distance from the walls
    bottom_clearance: float = 0.06  # bottom targets' height above the bin floor
    top_clearance: float = 0.04  # top targets' depth below the rim
    above_target_height: float = 0.38  # approaches come over the target at this z

    def __post_init__(self) -> None:
        half = 0.5 * np.asarray(self.bin_interior_size)
        if np.any(half[:2] <= self.wall_inset):
            raise RamoInputError("DemoGeometry.wall_inset: larger than half the bin interior")
        if self.bottom_clearance + self.top_clearance >= self.bin_interior_size[2]:
            raise RamoInputError("DemoGeometry: bottom_clearance + top_clearance exceed the bin depth")
        if self.above_target_height <= self.bin_rim_z:
            raise RamoInputError("DemoGeometry.above_target_height: must be above the bin rim")

    @property
    def bin_rim_z(self) -> float:
        return self.bin_floor_center[2] + self.bin_interior_size[2]

    @property
    def box_rim_z(self) -> float:
        return self.box_floor_center[2] + self.box_interior_size[2]

    def corner_targets(self) -> np.ndarray:
        """(8, 3) tool-point targets near the bin's interior corners.

        Corner c has bit 0 = +x side, bit 1 = +y side, bit 2 = top (else bottom), i.e.
        0-3 at the bottom, 4-7 at the top.
        """
        c = np.arange(8)
        sign_x = np.where(c & 1, 1.0, -1.0)
        sign_y = np.where(c & 2, 1.0, -1.0)
        top = (c & 4).astype(bool)
        cx, cy, cz = self.bin_floor_center
        hx, hy, _ = 0.5 * np.asarray(self.bin_interior_size) - self.wall_inset
        z = np.where(top, self.bin_rim_z - self.top_clearance, cz + self.bottom_clearance)
        return np.column_stack([cx + sign_x * hx, cy + sign_y * hy, z])


def corner_name(corner: int) -> str:
    """Human-readable name of corner index `corner` (see `DemoGeometry.corner_targets`)."""
    return (
        f"{'top' if corner & 4 else 'bottom'} "
        f"{'+x' if corner & 1 else '-x'} {'+y' if corner & 2 else '-y'}"
    )


@dataclass(frozen=True)
class _SubMovement:
    """A minimum-jerk move by `delta` during the path-phase window [begin, end]."""

    delta: np.ndarray
    begin: float
    end: float


def _smootherstep(x: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 0 -> 1 on [0, 1] (zero velocity and acceleration at ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 + x * (-15.0 + 6.0 * x))


def _bump(u: np.ndarray, begin: float, end: float, amplitudes: np.ndarray) -> np.ndarray:
    """Smooth (n, 3) deviation that vanishes, with zero slope, outside [begin, end]."""
    v = np.clip((u - begin) / (end - begin), 0.0, 1.0)[:, None]
    return np.sin(np.pi * v) ** 2 * (amplitudes[0] + amplitudes[1] * np.cos(np.pi * v))


def _demonstration(
    start: np.ndarray,
    moves: Sequence[_SubMovement],
    free_window: tuple[float, float],
    rng: np.random.Generator,
    source: str,
) -> Demonstration:
    """Synthesises a demo the way people move: overlapping minimum-jerk sub-movements.

    The path phase u runs over a random monotone time warp of a 3-5 s demo sampled at
    100 Hz; a smooth random wander of a few cm is added only inside `free_window`
    (where there is nothing to hit). Positions are rounded to 10 um, the resolution of
    a recorded robot position, so files read back exactly.
    """
    n_steps = int(round(rng.uniform(3.0, 5.0) * 100))
    t = np.arange(n_steps + 1) / 100.0
    tau = t / t[-1]
    c1, c2 = rng.uniform(-0.15, 0.15, size=2)
    rate = 1.0 + c1 * np.sin(np.pi * tau) + c2 * np.sin(2 * np.pi * tau)  # > 0.7
    u = np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(tau))))
    u /= u[-1]
    p = np.broadcast_to(start, (len(u), 3)).copy()
    for m in moves:
        p += _smootherstep((u - m.begin) / (m.end - m.begin))[:, None] * m.delta
    p += _bump(u, *free_window, rng.normal(0.0, [[0.015], [0.0075]], size=(2, 3)))
    return Demonstration(t=t, p_WT=np.round(p, 5), source=source)


@dataclass(frozen=True)
class _Scatter:
    """How much the synthetic demonstrator varies (standard deviations, m)."""

    target_end: float = 0.01  # endpoint near a bin corner
    common_end: float = 0.003  # the shared start (approach) or drop point (depart)
    waypoint: float = 0.02  # intermediate via points


_SCATTER = _Scatter()


def _scattered(point: Sequence[float], sigma: float, rng: np.random.Generator) -> np.ndarray:
    return np.asarray(point) + np.clip(rng.normal(0.0, sigma, 3), -2 * sigma, 2 * sigma)


def synthetic_approach_demos(
    seed: int = 0, per_corner: int = 2, geometry: DemoGeometry | None = None
) -> list[Demonstration]:
    """Approach demos from the common start to near each of the bin's 8 corners.

    Each comes over its target at about `above_target_height` and then descends
    vertically into the bin (the xy motion is finished well above the rim), as in the
    paper's Fig. 4 (left).
    """
    geometry = geometry if geometry is not None else DemoGeometry()
    rng = np.random.default_rng(seed)
    demos = []
    for corner, target in enumerate(geometry.corner_targets()):
        for i in range(per_corner):
            start = _scattered(geometry.approach_start, _SCATTER.common_end, rng)
            goal = _scattered(target, _SCATTER.target_end, rng)
            above = np.array([goal[0], goal[1], geometry.above_target_height + rng.uniform(-0.03, 0.03)])
            over_end = rng.uniform(0.5, 0.6)
            moves = [
                _SubMovement(above - start, 0.0, over_end),
                _SubMovement(goal - above, over_end - rng.uniform(0.12, 0.18), 1.0),
            ]
            source = f"synthetic seed={seed} corner={corner} ({corner_name(corner)}) demo={i}"
            demos.append(_demonstration(start, moves, (0.0, over_end - 0.05), rng, source))
    return demos


def synthetic_depart_demos(
    seed: int = 1, per_corner: int = 2, geometry: DemoGeometry | None = None
) -> list[Demonstration]:
    """Depart demos from near each of the bin's 8 corners to drop points above the box.

    Each first moves away from the nearest walls towards the bin centre (rising a
    little), then rises above the rim, then arcs in front of the robot (through
    `depart_via`, not over its base) to a drop point above the box: Fig. 4 (right).
    The drop points spread over the box (`drop_spread`), as a person fills a box, so
    the model can end a depart where the box has room.
    """
    geometry = geometry if geometry is not None else DemoGeometry()
    rng = np.random.default_rng(seed)
    centre_xy = np.asarray(geometry.bin_floor_center[:2])
    demos = []
    for corner, target in enumerate(geometry.corner_targets()):
        for i in range(per_corner):
            start = _scattered(target, _SCATTER.target_end, rng)
            away = start.copy()
            away[:2] += rng.uniform(0.55, 0.75) * (centre_xy - start[:2])
            away[2] += rng.uniform(0.03, 0.06)
            up = np.array([away[0], away[1], geometry.bin_rim_z + rng.uniform(0.13, 0.18)])
            via = _scattered(geometry.depart_via, _SCATTER.waypoint, rng)
            drop = np.asarray(geometry.drop_point) + np.append(
                rng.uniform(-geometry.drop_spread, geometry.drop_spread, 2), 0.0)
            jitter = rng.uniform(-0.015, 0.015, size=4)
            moves = [
                _SubMovement(away - start, 0.0, 0.3 + jitter[0]),
                _SubMovement(up - away, 0.2 + jitter[1], 0.5),
                _SubMovement(via - up, 0.42 + jitter[2], 0.78),
                _SubMovement(drop - via, 0.66 + jitter[3], 1.0),
            ]
            source = f"synthetic seed={seed} corner={corner} ({corner_name(corner)}) demo={i}"
            demos.append(_demonstration(start, moves, (0.5, 1.0), rng, source))
    return demos


_SYNTHESISERS: dict[str, Callable[..., list[Demonstration]]] = {
    "approach": synthetic_approach_demos,
    "depart": synthetic_depart_demos,
}
DEFAULT_SEEDS: dict[str, int] = {"approach": 0, "depart": 1}


def synthetic_demos(
    kind: str, seed: int | None = None, per_corner: int = 2, geometry: DemoGeometry | None = None
) -> list[Demonstration]:
    """`synthetic_approach_demos` or `synthetic_depart_demos` by `kind`."""
    geometry = geometry if geometry is not None else DemoGeometry()
    if kind not in _SYNTHESISERS:
        raise RamoInputError(f"kind: must be 'approach' or 'depart', got {kind!r}")
    seed = DEFAULT_SEEDS[kind] if seed is None else seed
    return _SYNTHESISERS[kind](seed=seed, per_corner=per_corner, geometry=geometry)


def write_synthetic_demo_set(
    out_dir: str | os.PathLike,
    kind: str,
    seed: int | None = None,
    per_corner: int = 2,
    geometry: DemoGeometry | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Writes a synthetic set as `{kind}_c{corner}_{i}.csv` files into `out_dir`.

    Returns the paths written. Existing files are refused unless `overwrite`.
    """
    geometry = geometry if geometry is not None else DemoGeometry()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    demos = synthetic_demos(kind, seed, per_corner, geometry)
    paths = [
        out_dir / f"{kind}_c{n // per_corner}_{n % per_corner}.csv" for n in range(len(demos))
    ]
    if not overwrite:
        existing = [str(p) for p in paths if p.exists()]
        if existing:
            raise RamoInputError(f"{existing[0]}: exists already; refusing to overwrite it (pass overwrite)")
    return [save_demonstration(d, p, overwrite=overwrite) for d, p in zip(demos, paths)]
