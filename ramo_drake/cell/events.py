"""The scenario's scripted events in the simulated cell (`ramo_drake.config.events`):
`SceneEvents`, the system that starts them and drives what they move, and where the
items a `Drop` brings wait (the intruder's body is `ramo_drake.cell.intruder`).

Items are moved by forces on their bodies, not by rewriting the plant's state, so the
plant's dynamics and contacts stay in charge: a pushed item is servoed at a velocity
and stops where friction and the pile let it; a dropped item is carried by a
position servo with its weight compensated, then let go. The intruder is a body on
PD-actuated joints (x, y, z and yaw) whose desired state follows its path, so it moves
as a hand does, whatever it meets, and is seen by the cameras and the sampled-geometry
cloud like any other surface.

.. pydrake_system::

    name: scene_events
    input_ports:
    - body_poses
    - body_spatial_velocities
    - motion_phase (optional)
    - applied_spatial_force (optional)
    output_ports:
    - spatial_forces
    - intruder_desired_state
"""

import dataclasses as dc
import math
import typing

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ramo_drake.cell.intruder import GRAVITY, far_side_direction, intruder_park
from ramo_drake.config.events import (Drop, Intrusion, Push, SceneEventConfig, Shift, draw,
                                      drop_name)
from ramo_drake.config.scenario import LoadedScenario, ObjectInstance, container_interior
from ramo_drake.geometry.shapes import half_extent_along

# How often the triggers are checked (s): a quarter of the controller's tick.
CHECK_PERIOD = 0.0025
# The velocity servo of a push (1/s): at rest, an item is pushed with 100 times its
# mass times the speed (5 N for a 0.35 kg can at 0.15 m/s, three times its friction on
# the floor), up to `max_force`. And the carry's position servo (rad/s).
PUSH_GAIN = 100.0
# A push ends when the item has gone its distance, or after this many times the time
# that takes at its speed.
PUSH_TIMEOUT = 3.0
CARRY_FREQUENCY = 25.0
# The speed of a smooth-step segment peaks at 1.5 times its mean.
SMOOTH_PEAK = 1.5


@dc.dataclass(frozen=True)
class MotionPhase:
    """What the arm is doing, for events that start at a point of a motion: the
    controller's phase ("approach", "depart", ...), its path variable, and the item
    of the pick in progress ("" for none)."""

    motion: str = ""
    s: float = 0.0
    target: str = ""


@dc.dataclass(frozen=True)
class _Path:
    """Straight segments, each with a smooth-step speed profile: (start, end, duration)."""

    segments: typing.Tuple[typing.Tuple[np.ndarray, np.ndarray, float], ...]

    @staticmethod
    def through(points: typing.Sequence[np.ndarray], speed: float,
                dwell_after: typing.Dict[int, float] = None) -> "_Path":
        segments = []
        for i, (a, b) in enumerate(zip(points[:-1], points[1:])):
            segments.append((a, b, SMOOTH_PEAK * np.linalg.norm(b - a) / speed))
            if dwell_after and i + 1 in dwell_after:
                segments.append((b, b, dwell_after[i + 1]))
        return _Path(tuple(segments))

    @property
    def duration(self) -> float:
        return sum(d for _, _, d in self.segments)

    def at(self, t: float) -> typing.Tuple[np.ndarray, np.ndarray]:
        """Position and velocity at time t from the path's start (held at its ends)."""
        for a, b, d in self.segments:
            if t < d:
                u = t / d
                return (a + (b - a) * (3 * u**2 - 2 * u**3),
                        (b - a) * (6 * u - 6 * u**2) / d)
            t -= d
        return self.segments[-1][1], np.zeros(3)


@dc.dataclass(frozen=True)
class _Started:
    """An event under way: when it started, the bodies it moves, where they were, and
    its path (for a carry or an intrusion)."""

    time: float
    bodies: typing.Tuple[int, ...] = ()
    origins: typing.Tuple[np.ndarray, ...] = ()
    path: typing.Optional[_Path] = None
    # A carried item's orientation when it was taken (world).
    R_WB0: typing.Optional[np.ndarray] = None
    # An intrusion's forearm yaw (rad).
    yaw: float = 0.0


@dc.dataclass(frozen=True)
class _EventsState:
    started: typing.Tuple[typing.Optional[_Started], ...]
    # Motions begun so far, by kind, and the phase at the last check.
    motions: typing.Tuple[typing.Tuple[str, int], ...] = ()
    last_motion: str = ""


