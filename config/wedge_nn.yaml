# Paper 2 Scenario I, case 2 (P2 §IV): the wedge of five robots at 5 m/s under the neural-network
# adaptive torque law (P2 eqs 31, 36 followers; 48, 49 leader), only B̄ known.
# Robots: robot1 = L (leader), robot2 = F1, robot3 = F2, robot4 = F3, robot5 = F4 (Figure 4):
# F1 and F3 follow L, F2 follows F1, F4 follows F3, each at L_ijd = 2 m, ψ_ijd = ±120°.
# The reference is wedge_fast.yaml's: 5 m/s from t = 0 (the robots start at rest), a 90° turn at
# t = 2 s through an angular acceleration of 0.5 rad/s².
#
# Unknown dynamics: every plant's friction μ1..μ4 is drawn per robot, uniformly in [0, 1), from
# friction_seed (P2 §IV); the controllers' `model` keeps the paper's numbers, but mode nn uses only
# its B̄ (wheel_radius, half_track) and max_wheel_torque, never its mass, inertia or friction.
# wedge_case1.yaml runs the same plants under case 1.
#
# dt = 5 ms: the NN needs dt <= 5 ms at 5 m/s (docs/theory.md). Here, worst follower error over
# 2 s <= t < 8 s (the turn): 7.1 cm at dt = 10 ms, 2.5 cm at 5 ms, 2.4 cm at 2 ms and 1 ms. The
# weight tuning law is integrated exactly over dt (exponential Euler, core/nn.py), so
# κ F ‖e_c‖ dt > 2 cannot blow the weights up at any dt. physics_substeps = 5: 1 ms RK4 steps.
#
# The followers start at rest in their nominal slots (P2 gives no initial offsets), the weights at
# zero. The learning transient is the start-up to 5 m/s (up to 0.26 m / 10° in the first second,
# < 0.11 m / 5° by t = 1 s); metrics count from t = 2 s, which includes the turn.
# From wedge_fast's 0.5 m / 10-18° offsets the NN with the Table I gains asks for ~2.5 kN·m per
# wheel in the first second (it has no M̄ v̇_c feed-forward until it has learnt one); with the
# 100 N·m limit the second rank (F2, F4) is lost from offsets of ~0.1 m on.
# expect: in a 6 s run, from t = 2 s: every follower within 0.025 m and 1.2 deg of its slot
name: wedge_nn
dt: 0.005
duration: 20.0
clock: lockstep
physics_substeps: 5
transient: 2.0
friction_seed: 2007
defaults:
  mode: nn
  model:
    mass: 5.0
    inertia: 3.0
    wheel_radius: 0.08
    half_track: 0.175
    front_offset: 0.45
    friction: [0.5, 0.25, 0.75, 0.3]
    sign_band: 0.001
    max_wheel_torque: 100.0
  plant_model:
    friction: random
  leader_gains: {k1: 10.0, k2: 5.0, k3: 4.0, k4: 40.0}
  follower_gains: {k1: 7.0, k2: 20.0, k3: 0.01, k4: 40.0, kv: 1.0}
  nn: {hidden: 10, seed: 0, gain: 40.0, kappa: 0.1}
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
    pose: {x: -1.45, y: 1.732, yaw_deg: 0.0}  # nominal slot
  - name: robot3  # F2
    role: follower
    leader: robot2
    separation: 2.0
    bearing_deg: 120.0
    pose: {x: -2.9, y: 3.464, yaw_deg: 0.0}
  - name: robot4  # F3
    role: follower
    leader: robot1
    separation: 2.0
    bearing_deg: -120.0
    pose: {x: -1.45, y: -1.732, yaw_deg: 0.0}
  - name: robot5  # F4
    role: follower
    leader: robot4
    separation: 2.0
    bearing_deg: -120.0
    pose: {x: -2.9, y: -3.464, yaw_deg: 0.0}
