# Unknown dynamics among obstacles (issue 5 with Paper 1 Figs. 15-20 (moving)): the obstacles, lidar and
# avoidance of wedge_moving_obstacles.yaml, every robot in mode nn (Paper 2: only B-bar known), each plant's
# friction mu1..mu4 drawn in [0, 1] from friction_seed as in wedge_nn.yaml. 1 m/s at dt = 10 ms
# (NN: dt <= 5 ms only at 5 m/s, docs/theory.md). The followers start in their slots, at rest:
# from offsets the Table I gains ask far more torque than the 30 N m limit in the learning
# transient (docs/theory.md). Measured: no contact (min body clearance 0.31 / 0.37 m), every
# follower back within 5 mm of its slot by 25.5 s.
# expect: in a 6 s run, from t = 2 s: every follower within 0.02 m and 0.5 deg of its slot
name: wedge_nn_moving_obstacles
dt: 0.01
duration: 27.0
clock: lockstep
physics_substeps: 10
sensor: {fov_deg: 360.0, beams: 180, range_min: 0.0, range_max: 4.0}
body_radius: 0.25
# Avoidance bends each follower's set point off its slot (eq 66): measured against the slot, the
# followers are up to 0.93 m / 17.5° off while they pass the obstacles (lockstep), so the verdict
# allows that much with a margin.
tolerance: {separation: 1.2, bearing_deg: 30.0}
obstacles:
- name: rock
  type: circle
  center: [6.55, 11.0]
  radius: 0.4
  velocity: [0.0, -0.3]
  start: detection
  duration: 10.0
- name: drum
  type: circle
  center: [10.41, 14.5]
  radius: 0.4
  velocity: [0.1, -0.25]
  start: detection
  duration: 10.0
defaults:
  avoidance: {law: bounded, s_d: 1.5}
  mode: nn
  model:
    mass: 5.0
    inertia: 3.0
    wheel_radius: 0.08
    half_track: 0.175
    front_offset: 0.45
    friction: [0.5, 0.25, 0.75, 0.3]
    sign_band: 0.001
    max_wheel_torque: 30.0
  leader_gains: {k1: 10.0, k2: 5.0, k3: 4.0, k4: 40.0}
  follower_gains: {k1: 7.0, k2: 20.0, k3: 0.01, k4: 40.0, kv: 1.0}
  plant_model: {friction: random}
  nn: {hidden: 10, seed: 0, gain: 40.0, kappa: 0.1}
robots:
- name: robot1
  role: leader
  pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
  reference: {type: accel_turn, speed: 1.0, turn_start: 2.0, turn_angle_deg: 90.0, angular_acceleration: 0.1,
    max_yaw_rate: 0.2}
- name: robot2
  role: follower
  leader: robot1
  separation: 2.0
  bearing_deg: 120.0
  pose: {x: -1.45, y: 1.732, yaw_deg: 0.0}
- name: robot3
  role: follower
  leader: robot2
  separation: 2.0
  bearing_deg: 120.0
  pose: {x: -2.9, y: 3.464, yaw_deg: 0.0}
- name: robot4
  role: follower
  leader: robot1
  separation: 2.0
  bearing_deg: -120.0
  pose: {x: -1.45, y: -1.732, yaw_deg: 0.0}
- name: robot5
  role: follower
  leader: robot4
  separation: 2.0
  bearing_deg: -120.0
  pose: {x: -2.9, y: -3.464, yaw_deg: 0.0}
friction_seed: 2007
