"""Allowable grasp surfaces of the shape primitives (paper Sec. IV and Fig. 3).

The grasp point is not fixed in advance: the controller only asks that the end of the
approach trajectory lies on the *augmented* allowable surface of the target object,
``f(1, chi) = P(f) + m n(f)``, where ``f`` are a few surface coordinates (the feature
variables chi_fsurf of the paper, e.g. theta and h on a cylinder's side) that are
decision variables of the reactive QP themselves. This module gives, for each shape
primitive of `ramo_drake.config.catalog`, the parametrised surfaces on which a suction cup of
diameter D can seal:

=========  ==================================  ===================================
primitive  surfaces (names)                    features f and hard limits
=========  ==================================  ===================================
cylinder   "side"                              (theta, h): theta free,
                                               |h| <= H/2 - D/2
           "top", "bottom" (the caps, z = +-H/2)  (u, v) along (x, y):
                                               |u|, |v| <= (R - D/2)/sqrt(2)
box        "+x", "-x", "+y", "-y", "+z", "-z"   (u, v) on the face, face shrunk by D/2
sphere     "cap" (a cone about a direction d)   (a, b) tangent-plane coordinates:
                                               |a|, |b| <= tan(half angle)
envelope   "+z", "-z" (its two large faces)     (u, v) along (x, y), shrunk by D/2,
                                               |u| <= L/4 (the middle half)
=========  ==================================  ===================================

All limits are *box* limits on the features, so that the controller can impose them as
plain linear inequality rows. On a cylinder cap that means a square inscribed in the
disk of radius R - D/2 (the disk the cup's centre may reach with its rim still on the
cap), which gives away the disk's corners for linearity. A sphere's cap is likewise a
square in the tangent-plane coordinates, i.e. a pyramid rather than a cone (its corners
reach atan(sqrt(2) tan(half angle)) off the axis).

Every surface has a preferred point (the paper's low-weight soft row, e.g. mid-height
on a cylinder's side); features whose `preferred_weight` is 0 have no preference
(theta). Points, normals and their Jacobians are in the object frame O; surfaces are
immutable (`ramo_drake.geometry.grasp_surface`).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ramo_drake.config.catalog import (BoxShape, CylinderShape, EnvelopeShape, ObjectShape,
                                       SphereShape)
from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.grasp_surface import (DEFAULT_SPHERE_HALF_ANGLE, CylinderSideSurface,
                                               GraspSurface, PlanarSurface, SphereCapSurface,
                                               facing, warm_start_features)
from ramo_drake.geometry.shapes import primitive_name
from ramo_drake.geometry.signed_distance import pose_arrays

# An envelope is taken within the middle half of its length (|u| <= this fraction of
# its half-length). Taken near an end, the rest of it is a lever twice as long: what
# touches its far end (a bin wall, a neighbour, an item lying on it) peels it off the
# cup. Over seeds 300 to 372 of the default scenario (a7787c1, faces shrunk by the cup
# radius only), envelopes taken within 3 cm of the middle reached the box 56 times in
# 58, those taken 6 cm or more from it once in 11.
ENVELOPE_GRASP_LENGTH_FRACTION = 0.5


_NAMES = {
    "cylinder": ("side", "top", "bottom"),
    "box": ("+x", "-x", "+y", "-y", "+z", "-z"),
    "sphere": ("cap",),
    "envelope": ("+z", "-z"),
}


def default_surface_names(shape: ObjectShape) -> tuple[str, ...]:
    """All surface names of the shape's primitive, whether or not a given cup fits them
    (`grasp_surfaces` skips those it does not fit)."""
    return _NAMES[primitive_name(shape)]


def _face(name: str, half_extents: np.ndarray, cup_radius: float,
          max_half=(np.inf, np.inf, np.inf)) -> PlanarSurface | None:
    """The box face `name` ("+x", ...) shrunk by the cup radius, and to at most
    `max_half` (per axis of the box) about its centre; None if the face is narrower
    than the cup in both directions."""
    axis = "xyz".index(name[1])
    sign = 1.0 if name[0] == "+" else -1.0
    # (u, v) along the next two axes in cyclic order: +-x -> (y, z), +-y -> (z, x),
    # +-z -> (x, y).
    iu, iv = (axis + 1) % 3, (axis + 2) % 3
    eye = np.eye(3)
    shrunk = np.array([half_extents[iu], half_extents[iv]]) - cup_radius
    if np.all(shrunk < 0):
        return None
    half_u, half_v = np.minimum(np.maximum(shrunk, 0.0), [max_half[iu], max_half[iv]])
    return PlanarSurface(name, sign * half_extents[axis] * eye[axis], sign * eye[axis],
                         eye[iu], eye[iv], half_u, half_v)


def _all_surfaces(shape: ObjectShape, cup_diameter: float, sphere_direction_O,
                  sphere_half_angle: float) -> dict[str, GraspSurface | None]:
    cup_radius = cup_diameter / 2
    if isinstance(shape, CylinderShape):
        R, H = shape.diameter / 2, shape.height
        side = CylinderSideSurface(R, H, cup_diameter) if H >= cup_diameter else None
        surfaces: dict[str, GraspSurface | None] = {"side": side}
        for name, sign in (("top", 1.0), ("bottom", -1.0)):
            if R < cup_radius:
                surfaces[name] = None
                continue
            half = (R - cup_radius) / math.sqrt(2)
            # e_u x e_v = n keeps each cap right-handed: bottom uses (y, x).
            e_u, e_v = ((1, 0, 0), (0, 1, 0)) if sign > 0 else ((0, 1, 0), (1, 0, 0))
            surfaces[name] = PlanarSurface(name, (0, 0, sign * H / 2), (0, 0, sign),
                                           e_u, e_v, half, half)
        return surfaces
    if isinstance(shape, SphereShape):
        return {"cap": SphereCapSurface(shape.diameter / 2, sphere_direction_O,
                                        sphere_half_angle)}
    max_half = np.full(3, np.inf)
    if isinstance(shape, BoxShape):
        half = np.asarray(shape.size, dtype=float) / 2
    elif isinstance(shape, EnvelopeShape):
        half = np.array([shape.length, shape.width, shape.thickness]) / 2
        max_half[0] = ENVELOPE_GRASP_LENGTH_FRACTION * half[0]
    else:
        raise RamoInputError(f"grasp surfaces: unknown shape primitive {shape!r}")
    return {name: _face(name, half, cup_radius, max_half)
            for name in _NAMES[primitive_name(shape)]}


def grasp_surfaces(
    shape: ObjectShape,
    cup_diameter: float,
    allowed: Sequence[str] | None = None,
    *,
    sphere_direction_O=(0.0, 0.0, 1.0),
    sphere_half_angle: float = DEFAULT_SPHERE_HALF_ANGLE,
) -> list[GraspSurface]:
    """The allowable grasp surfaces of `shape` for a cup of diameter `cup_diameter` (m).

    Args:
        shape: a primitive of `ramo_drake.config.catalog`.
        cup_diameter: D, the suction cup's diameter in m.
        allowed: surface names to keep (see `default_surface_names`); None for all.
        sphere_direction_O: the sphere cap's axis d in the object frame (a sphere's
            frame orientation is arbitrary, so callers typically pass "up" or the
            direction towards the tool, expressed in O).
        sphere_half_angle: the sphere cap's half angle in rad.

    Surfaces the cup does not fit on (a face narrower than the cup in both directions,
    a cylinder shorter than the cup for its side, or narrower for its caps) are skipped.

    Raises:
        RamoInputError: an unknown surface name (the message lists the valid ones), a
            non-positive cup diameter, or no surface left that the cup fits on.
    """
    if not (np.isfinite(cup_diameter) and cup_diameter > 0):
        raise RamoInputError(
            f"grasp surfaces: cup diameter: expected a positive length in m, got "
            f"{cup_diameter}")
    valid = default_surface_names(shape)
    names = valid if allowed is None else tuple(allowed)
    unknown = [name for name in names if name not in valid]
    if unknown:
        raise RamoInputError(
            f"grasp surfaces: unknown surface name(s) {unknown} for a "
            f"{primitive_name(shape)}; valid names: {list(valid)}")
    every = _all_surfaces(shape, cup_diameter, sphere_direction_O, sphere_half_angle)
    surfaces = [every[name] for name in dict.fromkeys(names) if every[name] is not None]
    if not surfaces:
        raise RamoInputError(
            f"grasp surfaces: a cup of diameter {cup_diameter} m fits on none of the "
            f"surfaces {list(names)} of {shape}")
    return surfaces


def choose_surface(surfaces: Sequence[GraspSurface], X_WO, p_W_from) -> tuple[GraspSurface, np.ndarray]:
    """The surface the tool coming from `p_W_from` should aim at, and warm-start features.

    Rule: for each surface take its warm-start features f0 (`warm_start_features`: the
    preferred point, with free features such as theta turned towards p_W_from), and
    score it by cos of the angle between its outward normal in world, R_WO n(f0), and the
    direction from its point P(f0) to p_W_from. The highest score wins (ties: the first
    surface in the list). For an upright can seen from above that is the top cap, for a
    lying can the side facing the tool.
    """
    if not surfaces:
        raise RamoInputError("choose_surface: no grasp surfaces to choose from")
    R_WO, p_WO = pose_arrays(X_WO)
    p_W_from = np.asarray(p_W_from, dtype=float).reshape(3)
    p_O_from = R_WO.T @ (p_W_from - p_WO)
    best, best_f, best_score = None, None, -np.inf
    for surface in surfaces:
        f0 = warm_start_features(surface, p_O_from)
        score = facing(surface, f0, p_O_from)
        if score > best_score:
            best, best_f, best_score = surface, f0, score
    return best, best_f
