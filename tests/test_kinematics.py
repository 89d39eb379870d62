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


def test_the_limits_the_controllers_keep_are_the_joints_less_the_margin_and_no_less(
        default_scenario):
    import pytest

    kin = RobotKinematics(default_scenario)
    lower, upper = kin.limits_within(2.0)
    np.testing.assert_allclose(lower, kin.q_lower + np.radians(2.0))
    np.testing.assert_allclose(upper, kin.q_upper - np.radians(2.0))
    # A margin wider than half a joint's range leaves it none.
    half_range = np.degrees(np.min(kin.q_upper - kin.q_lower)) / 2
    with pytest.raises(ValueError, match="larger than half a joint's range"):
        kin.limits_within(half_range + 1.0)


def test_the_arms_exact_distances_are_what_its_spheres_over_cover(default_scenario):
    # Link 7 is a 5 cm radius cylinder 4.5 cm long, covered by two 5.5 cm spheres at
    # its caps: 3 cm beyond its cap on the tool's side, along its axis, a point is
    # inside a sphere, and 3 cm from the arm (the tool, there, is not the arm).
    kin = RobotKinematics(default_scenario)
    q = kin.home_q
    kin.set_positions(q)
    X_WL = kin.plant.GetBodyByName("iiwa_link_7").body_frame().CalcPoseInWorld(kin._context)
    beyond_cap = X_WL.multiply(np.array([0.0, 0.0, 0.075]))
    centers, radii, _ = kin.sphere_kinematics()
    assert np.any((np.linalg.norm(centers - beyond_cap, axis=1) < radii) & kin.on_arm)
    centre = X_WL.multiply(np.array([0.0, 0.0, 0.0225]))
    d = kin.arm_distances(q, np.array([beyond_cap, centre]), threshold=0.2)
    np.testing.assert_allclose(d, [0.03, -0.0225], atol=1e-6)  # the second: inside it
    # Farther than the threshold: the threshold.
    assert kin.arm_distances(q, np.array([[5.0, 5.0, 5.0]]), threshold=0.1)[0] == 0.1
