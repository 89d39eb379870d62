"""Which allowable surface, and which point on it, an approach aims at: one the tool
can reach clear of the bin and the clutter.

The approach's grasp point slides during the motion (the controller's grasp-clearance
and preferred-point rows), but only a few centimetres, and only on the surface it
started on. A grasp chosen by its facing alone can be one the tool cannot take: the
top cap of a can leaning into a corner of the bin, whose normal points the tube into
both walls, while its side, as far from vertical, is free. The approach then stalls
against the arm's hard clearance rows until the sequencer's watchdog gives it up.

So the choice looks at the tool itself: for candidate points on every surface that
faces the approach, it places the tool's spheres at the pre-grasp pose (the end of
the approach, `margin` out along the normal) and at the grasp pose (lip on the
surface), and measures their clearance to the cloud without the target's own points.
The first surface in the facing order (`primitives.choose_surface`'s rule) with a
candidate clear enough wins, at its clear candidate nearest to the warm start;
where nothing is clear enough the approach is not started (the sequencer tries other
items first, and this one again once the bin has changed).

Given a `reach` test (`reach.ReachCheck.arm_clearance`), the clear candidates are
also asked whether the arm can take them and how clear its links are there, in order,
at most `MAX_REACH_CHECKS` of them, and the first reachable one with the arm clear
wins: an item between two others by the bin's wall on the robot's side is taken where
the arm reaches it, not with the cup tilted towards the robot, which folds the elbow
onto its limit; an item by the far wall is not taken where the forearm would come
down onto the wall's rim; and one the arm can lift from is preferred to one it can
only take (`Reach.liftable`). Where the arm reaches some of those asked but never clear,
the one it is clearest at is the grasp (its `arm_clearance` says so: the caller
refuses it, `refusal`). Where it reaches none, the first clear one is still the grasp
(`reachable` False): the grasp point slides during the approach and may end where the
arm reaches it; where it does not, the controller stops the approach at the joint's
limit (`limit_stall.LIMIT_STALL_TIME`).

Grasps to `avoid` are those where an earlier motion of the same item failed (the
sequencer's `PickPlan.avoided`: an approach that stalled or stood at a joint's limit,
a depart the arm could not lift from there): candidates within `AVOID_DISTANCE` of
one, on the same surface, come after every other clear candidate, so the item is
tried again elsewhere (another face, the other end of a face) instead of where it
failed. Where no other is clear they are still tried: the item was put aside while
others were taken, so the bin around it has changed, and the sequencer's retry limit
bounds how often (a can whose only face up is a 6 cm cap is otherwise never taken
again after one approach that stood at a joint's limit).
"""

import dataclasses as dc
import itertools
import math
import typing

import numpy as np

from ramo_drake.geometry.grasp_surface import GraspSurface, facing, warm_start_features
from ramo_drake.geometry.rotations import tool_rotation

# Surfaces other than the best-facing one are candidates while their normal is within
# this angle of the direction to the tool (the demonstrations enter the bin from above).
MAX_ALTERNATIVE_ANGLE_DEG = 60.0
# Candidate features per bounded feature (its limits and centre, and the warm start),
# and the turns of an unbounded one (a can side's theta) about its warm start.
THETA_TURNS_DEG = (-60.0, -30.0, 0.0, 30.0, 60.0)
# Inverse kinematics solves per choice, at a few milliseconds each (the choice is made
# in the tick that starts an approach).
MAX_REACH_CHECKS = 6
# A candidate this near one the arm could not reach (its grasp point, and its normal's
# angle) is passed over without asking: the checks go to other orientations.
SAME_POSE_DISTANCE = 0.03
SAME_AXIS_DEG = 5.0
_SAME_AXIS_COS = math.cos(math.radians(SAME_AXIS_DEG))
# A candidate this near (its grasp point, in the item's frame) a grasp to avoid is
# taken as that grasp: about the spacing of a face's candidates on a small item's face.
AVOID_DISTANCE = 0.03



@dc.dataclass(frozen=True)
class Reach:
    """What the arm does at a candidate it can take: its links' clearance to the cloud
    there (m), and whether it can lift the item from there too (the depart's straight
    lift)."""

    arm_clearance: float
    liftable: bool = True


# (surface name, features): a grasp where an earlier motion of the item failed.
AvoidedGrasp = typing.Tuple[str, typing.Tuple[float, ...]]
# reach(p_pre_W, p_grasp_W, axis_W): the arm there, None if it cannot take the pose.
ReachTest = typing.Callable[[np.ndarray, np.ndarray, np.ndarray], typing.Optional[Reach]]


