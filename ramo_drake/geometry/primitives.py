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
immutable.
"""

from __future__ import annotations

import abc
import math
from typing import Sequence

import numpy as np

from ramo_drake.config.catalog import (BoxShape, CylinderShape, EnvelopeShape, ObjectShape,
                                       SphereShape)
from ramo_drake.config.errors import RamoInputError
from ramo_drake.geometry.shapes import primitive_name
from ramo_drake.geometry.signed_distance import pose_arrays

DEFAULT_SPHERE_HALF_ANGLE = math.radians(45.0)
# An envelope is taken within the middle half of its length (|u| <= this fraction of
# its half-length). Taken near an end, the rest of it is a lever twice as long: what
# touches its far end (a bin wall, a neighbour, an item lying on it) peels it off the
# cup. Over seeds 300 to 372 of the default scenario (a7787c1, faces shrunk by the cup
# radius only), envelopes taken within 3 cm of the middle reached the box 56 times in
# 58, those taken 6 cm or more from it once in 11.
ENVELOPE_GRASP_LENGTH_FRACTION = 0.5
# Below this, a normal's direction is ill-defined (e.g. a query point on the axis).
_TINY = 1e-12


def _frozen_array(values, n: int, what: str) -> np.ndarray:
    array = np.array(values, dtype=float).reshape(-1)
    if array.shape != (n,):
        raise ValueError(f"{what}: expected {n} values, got {array.shape}")
    array.setflags(write=False)
    return array


class GraspSurface(abc.ABC):
    """A parametrised allowable grasp surface of a primitive, in the object frame O.

    Attributes:
        name: the surface's name, unique within its primitive ("side", "+x", ...).
        feature_names: names of the features f, in order.
        lower, upper: (nf,) hard limits of f; may be -inf/inf (theta).
        preferred: (nf,) the preferred features (the centre of a face, mid-height).
        preferred_weight: (nf,) relative weights of the low-weight preferred-point
            rows; 0 means no preference for that feature.
    """

    name: str
    feature_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    preferred: np.ndarray
    preferred_weight: np.ndarray

    def _init_base(self, name, feature_names, lower, upper, preferred, preferred_weight):
        nf = len(feature_names)
        object.__setattr__(self, "name", str(name))
        object.__setattr__(self, "feature_names", tuple(feature_names))
        object.__setattr__(self, "lower", _frozen_array(lower, nf, "lower"))
        object.__setattr__(self, "upper", _frozen_array(upper, nf, "upper"))
        object.__setattr__(self, "preferred", _frozen_array(preferred, nf, "preferred"))
        object.__setattr__(
            self, "preferred_weight", _frozen_array(preferred_weight, nf, "preferred_weight"))
        object.__setattr__(self, "_frozen", True)

    def __setattr__(self, key, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(f"{type(self).__name__} is immutable")
        object.__setattr__(self, key, value)

    @property
    def num_features(self) -> int:
        return len(self.feature_names)

    def clip(self, f) -> np.ndarray:
        """The features clipped to the hard limits."""
        return np.clip(np.asarray(f, dtype=float), self.lower, self.upper)

    @abc.abstractmethod
    def point(self, f) -> np.ndarray:
        """p_OP (3,): the surface point with features f, in the object frame."""

    @abc.abstractmethod
    def normal(self, f) -> np.ndarray:
        """n_O (3,): the outward unit normal at that point."""

    @abc.abstractmethod
    def point_jacobian(self, f) -> np.ndarray:
        """dP/df (3, nf)."""

    @abc.abstractmethod
    def normal_jacobian(self, f) -> np.ndarray:
        """dn/df (3, nf)."""

    @abc.abstractmethod
    def closest_features(self, p_OQ, f_ref=None) -> np.ndarray:
        """Features of the surface point nearest to p_OQ, clipped to the limits.

        Meant as a warm start. `f_ref`, if given, resolves periodic features (theta is
        unwrapped to within pi of f_ref's theta) so that warm starts stay continuous.
        """

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(name={self.name!r}, features={self.feature_names}, "
                f"lower={self.lower.tolist()}, upper={self.upper.tolist()})")


class CylinderSideSurface(GraspSurface):
    """The side of a cylinder of radius R and height H (axis O's z, centred at O).

    Features (theta, h): P = (R cos theta, R sin theta, h), n = (cos theta, sin theta, 0).
    The rim of a cup of diameter D must stay on the side: |h| <= H/2 - D/2 (the paper's
    D/2 <= h <= H - D/2, here measured from mid-height). theta is unbounded and has no
    preference; h prefers 0 (mid-height).
    """

    def __init__(self, radius: float, height: float, cup_diameter: float) -> None:
        object.__setattr__(self, "radius", float(radius))
        object.__setattr__(self, "height", float(height))
        h_max = height / 2 - cup_diameter / 2
        self._init_base("side", ("theta", "h"), [-np.inf, -h_max], [np.inf, h_max],
                        [0.0, 0.0], [0.0, 1.0])

    def point(self, f) -> np.ndarray:
        theta, h = f
        return np.array([self.radius * math.cos(theta), self.radius * math.sin(theta), h])

    def normal(self, f) -> np.ndarray:
        theta = f[0]
        return np.array([math.cos(theta), math.sin(theta), 0.0])

    def point_jacobian(self, f) -> np.ndarray:
        theta = f[0]
        return np.array([[-self.radius * math.sin(theta), 0.0],
                         [self.radius * math.cos(theta), 0.0],
                         [0.0, 1.0]])

    def normal_jacobian(self, f) -> np.ndarray:
        theta = f[0]
        return np.array([[-math.sin(theta), 0.0],
                         [math.cos(theta), 0.0],
                         [0.0, 0.0]])

    def closest_features(self, p_OQ, f_ref=None) -> np.ndarray:
        x, y, z = np.asarray(p_OQ, dtype=float)
        if math.hypot(x, y) < _TINY:  # on the axis: any theta is nearest
            theta = float(f_ref[0]) if f_ref is not None else 0.0
        else:
            theta = math.atan2(y, x)
            if f_ref is not None:
                theta += 2 * math.pi * round((float(f_ref[0]) - theta) / (2 * math.pi))
        return self.clip([theta, z])


class PlanarSurface(GraspSurface):
    """A rectangle in a plane: P = c + u e_u + v e_v, n constant.

    Used for cylinder caps, box faces and envelope faces. Features (u, v) are the
    coordinates along e_u, e_v measured from the face centre c; the limits are the
    face's half-extents shrunk by the cup radius (0 where the face is narrower than the
    cup). The centre is preferred.
    """

    def __init__(self, name: str, center, normal, e_u, e_v, half_u: float,
                 half_v: float) -> None:
        for attr, value in (("center", center), ("n", normal), ("e_u", e_u), ("e_v", e_v)):
            object.__setattr__(self, attr, _frozen_array(value, 3, attr))
        jac = np.column_stack([self.e_u, self.e_v])
        jac.setflags(write=False)
        object.__setattr__(self, "_jac", jac)
        self._init_base(name, ("u", "v"), [-half_u, -half_v], [half_u, half_v],
                        [0.0, 0.0], [1.0, 1.0])

    def point(self, f) -> np.ndarray:
        return self.center + f[0] * self.e_u + f[1] * self.e_v

    def normal(self, f) -> np.ndarray:
        return self.n.copy()

    def point_jacobian(self, f) -> np.ndarray:
        return self._jac.copy()

    def normal_jacobian(self, f) -> np.ndarray:
        return np.zeros((3, 2))

    def closest_features(self, p_OQ, f_ref=None) -> np.ndarray:
        d = np.asarray(p_OQ, dtype=float) - self.center
        return self.clip([d @ self.e_u, d @ self.e_v])


class SphereCapSurface(GraspSurface):
    """A cap of a sphere of radius r about the unit direction d (object frame).

    Features (a, b) are tangent-plane coordinates: w = a e1 + b e2 + d,
    n = w/|w|, P = r n, with (e1, e2, d) a right-handed orthonormal basis. |a|, |b| <=
    tan(half angle) (a square pyramid about d; see the module notes); (0, 0), the point
    along d, is preferred. The parametrisation is smooth everywhere on the cap, unlike
    polar angles at the pole.
    """

    def __init__(self, radius: float, direction=(0.0, 0.0, 1.0),
                 half_angle: float = DEFAULT_SPHERE_HALF_ANGLE) -> None:
        d = np.asarray(direction, dtype=float).reshape(3)
        norm = np.linalg.norm(d)
        if not (np.isfinite(norm) and norm > _TINY):
            raise RamoInputError(
                f"sphere cap direction: expected a nonzero finite 3-vector, got {direction}")
        if not (0.0 < half_angle < math.pi / 2):
            raise RamoInputError(
                f"sphere cap half angle: expected in (0, 90) deg, got "
                f"{math.degrees(half_angle)} deg")
        d = d / norm
        # e1: O's x (or y, if d is near x) made orthogonal to d; for d = +z, (a, b) run
        # along (x, y).
        helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = helper - (helper @ d) * d
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        object.__setattr__(self, "radius", float(radius))
        for attr, value in (("d", d), ("e1", e1), ("e2", e2)):
            object.__setattr__(self, attr, _frozen_array(value, 3, attr))
        limit = math.tan(half_angle)
        self._init_base("cap", ("a", "b"), [-limit, -limit], [limit, limit],
                        [0.0, 0.0], [1.0, 1.0])

    def _w(self, f) -> np.ndarray:
        return f[0] * self.e1 + f[1] * self.e2 + self.d

    def point(self, f) -> np.ndarray:
        return self.radius * self.normal(f)

    def normal(self, f) -> np.ndarray:
        w = self._w(f)
        return w / np.linalg.norm(w)

    def normal_jacobian(self, f) -> np.ndarray:
        w = self._w(f)
        norm = np.linalg.norm(w)
        n = w / norm
        dn_dw = (np.eye(3) - np.outer(n, n)) / norm
        return dn_dw @ np.column_stack([self.e1, self.e2])

    def point_jacobian(self, f) -> np.ndarray:
        return self.radius * self.normal_jacobian(f)

    def closest_features(self, p_OQ, f_ref=None) -> np.ndarray:
        q = np.asarray(p_OQ, dtype=float)
        x, y, z = q @ self.e1, q @ self.e2, q @ self.d
        if np.linalg.norm(q) < _TINY:
            return self.preferred.copy()
        if z > _TINY:
            return self.clip([x / z, y / z])
        # Behind the tangent plane: go as far as the limits allow towards (x, y).
        scale = max(abs(x), abs(y))
        if scale < _TINY:
            return self.preferred.copy()
        return self.clip(np.array([x, y]) / scale * 1e6)


def augmented_point(surface: GraspSurface, f, margin: float) -> np.ndarray:
    """p_O = P(f) + margin n(f): the point of the augmented surface (paper Sec. IV), where
    the tool aligns with the normal before its last straight motion along -n."""
    return surface.point(f) + margin * surface.normal(f)


def augmented_point_jacobian(surface: GraspSurface, f, margin: float) -> np.ndarray:
    """d(augmented_point)/df (3, nf) = dP/df + margin dn/df."""
    return surface.point_jacobian(f) + margin * surface.normal_jacobian(f)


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


def warm_start_features(surface: GraspSurface, p_OQ, f_ref=None) -> np.ndarray:
    """The preferred features where the surface has a preference, and the closest
    features to p_OQ where it has none (theta): a warm start that respects the
    preferred point but faces the query point."""
    closest = surface.closest_features(p_OQ, f_ref)
    return np.where(surface.preferred_weight > 0, surface.preferred, closest)


def facing(surface: GraspSurface, f, p_O_from) -> float:
    """cos of the angle between the surface's outward normal at features f and the
    direction from its point P(f) to p_O_from (object frame); -1 at the point itself."""
    to_from = np.asarray(p_O_from, dtype=float) - surface.point(f)
    distance = np.linalg.norm(to_from)
    return float(surface.normal(f) @ to_from / distance) if distance > _TINY else -1.0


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
