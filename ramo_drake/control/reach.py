"""Whether the arm can take a tool pose within its joint limits, and how clear of the
cloud its links are there.

The reactive controller follows its trajectory by resolved rates: it never asks
whether the end of an approach is a pose the arm can take. Where it is not (an item
near the bin's wall on the robot's side, whose grasp needs the elbow folded beyond its
limit), the approach slows as a joint's limit damper closes, and stops short of the
item until the sequencer's watchdog gives it up, twice. The grasp choice asks this
module first, by inverse kinematics from the arm's current configuration, for the
pre-grasp and the grasp pose of a candidate; an unreachable candidate is passed over
for the next clear one, and so is one the arm takes only with a link near the bin
or the clutter (`ReachCheck.arm_clearance`).

The check is Drake's `InverseKinematics`: generic for any arm a scenario loads, a few
milliseconds per pose, run only when a motion starts.
"""

import math
import typing

import numpy as np
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.geometry.distance import CloudDistance

# How close a pose must be taken: the tool frame within this of the position, the
# cup's axis within this angle of the direction (the spin about it is free: the
# controller turns it as it goes).
POSITION_TOLERANCE = 1e-3
AXIS_TOLERANCE_DEG = 1.0


class ReachCheck:
    """Inverse kinematics of the tool frame with the cup's axis along a direction,
    inside the joint limits shrunk by `joint_margin_deg` (room for the limit dampers,
    which slow a joint before its limit)."""

    def __init__(self, kin: RobotKinematics, joint_margin_deg: float = 2.0):
        self._kin = kin
        self._plant = kin.plant
        self._tool_frame = kin.tool_frame
        self._lower, self._upper = kin.limits_within(joint_margin_deg)
        self._context = self._plant.CreateDefaultContext()

    def solve(self, p_WT: np.ndarray, axis_W: np.ndarray,
              q_guess: np.ndarray) -> typing.Optional[np.ndarray]:
        """A configuration (nq,) with the tool frame at `p_WT` and its z axis (the
        cup's) along `axis_W`, the one nearest `q_guess` that the solver finds; None
        when it finds none."""
        ik = InverseKinematics(self._plant, self._context, with_joint_limits=False)
        q = ik.q()
        world = self._plant.world_frame()
        p_WT = np.asarray(p_WT, dtype=float)
        ik.AddPositionConstraint(self._tool_frame, np.zeros(3), world,
                                 p_WT - POSITION_TOLERANCE, p_WT + POSITION_TOLERANCE)
        ik.AddAngleBetweenVectorsConstraint(world, np.asarray(axis_W, dtype=float),
                                            self._tool_frame, np.array([0.0, 0.0, 1.0]),
                                            0.0, math.radians(AXIS_TOLERANCE_DEG))
        prog = ik.get_mutable_prog()
        prog.AddBoundingBoxConstraint(self._lower, self._upper, q)
        prog.AddQuadraticErrorCost(np.eye(len(q_guess)), q_guess, q)
        prog.SetInitialGuess(q, np.clip(q_guess, self._lower, self._upper))
        result = Solve(prog)
        return result.GetSolution(q) if result.is_success() else None

    def configurations(self, poses: typing.Sequence[typing.Tuple[np.ndarray, np.ndarray]],
                       q_guess: np.ndarray) -> typing.Optional[typing.List[np.ndarray]]:
        """A configuration for each (p_WT, axis_W) of `poses`, each solved from the one
        before (the first from `q_guess`); None where one is not reachable."""
        q, solved = np.asarray(q_guess, dtype=float), []
        for p_WT, axis_W in poses:
            q = self.solve(p_WT, axis_W, q)
            if q is None:
                return None
            solved.append(q)
        return solved

    def reachable(self, poses: typing.Sequence[typing.Tuple[np.ndarray, np.ndarray]],
                  q_guess: np.ndarray) -> bool:
        """Whether every (p_WT, axis_W) of `poses` is reachable (`configurations`)."""
        return self.configurations(poses, q_guess) is not None

    def arm_clearance(self, field: CloudDistance, configurations: typing.Sequence[np.ndarray],
                      needed: float) -> float:
        """The least clearance (m) of the arm's links (the tool left out: at a grasp it
        is on the target) to `field` at `configurations`, `needed` where it is at
        least that. The approach keeps the arm clear, but its last centimetres onto
        the item go straight along the normal: a grasp by the bin's far wall can bring
        the forearm down onto the wall's rim there.

        The link spheres answer first; where one is nearer than `needed`, the cloud
        points near it are measured against the links' own shapes, which the spheres
        over-cover (`RobotKinematics.arm_distances`)."""
        kin, points = self._kin, field.points
        radii = kin.sphere_radii[kin.on_arm]
        least = needed
        for q in configurations:
            self._plant.SetPositions(self._context, q)
            centers = kin.sphere_centers(self._context)[kin.on_arm]
            d, _, _ = field.query(centers, radii, max_distance=needed)
            near = np.zeros(len(points), dtype=bool)
            for center, radius in zip(centers[d < needed], radii[d < needed]):
                near |= np.linalg.norm(points - center, axis=1) < radius + needed
            if near.any():
                least = min(least, float(kin.arm_distances(q, points[near], needed).min()))
        return least