@dc.dataclass(frozen=True)
class GraspChoice:
    """The chosen surface, features, and the tool's clearance there (m): the smaller
    of its clearances at the pre-grasp and at the grasp pose."""

    surface: GraspSurface
    features: np.ndarray
    clearance: float
    facing: float  # cos of the angle between the normal and the direction to the tool
    # False when the arm reaches none of the clear candidates asked.
    reachable: bool = True
    # The arm's links' clearance to the cloud with the tool there (m; +inf: not asked),
    # and whether it can lift the item from there.
    arm_clearance: float = math.inf
    liftable: bool = True


def refusal(choice: GraspChoice, min_grasp_clearance: float, arm_clearance: float) -> str:
    """Why `choice` is not a grasp to approach ("" when it is): the tool, or the arm,
    would come nearer the bin or the clutter than it may."""
    if choice.clearance == -math.inf:
        return "no clear grasp: no allowable grasp point faces the tool"
    if choice.clearance < min_grasp_clearance:
        return (f"no clear grasp: the tool would come within "
                f"{1000 * max(choice.clearance, -1.0):.0f} mm of the bin or the clutter at "
                f"every allowable grasp point tried (best: {choice.surface.name})")
    if choice.arm_clearance < arm_clearance:
        return (f"no clear grasp: the arm would come within "
                f"{1000 * max(choice.arm_clearance, -1.0):.0f} mm of the bin or the clutter "
                f"at every grasp point it reaches (best: {choice.surface.name})")
    return ""


def candidate_features(surface: GraspSurface, f0: np.ndarray) -> np.ndarray:
    """(m, nf) features to try on `surface`, the warm start `f0` first, then the rest
    in order of distance from it."""
    axes = []
    for i in range(surface.num_features):
        lower, upper = surface.lower[i], surface.upper[i]
        if np.isfinite(lower) and np.isfinite(upper):
            axes.append(sorted({float(f0[i]), float(lower), float(upper),
                                float((lower + upper) / 2)}))
        else:
            axes.append([float(f0[i]) + math.radians(turn) for turn in THETA_TURNS_DEG])
    grid = np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, len(f0))
    order = np.argsort(np.linalg.norm(grid - f0, axis=1), kind="stable")
    return grid[order]


