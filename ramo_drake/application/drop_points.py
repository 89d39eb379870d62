"""Where a held item is let go over the box (`DropPoints`): the drop offset with least
under it (the offsets in turn among those as low), moved towards the box's centre as
far as it takes for the item, as the cup will hold it there, to hang clear of the
box's walls; and how far below it the item is placed, a few centimetres above what is
already in the box.

Taken strictly in turn, the offsets of a dense bin's twelve picks piled three items
under each: the twelfth, an envelope laid on the heap under its offset, rested
reaching above the box's rim (seed 0 of `dense_bin.yaml`) beside an offset with only
a ball and a flat envelope under it."""

import typing

import numpy as np
from pydrake.math import RigidTransform

from ramo_drake.cell.scene import Scene, container_interior
from ramo_drake.config.catalog import ObjectShape
from ramo_drake.config.sequencer import SequencerConfig
from ramo_drake.control.depart_plan import DepartSpin, depart_end_turn
from ramo_drake.geometry.shapes import bounding_radius, half_extent_along

# A released item falls this far clear of the box's inner walls at least (m): one that
# meets the rim on its way down tumbles, and lands on a corner faster than its
# hydroelastic margin catches.
DROP_WALL_CLEARANCE = 0.02
# Drop offsets with at most this much more under them than the lowest (m: an envelope
# lying flat, and the settling of what lies there) count as low as it.
HEAP_TOLERANCE = 0.02


