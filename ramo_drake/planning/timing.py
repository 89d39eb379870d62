"""A planned joint path timed within the arm's limits (`time_path`): Drake's Toppra
(time-optimal path parametrisation) over a shape-preserving cubic through the path's
states, within the joint velocity and acceleration limits."""

import numpy as np
from pydrake.multibody.optimization import CalcGridPointsOptions, Toppra
from pydrake.multibody.plant import MultibodyPlant
from pydrake.trajectories import PathParameterizedTrajectory, PiecewisePolynomial

# Toppra meets its limits at its grid points only: between them the trajectory
# exceeded the velocity limit by up to 4% in trials, so the limits it is given are
# this share of the arm's.
LIMIT_SHARE = 0.95


# The joint acceleration limit (rad/s^2) kept where the robot model gives none (the
# shipped iiwa's SDFormat gives velocity limits only).
DEFAULT_ACCELERATION_LIMIT = 5.0


def acceleration_limits(plant: MultibodyPlant) -> np.ndarray:
    """The plant's joint acceleration limits, DEFAULT_ACCELERATION_LIMIT where it has
    none."""
    a_max = plant.GetAccelerationUpperLimits()
    return np.where(np.isfinite(a_max), a_max, DEFAULT_ACCELERATION_LIMIT)


def time_path(path: np.ndarray, plant: MultibodyPlant, v_max: np.ndarray,
              a_max: np.ndarray) -> PathParameterizedTrajectory:
    """The fastest trajectory q(t) along `path` (n, nq) from rest to rest with
    |qdot| <= v_max and |qddot| <= a_max (nq,) at Toppra's grid points (each limit
    taken at `LIMIT_SHARE`). `plant` is a robot-only plant of the path's joints."""
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        raise ValueError(f"time_path: a path needs two states or more, got {len(path)}")
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    keep = np.concatenate([[True], steps > 1e-9])
    if keep.sum() < 2:
        raise ValueError("time_path: the path does not move (all its states are one)")
    shape = PiecewisePolynomial.CubicShapePreserving(s[keep], path[keep].T,
                                                     zero_end_point_derivatives=True)
    toppra = Toppra(shape, plant, Toppra.CalcGridPoints(shape, CalcGridPointsOptions()))
    toppra.AddJointVelocityLimit(-LIMIT_SHARE * v_max, LIMIT_SHARE * v_max)
    toppra.AddJointAccelerationLimit(-LIMIT_SHARE * a_max, LIMIT_SHARE * a_max)
    s_of_t = toppra.SolvePathParameterization()
    if s_of_t is None:
        raise RuntimeError("time_path: Toppra found no parametrisation within the limits")
    return PathParameterizedTrajectory(shape, s_of_t)