def choose_clear_grasp(surfaces: typing.Sequence[GraspSurface], X_WO, p_W_from: np.ndarray,
                       field, tool_centers_T: np.ndarray, tool_radii: np.ndarray, *,
                       margin: float, pre_grasp_clearance: float, grasp_clearance: float,
                       R_start: np.ndarray, max_distance: float,
                       reach: typing.Optional[ReachTest] = None,
                       arm_clearance: float = 0.0,
                       avoid: typing.Sequence[AvoidedGrasp] = ()) -> GraspChoice:
    """The grasp an approach from `p_W_from` should aim at (module docstring).

    Args:
        surfaces: the target's allowable surfaces (`primitives.grasp_surfaces`).
        X_WO: the target's pose.
        p_W_from: where the tool comes from (world).
        field: the cloud's distance field without the target (`distance.CloudDistance`).
        tool_centers_T, tool_radii: the tool's spheres, centres (n, 3) in the tool frame.
        margin: the approach's margin m: the pre-grasp is m out along the normal.
        pre_grasp_clearance, grasp_clearance: the clearance the tool needs at the
            pre-grasp and at the grasp pose (m).
        R_start: the tool's orientation now (the spin about the cup's axis follows it).
        max_distance: clearances beyond this count as this (no search that far).
        reach: reach(p_pre_W, p_grasp_W, axis_W), the arm (`Reach`) with the tool at
            the pre-grasp and at the grasp point, the cup's axis along axis_W; None
            where the arm cannot take them. None: every pose counts as reachable.
        arm_clearance: the clearance the arm needs there (m).
        avoid: (surface name, features) of grasps to take again only where no other
            is clear (module docstring).

    Returns:
        the first clear enough candidate in the facing order (with `reach`: the first
        the arm reaches with `arm_clearance` and lifts from, else the first it reaches
        with that clearance, else the one reached with the arm clearest, else the
        first, with `reachable` False); if none is clear, the clearest (its
        `clearance` then below what is needed). The caller decides (`refusal`).
    """
    R_WO = X_WO.rotation().matrix()
    p_WO = X_WO.translation()
    p_O_from = R_WO.T @ (np.asarray(p_W_from, dtype=float) - p_WO)
    ranked = []
    for surface in surfaces:
        f0 = warm_start_features(surface, p_O_from)
        ranked.append((facing(surface, f0, p_O_from), surface, f0))
    ranked.sort(key=lambda entry: -entry[0])
    min_facing = min(ranked[0][0], math.cos(math.radians(MAX_ALTERNATIVE_ANGLE_DEG)))

    def in_order() -> typing.Iterator[typing.Tuple[GraspChoice, bool]]:
        """(candidate, whether it is clear): the clear ones not to avoid, surface by
        surface in the facing order (each nearest its warm start first); then the
        clear ones to avoid, in the same order; then the others, clearest first."""
        clear_avoided, rest = [], []
        for _, surface, f0 in ranked:
            candidates = candidate_features(surface, f0)
            scores = np.array([facing(surface, f, p_O_from) for f in candidates])
            keep = scores >= min_facing
            candidates, scores = candidates[keep], scores[keep]
            if len(candidates) == 0:
                continue
            pre, grasp = _tool_clearances(surface, candidates, R_WO, p_WO, field,
                                          tool_centers_T, tool_radii, margin, R_start,
                                          max_distance)
            clear = (pre >= pre_grasp_clearance) & (grasp >= grasp_clearance)
            avoided = _avoided(surface, candidates, avoid)
            clearance = np.minimum(pre, grasp)
            choices = [GraspChoice(surface, f, float(d), float(score))
                       for f, d, score in zip(candidates, clearance, scores)]
            yield from ((choices[i], True) for i in np.flatnonzero(clear & ~avoided))
            clear_avoided.extend(choices[i] for i in np.flatnonzero(clear & avoided))
            rest.extend(choices[i] for i in np.flatnonzero(~clear))
        yield from ((choice, True) for choice in clear_avoided)
        yield from ((choice, False) for choice in sorted(rest, key=lambda c: -c.clearance))

    first: typing.Optional[GraspChoice] = None  # the first clear one
    unliftable: typing.Optional[GraspChoice] = None  # the first reached clear, not lifted
    blocked: typing.Optional[GraspChoice] = None  # reached, the arm clearest, not enough
    asked = 0  # clear candidates the arm was asked about and that would not do
    unreachable = []  # the grasp points and normals of those it could not reach
    for choice, clear in in_order():
        if reach is None or not clear:
            return unliftable or blocked or first or choice
        if first is None:
            first = dc.replace(choice, reachable=False)
        if asked == MAX_REACH_CHECKS:
            break
        n_W = R_WO @ choice.surface.normal(choice.features)
        p_W = R_WO @ choice.surface.point(choice.features) + p_WO
        if any(n_W @ n >= _SAME_AXIS_COS and np.linalg.norm(p_W - p) <= SAME_POSE_DISTANCE
               for p, n in unreachable):
            continue  # as near one the arm cannot reach: no solve spent on it
        answer = reach(p_W + margin * n_W, p_W, -n_W)
        asked += 1
        if answer is None:
            unreachable.append((p_W, n_W))
            continue
        choice = dc.replace(choice, arm_clearance=answer.arm_clearance,
                            liftable=answer.liftable)
        if answer.arm_clearance < arm_clearance:
            if blocked is None or answer.arm_clearance > blocked.arm_clearance:
                blocked = choice
        elif answer.liftable:
            return choice
        elif unliftable is None:
            unliftable = choice
    if unliftable or blocked or first:
        return unliftable or blocked or first
    _, surface, f0 = ranked[0]  # nothing faces the tool: the best-facing warm start
    return GraspChoice(surface, f0, -np.inf, ranked[0][0])


def _avoided(surface: GraspSurface, candidates: np.ndarray,
             avoid: typing.Sequence[AvoidedGrasp]) -> np.ndarray:
    """Per candidate, whether it lies within AVOID_DISTANCE of a grasp to avoid on
    `surface`."""
    near = np.zeros(len(candidates), dtype=bool)
    points = None
    for name, features in avoid:
        if name != surface.name or len(features) != surface.num_features:
            continue
        if points is None:
            points = np.array([surface.point(f) for f in candidates]).reshape(-1, 3)
        p_avoid = surface.point(np.asarray(features, dtype=float))
        near |= np.linalg.norm(points - p_avoid, axis=1) < AVOID_DISTANCE
    return near


def _tool_clearances(surface, candidates, R_WO, p_WO, field, tool_centers_T, tool_radii,
                     margin, R_start, max_distance):
    """Per candidate, the tool spheres' smallest clearance at the pre-grasp pose and at
    the grasp pose: one query for all."""
    centers = []
    for f in candidates:
        n_W = R_WO @ surface.normal(f)
        p_W = R_WO @ surface.point(f) + p_WO
        R_WT = tool_rotation(-n_W, 0.0, R_start)
        spheres_W = tool_centers_T @ R_WT.T
        centers.append(p_W + margin * n_W + spheres_W)
        centers.append(p_W + spheres_W)
    n = len(tool_radii)
    d, _, _ = field.query(np.concatenate(centers), np.tile(tool_radii, 2 * len(candidates)),
                          max_distance=max_distance)
    d = np.minimum(d, max_distance).reshape(len(candidates), 2, n).min(axis=2)
    return d[:, 0], d[:, 1]
