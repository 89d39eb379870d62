"""The tool's geometry read from its model (`read_tool_geometry`): the cylinders on the
cup's axis that the suction model, the allowable surfaces and the virtual tools are
made from (`ramo_drake.geometry.tool`)."""

import numpy as np
from pydrake.geometry import Cylinder
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame

from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.tool import ToolCylinder, ToolGeometry

# How far (m, and in the cosine of the axes' angle) a cylinder may be off the cup's
# axis, and its end face off the lip, to count as on it.
ON_AXIS_TOLERANCE = 1e-6


def read_tool_geometry(plant: MultibodyPlant, scene_graph, tool_frame: Frame,
                       where: str) -> ToolGeometry:
    """The collision cylinders of the tool frame's body, in the tool frame T.

    Each must be a cylinder on T's z axis, and one must end in T's xy plane: the cup,
    whose end face is the lip at T's origin. Anything else is refused, naming the
    geometry and `where` (the tool model's field or file): the virtual tools would not
    contain it, and the arm could carry it into the clutter unseen."""
    inspector = scene_graph.model_inspector()
    X_TB = tool_frame.GetFixedPoseInBodyFrame().inverse()
    cylinders = []
    for geometry in plant.GetCollisionGeometriesForBody(tool_frame.body()):
        name = inspector.GetName(geometry).split("::")[-1]
        shape = inspector.GetShape(geometry)
        X_TG = X_TB @ inspector.GetPoseInFrame(geometry)
        axis, p_TG = X_TG.rotation().col(2), X_TG.translation()
        if not isinstance(shape, Cylinder):
            raise RamoInputError(
                f"{where}: collision geometry '{name}' of the tool is a "
                f"{type(shape).__name__}; the tool's collision geometry must be cylinders "
                f"on the cup's axis (the z axis of frame '{tool_frame.name()}')")
        if abs(abs(axis[2]) - 1) > ON_AXIS_TOLERANCE or np.hypot(*p_TG[:2]) > ON_AXIS_TOLERANCE:
            raise RamoInputError(
                f"{where}: collision cylinder '{name}' of the tool is not on the cup's axis "
                f"(the z axis of frame '{tool_frame.name()}'): its axis is {np.round(axis, 6)} "
                f"and its centre {np.round(p_TG, 6)} in that frame")
        # Rounded to picometres: the model's numbers as written, not the last bits of
        # the composed frames (-8.7e-18 for the shipped cup's end).
        half = shape.length() / 2
        cylinders.append(ToolCylinder(name=name, radius=shape.radius(),
                                      z0=round(float(p_TG[2] - half), 12),
                                      z1=round(float(p_TG[2] + half), 12)))
    cylinders.sort(key=lambda cylinder: -cylinder.z1)
    if not cylinders or abs(cylinders[0].z1) > ON_AXIS_TOLERANCE:
        raise RamoInputError(
            f"{where}: no collision cylinder of the tool ends at the origin of frame "
            f"'{tool_frame.name()}' (the cup's lip); the tool's cylinders end at z = "
            f"{[round(c.z1, 6) for c in cylinders]} m in that frame")
    return ToolGeometry(cylinders=tuple(cylinders))
