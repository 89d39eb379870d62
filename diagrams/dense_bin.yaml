# A dense bin: the default cell (a KUKA iiwa 14 with a suction cup between a red bin
# and a cardboard box) with twelve random items of all four types dropped into the
# bin, settled, then picked one by one into the box. Items lie on and against each
# other, so grasp surfaces are partly covered and the arm works close to clutter.
# Every field is documented in ramo_drake/config/ (scenario.py and the modules it
# names); omitted fields keep defaults.
robot:
  model: package://ramo_drake/iiwa14_primitive.sdf
  tool_model: package://ramo_drake/suction_tool.sdf
  # Tool at (0, -0.30, 0.65), cup pointing down: above the bin's near wall, clear of
  # items dropped into the bin, where the approach demonstrations start.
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
object_catalog: package://ramo_drake/object_types.yaml
clutter:
  count: 12
  types: [can, parcel, envelope, ball]
  seed: 0
  settle_time: 3.0
simulation_duration: 2.0  # (for task.command: hold)
plant_config:
  # 2.5 ms: four plant steps per controller tick. An envelope released over the box
  # lands at about 3.1 m/s; at 10 ms steps it moved 3 cm in one step, more than its
  # own half thickness and a hydroelastic margin thinner than the box's 1 cm floor
  # can catch, so it went into the floor and was thrown out of the box (the NaN runs
  # of seeds 7100013 and 7100021). A thin item gets the margin that catches it
  # (scene.landing_margin), and a time step too long for that is refused.
  # The SAP-based "similar" approximation: "lagged" let a held parcel be knocked off
  # the cup within one 10 ms step.
  time_step: 0.0025
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: similar
scene_graph_config:
  default_proximity_properties:
    # Drake's hydroelastic margin (m), for the compliant items (the only geometry it
    # applies to): speculative contact constraints for surfaces closer than this, so
    # that the solver stops an item in the step in which it would reach into the cup
    # or the cell; no force at a distance. Without it, already at 5 ms steps, the
    # cup's 87 N pull (up to 1000 m/s^2 on a light item) drew a parcel 10 mm into the
    # rigid cup as the seal formed, and it came off tilted.
    margin: 0.001
# The compliant cans' and balls' mesh size (m; 1 cm by default): at 2 cm a can's
# section is a 10-gon, within 1.7 mm of its circle, and the resting pile's contact
# costs a quarter less.
item_mesh_resolution: 0.02
simulator_config:
  target_realtime_rate: 1.0
  publish_every_time_step: false
cameras:
  # Two depth cameras looking down into the bin from either side.
  - name: camera_bin_left
    depth: true
    rgb: false
    label: true
    fps: 10.0
    X_PB:
      translation: [-0.35, -0.52, 0.75]
      rotation: !Rpy {deg: [-145.0, 0.0, -90.0]}
  - name: camera_bin_right
    depth: true
    rgb: false
    label: true
    fps: 10.0
    X_PB:
      translation: [0.35, -0.52, 0.75]
      rotation: !Rpy {deg: [-145.0, 0.0, 90.0]}
visualization:
  publish_period: 0.02
  publish_contacts: true
  publish_inertia: false
  enable_alpha_sliders: true
meshcat_camera:
  eye: [1.5, -1.3, 1.2]
  target: [0.0, -0.15, 0.25]
perception:
  # The scene's geometry sampled (fast); "cameras" for the two depth cameras.
  source: geometry
  refresh_period: 0.1
pose_estimation:
  # The plant's poses; "fit" fits the primitives to the cameras' points.
  mode: ground_truth
  period: 0.02
task:
  command: pick_and_place
sequencer:
  start_after: 3.0  # the clutter's settle time
  # 25 s per item, as the default scenario allows: about 15 s per pick, and time for
  # picks put aside and tried again (at 200 s, seed 300 ran out with five items left).
  time_limit: 300.0
  max_picks: 12
