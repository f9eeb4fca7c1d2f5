# Camera inspection of the marker square in the virtual test field (flexdrake/scans/scene.py):
# the 0.8 m square at (1.2, -1.2) on the floor, looked at from 0.5 m above its centre and
# corner, the camera held still for the exposures (waits).
# Activity format of issue 9 (flexdrake.planning.Activity); paths relative to this file.
robot: ../../models/flexarm.yaml
environment:
  - {file: ../../scans/test_field_small.e57}
margin_m: 0.02
start:
  base: {x_m: 0.8, y_m: 0.5, yaw_deg: -150}   # as the example rubble_removal.yaml
  posture_deg: {swing2: -45}
steps:
  - {name: to_marker, kind: drive, to: {x_m: 0.4, y_m: -0.4, yaw_deg: -45}}
  - {name: above_centre, kind: reach, target_m: [1.2, -1.2, 0.5], approach: [0, 0, -1], approach_tol_deg: 10}
  - {name: expose_centre, kind: wait, seconds: 20}
  - {name: above_corner, kind: reach, target_m: [1.5, -1.5, 0.5], approach: [0, 0, -1], approach_tol_deg: 10}
  - {name: expose_corner, kind: wait, seconds: 20}
  - {name: lift, kind: move_tcp, delta_m: [0, 0, 0.2]}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
