"""The suction tool as the controller and the suction model see it: its collision
cylinders on the cup's axis in the tool frame T, the cup among them, and the spheres
that cover them (the virtual tools).

One source of truth: `ramo_drake.cell.tool.read_tool_geometry` reads a `ToolGeometry`
from the tool model the scenario names (`robot.tool_model`), and the suction model's
rim, the allowable surfaces' shrink by the cup and the controller's virtual tools all
follow from it.
"""

import dataclasses as dc

from ramo_drake.geometry.distance import cover_cylinder


@dc.dataclass(frozen=True)
class ToolCylinder:
    """A solid cylinder on the z axis of the tool frame T: its geometry's name in the
    tool model, its radius and its extent z0 < z1 along z (m)."""

    name: str
    radius: float
    z0: float
    z1: float


@dc.dataclass(frozen=True)
class ToolGeometry:
    """The tool's collision cylinders in T (z along the cup's axis, out of the cup),
    nearest the lip first: the first is the cup, whose end face is the lip, in T's xy
    plane."""

    cylinders: tuple

    @property
    def cup(self) -> ToolCylinder:
        return self.cylinders[0]

    @property
    def cup_radius(self) -> float:
        """Radius of the cup's lip (m)."""
        return self.cup.radius

    @property
    def cup_diameter(self) -> float:
        return 2 * self.cup.radius


def virtual_tool_spheres(tool: ToolGeometry) -> list:
    """Spheres in T that contain the tool: each cylinder cut into slabs about three of
    its radii long (the shipped cup and plate one each, the tube four), each slab in
    the sphere about its middle (`cover_cylinder`). Conservative by construction; the
    cup's sphere reaches beyond the lip (to z = +1 cm for the shipped 35 mm cup), so
    the lip's surroundings are kept clear too."""
    spheres = []
    for cylinder in tool.cylinders:
        length = cylinder.z1 - cylinder.z0
        count = max(1, round(length / (3 * cylinder.radius)))
        spheres += cover_cylinder(cylinder.radius, cylinder.z0, cylinder.z1, count)
    return spheres

