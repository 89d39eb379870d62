"""The straight motions of a pick (`StraightMotions`): the contact onto the grasp point
and the retreat from it, the place down into the box and the rise back out, by
resolved rates (a few centimetres in a straight line need none of the learned
motion's rows)."""

import math
import typing

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.catalog import ObjectCatalog, ObjectShape
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.memory import (ControllerFault, ControllerMemory, ControllerStatus,
                                       holding, replaced)
from ramo_drake.control.resolved_rates import JointRates, joint_rates
from ramo_drake.geometry.distance import CloudDistance
from ramo_drake.geometry.rotations import log_rotation, tool_rotation
from ramo_drake.geometry.shapes import bounding_radius, half_extent_along
from ramo_drake.geometry.signed_distance import signed_distance_to_shape

# What follows the retreat: (context, memory, (held type, X_TO)) -> the next memory.
# The place and the rise end this near their end point (m).
PLACE_TOLERANCE = 0.002
# A contact a joint's limit stops this near the item (m) ends there: the cup's lip
# seals across such a gap (the default suction's full force reaches 2 mm,
# `SuctionConfig.full_force_gap`). Farther, the item is out of reach from there.
SHORT_CONTACT_GAP = 0.002

AfterRetreat = typing.Callable[[Context, ControllerMemory, typing.Tuple[str, RigidTransform]],
                               ControllerMemory]


