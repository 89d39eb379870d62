robot:
  model: package://ramo_drake/iiwa14_primitive.sdf
  base_frame: iiwa_link_0
  X_WB:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  tool_model: package://ramo_drake/suction_tool.sdf
  mount_frame: flange
  tool_frame: T
  home_q_deg: [-90.0, -8.463, 0.0, -73.221, 0.0, 115.241, 0.0]
workcell:
  bin:
    X_WC:
      translation: [0.0, -0.52, 0.0]
      rotation: {}
    inner_size: [0.4, 0.3, 0.18]
    wall_thickness: 0.015
    floor_thickness: 0.02
    color:
      rgba: [0.8, 0.1, 0.1, 1.0]
    friction: 0.5
  box:
    X_WC:
      translation: [0.0, 0.55, 0.0]
      rotation: {}
    inner_size: [0.34, 0.3, 0.22]
    wall_thickness: 0.01
    floor_thickness: 0.01
    color:
      rgba: [0.72, 0.55, 0.35, 1.0]
    friction: 0.5
  floor_size: [3.0, 3.0]
object_catalog: package://ramo_drake/object_types.yaml
objects:
- name: envelope_0
  type: envelope
  X_WO:
    translation: [0.009836166932671732, -0.4906643362940711, 0.02500037749844883]
    rotation: !Rpy
      deg: [0.000896162458006474, -0.00021180573495978975, 80.71894530692973]
- name: can_1
  type: can
  X_WO:
    translation: [-0.1356311936453387, -0.5945240759764416, 0.051658394704591694]
    rotation: !Rpy
      deg: [-90.00001832822932, 73.63620365759984, 36.163754741534305]
- name: parcel_2
  type: parcel
  X_WO:
    translation: [0.06917458902010365, -0.5693299460486367, 0.052204531092661224]
    rotation: !Rpy
      deg: [-0.278418775989377, -8.148623056592381, 174.94707530236155]
- name: envelope_3
  type: envelope
  X_WO:
    translation: [0.0772905422955435, -0.47286569216405117, 0.05460643497856932]
    rotation: !Rpy
      deg: [-24.589358803054267, 1.1429930879230825, -15.154862460121848]
- name: ball_4
  type: ball
  X_WO:
    translation: [0.06013861253577807, -0.6366442956185936, 0.09389981655311073]
    rotation: !Rpy
      deg: [76.5936248144687, 1.1847792564266453, -87.84214518819594]
simulation_duration: 2.0
plant_config:
  time_step: 0.0025
  use_sampled_output_ports: true
  penetration_allowance: 0.001
  stiction_tolerance: 0.0001
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: similar
  sap_near_rigid_threshold: 1.0
  contact_surface_representation: polygon
  adjacent_bodies_collision_filters: true
scene_graph_config:
  default_proximity_properties:
    compliance_type: undefined
    hydroelastic_modulus: 10000000.0
    resolution_hint: 0.02
    margin: 0.001
    dynamic_friction: 0.5
    static_friction: 0.5
    hunt_crossley_dissipation: 50.0
    relaxation_time: 0.1
    point_stiffness: 1000000.0
item_mesh_resolution: 0.02
simulator_config:
  integration_scheme: runge_kutta3
  max_step_size: 0.1
  accuracy: 0.0001
  use_error_control: true
  start_time: 0.0
  target_realtime_rate: 1.0
  publish_every_time_step: false
cameras:
- width: 640
  height: 480
  focal: !FovDegrees
    y: 45.0
  clipping_near: 0.01
  clipping_far: 500.0
  z_near: 0.1
  z_far: 5.0
  X_PB:
    translation: [-0.35, -0.52, 0.75]
    rotation: !Rpy
      deg: [-145.0, 0.0, -90.0]
  X_BC:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  X_BD:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  renderer_name: default
  renderer_class: ''
  background:
    rgba: [0.8, 0.8980392156862745, 1.0, 1.0]
  name: camera_bin_left
  fps: 10.0
  capture_offset: 0.0
  output_delay: 0.0
  rgb: false
  depth: true
  label: true
  show_rgb: false
  do_compress: true
  lcm_bus: default
- width: 640
  height: 480
  focal: !FovDegrees
    y: 45.0
  clipping_near: 0.01
  clipping_far: 500.0
  z_near: 0.1
  z_far: 5.0
  X_PB:
    translation: [0.35, -0.52, 0.75]
    rotation: !Rpy
      deg: [-145.0, 0.0, 90.0]
  X_BC:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  X_BD:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  renderer_name: default
  renderer_class: ''
  background:
    rgba: [0.8, 0.8980392156862745, 1.0, 1.0]
  name: camera_bin_right
  fps: 10.0
  capture_offset: 0.0
  output_delay: 0.0
  rgb: false
  depth: true
  label: true
  show_rgb: false
  do_compress: true
  lcm_bus: default
