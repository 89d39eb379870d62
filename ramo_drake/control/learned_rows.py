"""One tick's numbers written into a learned motion's program (`LearnedRows`): the
rows of the controller's module docstring, in place where the compiled program keeps
them (`CompiledTask.row`), from the motion model's pass, the kinematics and the
distance field of the tick."""

import typing

import numpy as np
from pydrake.math import RigidTransform

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.catalog import ObjectCatalog
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.damper_rows import arm_damper_rows, tool_damper_rows
from ramo_drake.control.depart_plan import DEPART_END_AXIS, SwingProgress, spun_down
from ramo_drake.control.learned_program import LIMIT_DAMPERS, VARIABLES
from ramo_drake.control.memory import ControllerMemory
from ramo_drake.control.task import CompiledTask
from ramo_drake.geometry.distance import Sphere, crowding, sphere_arrays
from ramo_drake.geometry.rotations import log_rotation, skew
from ramo_drake.geometry.signed_distance import shape_clearance, shape_seeds

# Crowding (m^2, see `distance.crowding`) of a few points a centimetre deep: the unit
# of the grasp-clearance rows.
CROWDING_SCALE = 0.03
_EYE2 = np.eye(2)


class LearnedRows:
    """Writes a tick's rows into the programs of the learned motions (`tasks`, by
    motion name), each method a group of rows of the motion in `memory.phase`."""

    def __init__(self, kin: RobotKinematics, config: ControllerConfig, catalog: ObjectCatalog,
                 tool_spheres: typing.Sequence[Sphere],
                 tasks: typing.Mapping[str, CompiledTask], swing: SwingProgress):
        self._kin = kin
        self._config = config
        self._catalog = catalog
        self._swing = swing
        self._tool_centers_T, self._tool_radii = sphere_arrays(list(tool_spheres))
        self._num_tool_spheres = len(tool_spheres)
        # Where to look for the cloud points nearest to a held item, per catalog type.
        self._held_seeds = {name: shape_seeds(object_type.shape)
                            for name, object_type in catalog.types.items()}
        self.slices = {name: {group: task.slice(group) for group in VARIABLES}
                       for name, task in tasks.items()}
        # Each tick writes its rows' numbers where the program keeps them.
        self._rows = {name: {row: task.row(row) for row in task.row_names()}
                      for name, task in tasks.items()}
        self._dampers = {name: {limits: task.limit_damper(limits) for limits in LIMIT_DAMPERS}
                         for name, task in tasks.items()}
        # The radii of the spheres a tick queries: those of n distinct virtual tools, the
        # arm's, and (approaching) the tool's at the grasp pose; and which distinct tool
        # each of the look-ahead values has (they repeat the last one where clamped at 1).
        tools = len(config.lookahead)
        self._query_radii = {
            (n, grasp): np.concatenate([np.tile(self._tool_radii, n), kin.sphere_radii]
                                       + ([self._tool_radii] if grasp else []))
            for n in range(1, tools + 1) for grasp in (False, True)}
        self._distinct_tool = {n: np.minimum(np.arange(tools), n - 1)
                               for n in range(1, tools + 1)}
        self.q_lower, self.q_upper = kin.limits_within(config.joint_limit_margin_deg)

    def grasp_tool_centers(self, p_grasp: np.ndarray, R_end: np.ndarray) -> np.ndarray:
        """(n, 3) the tool's sphere centres at the grasp pose."""
        return p_grasp + self._tool_centers_T @ R_end.T

    def grasp_clearance(self, memory: ControllerMemory, d_grasp: np.ndarray,
                        grasp_centers: np.ndarray, dp_df: np.ndarray) -> None:
        """The tool at the grasp pose clear of the clutter: its crowding (only where a
        point is nearer than the grasp clearance) pulled to zero by the features."""
        c = self._config
        sl = self.slices[memory.phase]
        J, e = self._rows[memory.phase]["grasp_clearance"]
        if d_grasp.min() < c.grasp_clearance:
            crowd, grad = crowding(memory.field, grasp_centers,
                                   self._tool_radii + c.grasp_clearance)
            J[:, sl["fdot"]] = (grad @ dp_df) / CROWDING_SCALE
            e[:] = crowd / CROWDING_SCALE
        else:
            J[:] = 0.0
            e[:] = 0.0

    def tracking(self, memory: ControllerMemory, X_WT: RigidTransform, tracking_error: np.ndarray,
                 df: np.ndarray, W: np.ndarray, turn) -> None:
        """Rows 1 and 1b: the tool's position tracks f(s, chi), its orientation R(s);
        R_end turns with the surface normal (features) and with alpha about the cup
        axis. `turn` holds the turn a that R(s) follows, R_end's z axis, dz/dfeatures
        and R(s) (n, 3, 3) at s first (`LearnedMotions.end_orientation`)."""
        s = memory.s
        a, z_end, dz_df, R_path = turn
        rows, sl = self._rows[memory.phase], self.slices[memory.phase]
        J_WT = self._kin.tool_jacobian()
        J, e = rows["position"]
        J[:, sl["qdot"]] = J_WT[3:]
        J[:, sl["sdot"]] = -df[0][:, None]
        J[:, sl["chidot"]] = -W[0]
        e[:] = tracking_error

        J, e = rows["orientation"]
        J[:, sl["qdot"]] = J_WT[:3]
        if memory.phase == "approach" or memory.alpha == 0.0:
            J[:, sl["sdot"]] = -a[:, None]
        else:  # dR/ds: the spin's rate about the vertical, then the turn, spun
            sigma, dsigma = self._swing(s)
            J[:, sl["sdot"]] = -(dsigma * memory.alpha * DEPART_END_AXIS
                                 + spun_down(sigma * memory.alpha) @ a)[:, None]
        J[:, sl["fdot"]] = -s * (skew(z_end) @ dz_df)  # z_end x dz/df
        J[:, sl["alphadot"]] = -s * z_end[:, None]
        e[:] = log_rotation(X_WT.rotation().matrix() @ R_path[0].T)

    def end(self, memory: ControllerMemory, f: np.ndarray, W: np.ndarray, X_WO: RigidTransform,
            z_end: np.ndarray, dz_df: np.ndarray):
        """Row 2: the end on the augmented surface (approach), or the start pinned and
        the end at the drop point (depart). Returns the endpoint row's error and, when
        approaching, the grasp point P(f) in W with dP/df (else None)."""
        rows, sl = self._rows[memory.phase], self.slices[memory.phase]
        J, e_end = rows["endpoint"]
        J[:, sl["chidot"]] = W[1]
        if memory.phase == "approach":
            # The grasp point and its point on the augmented surface P + m n = P - m z_end.
            surface = memory.surface
            p_grasp = X_WO.multiply(surface.point(memory.features))
            dp_df = X_WO.rotation().matrix() @ surface.point_jacobian(memory.features)
            m = self._config.approach_margin
            J[:, sl["fdot"]] = m * dz_df - dp_df
            e_end[:] = f[1] - p_grasp + m * z_end
            return e_end, (p_grasp, dp_df)
        e_end[:] = f[1] - memory.p_pick
        J, e = rows["drop"]
        if np.all(np.isfinite(memory.p_drop)):
            J[:, sl["chidot"]] = W[-1]
            e[:] = f[-1] - memory.p_drop
        else:
            J[:] = 0.0
            e[:] = 0.0
        return e_end, None

    def limits(self, memory: ControllerMemory) -> float:
        """Rows 3, 4 and 6: the grasp's limits and preferred point (approach only: the
        features are fixed else), the latent prior, the joint limits and the path speed.
        While the features initialise, the arm is frozen: its limit dampers' e = 0 hold
        qdot at 0, and s is not pulled along. Returns 0 then, else 1."""
        c = self._config
        rows, sl = self._rows[memory.phase], self.slices[memory.phase]
        dampers = self._dampers[memory.phase]
        if memory.phase == "approach":
            surface = memory.surface
            J, e = rows["preferred"]
            weight = surface.preferred_weight
            J[:, sl["fdot"]] = weight * _EYE2
            e[:] = weight * (memory.features - memory.preferred)
            lower, upper = dampers["feature_limits"]
            np.subtract(memory.features, surface.lower, out=lower)  # inf: no limit
            np.subtract(surface.upper, memory.features, out=upper)
        rows["prior"][1][:] = memory.chi
        lower, upper = dampers["chi_limits"]
        np.add(c.chi_limit, memory.chi, out=lower)
        np.subtract(c.chi_limit, memory.chi, out=upper)
        moving = 0.0 if memory.tick < c.init_ticks else 1.0
        lower, upper = dampers["joint_limits"]
        np.multiply(moving, memory.q - self.q_lower, out=lower)
        np.multiply(moving, self.q_upper - memory.q, out=upper)
        rows["speed"][1][0] = -c.nominal_sdot * moving
        dampers["path_end"][1][0] = 1.0 - memory.s
        return moving

    def clearance(self, memory: ControllerMemory, ahead, distinct: int,
                  grasp_centers: np.ndarray) -> typing.Tuple[float, np.ndarray]:
        """Dampers d_i - d_safe >= 0 for the virtual tools and the arm's spheres.

        `ahead` holds f, df/ds, W = df/dchi and R at the look-ahead values of s, of
        which the first `distinct` differ: the look-ahead values clamped at s = 1
        repeat the last virtual tool, which is queried once and its clearances copied
        (the same program, fewer queries near the end of a motion). Returns the
        smallest of the clearances, and the clearances of the tool's spheres at
        `grasp_centers` (one k-d tree query answers all)."""
        c = self._config
        rows, sl = self._rows[memory.phase], self.slices[memory.phase]
        field = memory.field
        f_ahead, df_ahead, W_ahead, R_ahead = ahead
        tool = self._distinct_tool[distinct]
        # (distinct tools, spheres, 3): f(s_i) + R(s_i) offset.
        centers = (f_ahead[:distinct, None, :]
                   + (R_ahead[:distinct] @ self._tool_centers_T.T).transpose(0, 2, 1))
        centers_arm, _, J_arm = self._kin.sphere_kinematics()
        n_tools = centers.shape[0] * centers.shape[1]
        n_robot = n_tools + len(centers_arm)
        d_all, grad_all, _ = field.query(
            np.concatenate([centers.reshape(-1, 3), centers_arm, grasp_centers]),
            self._query_radii[distinct, len(grasp_centers) > 0],
            max_distance=c.damper_influence_distance)
        J, e = rows["tool_clearance"]
        tool_damper_rows(grad_all, d_all, tool, self._num_tool_spheres, df_ahead, W_ahead,
                          c.tool_clearance, J[:, sl["sdot"].start], J[:, sl["chidot"]], e)
        if memory.phase == "depart":  # the held item at each virtual tool's pose
            J, e = rows["held_clearance"]
            if memory.held_type:
                R_X, p_X = memory.X_TO.rotation().matrix(), memory.X_TO.translation()
                d_held, grad_held = shape_clearance(
                    field, R_ahead[:distinct] @ R_X, f_ahead[:distinct] + R_ahead[:distinct] @ p_X,
                    self._catalog.types[memory.held_type].shape,
                    self._held_seeds[memory.held_type], max_distance=c.damper_influence_distance)
                tool_damper_rows(grad_held, d_held, tool, 1, df_ahead, W_ahead,
                                  c.tool_clearance, J[:, sl["sdot"].start], J[:, sl["chidot"]], e)
            else:  # nothing on the cup: the rows stay inactive
                J[:] = 0.0
                e[:] = np.inf
        J, e = rows["robot_clearance"]
        arm_damper_rows(grad_all[n_tools:n_robot], d_all[n_tools:n_robot], J_arm,
                         c.robot_clearance, J[:, sl["qdot"]], e)
        return float(d_all[:n_robot].min(initial=np.inf)), d_all[n_robot:]
