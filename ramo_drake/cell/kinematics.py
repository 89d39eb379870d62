"""What the controller needs of the arm each tick: the tool pose and Jacobian, and
spheres covering the arm's links with their positions and Jacobians.

`RobotKinematics` owns a robot-only plant (arm and tool, with their collision
geometry) and one Context for it, so the kinematics cache is shared by all queries
after one `set_positions`. The link spheres are derived once from the plant's own
collision shapes (cylinders become rows of spheres, spheres stay spheres), so they
follow whatever robot model the scenario names.

The spheres' Jacobians come from the tool's spatial Jacobian, shifted to each centre
c: a joint moves the whole subtree below it rigidly, so its column of c's
translational Jacobian is ``v_T + w_T x (c - p_T)`` for the joints that move c (and 0
for the others), as long as every joint that moves a link also moves the tool (an
arm with the tool at its end). One Drake Jacobian and one compiled loop (`jit`) then
give the Jacobians of all spheres, instead of one Drake call per link.
"""

import dataclasses as dc
import typing

import numpy as np
from pydrake.geometry import Box, Capsule, Cylinder, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.systems.framework import Context, DiagramBuilder

from ramo_drake.cell.scene import add_robot, tool_model_source
from ramo_drake.cell.tool import read_tool_geometry
from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.geometry.jit import kernel


@dc.dataclass(frozen=True)
class LinkSpheres:
    """Spheres fixed to one body: centres (3, n) in the body frame, radii (n,)."""

    frame: Frame
    centers_B: np.ndarray
    radii: np.ndarray


