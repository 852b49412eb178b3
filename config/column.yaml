# Three robots in a column along a waypoint path: robot2 follows robot1, robot3 follows robot2,
# each 1.5 m straight behind (ψ_ijd = 180°). The leader's cart starts at its front point (0.45, 0)
# and rounds two ≈50° corners at 0.5 rad/s (radius 2 m). Paper model and Table I gains (the core
# defaults), computed torque. In the corners robot3's bearing strays by up to 3° (1.6° for robot2).
# Followers start 0.3 m and 10° off their nominal slots (computed with every yaw = 0).
# Longer chains amplify errors: on 90° corners a 4th or 5th robot in such a column strays by
# meters (docs/theory.md, Long chains; the loader warns beyond 2 leader links).
# expect: in a 6 s run, from t = 2 s: every follower within 0.01 m and 0.5 deg of its slot
name: column
dt: 0.01
duration: 40.0
clock: lockstep
physics_substeps: 10
robots:
  - name: robot1
    role: leader
    pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
    reference:
      type: waypoints
      speed: 1.0
      turn_rate: 0.5
      points: [[0.45, 0.0], [10.0, 0.0], [15.0, 6.0], [25.0, 6.0]]
  - name: robot2
    role: follower
    leader: robot1
    separation: 1.5
    bearing_deg: 180.0
    pose: {x: -1.95, y: 0.3, yaw_deg: 10.0}  # nominal slot (-1.95, 0, 0°)
  - name: robot3
    role: follower
    leader: robot2
    separation: 1.5
    bearing_deg: 180.0
    pose: {x: -3.688, y: -0.212, yaw_deg: -10.0}  # nominal slot (-3.9, 0, 0°)
