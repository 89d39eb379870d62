"""What the cloud must not contain: the robot's own links and the tool (the
self-filter, by signed distance to their collision solids), and what lies outside
the work volume above the bin."""

import dataclasses as dc
import typing

import numpy as np
from pydrake.geometry import Box, Capsule, Cylinder, Sphere
from pydrake.math import RigidTransform

from ramo_drake.cell.scene import container_interior
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.perception import PerceptionConfig
from ramo_drake.geometry.shapes import bounding_radius
from ramo_drake.geometry.signed_distance import least_signed_distance

# ---------------------------------------------------------------------------------------
# Analytic solids: what the self-filter and the wall removal test points against.

@dc.dataclass(frozen=True)
class Solid:
    """A convex solid attached to a body: `shape` at X_BG in the frame of body `body`."""

    name: str
    body: int
    X_BG: RigidTransform
    shape: typing.Any  # pydrake.geometry Box, Sphere, Cylinder or Capsule


def distance_to_solids(p_W: np.ndarray, solids: typing.Sequence[Solid],
                       X_WB: typing.Sequence[RigidTransform]) -> np.ndarray:
    """Smallest signed distance of each point (3 x N, world) to any of `solids`, whose
    bodies are at the poses X_WB (indexed by body index); +inf with no solids."""
    return least_signed_distance(p_W, [solid.shape for solid in solids],
                                 [X_WB[solid.body] @ solid.X_BG for solid in solids])


def collision_solids(plant, scene_graph, bodies) -> typing.List[Solid]:
    """The collision geometries of `bodies` (Body objects) as analytic solids.

    A shape other than box, sphere, cylinder or capsule is refused: the filter would
    otherwise silently let the robot see itself.
    """
    inspector = scene_graph.model_inspector()
    solids = []
    for body in bodies:
        for geometry in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(geometry)
            if not isinstance(shape, (Box, Sphere, Cylinder, Capsule)):
                raise RamoInputError(
                    f"collision geometry '{inspector.GetName(geometry)}' of body "
                    f"'{body.name()}' is a {type(shape).__name__}; the point-cloud self-filter "
                    f"handles box, sphere, cylinder and capsule")
            solids.append(Solid(name=inspector.GetName(geometry), body=int(body.index()),
                                X_BG=inspector.GetPoseInFrame(geometry), shape=shape))
    return solids


class SelfFilter:
    """Removes the points on the robot and on the item it holds, against the current
    poses of their collision geometry, inflated by `margin` (m)."""

    def __init__(self, scene, margin: float = 0.01):
        plant = scene.plant
        robot_bodies = [plant.get_body(index) for instance in (scene.robot, scene.tool)
                        for index in plant.GetBodyIndices(instance)]
        self.margin = margin
        self.robot_solids = collision_solids(plant, scene.scene_graph, robot_bodies)
        self.object_solids = {name: collision_solids(plant, scene.scene_graph, [body])
                              for name, body in scene.objects.items()}

    def keep(self, p_W: np.ndarray, X_WB: typing.Sequence[RigidTransform],
             held_object: str = "") -> np.ndarray:
        """Boolean mask of the points (3 x N) that are on neither robot nor held item."""
        solids = list(self.robot_solids)
        if held_object:
            if held_object not in self.object_solids:
                raise ValueError(f"held_object: unknown item '{held_object}'; expected one of "
                                 f"{sorted(self.object_solids)} or ''")
            solids += self.object_solids[held_object]
        keep = np.ones(p_W.shape[1], dtype=bool)
        if not solids or not p_W.shape[1]:
            return keep
        # Only points in the box around the solids' bounding spheres are tested.
        centres = np.stack([(X_WB[s.body] @ s.X_BG).translation() for s in solids], axis=1)
        radii = np.array([bounding_radius(s.shape) for s in solids]) + self.margin
        lower = (centres - radii).min(axis=1)
        upper = (centres + radii).max(axis=1)
        near = np.flatnonzero(np.all((p_W >= lower[:, None]) & (p_W <= upper[:, None]), axis=0))
        keep[near] = distance_to_solids(p_W[:, near], solids, X_WB) > self.margin
        return keep


# ---------------------------------------------------------------------------------------
# The work volume and the bin's walls.

@dc.dataclass(frozen=True)
class WorkVolume:
    """An axis-aligned box [lower, upper] in the frame V posed at X_WV."""

    X_WV: RigidTransform
    lower: np.ndarray
    upper: np.ndarray

    def contains(self, p_W: np.ndarray) -> np.ndarray:
        """Mask of the points (3 x N, world) inside the volume."""
        X_VW = self.X_WV.inverse()
        p_V = X_VW.rotation().matrix() @ np.asarray(p_W) + X_VW.translation()[:, None]
        return np.all((p_V >= self.lower[:, None]) & (p_V <= self.upper[:, None]), axis=0)


def work_volume(loaded, config: PerceptionConfig) -> WorkVolume:
    """The bin interior, widened by the margin on each side, from halfway down its floor
    slab (excluding the cell floor outside) to `height_above_rim` above its rim."""
    container = loaded.scenario.workcell.bin
    X_WI, half = container_interior(container)
    margin = config.work_volume_margin
    lower = np.array([-half[0] - margin, -half[1] - margin, -container.floor_thickness / 2])
    upper = np.array([half[0] + margin, half[1] + margin, 2 * half[2] + config.height_above_rim])
    return WorkVolume(X_WV=X_WI, lower=lower, upper=upper)


def bin_wall_solids(scene) -> typing.List[Solid]:
    """The bin's wall slabs (not its floor), as solids of the bin body."""
    plant = scene.plant
    bin_body = plant.GetBodyByName("bin")
    return [solid for solid in collision_solids(plant, scene.scene_graph, [bin_body])
            if "wall" in solid.name]


def fixed_body_poses(plant) -> typing.List[RigidTransform]:
    context = plant.CreateDefaultContext()
    return [plant.EvalBodyPoseInWorld(context, plant.get_body(index))
            for index in _all_body_indices(plant)]


def _all_body_indices(plant):
    from pydrake.multibody.tree import BodyIndex
    return [BodyIndex(i) for i in range(plant.num_bodies())]
