"""Whether a configuration of the arm is clear of the cloud (`ArmClearance`): the
state validity a planner checks its samples and edges with.

The arm and the tool are the spheres the reactive controller keeps clear of the cloud
(`RobotKinematics`, from the robot's and the tool's collision shapes), and the
obstacles the same distance field (`CloudDistance`, the cell's known walls included
where the cloud does not show them): both motions see the same world, and only how
they move differs. One check is a forward kinematics pass and one batched query of
the field.
"""

import dataclasses as dc
import typing

import numpy as np
from pydrake.math import RigidTransform

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.catalog import ObjectShape
from ramo_drake.geometry.distance import CloudDistance
from ramo_drake.geometry.signed_distance import shape_clearance, shape_seeds


@dc.dataclass(frozen=True)
class HeldItem:
    """An item on the cup: its primitive and its pose X_TO in the tool frame, and the
    clearance (m) it keeps to the field (or, where it starts nearer, the clearance it
    has at the start: an item just lifted from the pile is still among its
    neighbours, and may not come nearer them), except while the tool is within
    `contact_lift` (m) of where it starts, where it may touch them."""

    shape: ObjectShape
    X_TO: RigidTransform
    margin: float
    contact_lift: float = 0.0


class ArmClearance:
    """The clearance of the arm's spheres (and of a held item) to a field at a
    configuration, and whether it is at least `margin` (m) within the joint limits."""

    def __init__(self, kin: RobotKinematics, field: CloudDistance, margin: float,
                 held: typing.Optional[HeldItem] = None):
        if not (np.isfinite(margin) and margin >= 0):
            raise ValueError(f"ArmClearance margin: expected a distance >= 0 m, got {margin}")
        self._kin = kin
        self._field = field
        self._margin = float(margin)
        self._held = held
        self._held_seeds = shape_seeds(held.shape) if held is not None else None
        self._held_margin = held.margin if held is not None else 0.0
        self._p_start: typing.Optional[np.ndarray] = None
        self.checks = 0

    def held_clearance(self, q: np.ndarray) -> float:
        """The held item's clearance (m) to the field at `q` (+inf with none held)."""
        if self._held is None:
            return np.inf
        self._kin.set_positions(np.asarray(q, dtype=float))
        X_WO = self._kin.tool_pose() @ self._held.X_TO
        d, _ = shape_clearance(self._field, X_WO.rotation().matrix()[None],
                               X_WO.translation()[None], self._held.shape, self._held_seeds,
                               max_distance=self._held_margin + 0.05)
        return float(d[0])

    def start_at(self, q_start: np.ndarray) -> None:
        """The held item keeps the smaller of its margin and what it has at `q_start`
        (less a millimetre): it may leave the pile it was lifted from, not go deeper;
        near `q_start` (the item's `contact_lift`) it may touch it."""
        if self._held is not None:
            self._held_margin = min(self._held.margin, self.held_clearance(q_start) - 1e-3)
            self._p_start = self._kin.tool_pose().translation().copy()

    def held_may_touch(self, q: np.ndarray) -> bool:
        """Whether the held item may touch the field at `q`: the tool within the
        item's `contact_lift` of where `start_at` put it."""
        if self._held is None or self._p_start is None or self._held.contact_lift <= 0:
            return False
        self._kin.set_positions(np.asarray(q, dtype=float))
        return bool(np.linalg.norm(self._kin.tool_pose().translation() - self._p_start)
                    < self._held.contact_lift)

    @property
    def margin(self) -> float:
        return self._margin

    def clearance(self, q: np.ndarray) -> float:
        """The least distance (m) of the arm's spheres to the field at `q` (+inf with
        no point within reach of the check)."""
        self.checks += 1
        self._kin.set_positions(np.asarray(q, dtype=float))
        d, _, _ = self._field.query(self._kin.sphere_centers(), self._kin.sphere_radii,
                                    max_distance=self._margin + 0.05)
        return float(np.min(d, initial=np.inf))

    def within_limits(self, q: np.ndarray) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self._kin.q_lower) and np.all(q <= self._kin.q_upper))

    def valid(self, q: np.ndarray) -> bool:
        """Within the joint limits, the arm at least `margin` clear of the field, the
        held item (if any) at least its margin (`start_at`) or where it may touch."""
        return (self.within_limits(q) and self.clearance(q) >= self._margin
                and (self._held is None or self.held_may_touch(q)
                     or self.held_clearance(q) >= self._held_margin))
