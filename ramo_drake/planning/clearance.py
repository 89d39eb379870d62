"""Whether a configuration of the arm is clear of the cloud (`ArmClearance`): the
state validity a planner checks its samples and edges with.

The arm and the tool are the spheres the reactive controller keeps clear of the cloud
(`RobotKinematics`, from the robot's and the tool's collision shapes), and the
obstacles the same distance field (`CloudDistance`, the cell's known walls included
where the cloud does not show them): both motions see the same world, and only how
they move differs. One check is a forward kinematics pass and one batched query of
the field.
"""

import numpy as np

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.geometry.distance import CloudDistance


class ArmClearance:
    """The clearance of the arm's spheres to a field at a configuration, and whether
    it is at least `margin` (m) within the joint limits."""

    def __init__(self, kin: RobotKinematics, field: CloudDistance, margin: float):
        if not (np.isfinite(margin) and margin >= 0):
            raise ValueError(f"ArmClearance margin: expected a distance >= 0 m, got {margin}")
        self._kin = kin
        self._field = field
        self._margin = float(margin)
        self.checks = 0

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
        """Within the joint limits and at least `margin` clear of the field."""
        return self.within_limits(q) and self.clearance(q) >= self._margin
