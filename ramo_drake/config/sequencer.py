"""The pick-and-place sequence's limits and waits (`Scenario.sequencer`) and their
check."""

import dataclasses as dc
import typing

import numpy as np

from ramo_drake.config.errors import RamoInputError


@dc.dataclass
class DropOffset:
    """Where an item is dropped, from the centre of the box in its x and y (m)."""

    x: float = 0.0
    y: float = 0.0


@dc.dataclass
class SequencerConfig:
    """Limits and waits of the pick-and-place sequence."""

    # The first pick waits this long (s), e.g. for dropped clutter to come to rest.
    start_after: float = 0.0
    # Items another item rests on (`ramo_drake.geometry.pile`) are taken after the others: a
    # held item with clutter on it is dragged, peeled off the cup or caught.
    uncovered_first: bool = True
    # Stop after this many attempted picks, or this many simulated seconds.
    max_picks: int = 10
    time_limit: float = 120.0
    # The seal must hold this long before the depart starts (s)...
    seal_time: float = 0.2
    # ...and is given up after this long (s).
    seal_timeout: float = 1.0
    # How long the cup stays off over the box before the arm rises and the next pick
    # (s): a placed item falls its few centimetres in 0.1 s (0.8 s while items fell
    # from the drop point).
    release_time: float = 0.15
    # A failed seal is retried this many times before the item is skipped.
    max_retries: int = 1
    # An approach that stalls, or a depart that stalls or loses its item while over
    # the bin (the item falls back into it), puts its item aside this many times (it
    # is tried again once another pick has changed the bin) before it fails the pick.
    max_put_asides: int = 1
    # An approach or a depart whose path variable s has not grown by 0.01 in this long
    # (s) is given up as stalled (e.g. a held item caught under clutter); the cup lets
    # go of a held item, and the next target is taken.
    stall_time: float = 5.0
    # An approach whose s has not grown by 0.01 for this long while the controller's
    # hard rows hold it (`ControllerStatus.binding_rows`) is stuck where its
    # constraints cancel its progress, the method's known weak spot in dense clutter:
    # it is given up at once as stalled (not stall_time later), and the item's next
    # approach aims at another grasp (`grasp_choice`'s grasps to avoid).
    stuck_time: float = 1.0
    # Items are dropped this high above the box's rim (m; the depart demonstrations'
    # drop height), at these (x, y) offsets from the box's centre (m): in turn, among
    # those with least under them (`drop_points.lowest_offset`), so they spread over
    # the box instead of piling up (within the demonstrations' spread).
    drop_height: float = 0.27
    drop_offsets: typing.List[DropOffset] = dc.field(default_factory=lambda: [
        DropOffset(-0.06, -0.05), DropOffset(0.06, 0.05), DropOffset(-0.06, 0.05),
        DropOffset(0.06, -0.05)])
    # From the drop point the held item is placed: lowered straight down until its
    # lowest point is place_clearance above what is already in the box under it (or
    # the box's floor), the cup at most place_max_depth below the box's rim (the
    # default tool's plate is 15 cm above the cup's lip: it stays above the rim), and
    # let go there; the arm rises back to the drop point before it goes home. Off
    # (place: false), items fall from the drop point, some 45 cm at 3 m/s, and a few
    # bounced off what was in the box and out of it (default seeds 311 and 326).
    place: bool = True
    place_clearance: float = 0.04
    place_max_depth: float = 0.12
    # Seconds between plan updates.
    period: float = 0.01


def check_sequencer_config(config: SequencerConfig, box_inner_size, source: str) -> None:
    """Refuses a sequence that cannot run in a box of `box_inner_size`, naming the field."""
    if not config.stall_time > 0:
        raise RamoInputError(f"{source}: sequencer.stall_time: expected a positive number of "
                             f"seconds, got {config.stall_time}")
    if not 0 < config.stuck_time <= config.stall_time:
        raise RamoInputError(f"{source}: sequencer.stuck_time: expected a positive number of "
                             f"seconds, at most stall_time ({config.stall_time}), got "
                             f"{config.stuck_time}")
    if not config.place_clearance >= 0:
        raise RamoInputError(f"{source}: sequencer.place_clearance: expected a distance "
                             f">= 0 m above the box's contents, got {config.place_clearance}")
    offsets = config.drop_offsets
    if not offsets:
        raise RamoInputError(f"{source}: sequencer.drop_offsets: expected one or more "
                             f"offsets {{x: ..., y: ...}} in m")
    box_half = np.asarray(box_inner_size[:2]) / 2
    for i, offset in enumerate(offsets):
        if np.any(np.abs([offset.x, offset.y]) >= box_half):
            raise RamoInputError(f"{source}: sequencer.drop_offsets[{i}]: ({offset.x}, "
                                 f"{offset.y}) is outside the box (inner half size "
                                 f"{box_half.tolist()})")
