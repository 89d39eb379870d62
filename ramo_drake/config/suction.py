"""The suction gripper's settings (`SuctionConfig`) and their check."""

import dataclasses as dc
import math

from ramo_drake.config.errors import RamoInputError


@dc.dataclass
class SuctionConfig:
    """The suction cup's force law; the defaults suit the shipped 35 mm cup. The cup's
    size is the tool model's (`robot.tool_model`), not a setting."""

    # Vacuum in the cup below ambient pressure, in Pa.
    vacuum_pressure: float = 90e3
    # Number of points on the rim at which the seal is tested.
    rim_points: int = 12
    # How far along the cup axis the compliant lip reaches out to seal, in m.
    seal_reach: float = 0.006
    # Gap (lip centre to item surface, m) up to which the full force acts...
    full_force_gap: float = 0.002
    # ...and at which it has fallen linearly to zero.
    zero_force_gap: float = 0.008
    # The item counts as held from this seal fraction on (see `SuctionGripper`).
    held_seal_threshold: float = 0.5


def check_suction_config(config: SuctionConfig, where: str) -> None:
    """Refuses a force law that cannot work, naming the field under `where`."""
    for field in ("vacuum_pressure", "seal_reach", "zero_force_gap"):
        value = getattr(config, field)
        if not (math.isfinite(value) and value > 0):
            raise RamoInputError(f"{where}.{field}: expected a positive number, got {value}")
    if not (isinstance(config.rim_points, int) and config.rim_points >= 3):
        raise RamoInputError(
            f"{where}.rim_points: expected 3 or more points, got {config.rim_points}")
    if not (0 <= config.full_force_gap < config.zero_force_gap):
        raise RamoInputError(
            f"{where}.full_force_gap: expected 0 <= full_force_gap < zero_force_gap "
            f"({config.zero_force_gap}), got {config.full_force_gap}")
    if not (0 < config.held_seal_threshold <= 1):
        raise RamoInputError(f"{where}.held_seal_threshold: expected a fraction in (0, 1], "
                             f"got {config.held_seal_threshold}")
