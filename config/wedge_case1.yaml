# Paper 2 Scenario I, case 1 (P2 §IV): wedge_nn.yaml's robots, plants and reference under the
# baseline τ = B̄⁻¹ (M̄ v̇_c + V̄m v_c), V̄m ≡ 0: M̄ and B̄ known (the paper's m, I), no velocity
# feedback and no friction compensation, while each plant has its own random friction.
# Robots: robot1 = L (leader), robot2 = F1, robot3 = F2, robot4 = F3, robot5 = F4 (Figure 4):
# F1 and F3 follow L, F2 follows F1, F4 follows F3, each at L_ijd = 2 m, ψ_ijd = ±120°.
# The reference is wedge_fast.yaml's: 5 m/s from t = 0 (the robots start at rest), a 90° turn at
# t = 2 s through an angular acceleration of 0.5 rad/s².
#
# The plants are wedge_nn's (same friction_seed and robot order: the same μ per robot), as are dt,
# the start in the nominal slots and the 100 N·m limit. Case 1 does not form: the formation drifts
# apart by tens of centimetres to metres and tens of degrees (test/test_core_nn.py).
# expect: in a 6 s run, from t = 2 s: a follower more than 0.3 m and 10 deg off its slot
name: wedge_case1
dt: 0.005
duration: 20.0
clock: lockstep
physics_substeps: 5
transient: 2.0
# The baseline does not hold the wedge (above): it ends 1.05 m / 45.6° off (lockstep), which is
# what it shows, not a failed run; the verdict allows that with a margin.
tolerance: {separation: 1.5, bearing_deg: 60.0}
friction_seed: 2007
defaults:
  mode: case1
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
