# Small-bore pipe cutting in the virtual test field (flexdrake/scans/scene.py): the scanned 50 mm
# vertical pipe at (2.2, -1.5), cut through at 1.0 m above the floor by a disc cutter held in
# the gripper, planned as motion (kind: cut): the cutter's front edge comes along its axis
# (from the column towards the pipe) to the path's start, 30 mm beyond the pipe's axis (5 mm
# past its far wall), crosses the pipe sideways at 5 mm/s, and leaves back along its axis.
# Contact with the scanned pipe inside the kerf (kerf_m around the path) is intended; every
# other contact counts, unknown space included. The crawler starts where rubble_removal.yaml
# drives to (facing west: the arm turns to the pipe; facing the pipe from the marker area, the
# raised arm's way down passes space above the walls no scanner saw).
# The disc stands 0.1 m out of the fingers' tips: the fingers stay 45 mm from the pipe while
# the disc is through it (with a disc just past the tips they came within the 20 mm margin).
# Activity format of issue 9 (flexdrake.planning.Activity); paths relative to this file.
robot: ../../models/flexarm.yaml
environment:
  - {file: ../../scans/test_field_small.e57}
margin_m: 0.02
start:
  base: {x_m: 0.3, y_m: 0.1, yaw_deg: -167}   # as valve_isolation.yaml (the arm turns to the pipe)
  posture_deg: {swing2: -45}
tool:
  name: disc_cutter
  kind: cutter
  shape: cylinder              # the disc: 100 mm diameter, 6 mm thick
  radius_m: 0.05
  length_m: 0.006
  centre_m: [0, 0, 0.16]       # in the tcp frame (tcp +z: the gripper axis; the tips at 0.11)
  rpy_deg: [90, 0, 0]          # the disc's plane holds the gripper axis
  point_m: [0, 0, 0.21]        # the disc's front edge
  axis: [0, 0, 1]
  feed_min_m_s: 0.001
  feed_max_m_s: 0.02
  kerf_m: 0.12                 # the disc may touch the pipe within 0.12 m of the path
steps:
  # the raised arm turned towards the pipe (turn1 alone), then lowered onto the standoff
  - {name: turn_to_pipe, kind: posture, posture_deg: {swing2: -45, turn1: 131}}
  # the standoff: the tcp 0.05 + 0.21 m back from the cut's start along the tool axis
  - {name: approach, kind: reach, target_m: [1.985, -1.398, 1.0], approach: [0.765, -0.644, 0], approach_tol_deg: 10}
  - name: cut
    kind: cut
    points_m: [[2.184, -1.565, 1.0], [2.262, -1.473, 1.0]]   # across the pipe, 30 mm beyond its axis
    tool_axis: [0.765, -0.644, 0]                             # along the arm, towards the pipe
    feed_m_s: 0.005
    lead_in_m: 0.05
    lead_out_m: 0.05
    workpiece: test_field_small
  - {name: raise, kind: posture, posture_deg: {swing2: -45, turn1: 131}}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
