"""The reactive controller's settings (`Scenario.controller`) and their check; the
sense-plan-act baseline reads the same ones (`kind: sense_plan_act`)."""

import dataclasses as dc
import typing

import numpy as np

from ramo_drake.config.errors import RamoInputError


@dc.dataclass
class ControllerConfig:
    """Tuning of the reactive controller; the defaults suit the shipped cell."""

    # Control period in seconds (100 Hz).
    period: float = 0.01
    # Motion models (package URL, or path relative to the scenario file).
    approach_model: str = "package://ramo_drake/approach_model.npz"
    depart_model: str = "package://ramo_drake/depart_model.npz"
    # Margin m of the augmented surface: the approach ends this far out along n (m).
    approach_margin: float = 0.03
    # The depart first retreats straight out along the cup's axis by approach_margin,
    # to the pose the approach ended at (which the grasp choice found clear), before
    # its learned motion starts; off: the learned depart starts at the pick-up point,
    # where its virtual tools and the held item are amid the clutter.
    retreat_before_depart: bool = True
    # ...and then rises straight up until the held item is tool_clearance above the
    # highest cloud point around it (within its bounding radius and
    # lift_footprint_margin, horizontally), by at most this much (m; 0: no lift), at
    # lift_speed (m/s): the learned depart leaves the bin's corners sideways as it
    # rises, which sweeps an item still among its neighbours into them (default seeds
    # 300 to 319: held-item contacts 24 -> 10 with 8 cm). The lift ends early where
    # a joint's limit stops the straight line.
    depart_lift_max: float = 0.08
    lift_footprint_margin: float = 0.02
    lift_speed: float = 0.1
    # The place's straight line down into the box and the rise back out (free space
    # over the box): at most this speed (m/s), speeding up and slowing down at
    # place_acceleration (m/s^2).
    place_speed: float = 0.8
    place_acceleration: float = 4.0
    # Speed of the last motion along -n onto the surface (m/s).
    contact_speed: float = 0.05
    # Nominal path speed (1/s): s goes 0 -> 1 in about 1 / nominal_sdot seconds.
    nominal_sdot: float = 0.35
    # Clearance kept to the point cloud by the virtual tools and by the arm (m).
    tool_clearance: float = 0.01
    robot_clearance: float = 0.01
    # ...and this much more (m) from cloud points above the bin's rim: nothing of the
    # bin's content belongs there, so what is there has moved in (a person's hand, an
    # item carried in or falling) and is kept at a distance, in the manner of speed
    # and separation monitoring. 0 (the default): no more than from the clutter, so
    # that the arm still passes close by an obstacle that appears on its path; a cell
    # shared with people sets it (diagrams/dynamic/intrusion.yaml: 0.03).
    separation_above_rim: float = 0.0
    # A clearance damper is active only within this distance of the cloud (m): farther
    # out it would allow approach speeds beyond the arm's, and no search is needed.
    damper_influence_distance: float = 0.2
    # ...and by the tool at the grasp pose (lip on the surface), with this weight: more
    # than the cloud's sampling leaves unseen (a neighbour's edge reaches up to 3.5 mm
    # beyond its outermost points at 5 mm spacing; at 5 mm the cup pressed the parcel
    # beside a can it took by the side with 3 N, default seed 338).
    grasp_clearance: float = 0.008
    grasp_clearance_weight: float = 10.0
    # An approach starts only towards a grasp whose tool, at the pre-grasp and the grasp
    # pose, is at least this clear of the cloud (m; `ramo_drake.control.grasp_choice`).
    min_grasp_clearance: float = 0.002
    # ...and whose arm, at the pre-grasp, the grasp and the top of the depart's lift
    # (by inverse kinematics), keeps its links' own shapes at least this clear of the
    # cloud (m; `ramo_drake.control.reach`): the last centimetres onto the item go
    # straight along the normal, without the arm's rows (default seed 314: the forearm
    # on the far wall's rim). Contact is what is refused; the margin is for the cloud's
    # sampling and the arm ending nearby, not at, the configuration solved for.
    min_grasp_arm_clearance: float = 0.002
    # Where the virtual tools sit ahead of the current s.
    lookahead: typing.List[float] = dc.field(default_factory=lambda: [0.04, 0.12, 0.25, 0.45])
    # Cloud points within this distance of the target's primitive are the target (the
    # sensor's noise; clutter lying on the target must stay visible).
    target_margin: float = 0.004
    # Cut with the target too, the bin's walls next to an item that lies against one
    # (an envelope pushed there) left the cup a gap in the field, and it went onto the
    # wall: the points within perception.wall_margin of the walls' inner faces and
    # beyond stay in an approach's field (`ObstacleField`'s `BinWalls`).
    keep_walls_near_target: bool = True
    # While departing, points within this distance of the held item are taken to touch
    # it (what it lay on, what lies on it): they go with it, they are not obstacles.
    held_item_margin: float = 0.01
    # With the bin's walls not in the cloud (perception.walls_sensed: false), the
    # distance field holds them from the cell's model (`ramo_drake.perception.cell_model`):
    # the arm and the tool keep their clearances to walls the cameras do not show.
    known_walls: bool = True
    # Latent variables stay within this many standard deviations.
    chi_limit: float = 2.5
    # Ticks at the start of a motion in which only chi and the features move (arm frozen).
    init_ticks: int = 1
    # The approach has converged when the tool is this close to the end of the
    # trajectory in position (m) and orientation (deg).
    converged_distance: float = 0.003
    converged_angle_deg: float = 1.5
    # The contact motion stops with the cup's rim this close to the item (m).
    contact_tolerance: float = 0.001
    # Row gains (1/s) and weights.
    tracking_gain: float = 8.0
    endpoint_gain: float = 10.0
    damper_gain: float = 4.0
    limit_gain: float = 4.0
    tracking_weight: float = 100.0
    orientation_weight: float = 10.0
    endpoint_weight: float = 1000.0
    drop_weight: float = 10.0
    preferred_weight: float = 5.0
    prior_weight: float = 0.01
    virtual_tool_weight: float = 100.0
    # The held item's clearance (departs) weighs less than the path speed: where the
    # motion model can bend the path it keeps clear, but a held item that must lift what
    # lies on it (an envelope over one end) does, instead of stalling the depart.
    held_item_weight: float = 0.5
    speed_weight: float = 1.0
    # Joint limits are kept this far away (deg).
    joint_limit_margin_deg: float = 2.0
    # The arm stops if the tool falls this far behind the trajectory (m).
    max_tracking_error: float = 0.1
    # The arm stops where it is if a joint's measured position is this far from its
    # command (deg), plus `joint_lag_time` times the joint's measured speed: the arm is
    # blocked. A moving PD joint trails a command that speeds up and overshoots one that
    # slows (their inertia, which the gravity compensation does not cancel): in the fast
    # departs of seed 306, up to 2.1 deg at 66 deg/s (3.3 deg allowed; the least margin
    # there was 0.95 deg). A joint held still gets no allowance.
    max_joint_deviation_deg: float = 2.0
    joint_lag_time: float = 0.02
    # Where the rows take the arm's kinematics: "command" (the joint positions the
    # controller commands; the measured ones are held to them by the bound above) or
    # "measured" (robot_state: the loop closed on the arm as it is). With "measured", a
    # cup pressed against a neighbour of the target stays short of the surface and the
    # contact motion waits (seen in the default scenario), where "command" ends it.
    kinematics_at: str = "command"
    # The QP solver of each tick: "daqp" (a dual active-set method; on the ticks where
    # the arm's dampers bind it took 2 to 3 iterations and 0.08 ms median) or "osqp"
    # (ADMM, warm-started from the last tick: up to its 4000 iterations there).
    qp_solver: str = "daqp"
    # Which motions: "reactive" (RAMo: the learned motions adapted every tick) or
    # "sense_plan_act" (the baseline: each motion planned once from the cloud and the
    # target pose at its start, by OMPL and Toppra, and executed open loop;
    # `ramo_drake.planning.sense_plan_act`).
    kind: str = "reactive"
    # The sense-plan-act baseline's budget for each joint path: the planner gives up
    # after this many validity checks (a count, not a time: plans do not depend on
    # how busy the machine is). 50,000 are 5 s at `planning_check_cost`, MoveIt's
    # default planning time; at 20,000, 12 of the baseline's 19 losses on seeds 300 to
    # 311 were departs (tilted items lifted beside a wall) that 44,000 checks solved.
    planning_max_checks: int = 50000
    # The baseline's held item may touch the cloud while the tool is within this
    # distance (m) of where its depart starts, as MoveIt's allowed-collision matrix
    # lets an attached object leave what it rested among: an item lifted from the
    # pile cannot rise without brushing its neighbours, and a planner that forbids
    # it finds no path. Beyond it the item keeps its clearance. 0: never.
    planning_held_contact_lift: float = 0.05
    # The longest edge (rad, joint space) RRTConnect adds to a tree in one step. OMPL's
    # own (a fifth of the joint space's extent, 2.8 rad for this arm) lets a tree
    # that starts among the clutter grow by no step at all: every edge that long
    # leaves the free pocket it starts in (seed 327's first depart found no path in
    # 50,000 checks with it, one in 0.5 s with 0.5 rad).
    planning_range: float = 0.5
    # The time (s) the baseline's arm waits for each validity check its plan made: its
    # planning time as the cycle time counts it, independent of how busy the machine
    # is (`ramo-drake bench planner` measured 0.25 ms a check on a machine shared with
    # a campaign, about half of it the kinematics; 0.1 ms is about what it takes alone).
    planning_check_cost: float = 1e-4
    # The approach follows a moving target estimate at most this fast (m/s, deg/s):
    # a jump of the estimate re-conditions the motion over several ticks.
    max_target_speed: float = 0.2
    max_target_turn_rate_deg: float = 90.0


