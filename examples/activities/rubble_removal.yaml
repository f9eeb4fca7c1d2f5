# Rubble removal in the virtual test field (flexdrake/scans/scene.py): the 278 mm rubble cone
# at (-1.0, -1.6) is lifted and carried over the marker square at (1.2, -1.2).
# Activity format of issue 9 (flexdrake.planning.Activity); paths from the repository root.
robot: models/flexarm.yaml
environment:
  - {file: scans/test_field_small.e57}
margin_m: 0.02
start:
  base: {x_m: 0.3, y_m: 0.1, yaw_deg: -127}
  posture_deg: {swing2: -45}
steps:
  - {name: to_rubble, kind: drive, to: {x_m: -0.2, y_m: -0.6, yaw_deg: -110}}
  - {name: above, kind: reach, target_m: [-1.0, -1.6, 0.45], approach: [0, 0, -1], approach_tol_deg: 10}
  - {name: down, kind: move_tcp, delta_m: [0, 0, -0.2]}
  - {name: grasp, kind: grip, width_m: 0.05, hold: {radius_m: 0.139, height_m: 0.12}}
  - {name: lift, kind: move_tcp, delta_m: [0, 0, 0.3]}
  - {name: carry, kind: reach, target_m: [1.2, -1.2, 0.6]}
  - {name: drop, kind: grip, width_m: 0.2}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
