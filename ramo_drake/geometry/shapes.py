"""What follows from an item's shape primitive alone: its Drake shape, extents, the
half extent along a direction, bounding radius and spatial inertia.

The shape *is* the primitive the controller reasons about (`ramo_drake.config.catalog`):
a can is a `CylinderShape`, a parcel a `BoxShape`, a ball a `SphereShape`, an envelope
an `EnvelopeShape`. Geometry, inertia and the bounding radius used to drop clutter
safely are all derived from it here, so a new type needs one catalog entry and
nothing else.
"""

import typing

import numpy as np
from pydrake.geometry import Box, Capsule, Cylinder, Shape, Sphere
from pydrake.multibody.tree import SpatialInertia

from ramo_drake.config.catalog import (BoxShape, CylinderShape, EnvelopeShape, ObjectShape,
                                       ObjectType, SphereShape)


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


def bounding_radius(shape: typing.Union[ObjectShape, Shape]) -> float:
    """Radius of the smallest sphere about the shape's frame that holds it: an item's
    primitive, or a Drake Box, Sphere, Cylinder or Capsule (the robot's collision
    geometry, for the self-filter)."""
    if not isinstance(shape, Shape):
        shape = drake_shape(shape)
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Box):
        return float(np.linalg.norm(shape.size()) / 2)
    if isinstance(shape, Cylinder):
        return float(np.hypot(shape.radius(), shape.length() / 2))
    if isinstance(shape, Capsule):
        return shape.radius() + shape.length() / 2
    raise ValueError(f"bounding_radius: unsupported shape {shape}")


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
