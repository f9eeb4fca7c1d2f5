# Valve isolation in the virtual test field (flexdrake/scans/scene.py): the hand wheel
# (radius 0.12 m, at z = 0.75 m) on top of the low west pipe, stem at (-2.25, -0.5).
# The gripper takes the rim and holds while the wheel is turned (a wait).
# Activity format of issue 9 (flexdrake.planning.Activity); paths relative to this file.
robot: ../../models/flexarm.yaml
environment:
  - {file: ../../scans/test_field_small.e57}
margin_m: 0.02
start:
  base: {x_m: 0.8, y_m: 0.5, yaw_deg: -150}   # as the example rubble_removal.yaml
  posture_deg: {swing2: -45}
steps:
  - {name: to_valve, kind: drive, to: {x_m: -0.8, y_m: -0.4, yaw_deg: 180}}
  - {name: above_rim, kind: reach, target_m: [-2.13, -0.5, 0.9], approach: [0, 0, -1], approach_tol_deg: 15}
  - {name: down, kind: move_tcp, delta_m: [0, 0, -0.12]}
  - {name: take_rim, kind: grip, width_m: 0.03}
  - {name: turn_wheel, kind: wait, seconds: 45}
  - {name: release, kind: grip, width_m: 0.2}
  - {name: up, kind: move_tcp, delta_m: [0, 0, 0.2]}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
