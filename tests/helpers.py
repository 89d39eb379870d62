"""Small builders shared by the tests."""

import functools

import numpy as np
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RollPitchYaw

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.scenario import ObjectInstance, load_scenario
from ramo_drake.geometry.tool import ToolGeometry


def placed(name: str, type_name: str, xyz, rpy_deg=(0.0, 0.0, 0.0)) -> ObjectInstance:
    """An item of a catalog type at a position (m) and roll-pitch-yaw (deg)."""
    return ObjectInstance(name=name, type=type_name, X_WO=Transform(
        RigidTransform(RollPitchYaw(np.radians(rpy_deg)), xyz)))


@functools.cache
def shipped_tool() -> ToolGeometry:
    """The shipped tool model's geometry (models/suction_tool.sdf), as the default
    scenario's cell reads it."""
    return RobotKinematics(load_scenario()).tool