# The settings that may be 0 (every other number must be positive).
NON_NEGATIVE = ("separation_above_rim", "planning_held_contact_lift", "depart_lift_max",
                "joint_lag_time")


def check_controller_config(config: ControllerConfig,
                            resolve: typing.Callable[[str, str], typing.Any],
                            source: str) -> None:
    """Refuses settings the controller cannot run with, naming the field; `resolve(url,
    field)` finds a model file or refuses it."""
    for field in ("approach_model", "depart_model"):
        resolve(getattr(config, field), f"controller.{field}")
    for field in dc.fields(config):
        value = getattr(config, field.name)
        if field.name in NON_NEGATIVE:
            if not (np.isfinite(value) and value >= 0):
                raise RamoInputError(f"{source}: controller.{field.name}: expected 0 or a "
                                     f"positive number, got {value}")
        elif isinstance(value, float) and not (np.isfinite(value) and value > 0):
            raise RamoInputError(f"{source}: controller.{field.name}: expected a positive "
                                 f"number, got {value}")
    if not config.lookahead or not all(0 < x <= 1 for x in config.lookahead):
        raise RamoInputError(f"{source}: controller.lookahead: expected values of s in (0, 1], "
                             f"got {config.lookahead}")
    if config.init_ticks < 0:
        raise RamoInputError(f"{source}: controller.init_ticks: expected 0 or more")
    if config.qp_solver not in ("daqp", "osqp"):
        raise RamoInputError(f"{source}: controller.qp_solver: expected 'daqp' or 'osqp', "
                             f"got {config.qp_solver!r}")
    if config.kind not in ("reactive", "sense_plan_act"):
        raise RamoInputError(f"{source}: controller.kind: expected 'reactive' or "
                             f"'sense_plan_act', got {config.kind!r}")
    if config.kinematics_at not in ("command", "measured"):
        raise RamoInputError(f"{source}: controller.kinematics_at: expected 'command' or "
                             f"'measured', got {config.kinematics_at!r}")
