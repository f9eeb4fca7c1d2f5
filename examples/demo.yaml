# The README's main job. Angles in degrees (pose_deg), lengths in metres (pose_m).
out_dir: results
pose_deg: {swing1: 5.0, swing2: 10.0, arm0_qy: 5.0, arm1_qy: 5.0, arm2_qy: 5.0, arm3_qy: 5.0,
           arm2_qx: -10.0, arm3_qx: -10.0, swing3: 15.0}
pose_m: {grip: 0.15}
motion_s: 6.0
