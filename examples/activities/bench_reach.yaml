# A short arm check-out on a test bench given as a CAD mesh (bench_room.obj: a floor slab and
# a pillar; a mesh has no unknown space, so the plan is decided by the geometry alone): swing
# the arm out, reach above the floor beside the pillar's base with the gripper pointing down,
# and return to the transport posture. Feasible and planned in a few seconds; the example for
# `flexdrake schedule update examples/schedule_plan.csv --plan P20` (docs/schedule.md).
# Activity format of flexdrake.planning.Activity; paths relative to this file.
environment:
  - {file: bench_room.obj}
margin_m: 0.02
start:
  base: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}
  posture_deg: {swing2: -45}
steps:
  - {name: swing_out, kind: posture, posture_deg: {swing2: -15, turn1: 40, swing3: 20}}
  - {name: above, kind: reach, target_m: [2.3, 0.0, 0.5], approach: [0, 0, -1]}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
