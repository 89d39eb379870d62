# One reactive approach to a can lying alone in the bin (the systems tests of the
# controller add clutter, obstacles and faults around it). The controller sees the
# bin as the scene's geometry sampled (the paper's "point cloud generated from a CAD
# model"); set perception.source to "cameras" for the two depth cameras instead.
robot:
  home_q_deg: [-90.0, -8.463, 0.0, -73.221, 0.0, 115.241, 0.0]
workcell:
  bin:
    X_WC: {translation: [0.0, -0.52, 0.0]}
    inner_size: [0.40, 0.30, 0.18]
    wall_thickness: 0.015
    floor_thickness: 0.02
    color: {rgba: [0.8, 0.1, 0.1, 1.0]}
  box:
    X_WC: {translation: [0.0, 0.55, 0.0]}
    inner_size: [0.34, 0.30, 0.22]
    wall_thickness: 0.01
    floor_thickness: 0.01
    color: {rgba: [0.72, 0.55, 0.35, 1.0]}
objects:
  - name: target_can
    type: can
    # Lying along x at the bin's centre, on its floor (z = 0.02 + radius).
    X_WO:
      translation: [0.02, -0.52, 0.053]
      rotation: !Rpy {deg: [0.0, 90.0, 0.0]}
simulation_duration: 5.0
plant_config:
  time_step: 0.002
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: lagged
simulator_config:
  target_realtime_rate: 1.0
cameras:
  - name: camera_bin_left
    depth: true
    rgb: false
    label: true
    X_PB:
      translation: [-0.35, -0.52, 0.75]
      rotation: !Rpy {deg: [-145.0, 0.0, -90.0]}
  - name: camera_bin_right
    depth: true
    rgb: false
    label: true
    X_PB:
      translation: [0.35, -0.52, 0.75]
      rotation: !Rpy {deg: [-145.0, 0.0, 90.0]}
visualization:
  publish_period: 0.02
  publish_contacts: false
  publish_inertia: false
meshcat_camera:
  eye: [0.9, -1.2, 0.9]
  target: [0.0, -0.45, 0.2]
perception:
  source: geometry
  refresh_period: 0.1
pose_estimation:
  mode: ground_truth
  period: 0.02
task:
  command: approach
  target: target_can
