# Virtual scan of the reference test field (flexdrake.scans.scene.test_field_scene).
# Regenerate the committed small scan with:
#   flexdrake scan virtual --config scans/test_field.yaml --out scans/test_field_small.e57
# Larger scans go to scans/generated/ (git-ignored), e.g.
#   flexdrake scan virtual --points 1000000 --out scans/generated/test_field_1M.ply
seed: 0
# total points over all stations (exact); 0 uses the angular steps below
n_points: 50000
# scanner origins in world, metres (tripod 1.5 m high), inside the 5 m x 5 m field
stations:
  - [-1.5, -1.0, 1.5]
  - [1.6, 0.3, 1.5]
  - [-0.3, 1.7, 1.5]
scanner:
  h_step_deg: 0.36
  v_step_deg: 0.36
  h_start_deg: 0.0
  h_fov_deg: 360.0
  v_min_deg: -60.0
  v_max_deg: 90.0
  min_range_m: 0.4
  max_range_m: 80.0
  range_noise_m: 0.002
  range_noise_per_m: 0.0
  dropout_fraction: 0.01
  grazing_soft_deg: 75.0
  grazing_cutoff_deg: 87.0
  intensity: true
  colors: true
  normals: false
