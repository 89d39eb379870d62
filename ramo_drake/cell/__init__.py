"""The simulated robot cell: the MultibodyPlant scene (robot, tool, bin, box,
items), the station built from it, the suction gripper, the robot's kinematics, the
plant's divergence guard and the simulation runner."""