visualization:
  lcm_bus: default
  publish_period: 0.02
  publish_illustration: true
  default_illustration_color:
    rgba: [0.9, 0.9, 0.9, 1.0]
  publish_proximity: true
  default_proximity_color:
    rgba: [0.8, 0.0, 0.0, 1.0]
  initial_proximity_alpha: 0.5
  publish_contacts: true
  publish_inertia: false
  enable_meshcat_creation: true
  delete_on_initialization_event: true
  enable_alpha_sliders: true
meshcat_camera:
  eye: [1.5, -1.3, 1.2]
  target: [0.0, -0.15, 0.25]
perception:
  source: geometry
  refresh_period: 0.1
  voxel_size: 0.005
  crop_to_work_volume: true
  work_volume_margin: 0.03
  height_above_rim: 0.3
  self_filter_margin: 0.01
  pixel_stride: 1
  depth_noise_std: 0.0
  dropout_probability: 0.0
  seed: 388
  walls_sensed: true
  wall_margin: 0.005
  geometry_spacing: 0.005
  file: ''
  file_sequence: []
pose_estimation:
  mode: ground_truth
  period: 0.02
  strategy: highest
  keep_target: true
  min_points: 30
  voxel_size: 0.003
  inlier_tolerance: 0.003
  coverage_tolerance: 0.006
  max_tracking_points: 800
  min_tracked_inliers: 0.5
  max_jump: 0.02
  max_jump_deg: 15.0
  min_quality: 0.2
  max_held: 3
  position_noise_std: 0.0
  orientation_noise_std_deg: 0.0
  seed: 0
controller:
  period: 0.01
  approach_model: package://ramo_drake/approach_model.npz
  depart_model: package://ramo_drake/depart_model.npz
  approach_margin: 0.03
  retreat_before_depart: true
  depart_lift_max: 0.08
  lift_footprint_margin: 0.02
  lift_speed: 0.1
  place_speed: 0.8
  place_acceleration: 4.0
  contact_speed: 0.05
  nominal_sdot: 0.35
  tool_clearance: 0.01
  robot_clearance: 0.01
  separation_above_rim: 0.0
  damper_influence_distance: 0.2
  grasp_clearance: 0.008
  grasp_clearance_weight: 10.0
  min_grasp_clearance: 0.002
  min_grasp_arm_clearance: 0.002
  lookahead: [0.04, 0.12, 0.25, 0.45]
  target_margin: 0.004
  keep_walls_near_target: true
  held_item_margin: 0.01
  known_walls: true
  chi_limit: 2.5
  init_ticks: 1
  converged_distance: 0.003
  converged_angle_deg: 1.5
  contact_tolerance: 0.001
  tracking_gain: 8.0
  endpoint_gain: 10.0
  damper_gain: 4.0
  limit_gain: 4.0
  tracking_weight: 100.0
  orientation_weight: 10.0
  endpoint_weight: 1000.0
  drop_weight: 10.0
  preferred_weight: 5.0
  prior_weight: 0.01
  virtual_tool_weight: 100.0
  held_item_weight: 0.5
  speed_weight: 1.0
  joint_limit_margin_deg: 2.0
  max_tracking_error: 0.1
  max_joint_deviation_deg: 2.0
  joint_lag_time: 0.02
  kinematics_at: command
  qp_solver: daqp
  kind: reactive
  planning_max_checks: 50000
  planning_held_contact_lift: 0.05
  planning_range: 0.5
  planning_check_cost: 0.0001
  max_target_speed: 0.2
  max_target_turn_rate_deg: 90.0
suction:
  vacuum_pressure: 90000.0
  rim_points: 12
  seal_reach: 0.006
  full_force_gap: 0.002
  zero_force_gap: 0.008
  held_seal_threshold: 0.5
sequencer:
  start_after: 2.0
  uncovered_first: true
  max_picks: 10
  time_limit: 120.0
  seal_time: 0.2
  seal_timeout: 1.0
  release_time: 0.15
  max_retries: 1
  max_put_asides: 1
  stall_time: 5.0
  stuck_time: 1.0
  drop_height: 0.27
  drop_offsets:
  - x: -0.06
    y: -0.05
  - x: 0.06
    y: 0.05
  - x: -0.06
    y: 0.05
  - x: 0.06
    y: -0.05
  place: true
  place_clearance: 0.04
  place_max_depth: 0.12
  period: 0.01
task:
  command: pick_and_place
  target: ''
divergence:
  max_speed: 10.0
  max_angular_speed: 300.0
  cell_margin: 0.5
  min_z: -0.1
  max_z: 3.0
events: []
