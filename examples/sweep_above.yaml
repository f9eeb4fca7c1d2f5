# Where should the crawler stand for the `above` reach of the main job? 40 drive targets of
# `to_rubble` (an 8 x 5 grid around the example's 0.3, 0.1), each planned up to and including
# `above`: a sweep file of `flexdrake sweep` (docs/sweep.md), and benchmarks/sweep.py's load.
#   .venv/bin/flexdrake sweep examples/sweep_above.yaml -o results/sweep_above
activity: rubble_removal.yaml
until: above
vary:
  steps.to_rubble.to.x_m: {from: 0.0, to: 0.56, steps: 8}
  steps.to_rubble.to.y_m: {from: -0.2, to: 0.4, steps: 5}
seed: 0
