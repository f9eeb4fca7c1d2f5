# Valve isolation in the virtual test field (flexdrake/scans/scene.py): the hand wheel
# (rim radius 0.12 m, in the plane z = 0.75 m) on top of the low west pipe, stem at
# (-2.25, -0.5). The gripper comes down onto the rim along the stem, takes it and turns the
# wheel a full turn clockwise seen from above (closing), planned as motion (kind: turn):
# the tcp follows the rim circle with the jaws across the rim, in arcs as long as the arm
# can follow (the palm meets the west wall 0.13 m beyond the rim past about -107 deg), with
# regrips between them, each back over the rim. Not coaxial: the stem ends in the wheel's
# plane and the fingers do not fit inside the rim. The crawler starts in front of the valve (a drive
# further west meets floor no scanner saw, near (-1.2, -0.7) m: not free).
# Activity format of issue 9 (flexdrake.planning.Activity); paths relative to this file.
robot: ../../models/flexarm.yaml
environment:
  - {file: ../../scans/test_field_small.e57}
margin_m: 0.02
start:
  base: {x_m: 0.3, y_m: 0.1, yaw_deg: -167}   # where rubble_removal.yaml drives to, facing the valve
  posture_deg: {swing2: -45}
steps:
  - {name: open, kind: grip, width_m: 0.08}
  - {name: above_rim, kind: reach, target_m: [-2.13, -0.5, 0.95], approach: [0, 0, -1], approach_tol_deg: 15}
  - name: turn_wheel
    kind: turn
    stem_point_m: [-2.25, -0.5, 0.75]
    stem_axis: [0, 0, 1]
    radius_m: 0.12
    angle_deg: -360
    handle_rate_deg_s: 20
    grip_width_m: 0.026
    approach_m: 0.2
    workpiece: test_field_small
    allowance_m: 0.1             # the gripper may touch the wheel within 0.1 m of the rim (the wall is 0.13 m from it)
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
