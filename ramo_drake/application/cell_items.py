"""Where the cell's items are, as the sequencer asks (`CellItems`): in the bin, over it,
in the box, under a held item there; and which to take next."""

import typing

import numpy as np
from pydrake.math import RigidTransform

from ramo_drake.cell.scene import Scene, container_interior
from ramo_drake.config.catalog import ObjectShape
from ramo_drake.geometry.pile import Pile

Poses = typing.Sequence[RigidTransform]  # X_WB of every body of the plant, by index


class CellItems:
    """The items of `scene` (their bodies and primitives) and the interiors of the
    bin and the box of `loaded`'s cell."""

    def __init__(self, scene: Scene, loaded):
        types = dict(scene.object_types)
        self.shapes: typing.Dict[str, ObjectShape] = {
            name: loaded.catalog.types[t].shape for name, t in types.items()}
        self.bodies: typing.Dict[str, int] = {
            name: int(body.index()) for name, body in scene.objects.items()}
        self._pile = Pile(self.shapes)
        self._bin = container_interior(loaded.scenario.workcell.bin)
        self._box = container_interior(loaded.scenario.workcell.box)

    def in_bin(self, X_WB: Poses) -> typing.Dict[str, np.ndarray]:
        """The items inside the bin (`inside`), with their positions in its interior's
        frame."""
        positions = {name: self._position_in(self._bin, X_WB, name) for name in self.bodies}
        return {name: p for name, p in positions.items() if inside(p, self._bin[1])}

    def over_bin(self, X_WB: Poses, name: str) -> bool:
        """Whether the item is inside the bin's walls, at any height."""
        p = self._position_in(self._bin, X_WB, name)
        return bool(np.all(np.abs(p[:2]) <= self._bin[1][:2]))

    def in_box(self, X_WB: Poses, name: str) -> bool:
        """Whether the item is inside the box (`inside`)."""
        return inside(self._position_in(self._box, X_WB, name), self._box[1])

    def box_contents(self, X_WB: Poses, besides: str
                     ) -> typing.List[typing.Tuple[int, ObjectShape]]:
        """(body, primitive) of the items in the box but `besides`."""
        return [(self.bodies[name], self.shapes[name]) for name in self.bodies
                if name != besides and self.in_box(X_WB, name)]

    def highest(self, X_WB: Poses, excluded: typing.AbstractSet[str], first: str = "",
                uncovered_first: bool = True) -> str:
        """`first` if it is in the bin and not `excluded`; else the highest item in the
        bin and not excluded, among those nothing rests on when there are any (with
        `uncovered_first`); "" for none."""
        in_bin = self.in_bin(X_WB)
        candidates = [name for name in in_bin if name not in excluded]
        if first and first in candidates:
            return first
        if uncovered_first:
            covered = self._pile.covered({name: X_WB[self.bodies[name]] for name in in_bin})
            candidates = [name for name in candidates if name not in covered] or candidates
        heights = [in_bin[name][2] for name in candidates]
        return candidates[int(np.argmax(heights))] if candidates else ""

    def _position_in(self, container, X_WB: Poses, name: str) -> np.ndarray:
        """The item's position in the frame of a container's interior."""
        return container[0].inverse().multiply(X_WB[self.bodies[name]].translation())


def inside(p_I: np.ndarray, half: np.ndarray) -> bool:
    """Whether a position in a container's interior frame lies within its walls, from
    1 cm below its floor up to twice its height."""
    return bool(np.all(np.abs(p_I[:2]) <= half[:2]) and -0.01 <= p_I[2] <= 2 * half[2])
