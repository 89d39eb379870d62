"""Demonstrations made in the simulated cell: kinesthetic teaching by teleoperation.

`teleop_commander` lets the user drive the tool with Meshcat's pose sliders (or the
keyboard keys bound to them); differential inverse kinematics turns the tool pose
into joint positions for the station, and the run's tool trajectory is recorded as a
`Demonstration`. `cell_demo_geometry` reads the cell of a scenario into the
`DemoGeometry` that shapes synthetic demonstrations and plots.
"""

import typing

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (DifferentialInverseKinematicsIntegrator,
                                                  DifferentialInverseKinematicsParameters)
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import (SharedPointerSystem,
                                        StateInterpolatorWithDiscreteDerivative)
from pydrake.visualization import MeshcatPoseSliders

from ramo_drake.cell.scene import container_interior
from ramo_drake.cell.simulation import SimulationRun, build_simulation
from ramo_drake.cell.station import Station, make_robot_plant
from ramo_drake.config.scenario import LoadedScenario
from ramo_drake.learning.synthetic_demos import DemoGeometry

# Tool-pose commands are integrated into joint positions at this period (s).
TELEOP_PERIOD = 0.01


def home_tool_pose(loaded: LoadedScenario) -> RigidTransform:
    """X_WT with the arm at its home configuration."""
    plant = make_robot_plant(loaded)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.radians(loaded.scenario.robot.home_q_deg))
    return plant.GetFrameByName(loaded.scenario.robot.tool_frame).CalcPoseInWorld(context)


def cell_demo_geometry(loaded: LoadedScenario, drop_height: float = 0.27) -> DemoGeometry:
    """The scenario's cell as `DemoGeometry`, to the millimetre: its bin and box,
    approaches starting at the home tool position, departs ending `drop_height`
    above the centre of the box's rim."""
    workcell = loaded.scenario.workcell
    X_WB, bin_half = container_interior(workcell.bin)
    X_WX, box_half = container_interior(workcell.box)
    def point(p) -> tuple:  # to the millimetre: demonstrations are no finer
        return tuple(float(x) for x in np.round(p, 3))

    return DemoGeometry(
        bin_floor_center=point(X_WB.translation()),
        bin_interior_size=point(2 * bin_half),
        box_floor_center=point(X_WX.translation()),
        box_interior_size=point(2 * box_half),
        approach_start=point(home_tool_pose(loaded).translation()),
        drop_point=point(X_WX.translation() + [0, 0, 2 * box_half[2] + drop_height]))


def teleop_commander(loaded: LoadedScenario) -> typing.Callable:
    """A commander (see `ramo_drake.cell.simulation`) that drives the tool from Meshcat.

    Sliders x, y, z (m) and roll, pitch, yaw (rad) start at the home tool pose; keys
    Q/E, A/D, S/W move x, y, z and J/L, K/I, U/O turn roll, pitch, yaw. The arm
    follows through differential IK within its joint position and velocity limits.
    """

    def add(builder: DiagramBuilder, station: Station,
            meshcat: typing.Optional[Meshcat]) -> OutputPort:
        if meshcat is None:
            raise ValueError("teleoperation needs a Meshcat")
        X_WT_home = home_tool_pose(loaded)
        p = X_WT_home.translation()
        sliders = builder.AddNamedSystem("tool_pose_sliders", MeshcatPoseSliders(
            meshcat, initial_pose=X_WT_home,
            lower_limit=[-np.pi, -np.pi, -np.pi, p[0] - 0.6, p[1] - 0.6, 0.02],
            upper_limit=[np.pi, np.pi, np.pi, p[0] + 0.6, p[1] + 0.6, 1.0],
            step=[0.01, 0.01, 0.01, 0.005, 0.005, 0.005]))

        robot_plant = make_robot_plant(loaded)
        builder.AddNamedSystem("teleop_robot_plant_owner", SharedPointerSystem(robot_plant))
        parameters = DifferentialInverseKinematicsParameters(
            robot_plant.num_positions(), robot_plant.num_velocities())
        parameters.set_joint_position_limits(
            (robot_plant.GetPositionLowerLimits(), robot_plant.GetPositionUpperLimits()))
        speed = 0.5 * robot_plant.GetVelocityUpperLimits()  # leave margin to the PD loop
        parameters.set_joint_velocity_limits((-speed, speed))
        parameters.set_nominal_joint_position(np.radians(loaded.scenario.robot.home_q_deg))
        diff_ik = builder.AddNamedSystem("differential_ik", DifferentialInverseKinematicsIntegrator(
            robot_plant, robot_plant.GetFrameByName(loaded.scenario.robot.tool_frame),
            TELEOP_PERIOD, parameters, log_only_when_result_state_changes=False))
        builder.Connect(sliders.get_output_port(), diff_ik.GetInputPort("X_AE_desired"))
        builder.Connect(station.diagram.GetOutputPort("robot_state"),
                        diff_ik.GetInputPort("robot_state"))
        to_state = builder.AddNamedSystem(
            "desired_state_from_position",
            StateInterpolatorWithDiscreteDerivative(
                robot_plant.num_positions(), TELEOP_PERIOD, suppress_initial_transient=True))
        builder.Connect(diff_ik.GetOutputPort("joint_positions"), to_state.get_input_port())
        return to_state.get_output_port()

    return add


STOP_BUTTON = "Stop and save demonstration"


def teleoperate(loaded: LoadedScenario, meshcat: Meshcat, max_duration: float,
                record_period: float = 0.01) -> SimulationRun:
    """Runs the cell in real time under `teleop_commander` until the user presses the
    Meshcat button STOP_BUTTON or `max_duration` simulated seconds pass.

    Returns the `SimulationRun`; its `recorded_demonstration()` is the taught motion.
    """
    run = build_simulation(loaded, meshcat=meshcat, commander=teleop_commander(loaded),
                           record_tool_period=record_period)
    meshcat.AddButton(STOP_BUTTON)
    try:
        run.simulator.Initialize()
        time = run.simulator.get_context().get_time
        while time() < max_duration and meshcat.GetButtonClicks(STOP_BUTTON) == 0:
            run.advance_to(min(time() + 0.1, max_duration))
    finally:
        meshcat.DeleteButton(STOP_BUTTON)
    return run
