# Thesis Scenario I (Paper 1 §V): a wedge of five robots under computed torque (eq 42, 52),
# paper model with friction.
# Robots: robot1 = L (leader), robot2 = F1, robot3 = F2, robot4 = F3, robot5 = F4 (Figure 5):
# F1 and F3 follow L, F2 follows F1, F4 follows F3, each at L_ijd = 2 m, ψ_ijd = ±120°.
# wedge.yaml at the thesis' 5 m/s: at t = 2 s (cart at x ≈ 10.5) the leader turns by 90° through
# an angular acceleration of 0.5 rad/s² (peak yaw rate 0.89 rad/s: max_yaw_rate does not bind).
# Followers start 0.5-0.54 m and 10-18° off their nominal slots (computed with every yaw = 0).
# expect: in a 6 s run, from t = 2 s: every follower within 0.01 m and 0.5 deg of its slot
name: wedge_fast
dt: 0.01
duration: 20.0
clock: lockstep
physics_substeps: 10
defaults:
  mode: computed_torque
  model:
    mass: 5.0
    inertia: 3.0
    wheel_radius: 0.08
    half_track: 0.175
    front_offset: 0.45
    friction: [0.5, 0.25, 0.75, 0.3]
    sign_band: 0.001
    # At 5 m/s the Table I gains ask for more torque: with 50 N·m the wedge forms in 2 s, with
    # 100 N·m in 1 s.
    max_wheel_torque: 100.0
  leader_gains: {k1: 10.0, k2: 5.0, k3: 4.0, k4: 40.0}
  follower_gains: {k1: 7.0, k2: 20.0, k3: 0.01, k4: 40.0, kv: 1.0}
robots:
  - name: robot1  # L
    role: leader
    pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
    reference:
      type: accel_turn
      speed: 5.0
      turn_start: 2.0
      turn_angle_deg: 90.0
      angular_acceleration: 0.5
      max_yaw_rate: 1.0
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
