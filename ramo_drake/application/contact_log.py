"""The robot's unwanted contacts, as a run's report counts them: the arm or the tool
touching anything but the target, and the held item touching the walls or other items
(`ContactKinds.unwanted`), read after every plant step (`ContactLog`), without what the
held item lay against when the cup took it (`RestingContacts`)."""

import typing

from pydrake.geometry import Role

from ramo_drake.cell.scene import Scene

# A contact pushes with more than this (N): the hydroelastic margin
# (scene_graph_config's default_proximity_properties.margin) reports surfaces up to
# 1 mm apart as in contact, with no force, so that the solver can stop them touching.
MIN_CONTACT_FORCE = 1e-6


def contact_pairs(results, pushing: bool = True,
                  among: typing.Optional[typing.AbstractSet] = None
                  ) -> typing.Set[typing.Tuple[int, int]]:
    """The pairs of geometries in contact (point and hydroelastic contacts that push
    with more than `MIN_CONTACT_FORCE`; not `pushing`: also those within the margin),
    by id; given `among`, only the pairs with a geometry in it."""
    pairs = set()
    least = MIN_CONTACT_FORCE**2 if pushing else -1.0  # (squared: this runs every step)
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        pair = info.point_pair()
        a, b = pair.id_A, pair.id_B
        if among is not None and a not in among and b not in among:
            continue
        f = info.contact_force()
        if f @ f > least:
            pairs.add((a, b))
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        a, b = surface.id_M(), surface.id_N()
        if among is not None and a not in among and b not in among:
            continue
        f = info.F_Ac_W().translational()
        if f @ f > least:
            pairs.add((a, b))
    return pairs


class ContactKinds:
    """What each of a scene's proximity geometries stands for (its body, whether it is
    the robot's or the tool's, its name, whether it is a wall), looked up once, and the
    robot's unwanted contacts in the plant's contact results (`unwanted`). A contact
    results' pair counts only if one of its geometries is the robot's, the tool's or the
    held item's, so only those pairs are looked at: in a pile most contacts are between
    items, and this runs after every plant step."""

    def __init__(self, scene: Scene):
        self._scene = scene
        inspector = scene.scene_graph.model_inspector()
        self._info = {g: _geometry_info(scene, g)
                      for g in inspector.GetAllGeometryIds(Role.kProximity)}
        self._robot = frozenset(g for g, info in self._info.items() if info[1])
        self._of_item: typing.Dict[str, typing.FrozenSet] = {}  # item -> robot's and its

    def unwanted(self, results, target: str, held: str,
                 pushing: bool = True) -> typing.Set[typing.Tuple[str, str]]:
        """Contacts of the robot (arm and tool) with anything but the `target`, and of
        the `held` item ("" for none) with the walls of the bin or the box or with other
        items, as pairs of geometry names (`contact_pairs`, `pushing` or not). (The held
        item leaving the floor it rested on is not one.)"""
        among = self._of_item.get(held)
        if among is None:
            among = self._of_item.setdefault(held, self._robot | frozenset(
                g for g, info in self._info.items() if held and info[0] == held))
        objects = self._scene.objects
        found = set()
        for a, b in contact_pairs(results, pushing, among):
            info = {a: self._info[a], b: self._info[b]}
            for mine, other in ((a, b), (b, a)):
                (mine_body, mine_robot, mine_name, _), (other_body, other_robot, other_name,
                                                        other_wall) = info[mine], info[other]
                if other_robot:
                    continue
                if mine_robot:
                    counts = other_body != target
                else:
                    counts = mine_body == held and (other_body in objects or other_wall)
                if counts:
                    found.add((mine_name, other_name))
        return found


def _geometry_info(scene: Scene, geometry) -> typing.Tuple[str, bool, str, bool]:
    """(body name, whether the body is the robot's or the tool's, geometry name,
    whether the geometry is a wall). The arm's geometries are named with their link
    ("iiwa::iiwa_link_5::collision_1"): several links have a "collision_1"."""
    plant = scene.plant
    inspector = scene.scene_graph.model_inspector()
    body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry))
    name = inspector.GetName(geometry)
    if body.model_instance() == scene.robot and "::" in name:
        scope, local = name.split("::", 1)
        name = f"{scope}::{body.name()}::{local}"
    return (body.name(), body.model_instance() in (scene.robot, scene.tool), name,
            "wall" in name)


class RestingContacts:
    """The held item's contacts where it lay, not counted as the robot's: what it
    rests against or nearly touches (within the margin) from when the cup takes it
    until the depart moves it. The seal's pull may lift it off a contact for a step,
    or rock it onto a neighbour, while the arm stands."""

    def __init__(self):
        self._resting: typing.Dict[str, typing.Set[typing.Tuple[str, str]]] = {}

    def new(self, found: typing.Set[typing.Tuple[str, str]], held: str, phase: str,
            near: typing.Callable[[], typing.Set[typing.Tuple[str, str]]]
            ) -> typing.Set[typing.Tuple[str, str]]:
        """Of the unwanted contacts `found` in the sequencer's `phase`, those not
        where the `held` item ("" for none) lay; `near()` gives the contacts and near
        contacts now, asked only while they count as where it lies."""
        if held and (held not in self._resting or phase == "seal"):
            self._resting.setdefault(held, set()).update(
                pair for pair in near() if pair[0].startswith(held + "::"))
        return found - self._resting.get(held, set())


class ContactLog:
    """The robot's unwanted contacts (see `ContactKinds.unwanted`), read from the plant's
    contact results after every plant step, in every phase of the sequence; each pick
    gets those seen from its start to the start of the next one (its homing included,
    where its item is still its target: the cup leaving the item it let go of is not
    counted), with the phase each was first seen in."""

    def __init__(self, scene: Scene, sequencer, gripper, root_context):
        self._scene, self._sequencer, self._gripper = scene, sequencer, gripper
        self._contexts = (sequencer.GetMyContextFromRoot(root_context),
                          gripper.GetMyContextFromRoot(root_context))
        self._plant_context = scene.plant.GetMyContextFromRoot(root_context)
        self._kinds = ContactKinds(scene)
        self._resting = RestingContacts()
        # item -> {(geometry, other geometry): phase first seen in}; an item has one
        # pick record at most, and its approaches put aside before it count with it.
        self.contacts: typing.Dict[str, typing.Dict[typing.Tuple[str, str], str]] = {}

    def on_step(self, root_context) -> None:
        sequencer_context, gripper_context = self._contexts
        sequencer = self._sequencer
        # The pick in progress, or the last one while the arm goes home after it: its
        # item is still the target (the cup leaving the item it let go of is expected).
        target = sequencer.attributed_item(sequencer_context)
        if not target:
            return  # before the first pick: the arm has not moved
        held = self._gripper.GetOutputPort("held_object").Eval(gripper_context)
        results = self._scene.plant.get_contact_results_output_port().Eval(self._plant_context)
        found = self._kinds.unwanted(results, target, held)
        phase = sequencer.phase(sequencer_context)
        found = self._resting.new(found, held, phase, lambda: self._kinds.unwanted(
            results, target, held, pushing=False))
        if found:
            pick = self.contacts.setdefault(target, {})
            for pair in found:
                pick.setdefault(pair, phase)
