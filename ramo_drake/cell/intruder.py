"""The intruder of an `Intrusion` event: a person's hand and forearm in the cell, on
PD-actuated joints (x, y, z and yaw) that `SceneEvents` drives along its path; where
it waits, across the bin from the robot; and its clearance to the arm and the tool."""

import math
import typing

import numpy as np
from pydrake.geometry import Capsule, CollisionFilterDeclaration, GeometrySet, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (Body, PdControllerGains, PrismaticJoint, RevoluteJoint,
                                    SpatialInertia, UnitInertia)

from ramo_drake.config.events import Intrusion
from ramo_drake.config.scenario import LoadedScenario, container_interior

GRAVITY = 9.81
# The intruder: the mass of each of its three bodies (kg) and its joints' PD gains,
# stiff enough that a hand at 0.5 m/s lags its path by millimetres.
INTRUDER_BODY_MASS = 1.0
INTRUDER_GAINS = PdControllerGains(p=4.0e4, d=6.0e2)
INTRUDER_YAW_GAINS = PdControllerGains(p=40.0, d=0.6)
# The forearm's rise from the horizontal, from the hand back towards the person.
FOREARM_RISE_DEG = 25.0
# Where the intruder waits: its hand this far (m) beyond the sensed work volume's far
# side, so that it is seen only once it reaches in, and out of the arm's way (at
# 0.1 m, the elbow of an arm reaching to the bin's far half touched it there).
INTRUDER_WAIT_GAP = 0.35


def far_side_direction(loaded: LoadedScenario) -> np.ndarray:
    """The horizontal unit vector from the robot's base over the bin: the side of the
    bin a person across from the robot stands."""
    X_WI, _ = container_interior(loaded.scenario.workcell.bin)
    base = loaded.scenario.robot.X_WB.GetDeterministicValue().translation()
    d = X_WI.translation()[:2] - base[:2]
    return np.append(d / np.linalg.norm(d), 0.0)


def intrusion_event(loaded: LoadedScenario) -> typing.Optional[Intrusion]:
    """The scenario's `Intrusion`, if it has one."""
    for config in loaded.scenario.events:
        if isinstance(config.event, Intrusion):
            return config.event
    return None


def intruder_park(loaded: LoadedScenario) -> np.ndarray:
    """Where the intruder waits, [x, y, z, yaw] (world, m and rad): INTRUDER_WAIT_GAP
    beyond the far side of the sensed work volume (away from the robot), at its top,
    its forearm pointing away from the bin."""
    X_WI, half = container_interior(loaded.scenario.workcell.bin)
    perception = loaded.scenario.perception
    top = (X_WI @ np.array([0, 0, 2 * half[2] + perception.height_above_rim]))[2]
    away = far_side_direction(loaded)
    # The volume's half width along `away` (a box in the bin's frame).
    R_IW = X_WI.rotation().matrix().T
    reach = np.abs(R_IW @ away) @ (half + perception.work_volume_margin)
    centre = X_WI.translation()
    p = np.array([centre[0], centre[1], top]) + (reach + INTRUDER_WAIT_GAP) * away
    return np.append(p, math.atan2(away[1], away[0]))


def add_intruder(plant: MultibodyPlant, loaded: LoadedScenario, friction_properties) -> Body:
    """The intruder's hand and forearm on x, y and z prismatic joints and a yaw joint,
    all with PD-controlled actuators, at its parking place; returns the hand's body
    ("intruder"). The forearm points along the hand's +x, rising FOREARM_RISE_DEG: the
    yaw turns it back towards where the hand came from, as a person's would."""
    event = intrusion_event(loaded)
    instance = plant.AddModelInstance("intruder")
    inertia = SpatialInertia(INTRUDER_BODY_MASS, np.zeros(3), UnitInertia.SolidSphere(0.05))
    carriages = [plant.AddRigidBody(f"intruder_carriage_{axis}", instance, inertia)
                 for axis in "xyz"]
    hand = plant.AddRigidBody("intruder", instance, inertia)
    park = intruder_park(loaded)
    frames = [plant.world_frame()] + [body.body_frame() for body in carriages + [hand]]
    for k, axis in enumerate(np.eye(3)):
        joint = plant.AddJoint(PrismaticJoint(f"intruder_{'xyz'[k]}", frames[k], frames[k + 1],
                                              axis))
        joint.set_default_translation(park[k])
        plant.AddJointActuator(f"intruder_{'xyz'[k]}", joint).set_controller_gains(
            INTRUDER_GAINS)
    yaw = plant.AddJoint(RevoluteJoint("intruder_yaw", frames[3], frames[4], [0.0, 0.0, 1.0]))
    yaw.set_default_angle(park[3])
    plant.AddJointActuator("intruder_yaw", yaw).set_controller_gains(INTRUDER_YAW_GAINS)
    skin = [0.85, 0.65, 0.55, 1.0]
    length, rise = event.forearm_length, math.radians(FOREARM_RISE_DEG)
    # The forearm's capsule (along its z) from the hand's centre outwards along +x.
    R_BF = RotationMatrix.MakeYRotation(math.pi / 2 - rise)
    centre = (event.hand_radius / 2 + length / 2) * np.array([math.cos(rise), 0, math.sin(rise)])
    for name, X_BG, shape in (
            ("hand", RigidTransform(), Sphere(event.hand_radius)),
            ("forearm", RigidTransform(R_BF, centre), Capsule(event.forearm_radius, length))):
        plant.RegisterCollisionGeometry(hand, X_BG, shape, f"intruder_{name}",
                                        friction_properties)
        plant.RegisterVisualGeometry(hand, X_BG, shape, f"intruder_{name}", skin)
    return hand


def exclude_intruder_from_cell(plant: MultibodyPlant, scene_graph, intruder: Body) -> None:
    """The intruder passes through the cell's fixed parts (it stands for a person's
    arm, which would reach over a wall, not into it); it meets the arm and the items."""
    fixed = [geometry for body_name in ("bin", "box")
             for geometry in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(body_name))]
    fixed += plant.GetCollisionGeometriesForBody(plant.world_body())
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
        GeometrySet(plant.GetCollisionGeometriesForBody(intruder)), GeometrySet(fixed)))


def intruder_hold_force() -> np.ndarray:
    """The intruder's joint forces that carry its weight (its actuation input): the z
    joint carries its last carriage and the hand."""
    return np.array([0.0, 0.0, 2 * INTRUDER_BODY_MASS * GRAVITY, 0.0])


class IntruderClearance:
    """The least distance (m) from the intruder's hand and forearm to the arm and the
    tool, from a SceneGraph query object: negative in contact."""

    def __init__(self, scene):
        plant = scene.plant
        self._intruder = plant.GetCollisionGeometriesForBody(scene.intruder)
        self._robot = [geometry for instance in (scene.robot, scene.tool)
                       for index in plant.GetBodyIndices(instance)
                       for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(index))]

    def __call__(self, query_object) -> float:
        return min(query_object.ComputeSignedDistancePairClosestPoints(a, b).distance
                   for a in self._intruder for b in self._robot)
