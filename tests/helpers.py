"""Small builders shared by the tests."""

import numpy as np
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RollPitchYaw

from ramo_drake.config.scenario import ObjectInstance


def placed(name: str, type_name: str, xyz, rpy_deg=(0.0, 0.0, 0.0)) -> ObjectInstance:
    """An item of a catalog type at a position (m) and roll-pitch-yaw (deg)."""
    return ObjectInstance(name=name, type=type_name, X_WO=Transform(
        RigidTransform(RollPitchYaw(np.radians(rpy_deg)), xyz)))