class StraightMotions:
    """The straight motions by resolved rates: the contact (along -n onto the grasp
    point, until the cup's rim touches the item), the retreat (back out along the
    cup's axis by the approach margin), whose end starts the depart (`after_retreat`:
    the learned one, or a planned one), the place (from the depart's end down to
    drop_W, where the held item is let go) and the rise (back up to where the place
    started, before the move home)."""

    def __init__(self, kin: RobotKinematics, inputs, config: ControllerConfig,
                 catalog: ObjectCatalog, after_retreat: AfterRetreat):
        self._kin = kin
        self._catalog = catalog
        self._inputs = inputs
        self._config = config
        self._after_retreat = after_retreat
        self._nq = kin.plant.num_positions()
        self._q_lower, self._q_upper = kin.limits_within(config.joint_limit_margin_deg)
        # Points on the cup's rim (lip) in the tool frame.
        angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        radius = kin.tool.cup_radius
        self._rim_T = np.vstack([radius * np.cos(angles), radius * np.sin(angles),
                                 np.zeros_like(angles)])

    def start_retreat(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """The depart's first motion: straight back out along the cup's axis by the
        approach margin, to where the approach ended (the augmented surface, whose tool
        pose `grasp_choice` found clear of the clutter), orientation held; the depart
        starts from there."""
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        held_type, X_TO = self._inputs.held_item(context, X_WT)
        return replaced(memory, phase="retreat", s=0.0, tick=0, events={},
                         R_start=X_WT.rotation().matrix(), p_pick=X_WT.translation().copy(),
                         held_type=held_type, X_TO=X_TO, surface=None,
                         p_lift=np.full(3, np.nan), lift_to=math.nan,
                         status=ControllerStatus(phase="retreat"))

    def retreat_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """One tick of the retreat, by resolved rates like the contact motion (along
        the line through the pick-up point, out of the cup; then, with
        `depart_lift_max`, straight up out of the pile: `lift_height`), then the
        depart."""
        c = self._config
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        out = -memory.R_start[:, 2]  # the cup's axis points into the item
        offset = X_WT.translation() - memory.p_pick
        travelled = float(out @ offset)
        line, speed = out, c.contact_speed
        if math.isnan(memory.lift_to) and travelled >= c.approach_margin:
            if c.depart_lift_max <= 0.0 or not memory.held_type:
                return self._after(context, memory)
            field = self._inputs.field(context, True)
            if field is None:  # the held item's field comes next tick
                return replaced(memory, qdot=np.zeros(self._nq))
            lift = lift_height(field, self._catalog.types[memory.held_type].shape,
                               X_WT @ memory.X_TO, c)
            memory = replaced(memory, p_lift=X_WT.translation().copy(),
                              lift_to=float(X_WT.translation()[2] + lift))
        if not math.isnan(memory.lift_to):
            if X_WT.translation()[2] >= memory.lift_to:
                return self._after(context, memory)
            line, speed = np.array([0.0, 0.0, 1.0]), c.lift_speed
            offset = X_WT.translation() - memory.p_lift
            travelled = float(line @ offset)
        lateral = offset - travelled * line
        v_des = -c.tracking_gain * lateral + speed * line
        remaining = (c.approach_margin - travelled if math.isnan(memory.lift_to)
                     else memory.lift_to - X_WT.translation()[2])
        w_des = -c.tracking_gain * log_rotation(X_WT.rotation().matrix() @ memory.R_start.T)
        rates = self._rates(memory, np.concatenate([w_des, v_des]))
        if rates.clamped and float(line @ rates.twist[3:]) < 0.5 * speed:
            # The arm's joint limits stop the straight line (a wrist at its end):
            # the learned depart, whose rows keep the limits, goes on from here.
            return self._after(context, memory)
        qdot = rates.qdot
        return replaced(memory, q=memory.q + c.period * qdot, qdot=qdot,
                         tick=memory.tick + 1,
                         status=replaced(memory.status, phase="retreat",
                                          endpoint_distance=remaining))

    def _rates(self, memory: ControllerMemory, twist: np.ndarray) -> JointRates:
        """The joint rates of `twist` from the commanded joints, within the joints'
        limits (less `joint_limit_margin_deg`) and speed limits."""
        return joint_rates(self._kin.tool_jacobian(), twist, memory.q, self._q_lower,
                           self._q_upper, self._kin.v_upper, self._config.period)

    def _after(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        return self._after_retreat(context, replaced(memory, qdot=np.zeros(self._nq)),
                                   (memory.held_type, memory.X_TO))

    def start_place(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """The place: from where the depart ended to the point on drop_W (below it,
        over the box), orientation held: level until the tool is over that point (an
        item that hangs over a wall moves in before it comes down), then straight
        down."""
        if not self._inputs.drop_input.HasValue(context):
            raise ControllerFault("a place needs the point to lower the held item to "
                                  "(drop_W)")
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        return replaced(memory, phase="place", s=0.0, tick=0, events={},
                         R_start=X_WT.rotation().matrix(), p_place=X_WT.translation().copy(),
                         qdot=np.zeros(self._nq), status=ControllerStatus(phase="place"))

    def place_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """One tick of the place, level to over drop_W and then down to it, each line
        from rest to rest; "placed" where it ends, or where a joint's limit stops the
        line down (the item is let go there)."""
        p_to = np.array(self._inputs.drop_input.Eval(context), dtype=float)
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        if "over" not in memory.events:
            over = np.array([p_to[0], p_to[1], memory.p_place[2]])
            if np.linalg.norm(over - self._kin.tool_pose().translation()) > PLACE_TOLERANCE:
                return self._line_step(context, memory, over, "place", "place")
            memory = replaced(memory, tick=0, events={"over": context.get_time()})
        return self._line_step(context, memory, p_to, "place", "placed")

    def start_rise(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """The rise after a place: straight up to the height the place started at (the
        box's walls stay below the tool), orientation held."""
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        p_up = np.array([*X_WT.translation()[:2], memory.p_place[2]])
        return replaced(memory, phase="rise", tick=0, events={}, p_place=p_up,
                         R_start=X_WT.rotation().matrix(), qdot=np.zeros(self._nq),
                         status=ControllerStatus(phase="rise"))

    def rise_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """One tick of the rise; "risen" where it ends (the caller starts the move
        home)."""
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        return self._line_step(context, memory, memory.p_place, "rise", "risen")

    def _line_step(self, context: Context, memory: ControllerMemory, p_to: np.ndarray,
                   phase: str, done: str) -> ControllerMemory:
        """One tick of the tool straight to `p_to` at up to `place_speed`, orientation
        held at R_start, speeding up and slowing down at `place_acceleration`; phase
        `done` at `p_to` (within `PLACE_TOLERANCE`) or where a joint's limit stops the
        line. The caller has set the kinematics' positions (their pose is computed once
        per tick)."""
        c = self._config
        X_WT = self._kin.tool_pose()
        offset = p_to - X_WT.translation()
        remaining = float(np.linalg.norm(offset))
        if remaining <= PLACE_TOLERANCE:
            return holding(replaced(memory, status=replaced(
                memory.status, endpoint_distance=remaining)), done, "")
        # A trapezoid: up to speed at place_acceleration, and down to rest at it.
        a = c.place_acceleration
        speed = min(c.place_speed, a * (memory.tick + 1) * c.period,
                    math.sqrt(2 * a * remaining))
        v_des = speed * offset / remaining
        w_des = -c.tracking_gain * log_rotation(X_WT.rotation().matrix() @ memory.R_start.T)
        rates = self._rates(memory, np.concatenate([w_des, v_des]))
        if rates.clamped and float(offset @ rates.twist[3:]) < 0.5 * speed * remaining:
            return holding(replaced(memory, status=replaced(
                memory.status, endpoint_distance=remaining)), done,
                "a joint's limit ended the line")
        return replaced(memory, q=memory.q + c.period * rates.qdot, qdot=rates.qdot,
                         tick=memory.tick + 1,
                         status=replaced(memory.status, phase=phase,
                                          endpoint_distance=remaining))

    def contact_step(self, context: Context, memory: ControllerMemory) -> ControllerMemory:
        """The last motion: straight along -n onto the grasp point, orientation held,
        by resolved rates (a few centimetres in a straight line need none of the
        approach's rows), until the cup's rim touches the item."""
        c = self._config
        object_type, X_WO = self._inputs.target(context)
        X_WO = self._inputs.followed(memory, X_WO)
        surface = memory.surface
        self._kin.set_positions(self._inputs.kinematics_q(context, memory))
        X_WT = self._kin.tool_pose()
        p_grasp = X_WO.multiply(surface.point(memory.features))
        n_W = X_WO.rotation().matrix() @ surface.normal(memory.features)
        R_end = tool_rotation(-n_W, memory.alpha, memory.R_start)
        # How far the rim is from the item: on a curved surface it touches before the
        # cup's centre does.
        rim_W = X_WT.multiply(self._rim_T)
        gap = float(signed_distance_to_shape(X_WO.inverse().multiply(rim_W).T,
                                             object_type.shape).min())
        offset = X_WT.translation() - p_grasp
        lateral = offset - float(n_W @ offset) * n_W
        # Slow down over the last centimetre, so the cup does not shove the item.
        along = min(c.contact_speed, max(gap, 0.0) / 0.2)
        v_des = -c.tracking_gain * lateral - along * n_W
        w_des = -c.tracking_gain * log_rotation(X_WT.rotation().matrix() @ R_end.T)
        rates = self._rates(memory, np.concatenate([w_des, v_des]))
        qdot = rates.qdot
        done = gap <= c.contact_tolerance
        if not done and rates.clamped and float(-n_W @ rates.twist[3:]) < 0.2 * along:
            # A joint's limit keeps the cup from coming nearer (it closes the gap at a
            # fifth of the speed asked, or less): within the lip's reach it seals
            # across the gap; farther, the item is out of reach from here.
            done = gap <= SHORT_CONTACT_GAP
            if not done:
                raise ControllerFault(
                    f"target out of reach: joint {rates.clamped[0] + 1} stands at its limit "
                    f"{1000 * gap:.0f} mm short of the item", code="out_of_reach")
        phase = "at_grasp" if done else "contact"
        events = {**memory.events, "contact": context.get_time()} if done else memory.events
        status = replaced(memory.status, phase=phase, endpoint_distance=gap,
                           message="cup rim on the item" if done else "",
                           events=tuple(sorted(events.items())))
        return replaced(memory, phase=phase, q=memory.q + c.period * qdot,
                         qdot=np.zeros(self._nq) if done else qdot, tick=memory.tick + 1,
                         events=events, status=status, X_WO_followed=X_WO)


def lift_height(field: CloudDistance, shape: ObjectShape, X_WO: RigidTransform,
                config: ControllerConfig) -> float:
    """How far (m) an item of `shape` held at X_WO is to rise to be `tool_clearance`
    above the highest point of `field` around it (horizontally within its bounding
    radius and `lift_footprint_margin`), at most `depart_lift_max`."""
    p_WO = X_WO.translation()
    bottom = p_WO[2] - half_extent_along(shape, X_WO.rotation().inverse().multiply(
        np.array([0.0, 0.0, 1.0])))
    points = field.points
    radius = bounding_radius(shape) + config.lift_footprint_margin
    around = np.sum((points[:, :2] - p_WO[:2]) ** 2, axis=1) <= radius**2
    top = float(points[around, 2].max(initial=-np.inf))
    return float(np.clip(top + config.tool_clearance - bottom, 0.0, config.depart_lift_max))
