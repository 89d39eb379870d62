"""What rests on what, from shapes and poses: the sequencer takes uncovered items first."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from ramo_drake.config.catalog import BoxShape, CylinderShape, EnvelopeShape, SphereShape
from ramo_drake.geometry.pile import CONTACT_DISTANCE, Pile

ENVELOPE = EnvelopeShape(length=0.22, width=0.11, thickness=0.01)
CAN = CylinderShape(diameter=0.066, height=0.12)
BALL = SphereShape(diameter=0.07)
PARCEL = BoxShape(size=[0.12, 0.08, 0.05])
LYING = RollPitchYaw(np.pi / 2, 0.0, 0.0).ToRotationMatrix()  # a can's axis along y


def _pile(**shapes):
    return Pile(shapes)


def test_a_can_lying_across_an_envelopes_end_covers_it_and_a_can_beside_it_does_not():
    pile = _pile(envelope=ENVELOPE, on_top=CAN, beside=CAN)
    poses = {"envelope": RigidTransform([0.0, 0.0, 0.005]),
             # 0.5 mm into the envelope's top face, over its +x end.
             "on_top": RigidTransform(LYING, [0.09, 0.0, 0.01 + 0.033 - 0.0005]),
             # on the floor, its side 1 mm from the other can's.
             "beside": RigidTransform(LYING, [0.09 + 0.067, 0.0, 0.033])}
    assert pile.resting_on(poses) == {"envelope": ("on_top",), "on_top": (), "beside": ()}
    assert pile.covered(poses) == {"envelope"}


@pytest.mark.parametrize("gap, covered", [(CONTACT_DISTANCE - 0.001, {"parcel"}),
                                          (CONTACT_DISTANCE + 0.001, set())])
def test_an_item_rests_on_another_only_within_the_contact_distance(gap, covered):
    pile = _pile(parcel=PARCEL, ball=BALL)
    poses = {"parcel": RigidTransform([0.0, 0.0, 0.025]),
             "ball": RigidTransform([0.02, 0.01, 0.05 + gap + 0.035])}
    assert pile.covered(poses) == covered


def test_a_ball_against_a_standing_cans_side_does_not_cover_it_one_on_its_top_does():
    pile = _pile(can=CAN, ball=BALL)
    side = {"can": RigidTransform([0.0, 0.0, 0.06]), "ball": RigidTransform([0.068, 0, 0.035])}
    top = {"can": RigidTransform([0.0, 0.0, 0.06]), "ball": RigidTransform([0.0, 0, 0.1545])}
    assert pile.covered(side) == set()
    assert pile.covered(top) == {"can"}
