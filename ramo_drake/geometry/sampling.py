"""Points spread over a shape's surface: the surface samples that perception,
pose fitting and the pile's contact test share."""
import typing

import numpy as np
from pydrake.geometry import Box, Capsule, Cylinder, Sphere

# ---------------------------------------------------------------------------------------
# Surface samples of shapes: the geometry source and the pose estimator's models.

def surface_samples(shape, spacing: float) -> typing.Tuple[np.ndarray, np.ndarray]:
    """Points on the surface of a Drake Box, Sphere, Cylinder or Capsule, about
    `spacing` apart, and their outward unit normals, both 3 x N in the shape's frame.
    Deterministic (cell centres of a regular grid on each face)."""
    def centres(length):
        n = max(1, int(np.ceil(length / spacing)))
        return (np.arange(n) + 0.5) * length / n - length / 2

    def rings(radius, z, nz):  # a disc of the given radius at height z, normal nz
        points = [np.array([[0.0], [0.0], [z]])] if radius < spacing else []
        nr = max(1, int(round(radius / spacing)))
        for r in (np.arange(nr) + 0.5) * radius / nr if radius >= spacing else []:
            n = max(3, int(np.ceil(2 * np.pi * r / spacing)))
            a = np.arange(n) * 2 * np.pi / n
            points.append(np.stack([r * np.cos(a), r * np.sin(a), np.full(n, z)]))
        p = np.hstack(points)
        return p, np.tile([[0.0], [0.0], [nz]], p.shape[1])

    def side(radius, length):
        n = max(3, int(np.ceil(2 * np.pi * radius / spacing)))
        a = np.arange(n) * 2 * np.pi / n
        z = centres(length)
        A, Z = np.meshgrid(a, z)
        normal = np.stack([np.cos(A).ravel(), np.sin(A).ravel(), np.zeros(A.size)])
        return np.vstack([radius * normal[:2], Z.ravel()]), normal

    def sphere(radius, upper_only=None):
        n = max(8, int(np.ceil(4 * np.pi * radius**2 / spacing**2)))
        k = np.arange(n) + 0.5
        z = 1 - 2 * k / n
        a = np.pi * (1 + 5**0.5) * k
        r = np.sqrt(1 - z**2)
        normal = np.stack([r * np.cos(a), r * np.sin(a), z])
        if upper_only is not None:
            normal = normal[:, (normal[2] >= 0) == upper_only]
        return radius * normal, normal

    if isinstance(shape, Box):
        size = np.asarray(shape.size())
        points, normals = [], []
        for axis in range(3):
            u, v = [k for k in range(3) if k != axis]
            U, V = np.meshgrid(centres(size[u]), centres(size[v]))
            for sign in (-1, 1):
                p = np.zeros((3, U.size))
                p[u], p[v], p[axis] = U.ravel(), V.ravel(), sign * size[axis] / 2
                n = np.zeros_like(p)
                n[axis] = sign
                points.append(p)
                normals.append(n)
        return np.hstack(points), np.hstack(normals)
    if isinstance(shape, Sphere):
        return sphere(shape.radius())
    if isinstance(shape, Cylinder):
        r, h = shape.radius(), shape.length()
        parts = [side(r, h), rings(r, h / 2, 1.0), rings(r, -h / 2, -1.0)]
        return np.hstack([p for p, _ in parts]), np.hstack([n for _, n in parts])
    if isinstance(shape, Capsule):
        r, h = shape.radius(), shape.length()
        top, top_n = sphere(r, upper_only=True)
        bottom, bottom_n = sphere(r, upper_only=False)
        side_p, side_n = side(r, h)
        return (np.hstack([side_p, top + [[0], [0], [h / 2]], bottom - [[0], [0], [h / 2]]]),
                np.hstack([side_n, top_n, bottom_n]))
    raise ValueError(f"surface_samples: unsupported shape {shape}")
