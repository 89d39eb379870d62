"""What lies on what in the bin: the items another item rests on, from their shapes
and poses alone (no contact forces), so that the same test serves estimated poses.

An item B *rests on* an item A where B's surface comes within `contact_distance` of
A's surface at a point where A's outward normal points up by at least
`min_upward` (its z component). An item something rests on is *covered*: taken
first, it would drag what lies on it (a can lying across an envelope's end peels the
envelope off the cup as the depart lifts it), so the sequencer takes the uncovered
items first, the highest of them.
"""

import typing

import numpy as np
from pydrake.math import RigidTransform

from ramo_drake.config.catalog import ObjectShape
from ramo_drake.geometry.sampling import surface_samples
from ramo_drake.geometry.shapes import bounding_radius, drake_shape
from ramo_drake.geometry.signed_distance import (signed_distance_gradient,
                                                 signed_distance_to_shape)

# Two surfaces this close count as touching (m): the hydroelastic contact of resting
# items interpenetrates by about a millimetre, a pose estimate errs by a few.
CONTACT_DISTANCE = 0.004
# A resting contact's normal (A's, outward) has at least this upward component:
# cos 60 degrees, so that a can leaning on another's side covers it, while two items
# side by side (normals horizontal) do not.
MIN_UPWARD = 0.5
# Spacing of the surface samples of the item that may rest on another (m).
SAMPLE_SPACING = 0.01


class Pile:
    """The items' shapes, sampled once; `covered` tests a set of poses."""

    def __init__(self, shapes: typing.Mapping[str, ObjectShape],
                 contact_distance: float = CONTACT_DISTANCE,
                 min_upward: float = MIN_UPWARD):
        self._shapes = dict(shapes)
        self._samples = {name: surface_samples(drake_shape(shape), SAMPLE_SPACING)[0].T
                         for name, shape in self._shapes.items()}
        self._radii = {name: bounding_radius(shape) for name, shape in self._shapes.items()}
        self._contact = contact_distance
        self._min_upward = min_upward

    def resting_on(self, poses: typing.Mapping[str, RigidTransform]
                   ) -> typing.Dict[str, typing.Tuple[str, ...]]:
        """For each item of `poses`, the items of `poses` that rest on it (sorted)."""
        names = sorted(poses)
        on = {name: [] for name in names}
        for b in names:
            X_WB = poses[b]
            p_WB = X_WB.translation()
            samples_W = None
            for a in names:
                if a == b:
                    continue
                X_WA = poses[a]
                reach = self._radii[a] + self._radii[b] + self._contact
                if np.linalg.norm(X_WA.translation() - p_WB) > reach:
                    continue
                if samples_W is None:
                    samples_W = X_WB.multiply(self._samples[b].T).T
                p_A = X_WA.inverse().multiply(samples_W.T).T
                near = signed_distance_to_shape(p_A, self._shapes[a]) <= self._contact
                if not np.any(near):
                    continue
                grad_A = signed_distance_gradient(p_A[near], self._shapes[a])
                up_W = X_WA.rotation().matrix()[2] @ grad_A.T  # z of R_WA @ n_A
                norms = np.linalg.norm(grad_A, axis=1)
                if np.any(up_W >= self._min_upward * np.maximum(norms, 1e-12)):
                    on[a].append(b)
        return {name: tuple(sorted(others)) for name, others in on.items()}

    def covered(self, poses: typing.Mapping[str, RigidTransform]) -> typing.Set[str]:
        """The items of `poses` that another item of `poses` rests on."""
        return {name for name, others in self.resting_on(poses).items() if others}
