"""The clearance rows of the controller's velocity dampers, compiled (`jit`): the
virtual tools' (they move with the trajectory: with s and chi) and the arm's (they
move with the joints)."""

import numpy as np

from ramo_drake.geometry.jit import kernel


@kernel
def tool_damper_rows(grad: np.ndarray, d: np.ndarray, tool: np.ndarray, spheres: int,
                      df_ds: np.ndarray, W: np.ndarray, clearance: float,
                      J_s: np.ndarray, J_chi: np.ndarray, e: np.ndarray) -> None:
    """Clearance rows d - clearance >= 0 of spheres that move with the trajectory:
    sphere j of the virtual tool at look-ahead value i has the gradient `grad` (3,)
    and distance `d` of entry tool[i] * spheres + j, and moves with s and chi as f
    does there (df/ds (3,) and W (3, k) at s_i). Writes its row J_s (d/dsdot), J_chi
    (d/dchidot, (k,)) and e, in row i * spheres + j."""
    for i in range(tool.shape[0]):
        for j in range(spheres):
            row, entry = i * spheres + j, tool[i] * spheres + j
            gx, gy, gz = grad[entry, 0], grad[entry, 1], grad[entry, 2]
            J_s[row] = gx * df_ds[i, 0] + gy * df_ds[i, 1] + gz * df_ds[i, 2]
            for k in range(W.shape[2]):
                J_chi[row, k] = gx * W[i, 0, k] + gy * W[i, 1, k] + gz * W[i, 2, k]
            e[row] = d[entry] - clearance


@kernel
def arm_damper_rows(grad: np.ndarray, d: np.ndarray, J_arm: np.ndarray, clearance: float,
                     J_q: np.ndarray, e: np.ndarray) -> None:
    """Clearance rows d - clearance >= 0 of the arm's spheres: d(d)/dq = grad^T J
    for sphere i's gradient grad[i] (3,) and translational Jacobian J_arm[i] (3, nq)."""
    for i in range(grad.shape[0]):
        for q in range(J_arm.shape[2]):
            J_q[i, q] = (grad[i, 0] * J_arm[i, 0, q] + grad[i, 1] * J_arm[i, 1, q]
                         + grad[i, 2] * J_arm[i, 2, q])
        e[i] = d[i] - clearance
