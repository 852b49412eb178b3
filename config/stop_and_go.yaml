# A wedge that stops and goes: the leader's cart runs a speed profile along a line, 0 -> 1 m/s in
# 2 s, cruises, brakes to rest at 8 s, waits, starts again at 12 s and stops for good at 23 s
# (accelerations ±0.5 m/s^2). The followers, 2 m behind at ±135°, start 0.3-0.4 m and
# 10-12° off their nominal slots (computed with every yaw = 0). At each stop they come to rest in
# their slots and hold still until the leader moves again (control.RestBand, docs/theory.md).
# Paper model and Table I gains (the core defaults), computed torque.
# expect: in a 6 s run, from t = 2 s: every follower within 0.01 m and 0.3 deg of its slot
name: stop_and_go
dt: 0.01
duration: 30.0
clock: lockstep
physics_substeps: 10
robots:
  - name: robot1
    role: leader
    pose: {x: 0.0, y: 0.0, yaw_deg: 0.0}
    reference:
      type: line
      speed: [[0.0, 0.0], [2.0, 1.0], [6.0, 1.0], [8.0, 0.0], [12.0, 0.0], [14.0, 1.0],
              [21.0, 1.0], [23.0, 0.0]]
  - name: robot2
    role: follower
    leader: robot1
    separation: 2.0
    bearing_deg: 135.0
    pose: {x: -1.6, y: 1.7, yaw_deg: 12.0}  # nominal slot (-1.864, 1.414, 0°)
  - name: robot3
    role: follower
    leader: robot1
    separation: 2.0
    bearing_deg: -135.0
    pose: {x: -2.1, y: -1.2, yaw_deg: -10.0}  # nominal slot (-1.864, -1.414, 0°)
