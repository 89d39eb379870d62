"""A grasp surface (`GraspSurface`): a parametrised patch of a primitive on which a
suction cup can seal, with its point P(f) and outward normal n(f) and their Jacobians
in the object frame, box limits on the features f and a preferred point; the concrete
patches (a cylinder's side, a plane, a sphere's cap) and the augmented surface
P(f) + m n(f) that the end of an approach lies on (paper Sec. IV, Fig. 3). Which
surfaces each primitive has is `ramo_drake.geometry.primitives`."""

from __future__ import annotations

import abc
import math

import numpy as np

from ramo_drake.config.errors import RamoInputError

DEFAULT_SPHERE_HALF_ANGLE = math.radians(45.0)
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
