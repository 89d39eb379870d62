"""Meshcat drawing of what the reactive controller thinks: the predicted trajectory,
the virtual tools along it (yellow) and the allowable surface of the target (green),
live and in the replay.

Everything is drawn as objects created once and then moved or shown/hidden with
`SetTransform`/`SetProperty` stamped with the simulation time, which Meshcat's
recording keeps; so the replay shows the trajectory and the grasp point evolving.
"""

import typing

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from ramo_drake.control.controller import ReactiveController
from ramo_drake.control.memory import ControllerStatus
from ramo_drake.geometry.grasp_surface import GraspSurface, augmented_point

PREFIX = "/ramo"
TRAJECTORY_COLOR = Rgba(1.0, 0.45, 0.0, 1.0)
VIRTUAL_TOOL_COLOR = Rgba(1.0, 0.9, 0.1, 0.35)
SURFACE_COLOR = Rgba(0.1, 0.8, 0.2, 0.6)
FAR_AWAY = RigidTransform([0.0, 0.0, -100.0])


class ControllerVisualizer(LeafSystem):
    """Draws a `ReactiveController`'s trajectory (as its `TrajectoryGenerator` predicts
    it), virtual tools and target surface.

    .. pydrake_system::

        name: controller_visualizer
        input_ports:
        - trajectory_W
        - virtual_tools_W
        - X_WO
        - grasp_surface
        - status

    Connect the generator's ``trajectory_W``, the controller's outputs of the same
    names and the target pose.
    """

    def __init__(self, meshcat: Meshcat, controller: ReactiveController,
                 publish_period: float = 0.05, trajectory_samples: int = 25):
        super().__init__()
        self.set_name("controller_visualizer")
        self._meshcat = meshcat
        self._margin = controller.config.approach_margin
        self._samples = trajectory_samples
        self.trajectory_input = self.DeclareAbstractInputPort(
            "trajectory_W", Value(np.zeros((3, 0))))
        self.virtual_tools_input = self.DeclareAbstractInputPort(
            "virtual_tools_W", controller.virtual_tools_output.Allocate())
        self.X_WO_input = self.DeclareAbstractInputPort(
            "X_WO", controller.X_WO_input.Allocate())
        self.grasp_surface_input = self.DeclareAbstractInputPort(
            "grasp_surface", controller.grasp_surface_output.Allocate())
        self.status_input = self.DeclareAbstractInputPort("status",
                                                          controller.status_output.Allocate())
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        # What has been sent to Meshcat (a drawing cache, as Drake's own visualizers
        # keep): surface meshes by key, and how many virtual tools exist.
        self._drawn_surfaces: typing.Set[str] = set()
        self._tool_count = 0
        for i in range(trajectory_samples):
            meshcat.SetObject(f"{PREFIX}/trajectory/{i}", Sphere(0.004), TRAJECTORY_COLOR)

    def _publish(self, context: Context) -> EventStatus:
        t = context.get_time()
        status: ControllerStatus = self.status_input.Eval(context)
        self._draw_trajectory(self.trajectory_input.Eval(context), t)
        self._draw_virtual_tools(self.virtual_tools_input.Eval(context), t)
        self._draw_surface(status, self.grasp_surface_input.Eval(context),
                           self.X_WO_input.Eval(context), t)
        return EventStatus.Succeeded()

    def _draw_trajectory(self, trajectory: np.ndarray, t: float) -> None:
        shown = trajectory.shape[1] > 0
        if shown:
            index = np.linspace(0, trajectory.shape[1] - 1, self._samples).round().astype(int)
        for i in range(self._samples):
            X = RigidTransform(trajectory[:, index[i]]) if shown else FAR_AWAY
            self._meshcat.SetTransform(f"{PREFIX}/trajectory/{i}", X, t)

    def _draw_virtual_tools(self, tools, t: float) -> None:
        for i, (_, spheres) in enumerate(tools[self._tool_count:], start=self._tool_count):
            for j, sphere in enumerate(spheres):
                path = f"{PREFIX}/virtual_tools/{i}/{j}"
                self._meshcat.SetObject(path, Sphere(sphere.radius), VIRTUAL_TOOL_COLOR)
                self._meshcat.SetTransform(path, RigidTransform(sphere.center))
            self._tool_count = i + 1
        for i in range(self._tool_count):
            X = tools[i][0] if i < len(tools) else FAR_AWAY
            self._meshcat.SetTransform(f"{PREFIX}/virtual_tools/{i}", X, t)

    def _draw_surface(self, status: ControllerStatus, surface: typing.Optional[GraspSurface],
                      X_WO: RigidTransform, t: float) -> None:
        key = ""
        if surface is not None and status.phase in ("approach", "contact", "at_grasp"):
            key = f"surface_{id(surface)}"  # one surface object per approach
            if key not in self._drawn_surfaces:
                vertices, faces = surface_mesh(surface, self._margin)
                self._meshcat.SetTriangleMesh(f"{PREFIX}/surfaces/{key}", vertices, faces,
                                              SURFACE_COLOR)
                self._drawn_surfaces.add(key)
            self._meshcat.SetTransform(f"{PREFIX}/surfaces/{key}", X_WO, t)
        for drawn in self._drawn_surfaces:
            self._meshcat.SetProperty(f"{PREFIX}/surfaces/{drawn}", "visible", drawn == key, t)


def surface_mesh(surface: GraspSurface, margin: float, n: int = 24):
    """A triangle mesh (vertices (3, V), faces (3, F)) of the augmented surface
    P(f) + m n(f) over the feature limits, in the object frame."""
    lower = np.where(np.isfinite(surface.lower), surface.lower, -np.pi)
    upper = np.where(np.isfinite(surface.upper), surface.upper, np.pi)
    grid = [np.linspace(lo, hi, n) for lo, hi in zip(lower, upper)]
    vertices = np.array([augmented_point(surface, np.array([a, b]), margin)
                         for a in grid[0] for b in grid[1]]).T
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            v = i * n + j
            faces += [(v, v + n, v + 1), (v + 1, v + n, v + n + 1)]
    return vertices, np.array(faces, dtype=np.int32).T
