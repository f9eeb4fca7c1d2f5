# Small-bore pipe cutting in the virtual test field (flexdrake/scans/scene.py): the 50 mm
# vertical pipe at (2.2, -1.5), cut through at 1.0 m above the floor by a disc cutter held in
# the gripper, planned as motion (kind: cut): the cutter's front edge comes along its axis
# (from the crawler towards the pipe) to the path's start, crosses the pipe at 5 mm/s, and
# leaves back along its axis. Contact with the scanned pipe inside the kerf (kerf_m around the path)
# is intended; every other contact counts. The crawler starts where rubble_removal.yaml
# drives to (a drive with the cutter in the gripper and the arm raised meets the room).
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
  centre_m: [0, 0, 0.13]       # in the tcp frame (tcp +z: the gripper axis)
  rpy_deg: [90, 0, 0]          # the disc's plane holds the gripper axis
  point_m: [0, 0, 0.18]        # the disc's front edge
  axis: [0, 0, 1]
  feed_min_m_s: 0.001
  feed_max_m_s: 0.02
  kerf_m: 0.12                 # the disc may touch the pipe within 0.12 m of the path
steps:
  - {name: approach, kind: reach, target_m: [2.008, -1.417, 1.0], approach: [0.765, -0.644, 0], approach_tol_deg: 10}
  - name: cut
    kind: cut
    points_m: [[2.184, -1.565, 1.0], [2.262, -1.473, 1.0]]   # across the pipe, 30 mm beyond its axis
    tool_axis: [0.765, -0.644, 0]                             # along the arm, towards the pipe
    feed_m_s: 0.005
    lead_in_m: 0.05
    lead_out_m: 0.05
    workpiece: test_field_small
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
