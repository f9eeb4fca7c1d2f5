# The flexible-arm decommissioning robot. Lengths in m, masses in kg, angles in degrees
# (fields named *_deg), rates in deg/s or m/s, accelerations in deg/s^2 or m/s^2.
# `flexdrake model export` regenerates models/flexarm.sdf and models/flexarm.urdf from this file.
name: flexarm
crawler:
  length_m: 1.4
  width_m: 0.9
  height_m: 0.6
  track_width_m: 0.25
  track_height_m: 0.35
  floor_clearance_m: 0.01      # collision shapes start 10 mm above the (noisy) scanned floor
  mass_kg: 900.0
  forward_rate_m_s: 0.1
  forward_accel_m_s2: 0.1
  turn_rate_deg_s: 10.0
  turn_accel_deg_s2: 20.0
column:
  mount_x_m: 0.25
  turntable_height_m: 0.15
  turntable_radius_m: 0.3
  length_m: 1.2
  radius_m: 0.12
  mass_kg: 150.0
  turn1: {lower_deg: -170.0, upper_deg: 170.0, rate_deg_s: 10.0, accel_deg_s2: 20.0}
  swing1: {lower_deg: -30.0, upper_deg: 60.0, rate_deg_s: 10.0, accel_deg_s2: 20.0}
  swing2: {lower_deg: -45.0, upper_deg: 90.0, rate_deg_s: 10.0, accel_deg_s2: 20.0}
arm:
  root_length_m: 0.25
  sets:
    - {name: upper_arm, length_m: 1.0}
    - {name: forearm, length_m: 0.9}
  joints_per_set: 2
  radius_m: 0.09               # collision capsule around the tube and its pistons
  mass_per_m_kg: 40.0
  bend_limit_deg: 22.5         # the piston limit of each ball joint, per bend axis
  bend_rate_deg_s: 10.0
  bend_accel_deg_s2: 20.0
  piston_offset_m: 0.065
  piston_span_m: 0.12
  piston_radius_m: 0.02
wrist:
  length_m: 0.35               # swing3 axis to the suspension housing end; clears the arm at full contraction
  radius_m: 0.07
  slider_length_m: 0.25
  palm_length_m: 0.1
  palm_width_m: 0.3
  finger_length_m: 0.22
  finger_thickness_m: 0.03
  mass_kg: 40.0
  swing3: {lower_deg: -90.0, upper_deg: 90.0, rate_deg_s: 10.0, accel_deg_s2: 20.0}
  suspension: {lower_m: -0.15, upper_m: 0.15, rate_m_s: 0.05, accel_m_s2: 0.1}
  turn2: {lower_deg: -180.0, upper_deg: 180.0, rate_deg_s: 10.0, accel_deg_s2: 20.0}
  grip: {lower_m: 0.0, upper_m: 0.2, rate_m_s: 0.02, accel_m_s2: 0.05}
# Water hydraulics: one pump feeds every cylinder and motor, so coordinated motion is limited
# by flow as well as by each joint's rate (see docs/plan.md for where the numbers come from).
hydraulics:
  pump_flow_l_min: 30.0          # a water pump of the Danfoss Nessie PAH 20-25 class (~30-36 l/min)
  volumetric_efficiency: 0.9     # flow drawn = displaced volume / 0.9 (water: more leakage than oil)
  arm_piston_bore_m: 0.032       # the four pistons of every flexible joint (strokes: piston_strokes)
  arm_piston_rod_m: 0.018
  actuators:
    - {position: swing1, kind: cylinder, bore_m: 0.08, rod_m: 0.045, lever_m_rad: 0.25}
    - {position: swing2, kind: cylinder, bore_m: 0.08, rod_m: 0.045, lever_m_rad: 0.25}
    - {position: swing3, kind: cylinder, bore_m: 0.05, rod_m: 0.028, lever_m_rad: 0.12}
    - {position: suspension, kind: cylinder, bore_m: 0.05, rod_m: 0.028, lever_m_rad: 1.0}
    - {position: grip, kind: cylinder, bore_m: 0.04, rod_m: 0.02, lever_m_rad: 1.0}
    - {position: turn1, kind: motor, displacement_m3_rad: 4.8e-4}   # 50 cm3/rev motor, 60:1 slewing gear
    - {position: turn2, kind: motor, displacement_m3_rad: 9.5e-5}   # 20 cm3/rev motor, 30:1 gear
