"""Scripted changes of the bin during a run (`Scenario.events`): an item pushed, an
item dropped onto the pile, a hand and forearm reaching into the cell, the whole
content shifted. They make the scenes in which a motion planned once goes stale.

Each event starts at a simulated time or when the arm's motion reaches a point of its
path (`EventTrigger`). A number given as ``[lo, hi]`` is drawn uniformly from that
interval with the scene's seed (`clutter.seed`), so a campaign over seeds varies the
event as it varies the clutter; a single value is used as it is.
"""

import dataclasses as dc
import typing

import numpy as np

from ramo_drake.config.errors import RamoInputError

# A number or an interval [lo, hi] to draw it from.
Range = typing.List[float]

# The motions a trigger can name (the controller's phases).
TRIGGER_MOTIONS = ("approach", "depart")


@dc.dataclass
class EventTrigger:
    """When an event starts. With `motion` empty, at simulated `time`; otherwise when
    the `pick`-th motion of that kind (1: the first approach or depart of the run)
    has reached `s` of its path (the controller's path variable, 0 to 1)."""

    time: Range = dc.field(default_factory=lambda: [3.0])
    motion: str = ""
    s: Range = dc.field(default_factory=lambda: [0.5])
    pick: int = 1


@dc.dataclass
class Push:
    """An item driven sideways along the bin floor, as by a bump or a neighbour that
    gives way: its centre is servoed horizontally at `speed` until it has gone
    `distance`, with at most `max_force`; friction and the pile do the rest (a can on
    its side rolls on)."""

    # "target" (the item of the pick in progress when the event starts) or an item's name.
    item: str = "target"
    distance: Range = dc.field(default_factory=lambda: [0.03, 0.08])
    # Heading of the push in the bin's frame, degrees about z from +x.
    heading_deg: Range = dc.field(default_factory=lambda: [0.0, 360.0])
    speed: float = 0.15
    max_force: float = 20.0


@dc.dataclass
class Shift:
    """Every item in the bin driven by the same horizontal displacement at once, as
    when a person or a conveyor bumps the bin (each servoed like a `Push`)."""

    distance: Range = dc.field(default_factory=lambda: [0.02, 0.05])
    heading_deg: Range = dc.field(default_factory=lambda: [0.0, 360.0])
    speed: float = 0.2
    max_force: float = 20.0


@dc.dataclass
class Drop:
    """A new item of catalog `type` carried in from across the bin and let go above
    the pile. Until the event it rests on the cell floor `park_distance` beyond the
    bin's far side (across from the robot); then it is lifted, carried at
    `carry_height` above the rim to a point over the bin interior drawn from the seed,
    lowered to `release_height` above the rim and released. It is named `name`
    (default "dropped_<type>"). The carry height is above the arm's links over the
    bin (at 0.25 m the can was carried into the tool as it entered the bin: seed 301),
    so that what the arm meets is the item coming down onto the pile."""

    type: str = "can"
    name: str = ""
    release_height: Range = dc.field(default_factory=lambda: [0.05, 0.15])
    carry_height: float = 0.6
    park_distance: float = 0.35
    speed: float = 1.0


@dc.dataclass
class Intrusion:
    """A hand (sphere) on a forearm (capsule, rising back from the hand towards the
    person) driven into the space above the bin and out again, seen in the point cloud
    like any surface: a person reaching into the cell from the bin's far side (away
    from the robot). From where it waits, just beyond the far side of the sensed work
    volume at its top, it goes straight to a point `height` above the rim over the
    target item (`aim: target`) or over a point of the bin drawn from the seed
    (`aim: random`), at up to `speed`, stays `dwell` seconds and goes back."""

    aim: str = "target"
    height: Range = dc.field(default_factory=lambda: [0.0, 0.12])
    dwell: Range = dc.field(default_factory=lambda: [0.5, 1.5])
    speed: float = 0.8
    hand_radius: float = 0.05
    forearm_radius: float = 0.04
    forearm_length: float = 0.30


SceneEvent = typing.Union[Push, Shift, Drop, Intrusion]


@dc.dataclass
class SceneEventConfig:
    """One scripted event: what happens and when it starts."""

    at: EventTrigger = dc.field(default_factory=EventTrigger)
    event: SceneEvent = dc.field(default_factory=Push)


INTRUSION_AIMS = ("target", "random")


