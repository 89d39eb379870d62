"""Object types that can be picked, each described once: shape primitive, mass, colour.

The catalog (``models/object_types.yaml``) maps a type name to an `ObjectType`. The
shape *is* the primitive the controller reasons about: a can is a `CylinderShape`,
a parcel a `BoxShape`, a ball a `SphereShape`, an envelope an `EnvelopeShape` (a thin
flat box that is only ever grasped on its large faces). Geometry, inertia and the
bounding radius used to drop clutter safely are all derived from it here, so a new
type needs one catalog entry and nothing else.
"""


import dataclasses as dc
import typing
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Rgba, Shape, Sphere
from pydrake.multibody.tree import SpatialInertia

from ramo_drake.errors import RamoInputError
from ramo_drake.yaml_io import load_typed_yaml


@dc.dataclass
class CylinderShape:
    """A can: axis along the object's z, centred at the object frame."""

    diameter: float = 0.066
    height: float = 0.12


@dc.dataclass
class BoxShape:
    """A parcel: edge lengths along the object's x, y, z, centred at the object frame."""

    size: typing.List[float] = dc.field(default_factory=lambda: [0.1, 0.08, 0.05])


@dc.dataclass
class SphereShape:
    """A ball centred at the object frame."""

    diameter: float = 0.07


@dc.dataclass
class EnvelopeShape:
    """A thin flat box: length along x, width along y, thickness along z."""

    length: float = 0.22
    width: float = 0.11
    thickness: float = 0.01


ObjectShape = typing.Union[CylinderShape, BoxShape, SphereShape, EnvelopeShape]


@dc.dataclass
class ObjectType:
    """One kind of item in the bin."""

    # Shape primitive; its YAML tag names the primitive, e.g. `!CylinderShape`.
    shape: ObjectShape = dc.field(default_factory=CylinderShape)
    # Mass in kg.
    mass: float = 0.3
    # Display colour.
    color: Rgba = dc.field(default_factory=lambda: Rgba(0.6, 0.6, 0.6, 1.0))
    # Coulomb friction coefficient (static = dynamic) against everything.
    friction: float = 0.6


@dc.dataclass
class ObjectCatalog:
    """The object types known to a cell, by name."""

    types: typing.Dict[str, ObjectType] = dc.field(default_factory=dict)


def primitive_name(shape: ObjectShape) -> str:
    """The primitive's name: cylinder, box, sphere or envelope."""
    return {
        CylinderShape: "cylinder",
        BoxShape: "box",
        SphereShape: "sphere",
        EnvelopeShape: "envelope",
    }[type(shape)]


def extents(shape: ObjectShape) -> np.ndarray:
    """Edge lengths of the shape's bounding box in its own frame, [x, y, z] in m."""
    if isinstance(shape, CylinderShape):
        return np.array([shape.diameter, shape.diameter, shape.height])
    if isinstance(shape, BoxShape):
        return np.array(shape.size, dtype=float)
    if isinstance(shape, SphereShape):
        return np.full(3, shape.diameter)
    return np.array([shape.length, shape.width, shape.thickness])


def half_extent_along(shape: ObjectShape, u_O: np.ndarray) -> float:
    """How far the shape reaches from its frame's origin along the unit vector `u_O`
    (expressed in the object frame): the support function of the primitive."""
    u = np.asarray(u_O, dtype=float)
    if isinstance(shape, SphereShape):
        return shape.diameter / 2
    if isinstance(shape, CylinderShape):
        along_axis = abs(u[2])
        return (shape.diameter / 2 * np.sqrt(max(0.0, 1 - along_axis**2))
                + shape.height / 2 * along_axis)
    return float(np.abs(u) @ extents(shape) / 2)


def bounding_radius(shape: ObjectShape) -> float:
    """Radius of the smallest sphere about the object frame that holds the shape."""
    if isinstance(shape, SphereShape):
        return shape.diameter / 2
    if isinstance(shape, CylinderShape):
        return float(np.hypot(shape.diameter / 2, shape.height / 2))
    return float(np.linalg.norm(extents(shape)) / 2)


def drake_shape(shape: ObjectShape) -> Shape:
    """The Drake geometry of the primitive, for both collision and illustration."""
    if isinstance(shape, CylinderShape):
        return Cylinder(shape.diameter / 2, shape.height)
    if isinstance(shape, SphereShape):
        return Sphere(shape.diameter / 2)
    return Box(*extents(shape))


def spatial_inertia(object_type: ObjectType) -> SpatialInertia:
    """Inertia of a solid of uniform density with the type's mass, about its frame."""
    shape, mass = object_type.shape, object_type.mass
    if isinstance(shape, CylinderShape):
        return SpatialInertia.SolidCylinderWithMass(
            mass, shape.diameter / 2, shape.height, [0, 0, 1])
    if isinstance(shape, SphereShape):
        return SpatialInertia.SolidSphereWithMass(mass, shape.diameter / 2)
    return SpatialInertia.SolidBoxWithMass(mass, *extents(shape))


def validate_object_type(name: str, object_type: ObjectType, where: str) -> None:
    """Refuses non-positive dimensions, mass or friction, naming the field."""
    shape = object_type.shape
    for field in dc.fields(shape):
        values = np.atleast_1d(np.asarray(getattr(shape, field.name), dtype=float))
        if field.name == "size" and values.shape != (3,):
            raise RamoInputError(
                f"{where}: types.{name}.shape.size: expected 3 edge lengths [x, y, z] "
                f"in m, got {list(values)}")
        if not np.all(np.isfinite(values) & (values > 0)):
            raise RamoInputError(
                f"{where}: types.{name}.shape.{field.name}: expected a positive "
                f"dimension in m, got {getattr(shape, field.name)}")
    for field in ("mass", "friction"):
        value = getattr(object_type, field)
        if not (np.isfinite(value) and value > 0):
            raise RamoInputError(
                f"{where}: types.{name}.{field}: expected a positive number, got {value}")


def load_object_catalog(path: Path) -> ObjectCatalog:
    """Reads and checks a catalog file; errors name the file and the field."""
    catalog = load_typed_yaml(path, ObjectCatalog)
    if not catalog.types:
        raise RamoInputError(f"{path}: types: expected at least one object type")
    for name, object_type in catalog.types.items():
        validate_object_type(name, object_type, str(path))
    return catalog
