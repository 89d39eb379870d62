"""Human-like synthetic demonstration sets for the shipped bin-picking cell (the paper's
Fig. 4): approaches from above the bin to its 8 corners, and departs from the 8 corners
to drop points spread over the box, each a few smooth sub-movements scattered as a
person's hand would, drawn from a seed. `DemoGeometry` is the cell they are shaped by.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ramo_drake.config.errors import RamoInputError
from ramo_drake.learning.demonstrations import Demonstration, save_demonstration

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
