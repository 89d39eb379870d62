"""The object catalog (``models/object_types.yaml``): each type of item described
once, by its shape primitive, mass, colour and friction, read and checked.

A can is a `CylinderShape`, a parcel a `BoxShape`, a ball a `SphereShape`, an
envelope an `EnvelopeShape` (a thin flat box only ever grasped on its large faces).
What follows from a shape is computed in `ramo_drake.geometry.shapes`.
"""

import dataclasses as dc
import typing
from pathlib import Path

import numpy as np
from pydrake.geometry import Rgba

from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.yaml_io import load_typed_yaml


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