class SceneEvents(LeafSystem):
    """Starts the scenario's events at their triggers and drives what they move.

    ``spatial_forces`` are for the plant's applied-spatial-force input: the events'
    forces after those of ``applied_spatial_force`` (e.g. the suction cup's; none when
    unconnected), so the station's input of that name keeps its meaning.
    ``intruder_desired_state`` is for the intruder's desired-state input ([x, y, z,
    yaw] and their rates, of its joints; its parking place outside an intrusion).
    ``motion_phase`` (a `MotionPhase`) is needed by the events that start at a point of
    a motion; unconnected, they never start.
    """

    def __init__(self, scene, loaded: LoadedScenario):
        super().__init__()
        self._loaded = loaded
        # The bin's interior (pose, half sizes), fixed: the forces use it every step.
        self._X_WI, self._half = _bin_interior(loaded)
        self._events: typing.List[SceneEventConfig] = list(loaded.scenario.events)
        plant: MultibodyPlant = scene.plant
        self._objects = {name: int(body.index()) for name, body in scene.objects.items()}
        # The arm's links and the tool, whose place a `Drop` releases its item away from.
        self._robot_bodies = [int(index) for instance in (scene.robot, scene.tool)
                              for index in plant.GetBodyIndices(instance)]
        self._masses = {int(body.index()): body.default_mass()
                        for body in scene.objects.values()}
        self._inertias = {int(body.index()): body.default_rotational_inertia().CopyToFullMatrix3()
                          for body in scene.objects.values()}
        seed = loaded.scenario.clutter.seed if loaded.scenario.clutter is not None else 0
        self._draws = [_draw(config, np.random.default_rng([seed, 0x5EE1, i]))
                       for i, config in enumerate(self._events)]
        self._intruder_park = intruder_park(loaded) if scene.intruder is not None else None
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", Value([RigidTransform()] * plant.num_bodies()))
        self.body_spatial_velocities_input = self.DeclareAbstractInputPort(
            "body_spatial_velocities", Value([SpatialVelocity()] * plant.num_bodies()))
        self.motion_phase_input = self.DeclareAbstractInputPort("motion_phase",
                                                                Value(MotionPhase()))
        self.applied_spatial_force_input = self.DeclareAbstractInputPort(
            "applied_spatial_force", AbstractValue.Make([ExternallyAppliedSpatialForce()]))
        self._state_index = self.DeclareAbstractState(
            Value(_EventsState(started=(None,) * len(self._events))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(CHECK_PERIOD, 0.0, self._check)
        self.spatial_forces_output = self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_forces,
            {self.time_ticket(), self.abstract_state_ticket(self._state_index),
             self.body_poses_input.ticket(), self.body_spatial_velocities_input.ticket(),
             self.applied_spatial_force_input.ticket()})
        self.intruder_desired_state_output = self.DeclareVectorOutputPort(
            "intruder_desired_state", 8, self._calc_intruder,
            {self.time_ticket(), self.abstract_state_ticket(self._state_index)})

    def happened(self, context: Context) -> typing.List[dict]:
        """The events started so far, for a run's report: each one's kind, start time
        (s), the items it moved and its drawn values."""
        state: _EventsState = context.get_abstract_state(self._state_index).get_value()
        names = {body: name for name, body in self._objects.items()}
        return [{"event": type(config.event).__name__, "start_s": started.time,
                 "items": [names[body] for body in started.bodies],
                 "drawn": {k: round(v, 4) for k, v in draws.items()}}
                for config, draws, started in zip(self._events, self._draws, state.started)
                if started is not None]

    # -- Triggers ------------------------------------------------------------------

    def _check(self, context: Context, state: State) -> None:
        old: _EventsState = context.get_abstract_state(self._state_index).get_value()
        phase = (self.motion_phase_input.Eval(context)
                 if self.motion_phase_input.HasValue(context) else MotionPhase())
        motions = dict(old.motions)
        if phase.motion != old.last_motion and phase.motion:
            motions[phase.motion] = motions.get(phase.motion, 0) + 1
        t = context.get_time()
        started = list(old.started)
        for i, (config, draws) in enumerate(zip(self._events, self._draws)):
            if started[i] is not None:
                continue
            trigger = config.at
            if trigger.motion:
                due = (phase.motion == trigger.motion and motions.get(phase.motion) == trigger.pick
                       and phase.s >= draws["at.s"])
            else:
                due = t >= draws["at.time"]
            if due:
                started[i] = self._start(context, t, config.event, draws, phase.target)
        state.get_mutable_abstract_state(self._state_index).set_value(_EventsState(
            started=tuple(started), motions=tuple(sorted(motions.items())),
            last_motion=phase.motion))

    def _start(self, context: Context, t: float, event, draws, target: str) -> _Started:
        X_WB = self.body_poses_input.Eval(context)
        X_WI, half = self._X_WI, self._half
        if isinstance(event, Push):
            name = target if event.item == "target" else event.item
            bodies = (self._objects[name],) if name in self._objects else ()
        elif isinstance(event, Shift):
            bodies = tuple(body for body in self._objects.values()
                           if np.all(np.abs((X_WI.inverse() @ X_WB[body]).translation()[:2])
                                     <= half[:2]))
        elif isinstance(event, Drop):
            body = self._objects[drop_name(event)]
            p0 = X_WB[body].translation()
            rim = (X_WI @ np.array([0, 0, 2 * half[2]]))[2]
            release = self._release_point(draws, X_WB)
            lift = np.array([p0[0], p0[1], rim + event.carry_height])
            over = np.array([release[0], release[1], rim + event.carry_height])
            return _Started(time=t, bodies=(body,), origins=(p0,),
                            path=_Path.through([p0, lift, over, release], event.speed),
                            R_WB0=X_WB[body].rotation().matrix())
        else:  # Intrusion
            path, yaw = self._intrusion_path(event, draws, X_WB, target)
            return _Started(time=t, path=path, yaw=yaw)
        return _Started(time=t, bodies=bodies,
                        origins=tuple(X_WB[b].translation() for b in bodies))

    def _release_point(self, draws, X_WB) -> np.ndarray:
        """Where a `Drop` lets its item go (world): the drawn point over the bin or one
        of its mirror images across the bin's axes, whichever is farthest from the
        arm's links and the tool (horizontally), as a person drops an item onto the
        pile, not onto the arm that reaches over it (a release point drawn anywhere put
        the can onto the forearm: seed 301)."""
        X_WI, half = self._X_WI, self._half
        arm_xy = np.array([X_WB[body].translation()[:2] for body in self._robot_bodies])
        best, farthest = None, -np.inf
        for sx, sy in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
            p = X_WI @ np.array([sx * draws["release_x"] * half[0],
                                 sy * draws["release_y"] * half[1],
                                 2 * half[2] + draws["release_height"]])
            clearance = np.min(np.linalg.norm(arm_xy - p[:2], axis=1), initial=np.inf)
            if clearance > farthest:
                best, farthest = p, clearance
        return best

    def _intrusion_path(self, event: Intrusion, draws, X_WB, target: str
                        ) -> typing.Tuple[_Path, float]:
        """The hand's path, and the yaw that points its forearm back along it."""
        X_WI, half = self._X_WI, self._half
        if event.aim == "target" and target in self._objects:
            aim_xy = X_WB[self._objects[target]].translation()[:2]
        else:
            aim_xy = (X_WI @ np.array([draws["aim_x"] * half[0], draws["aim_y"] * half[1], 0]))[:2]
        rim = (X_WI @ np.array([0, 0, 2 * half[2]]))[2]
        reach = np.array([aim_xy[0], aim_xy[1], rim + draws["height"]])
        park = self._intruder_park[:3]
        back = park[:2] - reach[:2]
        path = _Path.through([park, reach, park], event.speed, dwell_after={1: draws["dwell"]})
        return path, math.atan2(back[1], back[0])

    # -- Outputs -------------------------------------------------------------------

    def _calc_forces(self, context: Context, output) -> None:
        state: _EventsState = context.get_abstract_state(self._state_index).get_value()
        t = context.get_time()
        forces = (list(self.applied_spatial_force_input.Eval(context))
                  if self.applied_spatial_force_input.HasValue(context) else [])
        X_WB = V_WB = None
        for config, draws, started in zip(self._events, self._draws, state.started):
            event = config.event
            if started is None or not started.bodies or isinstance(event, Intrusion):
                continue
            if X_WB is None:
                X_WB = self.body_poses_input.Eval(context)
                V_WB = self.body_spatial_velocities_input.Eval(context)
            elapsed = t - started.time
            if isinstance(event, (Push, Shift)):
                if elapsed > PUSH_TIMEOUT * draws["distance"] / event.speed:
                    continue  # held back by the pile: it goes no further
                heading = math.radians(draws["heading_deg"])
                R_WI = self._X_WI.rotation().matrix()
                direction = R_WI @ [math.cos(heading), math.sin(heading), 0.0]
                v_goal = event.speed * direction
                for body, p0 in zip(started.bodies, started.origins):
                    if (X_WB[body].translation() - p0) @ direction >= draws["distance"]:
                        continue
                    v = V_WB[body].translational()
                    f = self._masses[body] * PUSH_GAIN * (v_goal - v)
                    f[2] = 0.0
                    norm = np.linalg.norm(f)
                    if norm > event.max_force:
                        f *= event.max_force / norm
                    forces.append(_force_at_origin(body, np.zeros(3), f))
            elif isinstance(event, Drop) and elapsed <= started.path.duration:
                body = started.bodies[0]
                forces.append(self._carry_force(body, started, elapsed, X_WB[body], V_WB[body]))
        output.set_value(forces)

    def _carry_force(self, body: int, started: _Started, elapsed: float, X_WB: RigidTransform,
                     V_WB: SpatialVelocity) -> ExternallyAppliedSpatialForce:
        """A hand's grip: a position servo along the path with the weight compensated,
        and the item kept at the orientation it had when it was taken."""
        p_goal, v_goal = started.path.at(elapsed)
        m, w = self._masses[body], CARRY_FREQUENCY
        f = m * (w * w * (p_goal - X_WB.translation()) + 2 * w * (v_goal - V_WB.translational())
                 + [0.0, 0.0, GRAVITY])
        R = X_WB.rotation().matrix()
        I_W = R @ self._inertias[body] @ R.T
        # The rotation since it was taken, as an axis-angle vector, is the error.
        error = RotationMatrix(R @ started.R_WB0.T).ToAngleAxis()
        tau = I_W @ (-w * w * error.angle() * error.axis() - 2 * w * V_WB.rotational())
        return _force_at_origin(body, tau, f)

    def _calc_intruder(self, context: Context, output: BasicVector) -> None:
        if self._intruder_park is None:
            output.SetFromVector(np.zeros(8))
            return
        state: _EventsState = context.get_abstract_state(self._state_index).get_value()
        p, v, yaw = self._intruder_park[:3], np.zeros(3), self._intruder_park[3]
        latest = max((started for config, started in zip(self._events, state.started)
                      if isinstance(config.event, Intrusion) and started is not None),
                     key=lambda started: started.time, default=None)
        if latest is not None:
            p, v = latest.path.at(context.get_time() - latest.time)
            yaw = latest.yaw
        output.SetFromVector(np.concatenate([p, [yaw], v, [0.0]]))


def drop_item_poses(loaded: LoadedScenario):
    """Where the items that `Drop` events bring wait: on the cell floor beyond the bin's
    far side (across from the robot, where a person stands), `park_distance` out, one
    behind the other (`ObjectInstance`s). Carried in from there, an item comes over the
    far wall, not through the space the arm reaches into the bin from."""
    bin_config = loaded.scenario.workcell.bin
    X_WC = bin_config.X_WC.GetDeterministicValue()
    away = far_side_direction(loaded)
    R_CW = X_WC.rotation().matrix().T
    outer = np.asarray(bin_config.inner_size[:2], dtype=float) / 2 + bin_config.wall_thickness
    out = float(np.abs(R_CW @ away)[:2] @ outer)  # the bin's half extent along `away`
    instances = []
    for config in loaded.scenario.events:
        event = config.event
        if not isinstance(event, Drop):
            continue
        shape = loaded.catalog.types[event.type].shape
        along = half_extent_along(shape, R_CW @ away)
        out += event.park_distance + along
        p_W = X_WC.translation() + out * away
        p_W[2] = X_WC.translation()[2] + half_extent_along(shape, R_CW[:, 2]) + 1e-3
        out += along
        instances.append(ObjectInstance(name=drop_name(event), type=event.type,
                                        X_WO=Transform(RigidTransform(X_WC.rotation(), p_W))))
    return instances


# ---------------------------------------------------------------------------------------

def _draw(config: SceneEventConfig, rng: np.random.Generator) -> typing.Dict[str, float]:
    """The event's drawn values, by field name (the trigger's as "at.time", "at.s"),
    then points over the bin drawn as fractions of its half sizes in [-0.8, 0.8]."""
    draws = {"at.time": draw(config.at.time, rng), "at.s": draw(config.at.s, rng)}
    event = config.event
    for field in dc.fields(event):
        value = getattr(event, field.name)
        if isinstance(value, list):
            draws[field.name] = draw(value, rng)
    for name in ("release_x", "release_y", "aim_x", "aim_y"):
        draws[name] = float(rng.uniform(-0.8, 0.8))
    return draws


def _bin_interior(loaded: LoadedScenario):
    return container_interior(loaded.scenario.workcell.bin)


def _force_at_origin(body: int, tau_W: np.ndarray, f_W: np.ndarray
                     ) -> ExternallyAppliedSpatialForce:
    applied = ExternallyAppliedSpatialForce()
    applied.body_index = BodyIndex(body)
    applied.p_BoBq_B = np.zeros(3)
    applied.F_Bq_W = SpatialForce(np.asarray(tau_W, float), np.asarray(f_W, float))
    return applied
