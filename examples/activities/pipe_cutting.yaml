# Small-bore pipe cutting in the virtual test field (flexdrake/scans/scene.py): the 50 mm
# vertical pipe at (2.2, -1.5), cut at 1.0 m above the floor (the cut itself is a wait).
# Activity format of issue 9 (flexdrake.planning.Activity); paths relative to this file.
robot: ../../models/flexarm.yaml
environment:
  - {file: ../../scans/test_field_small.e57}
margin_m: 0.02
start:
  base: {x_m: 0.8, y_m: 0.5, yaw_deg: -150}   # as the example rubble_removal.yaml
  posture_deg: {swing2: -45}
steps:
  - {name: to_pipe, kind: drive, to: {x_m: 0.8, y_m: -0.5, yaw_deg: -35}}
  - {name: approach, kind: reach, target_m: [1.95, -1.5, 1.0], approach: [1, 0, 0], approach_tol_deg: 15}
  - {name: engage, kind: move_tcp, delta_m: [0.12, 0, 0]}
  - {name: clamp, kind: grip, width_m: 0.05}
  - {name: cut, kind: wait, seconds: 90}
  - {name: release, kind: grip, width_m: 0.2}
  - {name: back_off, kind: move_tcp, delta_m: [-0.2, 0, 0]}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
