# The main job (`make demo`): remove the rubble cone (278 mm base) in the virtual test field.
# The crawler drives towards the cone, the arm reaches above it with the gripper pointing down,
# descends, grasps the rubble (held as a cylinder of r 0.139 m, h 0.2 m, checked against the
# room from then on), lifts it, carries it over the marker square (the drop place), drops it
# and returns to the transport posture, then the crawler drives back.
# Angles in degrees (*_deg), lengths in metres (*_m); files relative to this file.
environment:
  - {file: ../scans/test_field_small.e57}
margin_m: 0.02
start:
  base: {x_m: 0.8, y_m: 0.5, yaw_deg: -150}
  posture_deg: {swing2: -45}          # arm raised: the transport posture
steps:
  - {name: to_rubble, kind: drive, to: {x_m: 0.3, y_m: 0.1, yaw_deg: -127}}
  - {name: above, kind: reach, target_m: [-1.0, -1.6, 0.45], approach: [0, 0, -1], approach_tol_deg: 10}
  - {name: down, kind: move_tcp, delta_m: [0, 0, -0.17]}
  - {name: grasp, kind: grip, width_m: 0.05, hold: {radius_m: 0.139, height_m: 0.2}}
  - {name: lift, kind: move_tcp, delta_m: [0, 0, 0.4]}
  - {name: carry, kind: reach, target_m: [1.2, -1.2, 0.8], approach: [0, 0, -1], approach_tol_deg: 20}
  - {name: drop, kind: grip, width_m: 0.2}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
  - {name: back, kind: drive, to: {x_m: 0.8, y_m: 0.5, yaw_deg: -150}}