class RobotKinematics:
    """Tool pose, tool Jacobian and link-sphere kinematics of the arm."""

    def __init__(self, loaded: LoadedScenario):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        robot, tool, tool_frame = add_robot(plant, loaded)
        plant.Finalize()
        self._diagram = builder.Build()  # owns plant and scene graph
        self._scene_graph = scene_graph
        self._geometry_context = None  # a Context of the diagram (`arm_distances`)
        self.plant: MultibodyPlant = plant
        self.tool_frame: Frame = tool_frame
        # The tool's cylinders in T, the cup first (the suction cup's size and the
        # virtual tools come from them).
        self.tool = read_tool_geometry(plant, scene_graph, tool_frame, tool_model_source(loaded))
        self.home_q = np.radians(loaded.scenario.robot.home_q_deg)
        self.q_lower = plant.GetPositionLowerLimits()
        self.q_upper = plant.GetPositionUpperLimits()
        self.v_upper = plant.GetVelocityUpperLimits()
        self._context = plant.CreateDefaultContext()
        # Of the current positions (`set_positions` forgets them).
        self._X_WT: typing.Optional[RigidTransform] = None
        self._J_WT: typing.Optional[np.ndarray] = None
        self.links = _link_spheres(plant, scene_graph, [robot, tool])
        self.num_spheres = sum(len(link.radii) for link in self.links)
        # Per sphere: its link (index into `links`), centre in the link frame, radius,
        # and which of the q's move it.
        self._sphere_link = np.concatenate(
            [np.full(len(link.radii), i) for i, link in enumerate(self.links)]).astype(np.intp)
        self._centers_B = np.ascontiguousarray(
            np.concatenate([link.centers_B.T for link in self.links]))
        self._radii = np.concatenate([link.radii for link in self.links])
        self._radii.setflags(write=False)
        # (n,) whether each sphere is on one of the arm's links (not on the tool).
        self.on_arm = np.array([link.frame.body().model_instance() == robot
                                for link in self.links])[self._sphere_link]
        self.on_arm.setflags(write=False)
        self._arm_geometries = {geometry for index in plant.GetBodyIndices(robot)
                                for geometry in plant.GetCollisionGeometriesForBody(
                                    plant.get_body(index))}
        self._moved_by = _moved_by(plant, [link.frame.body() for link in self.links],
                                   tool_frame.body())[self._sphere_link]
        # The shoulder (second joint's origin) and how far the tool frame can be from
        # it: the distance with the arm stretched (all joints at 0).
        stretched = plant.CreateDefaultContext()
        plant.SetPositions(stretched, np.zeros(plant.num_positions()))
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(robot)
                  if plant.get_joint(j).num_positions() == 1]
        shoulder_frame = joints[1].frame_on_child() if len(joints) > 1 else plant.world_frame()
        self.shoulder = shoulder_frame.CalcPoseInWorld(stretched).translation()
        self.reach = float(np.linalg.norm(
            tool_frame.CalcPoseInWorld(stretched).translation() - self.shoulder))

    def limits_within(self, margin_deg: float) -> typing.Tuple[np.ndarray, np.ndarray]:
        """The joints' position limits shrunk by `margin_deg` at each end (the room the
        controllers' limit rows keep), as (lower, upper); refused where the margin
        leaves a joint no range."""
        margin = np.radians(margin_deg)
        lower, upper = self.q_lower + margin, self.q_upper - margin
        if np.any(lower > upper):
            raise ValueError(f"joint limit margin {margin_deg} deg: larger than half a "
                             "joint's range")
        return lower, upper

    @property
    def sphere_radii(self) -> np.ndarray:
        """(n,) the radii of the spheres on the links, in `sphere_kinematics` order."""
        return self._radii

    def set_positions(self, q: np.ndarray) -> None:
        self.plant.SetPositions(self._context, q)
        self._X_WT = self._J_WT = None

    def tool_pose(self) -> RigidTransform:
        """X_WT of the current positions, computed once per `set_positions`."""
        if self._X_WT is None:
            self._X_WT = self.tool_frame.CalcPoseInWorld(self._context)
        return self._X_WT

    def tool_jacobian(self) -> np.ndarray:
        """(6, nq) spatial velocity Jacobian of T in W: rows [w; v]. Computed once per
        `set_positions` (read-only)."""
        if self._J_WT is None:
            self._J_WT = self.plant.CalcJacobianSpatialVelocity(
                self._context, JacobianWrtVariable.kQDot, self.tool_frame, np.zeros(3),
                self.plant.world_frame(), self.plant.world_frame())
            self._J_WT.setflags(write=False)
        return self._J_WT

    def sphere_kinematics(self) -> typing.Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres (n, 3) in W, radii (n,; read-only) and translational Jacobians
        (n, 3, nq)."""
        X_WB = np.array([link.frame.CalcPoseInWorld(self._context).GetAsMatrix34()
                         for link in self.links])
        centers, J = _sphere_kinematics(X_WB, self._sphere_link, self._centers_B,
                                        self.tool_jacobian(), self.tool_pose().translation(),
                                        self._moved_by)
        return centers, self._radii, J


    def sphere_centers(self, context: typing.Optional[Context] = None) -> np.ndarray:
        """Centres (n, 3) in W of the spheres at the current positions (or at those of
        `context`, a Context of `plant`), without their Jacobians: what a validity
        check needs."""
        context = self._context if context is None else context
        X_WB = np.array([link.frame.CalcPoseInWorld(context).GetAsMatrix34()
                         for link in self.links])
        return _sphere_centers(X_WB, self._sphere_link, self._centers_B)


    def arm_distances(self, q: np.ndarray, points_W: np.ndarray, threshold: float
                      ) -> np.ndarray:
        """(n,) the exact signed distance (m) of each point to the arm's links' collision
        geometry (the tool's left out) at positions `q`, `threshold` where farther: the
        spheres over-cover a link (a short cylinder's end spheres reach out beyond its
        caps), this does not. A Drake point query per point: for a few points."""
        if self._geometry_context is None:
            self._geometry_context = self._diagram.CreateDefaultContext()
        plant_context = self.plant.GetMyMutableContextFromRoot(self._geometry_context)
        self.plant.SetPositions(plant_context, np.asarray(q, dtype=float))
        query = self._scene_graph.get_query_output_port().Eval(
            self._scene_graph.GetMyContextFromRoot(self._geometry_context))
        distances = np.full(len(points_W), float(threshold))
        for i, p in enumerate(np.asarray(points_W, dtype=float)):
            for found in query.ComputeSignedDistanceToPoint(p, threshold):
                if found.id_G in self._arm_geometries:
                    distances[i] = min(distances[i], found.distance)
        return distances


@kernel
def _sphere_centers(X_WB: np.ndarray, link: np.ndarray, centers_B: np.ndarray) -> np.ndarray:
    """Centres (n, 3) in W of the spheres at `centers_B` (n, 3) on the links `link`
    (n,) with poses X_WB (links, 3, 4)."""
    centers = np.empty((link.shape[0], 3))
    for i in range(link.shape[0]):
        X, b = X_WB[link[i]], centers_B[i]
        for k in range(3):
            centers[i, k] = X[k, 0] * b[0] + X[k, 1] * b[1] + X[k, 2] * b[2] + X[k, 3]
    return centers


@kernel
def _sphere_kinematics(X_WB: np.ndarray, link: np.ndarray, centers_B: np.ndarray,
                       J_WT: np.ndarray, p_WT: np.ndarray, moved_by: np.ndarray
                       ) -> typing.Tuple[np.ndarray, np.ndarray]:
    """Centres c (n, 3) in W of the spheres at `centers_B` (n, 3) on the links
    `link` (n,) with poses X_WB (links, 3, 4), and their translational Jacobians
    (n, 3, nq): the tool's J_WT (6, nq) shifted to c, v_T + w_T x (c - p_WT), in the
    columns of the joints that move c (`moved_by` (n, nq) 1.0) and 0 in the others."""
    n, nq = link.shape[0], J_WT.shape[1]
    centers = np.empty((n, 3))
    J = np.zeros((n, 3, nq))
    for i in range(n):
        X, b = X_WB[link[i]], centers_B[i]
        for k in range(3):
            centers[i, k] = X[k, 0] * b[0] + X[k, 1] * b[1] + X[k, 2] * b[2] + X[k, 3]
        rx, ry, rz = centers[i, 0] - p_WT[0], centers[i, 1] - p_WT[1], centers[i, 2] - p_WT[2]
        for j in range(nq):
            if moved_by[i, j] != 0.0:
                wx, wy, wz = J_WT[0, j], J_WT[1, j], J_WT[2, j]
                J[i, 0, j] = J_WT[3, j] + wy * rz - wz * ry
                J[i, 1, j] = J_WT[4, j] + wz * rx - wx * rz
                J[i, 2, j] = J_WT[5, j] + wx * ry - wy * rx
    return centers, J


def _moved_by(plant: MultibodyPlant, bodies, tool_body) -> np.ndarray:
    """(len(bodies), nq) 1.0 where q_j moves the body (the joint is between it and the
    world), else 0.0. Refuses a body moved by a joint that does not move the tool:
    its Jacobian would not be a shift of the tool's."""
    moved = np.zeros((len(bodies), plant.num_positions()))
    tool_moved = np.zeros(plant.num_positions(), dtype=bool)
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_positions() == 0:
            continue
        affected = set(plant.GetBodiesKinematicallyAffectedBy([index]))
        q = slice(joint.position_start(), joint.position_start() + joint.num_positions())
        tool_moved[q] = tool_body.index() in affected
        for i, body in enumerate(bodies):
            if body.index() in affected:
                moved[i, q] = 1.0
    stray = moved.astype(bool) & ~tool_moved
    if stray.any():
        name = bodies[int(np.nonzero(stray.any(axis=1))[0][0])].name()
        raise RamoInputError(
            f"robot model: link {name!r} is moved by a joint that does not move the tool; "
            f"the clearance checks expect an arm with the tool at its end")
    return moved


def _link_spheres(plant, scene_graph, instances) -> typing.List[LinkSpheres]:
    inspector = scene_graph.model_inspector()
    links = []
    for instance in instances:
        for index in plant.GetBodyIndices(instance):
            body = plant.get_body(index)
            centers, radii = [], []
            for geometry in plant.GetCollisionGeometriesForBody(body):
                X_BG = inspector.GetPoseInFrame(geometry)
                c, r = _spheres_of(inspector.GetShape(geometry))
                centers.append(X_BG.multiply(c))
                radii.append(r)
            if centers:
                links.append(LinkSpheres(frame=body.body_frame(),
                                         centers_B=np.concatenate(centers, axis=1),
                                         radii=np.concatenate(radii)))
    return links


def _spheres_of(shape) -> typing.Tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (3, n) in the shape frame, radii) that cover a shape."""
    if isinstance(shape, Sphere):
        return np.zeros((3, 1)), np.array([shape.radius()])
    if isinstance(shape, (Cylinder, Capsule)):
        r, length = shape.radius(), shape.length()
        # Centres at most 2 r apart along the axis, ends included: a sphere of radius
        # hypot(r, gap / 2) <= r sqrt(2) then covers its slice of a cylinder (r itself
        # for a capsule).
        n = int(np.ceil(length / (2 * r))) + 1
        z = np.linspace(-length / 2, length / 2, n)
        gap = length / (n - 1)
        radius = r if isinstance(shape, Capsule) else float(np.hypot(r, gap / 2))
        return np.vstack([np.zeros((2, n)), z]), np.full(n, radius)
    if isinstance(shape, Box):
        size = np.array([shape.width(), shape.depth(), shape.height()])
        return np.zeros((3, 1)), np.array([np.linalg.norm(size) / 2])
    raise RamoInputError(
        f"robot model: collision shape {type(shape).__name__} is not supported for "
        f"clearance checks; use spheres, cylinders, capsules or boxes")
