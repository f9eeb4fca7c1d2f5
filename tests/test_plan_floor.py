"""Issue 11 §3: a warning when the crawler's start pose floats above the scanned floor or sits
below it (the scan is not in the robot's frame)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexdrake.environment import Environment
from flexdrake.planning import Activity
from flexdrake.planning.loading import _add_entry, start_floor_warning

REPO = Path(__file__).resolve().parents[1]

YAML = """
environment:
  - {{file: {scan}, transform: [0, 0, {dz}, 0]}}
start:
  base: {{x_m: 0.0, y_m: 0.0, yaw_deg: 0}}
steps:
  - {{name: wait, kind: wait, seconds: 1}}
"""


def _warning(dz):
    scan = REPO / "scans" / "test_field_small.e57"
    a = Activity.from_yaml(YAML.format(scan=scan, dz=dz), base_dir=REPO)
    env = Environment()
    for i, e in enumerate(a.environment):
        _add_entry(env, a, i, e)
    return start_floor_warning(a, env)


@pytest.mark.parametrize(
    ("dz", "expected"),
    [(0.0, None), (-0.12, "floats 0.1"), (0.2, "sits 0.2")],
)
def test_start_pose_against_the_floor_found(dz, expected):
    w = _warning(dz)
    if expected is None:
        assert w is None
    else:
        assert w is not None and expected in w, w
