# Sweep tests: the test bench (a floor slab and a pillar, CAD: no unknown space), a short
# drive and a reach above the floor beside the pillar. Planned in a few seconds.
environment:
  - {file: ../../../examples/activities/bench_room.obj}
margin_m: 0.02
start:
  base: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}
  posture_deg: {swing2: -45}
steps:
  - {name: to_spot, kind: drive, to: {x_m: 0.3, y_m: 0.0, yaw_deg: 0}}
  - {name: above, kind: reach, target_m: [2.3, 0.0, 0.5], approach: [0, 0, -1]}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