def check_events(events: typing.Sequence[SceneEventConfig], catalog_types, item_names,
                 source: str) -> None:
    """Refuses an event that cannot happen, naming the field."""
    intrusions = []
    for i, config in enumerate(events):
        where = f"{source}: events[{i}]"
        _check_trigger(config.at, f"{where}.at")
        event = config.event
        kind = type(event).__name__
        for field in dc.fields(event):
            value = getattr(event, field.name)
            if typing.get_type_hints(type(event))[field.name] == Range:
                _check_range(value, f"{where}.event (!{kind}).{field.name}",
                             angle=field.name.endswith("_deg"))
        positive = {"Push": ("speed", "max_force"), "Shift": ("speed", "max_force"),
                    "Drop": ("carry_height", "park_distance", "speed"),
                    "Intrusion": ("speed", "hand_radius", "forearm_radius",
                                  "forearm_length")}[kind]
        for name in positive:
            if not getattr(event, name) > 0:
                raise RamoInputError(f"{where}.event (!{kind}).{name}: expected a positive "
                                     f"number, got {getattr(event, name)}")
        if isinstance(event, Push) and event.item != "target" and event.item not in item_names:
            raise RamoInputError(f"{where}.event (!Push).item: no item '{event.item}'; expected "
                                 f"'target' or one of {sorted(item_names)}")
        if isinstance(event, (Push, Shift)) and min(event.distance) <= 0:
            raise RamoInputError(f"{where}.event (!{kind}).distance: expected positive "
                                 f"distances (m), got {event.distance}")
        if isinstance(event, Drop):
            if drop_name(event) in item_names:
                raise RamoInputError(f"{where}.event (!Drop).name: '{drop_name(event)}' is an "
                                     f"item of the scenario already; names must be unique")
            if event.type not in catalog_types:
                raise RamoInputError(f"{where}.event (!Drop).type: unknown object type "
                                     f"'{event.type}'; expected one of {sorted(catalog_types)}")
            if min(event.release_height) < 0 or max(event.release_height) > event.carry_height:
                raise RamoInputError(f"{where}.event (!Drop).release_height: expected heights "
                                     f"from 0 to carry_height ({event.carry_height} m) above "
                                     f"the rim, got {event.release_height}")
        if isinstance(event, Intrusion):
            intrusions.append(event)
            if event.aim not in INTRUSION_AIMS:
                raise RamoInputError(f"{where}.event (!Intrusion).aim: expected one of "
                                     f"{list(INTRUSION_AIMS)}, got '{event.aim}'")
            if event.aim == "target" and not config.at.motion:
                raise RamoInputError(f"{where}.event (!Intrusion).aim: 'target' needs a pick in "
                                     f"progress: set at.motion, or aim: random")
            if min(event.dwell) < 0 or min(event.height) < 0:
                raise RamoInputError(f"{where}.event (!Intrusion): expected dwell and height "
                                     f"of 0 or more, got {event.dwell}, {event.height}")
        if isinstance(event, Push) and event.item == "target" and not config.at.motion:
            raise RamoInputError(f"{where}.event (!Push).item: 'target' needs a pick in "
                                 f"progress: set at.motion, or name the item")
    sizes = {(e.hand_radius, e.forearm_radius, e.forearm_length) for e in intrusions}
    if len(sizes) > 1:
        raise RamoInputError(f"{source}: events: the Intrusions differ in hand_radius, "
                             f"forearm_radius or forearm_length; there is one intruder")


def drop_name(event: Drop) -> str:
    """The name of the item a `Drop` brings."""
    return event.name or f"dropped_{event.type}"


def draw(value: Range, rng: np.random.Generator) -> float:
    """A single value as it is; an interval [lo, hi] drawn uniformly (always one draw,
    so later draws do not depend on which fields are intervals)."""
    u = rng.uniform()
    return float(value[0]) if len(value) == 1 else float(value[0] + u * (value[1] - value[0]))


def _check_trigger(trigger: EventTrigger, where: str) -> None:
    if trigger.motion and trigger.motion not in TRIGGER_MOTIONS:
        raise RamoInputError(f"{where}.motion: expected '' (a time) or one of "
                             f"{list(TRIGGER_MOTIONS)}, got '{trigger.motion}'")
    if trigger.motion:
        _check_range(trigger.s, f"{where}.s")
        if not (0 <= min(trigger.s) and max(trigger.s) <= 1):
            raise RamoInputError(f"{where}.s: expected path values from 0 to 1, got {trigger.s}")
        if trigger.pick < 1:
            raise RamoInputError(f"{where}.pick: expected 1 (the first) or more, "
                                 f"got {trigger.pick}")
    else:
        _check_range(trigger.time, f"{where}.time")
        if min(trigger.time) < 0:
            raise RamoInputError(f"{where}.time: expected 0 or more seconds, got {trigger.time}")


def _check_range(value: Range, where: str, angle: bool = False) -> None:
    if len(value) not in (1, 2) or not np.all(np.isfinite(value)):
        raise RamoInputError(f"{where}: expected a number or an interval [lo, hi], got {value}")
    if len(value) == 2 and value[0] > value[1]:
        raise RamoInputError(f"{where}: expected lo <= hi, got {value}")
