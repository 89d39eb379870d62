"""The hardware station: the simulated cell's hardware as one Diagram, built from a
scenario (`ramo_drake.application.commanders.MakeRamoStation` adds what commands the arm).

The station is the hardware side: plant and scene graph, the arm's PD-controlled
joints with gravity compensation (Drake's `InverseDynamics` on a robot-only plant),
depth cameras and Meshcat visualization. What commands the arm (a hold, a
teleoperation, the reactive controller) is connected to its `robot_desired_state`
input from outside, as with a real robot's driver.

.. pydrake_system::

    name: ramo_station
    input_ports:
    - robot_desired_state
    - applied_spatial_force
    - motion_phase (with scripted events)
    output_ports:
    - robot_state
    - X_WT
    - body_poses
    - query_object
    - contact_results
    - <camera name>_depth_image (one per depth camera)
    - <camera name>_label_image (one per label camera)
"""

import typing
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.lcm import DrakeLcmParams
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import ApplyLcmBusConfig
from pydrake.systems.primitives import ConstantVectorSource, SharedPointerSystem
from pydrake.systems.sensors import ApplyCameraConfig
from pydrake.visualization import ApplyVisualizationConfig

from ramo_drake.cell.events import SceneEvents
from ramo_drake.cell.intruder import intruder_hold_force
from ramo_drake.cell.scene import AddBinPickingScene, Scene, add_robot
from ramo_drake.cell.sensors import ToolPoseSensor
from ramo_drake.config.scenario import LoadedScenario, Scenario, check_scenario


class Station(typing.NamedTuple):
    """The station Diagram and handles into its plant."""

    diagram: Diagram
    scene: Scene


def build_station(scenario: typing.Union[Scenario, LoadedScenario],
                  meshcat: typing.Optional[Meshcat] = None) -> Station:
    """Builds the station Diagram for `scenario`, with handles into its plant.

    `scenario` is a `LoadedScenario` (from `load_scenario`) or a bare `Scenario`,
    which is checked first with paths relative to the working directory. With a
    `meshcat`, the plant is drawn there as the scenario's `visualization` says.
    The scenario is not modified. Every system and exported port is named.
    """
    loaded = checked_scenario(scenario)
    builder = DiagramBuilder()
    scene = AddBinPickingScene(loaded, builder)
    plant = scene.plant

    # The joints' PD controllers take the desired state from outside the station;
    # gravity is compensated inside it.
    builder.ExportInput(plant.get_desired_state_input_port(scene.robot), "robot_desired_state")
    # External forces on bodies, e.g. the suction cup's pull and its reaction.
    if loaded.scenario.events:
        _add_scene_events(builder, scene, loaded)
    else:
        builder.ExportInput(plant.get_applied_spatial_force_input_port(),
                            "applied_spatial_force")
    # The diagram owns the robot-only plant, which must outlive InverseDynamics.
    robot_plant = make_robot_plant(loaded)
    builder.AddNamedSystem("robot_plant_owner", SharedPointerSystem(robot_plant))
    gravity = builder.AddNamedSystem(
        "gravity_compensation",
        InverseDynamics(robot_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    builder.Connect(plant.get_state_output_port(scene.robot),
                    gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(),
                    plant.get_actuation_input_port(scene.robot))
    tool_pose = builder.AddNamedSystem("tool_pose_sensor",
                                       ToolPoseSensor(plant, scene.tool_frame))
    builder.Connect(plant.get_body_poses_output_port(), tool_pose.body_poses_input)

    # Nothing here speaks LCM: a null bus keeps Drake's config functions offline.
    lcm_buses = ApplyLcmBusConfig({"default": DrakeLcmParams(lcm_url="memq://null")}, builder)
    for camera in loaded.scenario.cameras:
        ApplyCameraConfig(config=camera, builder=builder, lcm_buses=lcm_buses)
        sensor = builder.GetSubsystemByName(f"rgbd_sensor_{camera.name}")
        if camera.depth:
            builder.ExportOutput(sensor.depth_image_32F_output_port(),
                                 f"{camera.name}_depth_image")
        if camera.label:
            builder.ExportOutput(sensor.label_image_output_port(), f"{camera.name}_label_image")
    if meshcat is not None:
        ApplyVisualizationConfig(loaded.scenario.visualization, builder, lcm_buses=lcm_buses,
                                 meshcat=meshcat)
        eye, target = loaded.scenario.meshcat_camera.eye, loaded.scenario.meshcat_camera.target
        meshcat.SetCameraPose(camera_in_world=eye, target_in_world=target)

    builder.ExportOutput(plant.get_state_output_port(scene.robot), "robot_state")
    builder.ExportOutput(tool_pose.X_WT_output, "X_WT")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(scene.scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    diagram = builder.Build()
    diagram.set_name("ramo_station")
    return Station(diagram=diagram, scene=scene)


def _add_scene_events(builder: DiagramBuilder, scene: Scene, loaded: LoadedScenario) -> None:
    """The scenario's events, their forces added to those from outside the station,
    the intruder's joints following its path, and the `motion_phase` input that
    starts the events triggered by the arm's motion."""
    plant = scene.plant
    events = builder.AddNamedSystem("scene_events", SceneEvents(scene, loaded))
    builder.ExportInput(events.applied_spatial_force_input, "applied_spatial_force")
    builder.Connect(events.spatial_forces_output, plant.get_applied_spatial_force_input_port())
    builder.Connect(plant.get_body_poses_output_port(), events.body_poses_input)
    builder.Connect(plant.get_body_spatial_velocities_output_port(),
                    events.body_spatial_velocities_input)
    builder.ExportInput(events.motion_phase_input, "motion_phase")
    if scene.intruder is not None:
        instance = scene.intruder.model_instance()
        builder.Connect(events.intruder_desired_state_output,
                        plant.get_desired_state_input_port(instance))
        hold = builder.AddNamedSystem("intruder_weight", ConstantVectorSource(
            intruder_hold_force()))
        builder.Connect(hold.get_output_port(), plant.get_actuation_input_port(instance))


def make_robot_plant(loaded: LoadedScenario) -> MultibodyPlant:
    """A finalized plant of only the arm and its tool, for model-based control; its
    default configuration is the scenario's home configuration."""
    plant = MultibodyPlant(time_step=0.0)
    robot, _, _ = add_robot(plant, loaded)
    plant.Finalize()
    plant.SetDefaultPositions(robot, np.radians(loaded.scenario.robot.home_q_deg))
    return plant


def checked_scenario(scenario: typing.Union[Scenario, LoadedScenario]) -> LoadedScenario:
    """A `LoadedScenario` as it is; a bare `Scenario` checked, with paths relative to
    the working directory."""
    if isinstance(scenario, LoadedScenario):
        return scenario
    return check_scenario(scenario, source="scenario", base_dir=Path.cwd())
