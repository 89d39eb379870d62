"""The program of a learned motion (`learned_program`): the QP over
v = [qdot, sdot, chidot, fdot, alphadot] that an approach or a depart solves every
tick, its rows declared once (the module docstring of `ramo_drake.control.controller`
lists them); per tick only their numbers change (`learned_motion`)."""

import typing

import numpy as np

from ramo_drake.cell.kinematics import RobotKinematics
from ramo_drake.config.controller import ControllerConfig
from ramo_drake.control.task import CompiledTask
from ramo_drake.control.task_spec import TaskSpec

VARIABLES = ("qdot", "sdot", "chidot", "fdot", "alphadot")
LIMIT_DAMPERS = ("feature_limits", "chi_limits", "joint_limits", "path_end")


def learned_program(motion: str, n_components: int, config: ControllerConfig,
                    kin: RobotKinematics, num_tool_spheres: int) -> CompiledTask:
    """The compiled program of `motion` ("approach" or "depart") for a motion model of
    `n_components` latent variables. Each row group names the variables its Jacobian
    depends on (the QP's sparsity); the rows whose Jacobian is constant (prior, path
    speed) get it here once, and per tick only their values."""
    c = config
    k = n_components
    nq = kin.plant.num_positions()
    spec = TaskSpec({"qdot": nq, "sdot": 1, "chidot": k, "fdot": 2, "alphadot": 1})
    spec.add_soft_equality("position", 3, c.tracking_weight, c.tracking_gain,
                           columns=("qdot", "sdot", "chidot"))
    spec.add_soft_equality("orientation", 3, c.orientation_weight, c.tracking_gain,
                           columns=("qdot", "sdot", "fdot", "alphadot"))
    spec.add_soft_equality("endpoint", 3, c.endpoint_weight, c.endpoint_gain,
                           columns=("chidot", "fdot"))
    spec.add_soft_equality("preferred", 2, c.preferred_weight, 1.0, columns=("fdot",))
    spec.add_soft_equality("prior", k, c.prior_weight, 1.0, columns=("chidot",))
    spec.add_soft_equality("speed", 1, c.speed_weight, 1.0, columns=("sdot",))
    spec.add_limit_damper("feature_limits", "fdot", c.limit_gain)
    spec.add_limit_damper("chi_limits", "chidot", c.limit_gain)
    spec.add_limit_damper("joint_limits", "qdot", c.limit_gain)
    spec.add_limit_damper("path_end", "sdot", c.limit_gain)
    # Virtual tools are predictions: a soft damper, which also pushes the predicted
    # path out of clutter that appears on it. The arm's own clearance is hard.
    spec.add_soft_inequality("tool_clearance", len(c.lookahead) * num_tool_spheres,
                             c.virtual_tool_weight, c.damper_gain, columns=("sdot", "chidot"))
    if motion == "depart":  # its end at the drop point, the item on the cup clear
        spec.add_soft_equality("drop", 3, c.drop_weight, c.endpoint_gain, columns=("chidot",))
        spec.add_soft_inequality("held_clearance", len(c.lookahead), c.held_item_weight,
                                 c.damper_gain, columns=("sdot", "chidot"))
    spec.add_hard_inequality("robot_clearance", kin.num_spheres, c.damper_gain,
                             columns=("qdot",))
    # The tool at the grasp pose itself (lip on the surface) must be clear of the
    # clutter: its crowding is pulled to zero, sliding the grasp point out from
    # under clutter.
    spec.add_soft_equality("grasp_clearance", num_tool_spheres, c.grasp_clearance_weight,
                           c.damper_gain, columns=("fdot",))
    spec.add_monitor("end_reached", 1.0, "below")
    # The features move only while approaching.
    feature_speed = 2.0 if motion == "approach" else 0.0
    spec.set_variable_limits("qdot", -kin.v_upper, kin.v_upper)
    spec.set_variable_limits("sdot", [0.0], [3 * c.nominal_sdot])
    spec.set_variable_limits("fdot", [-feature_speed] * 2, [feature_speed] * 2)
    spec.set_variable_limits("alphadot", [-feature_speed], [feature_speed])
    task = spec.compile(solver=c.qp_solver)

    def constant_rows(name: str, group: str, blocks: typing.Sequence) -> None:
        J = np.zeros((sum(len(b) for b in blocks), task.nv))
        J[:, task.slice(group)] = np.vstack(blocks)
        task.set_row(name, J, np.zeros(len(J)))

    constant_rows("prior", "chidot", [np.eye(k)])
    constant_rows("speed", "sdot", [[[1.0]]])
    return task
