# Paper 1 Figs. 9-14: stationary obstacles.
# The wedge of wedge.yaml (Paper 1 Scenario I) meets obstacles in the followers' paths, not the
# leader's, on the north leg after the 90° turn: each sits 0.2 m outside its follower's line.
# Every robot carries a lidar (obstacle_sensor) at its front point; followers avoid with the
# default `bounded` law (docs/theory.md); set defaults.avoidance.law: paper (with s_d: 2.0) for
# the thesis' eqs 66-75.
# Thesis Scenario I (Paper 1 §V): a wedge of five robots under computed torque (eq 42, 52),
# paper model with friction.
# Robots: robot1 = L (leader), robot2 = F1, robot3 = F2, robot4 = F3, robot5 = F4 (Figure 5):
# F1 and F3 follow L, F2 follows F1, F4 follows F3, each at L_ijd = 2 m, ψ_ijd = ±120°.
# The leader runs at 1 m/s; at t = 2 s (cart at x ≈ 2.5) it turns by 90° through an angular
# acceleration of 0.1 rad/s² up to 0.2 rad/s.
# Followers start 0.5-0.54 m and 10-18° off their nominal slots (computed with every yaw = 0).
# expect: in a 6 s run, from t = 2 s: every follower within 0.01 m and 0.2 deg of its slot
name: wedge_obstacles
dt: 0.01
duration: 27.0  # the last follower is back in its slot by ~25 s
clock: lockstep
physics_substeps: 10
sensor: {fov_deg: 360.0, beams: 180, range_min: 0.0, range_max: 4.0}
body_radius: 0.25  # [m] capsule around base_link -> front point, for clearances
# Avoidance bends each follower's set point off its slot (eq 66): measured against the slot, the
# followers are up to 0.93 m / 17.5° off while they pass the obstacles (lockstep), so the verdict
# allows that much with a margin.
tolerance: {separation: 1.2, bearing_deg: 30.0}
obstacles:
  - {name: rock, type: circle, center: [6.55, 10.0], radius: 0.4}        # F1's path, t ~ 17 s
  - {name: crate, type: polygon, vertices: [[10.11, 12.7], [10.71, 12.7], [10.71, 13.3], [10.11, 13.3]]}  # F3's path, t ~ 20 s
  - {name: wall, type: segment, a: [4.62, 14.0], b: [5.32, 14.4]}         # F2's path, t ~ 23 s
defaults:
  avoidance: {law: bounded, s_d: 1.5}
  mode: computed_torque
  model:
    mass: 5.0
    inertia: 3.0
    wheel_radius: 0.08
    half_track: 0.175
    front_offset: 0.45
    friction: [0.5, 0.25, 0.75, 0.3]
    sign_band: 0.001
    # The Table I gains are stiff: 30 N·m is the smallest round limit with which the 1 m/s wedge
    # forms within ~1.5 s; with 10 N·m F2 and F4 are lost.
    max_wheel_torque: 30.0
  leader_gains: {k1: 10.0, k2: 5.0, k3: 4.0, k4: 40.0}
  follower_gains: {k1: 7.0, k2: 20.0, k3: 0.01, k4: 40.0, kv: 1.0}
robots:
  - name: robot1  # L
    role: leader
    pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
    reference:
      type: accel_turn
      speed: 1.0
      turn_start: 2.0
      turn_angle_deg: 90.0
      angular_acceleration: 0.1
      max_yaw_rate: 0.2
  - name: robot2  # F1
    role: follower
    leader: robot1
    separation: 2.0
    bearing_deg: 120.0
    pose: {x: -1.05, y: 1.432, yaw_deg: 15.0}  # nominal slot (-1.45, 1.732, 0°)
  - name: robot3  # F2
    role: follower
    leader: robot2
    separation: 2.0
    bearing_deg: 120.0
    pose: {x: -3.2, y: 3.864, yaw_deg: -12.0}  # nominal slot (-2.9, 3.464, 0°)
  - name: robot4  # F3
    role: follower
    leader: robot1
    separation: 2.0
    bearing_deg: -120.0
    pose: {x: -0.95, y: -1.532, yaw_deg: -18.0}  # nominal slot (-1.45, -1.732, 0°)
  - name: robot5  # F4
    role: follower
    leader: robot4
    separation: 2.0
    bearing_deg: -120.0
    pose: {x: -3.2, y: -3.914, yaw_deg: 10.0}  # nominal slot (-2.9, -3.464, 0°)
