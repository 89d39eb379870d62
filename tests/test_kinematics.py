"""The controller's kinematics: link spheres and their Jacobians, shifted from the tool's."""

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from ramo_drake.cell.kinematics import RobotKinematics


def test_sphere_jacobians_match_drakes_per_link_jacobians(default_scenario):
    kin = RobotKinematics(default_scenario)
    world = kin.plant.world_frame()
    rng = np.random.default_rng(0)
    for q in [kin.home_q, *rng.uniform(kin.q_lower, kin.q_upper, size=(5, len(kin.home_q)))]:
        kin.set_positions(q)
        centers, radii, J = kin.sphere_kinematics()
        expected_centers, expected_J = [], []
        for link in kin.links:
            X_WB = link.frame.CalcPoseInWorld(kin._context)
            expected_centers.append(X_WB.multiply(link.centers_B).T)
            J_link = kin.plant.CalcJacobianTranslationalVelocity(
                kin._context, JacobianWrtVariable.kQDot, link.frame, link.centers_B, world,
                world)
            expected_J.append(J_link.reshape(-1, 3, J_link.shape[1]))
        np.testing.assert_allclose(centers, np.concatenate(expected_centers), atol=1e-12)
        np.testing.assert_allclose(J, np.concatenate(expected_J), atol=1e-12)
        assert radii.shape == (kin.num_spheres,) and np.all(radii > 0)
