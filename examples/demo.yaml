# The README's main job: reach above the rubble cone in the virtual test field.
# Angles in degrees (*_deg), lengths in metres (*_m).
scan: scans/test_field_small.e57
mesh_method: paper
mesh_preset: mobile
out_dir: results
base_xy_m: [0.3, 0.1]
base_yaw_deg: -127.0
start_pose_deg: {swing2: -45.0}   # arm raised: the transport posture
target_m: [-1.0, -1.6, 0.25]
approach: [0.0, 0.0, -1.0]
margin_m: 0.02
motion_s: 8.0
