"""Readouts of the simulated cell as vector ports, for recorders and controllers."""

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame
from pydrake.systems.framework import BasicVector, Context, LeafSystem


class ToolPoseSensor(LeafSystem):
    """The pose X_WT of the tool frame, from the plant's body poses.

    .. pydrake_system::

        name: tool_pose_sensor
        input_ports:
        - body_poses
        output_ports:
        - X_WT

    ``X_WT`` is the vector [x, y, z, qw, qx, qy, qz]: position of T in W and the unit
    quaternion of R_WT, so that it can be logged with Drake's `VectorLogSink`.
    """

    def __init__(self, plant: MultibodyPlant, tool_frame: Frame):
        super().__init__()
        self._body_index = tool_frame.body().index()
        self._X_BT = tool_frame.GetFixedPoseInBodyFrame()
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", Value([RigidTransform()] * plant.num_bodies()))
        self.X_WT_output = self.DeclareVectorOutputPort("X_WT", 7, self._calc_X_WT)

    def _calc_X_WT(self, context: Context, output: BasicVector) -> None:
        X_WB = self.body_poses_input.Eval(context)[int(self._body_index)]
        X_WT = X_WB @ self._X_BT
        output.SetFromVector(np.concatenate(
            [X_WT.translation(), X_WT.rotation().ToQuaternion().wxyz()]))
