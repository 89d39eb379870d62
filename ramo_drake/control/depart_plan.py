"""How a depart turns the cup: to cup-down over the box (`depart_end_turn`), spun about
its axis for the arm's last joint (`DepartSpin`), the spin spread along the depart's
swing about the first joint (`SwingProgress`)."""

import dataclasses as dc
import math

import numpy as np

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.geometry.rotations import tool_turn
from ramo_drake.learning.motion_model import MotionModel

# A depart ends with the cup pointing down over the box.
DEPART_END_AXIS = np.array([0.0, 0.0, -1.0])


# The largest spin (rad) a depart gives the cup on its way to the box (see
# `DepartSpin`): with the turn to cup-down, the path's rotation stays short of a half
# turn, where its direction would be ambiguous.
MAX_DEPART_SPIN = math.radians(150.0)


def depart_end_turn(R_start: np.ndarray, spin: float = 0.0):
    """R_end at the end of a depart that starts at tool rotation R_start (the smallest
    turn to cup-down, then `spin` about the cup's axis), and the turn
    a = log(R_end R_start^T) (`tool_turn`)."""
    return tool_turn(DEPART_END_AXIS, spin, R_start)

def mean_swing(kin: RobotKinematics, model: MotionModel, s: np.ndarray) -> np.ndarray:
    """The bearing (rad, unwrapped) of the model's mean path f(s, 0) about the first
    joint's axis (vertical through the shoulder), at each of `s`."""
    path = model.evaluate(s, np.zeros(model.n_components))
    return np.unwrap(np.arctan2(path[:, 1] - kin.shoulder[1], path[:, 0] - kin.shoulder[0]))


@dc.dataclass(frozen=True)
class SwingProgress:
    """sigma(s) in [0, 1]: the share of a depart's swing about the first joint's axis
    done at path value s, along the depart model's mean path. The depart's spin
    (`DepartSpin`) follows it: turning the held item about the vertical from the start
    swept a long one round inside the bin, into its walls, while it was still being
    lifted out; with the swing, the last joint hardly turns."""

    s: np.ndarray  # (n,) a grid of s over [0, 1]
    sigma: np.ndarray  # (n,) sigma there, non-decreasing from 0 to 1
    dsigma: np.ndarray  # (n,) d sigma / ds there

    @classmethod
    def of(cls, kin: RobotKinematics, model: MotionModel,
           min_swing: float = math.radians(10.0)) -> "SwingProgress":
        """From the model's mean path; sigma = s for a path that swings less than
        `min_swing`."""
        grid = np.linspace(0.0, 1.0, 201)
        swing = mean_swing(kin, model, grid)
        total = swing[-1] - swing[0]
        if abs(total) < min_swing:
            return cls(grid, grid.copy(), np.ones_like(grid))
        sigma = np.maximum.accumulate(np.clip((swing - swing[0]) / total, 0.0, 1.0))
        sigma[-1] = 1.0
        return cls(grid, sigma, np.gradient(sigma, grid))

    def __call__(self, s):
        """sigma and d sigma / ds at s (a number or an array)."""
        return np.interp(s, self.s, self.sigma), np.interp(s, self.s, self.dsigma)


def spun_down(angle) -> np.ndarray:
    """The rotation(s) by `angle` (rad, a number or (n,)) about DEPART_END_AXIS, the
    vertical pointing down: (3, 3) or (n, 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(np.shape(angle) + (3, 3))
    # About -z: a rotation by -angle about z.
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, s, -s, c
    R[..., 2, 2] = 1.0
    return R


@dc.dataclass(frozen=True)
class DepartSpin:
    """The cup's spin over a depart, chosen for the arm's last joint.

    A depart holds the cup's spin in the world (`depart_end_turn` without spin) while
    the arm swings from the bin to the box, so the last joint turns by about the
    swing, half a turn in the shipped cell: from a wrist already turned that way it
    runs into its limit and the depart stalls. The cup is round, so the spin is free:
    the depart ends spun by the amount that brings the last joint back towards the
    middle of its range, within MAX_DEPART_SPIN.

    `wrist_turn` (rad) is how far the last joint turns over a depart without spin (the
    swing about the first joint's axis along the depart model's mean path, against the
    last joint's share of the cup's spin, at home with the cup down); `sign` is +1 or
    -1 as the last joint's axis is the cup's axis or its opposite, 0 where the last
    joint does not spin the cup (then the depart gets no spin)."""

    wrist_turn: float
    sign: float

    @classmethod
    def of(cls, kin: RobotKinematics, depart: MotionModel) -> "DepartSpin":
        kin.set_positions(kin.home_q)
        J_w = kin.tool_jacobian()[:3]
        cup_axis = kin.tool_pose().rotation().col(2)
        first_axis, last_axis = J_w[:, 0], J_w[:, -1]
        if abs(last_axis @ cup_axis) < 0.99 or abs(first_axis[2]) < 0.99:
            return cls(0.0, 0.0)
        swing = mean_swing(kin, depart, np.linspace(0.0, 1.0, 50))
        # The cup's spin about world z: the first joint adds the swing (its axis is
        # +-z), the last last_axis[2] per radian; holding it takes this turn.
        return cls(float(-(swing[-1] - swing[0]) / last_axis[2]),
                   float(np.sign(last_axis @ cup_axis)))

    def spin(self, q_last: float) -> float:
        """The spin for a depart that starts with the last joint at `q_last` (rad): it
        turns the last joint by about wrist_turn + sign * spin, to end near 0."""
        if self.sign == 0.0:
            return 0.0
        return float(np.clip(-self.sign * (q_last + self.wrist_turn),
                             -MAX_DEPART_SPIN, MAX_DEPART_SPIN))