class DropPoints:
    """The drop points of the box of `loaded`'s cell for `config`'s offsets and height,
    for a depart that spins the cup as `depart_spin` says."""

    def __init__(self, scene: Scene, loaded, config: SequencerConfig,
                 depart_spin: DepartSpin):
        self._scene = scene
        self._depart_spin = depart_spin
        self._config = config
        self._box = container_interior(loaded.scenario.workcell.box)
        X_WX, half = self._box
        self.nominal = [X_WX.multiply([o.x, o.y, 2 * half[2] + config.drop_height])
                        for o in config.drop_offsets]

    def nominal_for(self, pick: int) -> np.ndarray:
        """The drop offset of pick number `pick` (from 0), the offsets in turn."""
        return self.nominal[pick % len(self.nominal)]

    def for_item(self, pick: int, X_WB: typing.Sequence[RigidTransform], item_body: int,
                 shape: ObjectShape, q_last: float,
                 contents: typing.Sequence[typing.Tuple[int, ObjectShape]] = ()
                 ) -> typing.Tuple[float, ...]:
        """Where the tool lets go of the held item (its body `item_body` among the
        poses X_WB, its primitive `shape`) on pick number `pick`: the drop offset with
        least of the box's `contents` (body, shape) under it (`lowest_offset`), moved
        in as far as it takes for the item, as the cup will hold it there (cup down,
        turned from its pick-up orientation and spun as the depart will turn it for a
        last joint at `q_last` rad), to hang DROP_WALL_CLEARANCE clear of the
        walls."""
        frame = self._scene.tool_frame
        X_WT = X_WB[int(frame.body().index())] @ frame.GetFixedPoseInBodyFrame()
        X_TO = X_WT.inverse() @ X_WB[item_body]
        R_end, _ = depart_end_turn(X_WT.rotation().matrix(), self._depart_spin.spin(q_last))
        R_WO = R_end @ X_TO.rotation().matrix()
        p_TO_W = R_end @ X_TO.translation()  # the item's centre from the cup, at the drop
        X_WX, half = self._box  # the box's interior, its axes those of its walls
        R_WX = X_WX.rotation().matrix()
        reach = np.array([half_extent_along(shape, R_WO.T @ R_WX[:, k]) for k in range(2)])
        room = np.maximum(half[:2] - reach - DROP_WALL_CLEARANCE, 0.0)
        # The item's centre in the box frame as each drop offset would place it, moved in.
        centres = []
        for p_nominal in self.nominal:
            wanted = X_WX.inverse().multiply(p_nominal + p_TO_W)
            wanted[:2] = np.clip(wanted[:2], -room, room)
            centres.append(wanted)
        tops = [self._highest_under(X_WB, centre[:2], reach, contents) for centre in centres]
        chosen = lowest_offset(tops, pick)
        placed = X_WX.multiply(centres[chosen]) - p_TO_W
        return (float(placed[0]), float(placed[1]), float(self.nominal[chosen][2]))

    def _highest_under(self, X_WB: typing.Sequence[RigidTransform], p_X: np.ndarray,
                       reach: np.ndarray,
                       contents: typing.Sequence[typing.Tuple[int, ObjectShape]]) -> float:
        """The highest point (world z; the box's floor for none) of `contents` whose
        footprint meets that of an item centred at `p_X` (box frame, x y) reaching
        `reach` (x y) from it: footprints as rectangles along the box's walls."""
        X_WX, _ = self._box
        R_WX = X_WX.rotation().matrix()
        highest = float(X_WX.translation()[2])
        for body, other in contents:
            X_WO = X_WB[body]
            R_OW = X_WO.rotation().matrix().T
            other_reach = np.array([half_extent_along(other, R_OW @ R_WX[:, k])
                                    for k in range(2)])
            q_X = X_WX.inverse().multiply(X_WO.translation())[:2]
            if np.all(np.abs(q_X - p_X) < reach + other_reach):
                highest = max(highest, _vertical_extent(X_WO, other)[2])
        return highest

    def place_point(self, X_WB: typing.Sequence[RigidTransform], item_body: int,
                    shape: ObjectShape,
                    contents: typing.Sequence[typing.Tuple[int, ObjectShape]]
                    ) -> typing.Tuple[float, ...]:
        """Where the place takes the tool to, from where it is (X_WB): over the point
        where the held item (body `item_body`, primitive `shape`), as it hangs now,
        is DROP_WALL_CLEARANCE inside the box's walls (its hold may have turned from
        the one `for_item` foresaw), and down until the item is `place_clearance`
        above the highest of the box's `contents` (body, shape) under it (their
        bounding circles overlapping) or above the box's floor, the cup at most
        `place_max_depth` below the box's rim; never up."""
        c = self._config
        frame = self._scene.tool_frame
        X_WT = X_WB[int(frame.body().index())] @ frame.GetFixedPoseInBodyFrame()
        p_WT = X_WT.translation()
        X_WX, half = self._box
        X_WO = X_WB[item_body]
        # Moved in as far as it takes for the item to hang clear of the walls.
        R_WX = X_WX.rotation().matrix()
        R_OW = X_WO.rotation().matrix().T
        reach = np.array([half_extent_along(shape, R_OW @ R_WX[:, k]) for k in range(2)])
        room = np.maximum(half[:2] - reach - DROP_WALL_CLEARANCE, 0.0)
        p_XO = X_WX.inverse().multiply(X_WO.translation())
        shift_X = np.zeros(3)
        shift_X[:2] = np.clip(p_XO[:2], -room, room) - p_XO[:2]
        shift = R_WX @ shift_X
        floor = float(X_WX.translation()[2])
        rim = floor + 2 * float(half[2])
        p_item, bottom, _ = _vertical_extent(X_WO, shape)
        p_item = p_item + shift
        below = floor
        radius = bounding_radius(shape)
        for body, other in contents:
            p_other, _, top = _vertical_extent(X_WB[body], other)
            if np.linalg.norm(p_other[:2] - p_item[:2]) < radius + bounding_radius(other):
                below = max(below, top)
        drop = bottom - (below + c.place_clearance)
        z = max(p_WT[2] - max(drop, 0.0), rim - c.place_max_depth)
        return (float(p_WT[0] + shift[0]), float(p_WT[1] + shift[1]),
                float(min(z, p_WT[2])))


def lowest_offset(tops: typing.Sequence[float], pick: int) -> int:
    """The drop offset for pick number `pick`, given the height of what lies under the
    item at each offset (`tops`): the first in turn from `pick`'s own (the offsets
    taken in turn) with at most HEAP_TOLERANCE more under it than the lowest."""
    lowest = min(tops)
    order = [(pick + k) % len(tops) for k in range(len(tops))]
    return next(i for i in order if tops[i] <= lowest + HEAP_TOLERANCE)


def _vertical_extent(X_WO: RigidTransform, shape: ObjectShape
                     ) -> typing.Tuple[np.ndarray, float, float]:
    """An item's centre and the heights (world z) of its lowest and highest points."""
    p = X_WO.translation()
    half = half_extent_along(shape, X_WO.rotation().matrix()[2])  # along world z, in O
    return p, float(p[2] - half), float(p[2] + half)
