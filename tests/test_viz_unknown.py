"""Unknown space drawn for the engineer: the frontier of the unknown (next to known free
space) as translucent boxes, decimated to coarse cells."""

from __future__ import annotations

import numpy as np

from flexdrake.occupancy.map import FREE, OCCUPIED, UNKNOWN, VoxelGrid
from flexdrake.viz.unknown import coarse_cells, unknown_mesh


def _grid():
    # a 2 m cube of 5 cm voxels: free inside, a wall of occupied voxels at x = 1.5 m, and an
    # unseen pocket (0.4 m cube) in the free space; unknown beyond the wall
    state = np.full((40, 40, 40), FREE, np.uint8)
    state[30, :, :] = OCCUPIED
    state[31:, :, :] = UNKNOWN
    state[8:16, 8:16, 8:16] = UNKNOWN
    return VoxelGrid(np.zeros(3), 0.05, state, np.array([[0.2, 1.0, 1.0]]))


def test_frontier_cells_are_the_pocket_and_the_known_edge():
    g = _grid()
    lo, edge = coarse_cells(g, cell_m=0.2)
    assert edge == 0.2
    centres = lo + edge / 2
    # the pocket (0.4..0.8 m) is among the frontier cells
    in_pocket = np.all((centres > 0.4) & (centres < 0.8), axis=1)
    assert in_pocket.sum() == 8  # the 0.4 m pocket is 2 x 2 x 2 coarse cells
    # beyond the wall only the first layer of cells touches free space: deep unknown is not drawn
    beyond = centres[:, 0] > 1.55
    assert beyond.sum() == 0  # the occupied wall separates them from the free space
    everything, _ = coarse_cells(g, cell_m=0.2, frontier=False)
    assert len(everything) > len(lo)


def test_mesh_is_boxes_and_bounded():
    g = _grid()
    V, F, n, found = unknown_mesh(g, cell_m=0.2, max_cells=5)
    assert n == 5 and found > 5
    assert V.shape == (8 * n, 3) and F.shape == (12 * n, 3)
    assert F.max() < len(V)


def test_replay_draws_the_unknown_space(tmp_path):
    from flexdrake.robot import build
    from flexdrake.viz.replay import write_replay_html

    robot = build()
    q = robot.q_default()
    Q = np.stack([q, q])
    html = tmp_path / "r.html"
    write_replay_html(html, robot=robot, environment=None, t=[0.0, 1.0], Q=Q, unknown=_grid())
    text = html.read_text()
    assert "unknown" in text
    plain = tmp_path / "p.html"
    write_replay_html(plain, robot=robot, environment=None, t=[0.0, 1.0], Q=Q)
    assert len(text) > len(plain.read_text()) + 1000  # the boxes are in the scene


def test_scan_info_unknown_reports_fractions_and_draws(tmp_path):
    import json
    from pathlib import Path

    from click.testing import CliRunner

    from flexdrake.cli.scan import cli

    scan = Path(__file__).resolve().parents[1] / "scans" / "test_field_small.e57"
    html = tmp_path / "unknown.html"
    r = CliRunner().invoke(
        cli, ["info", str(scan), "--no-floor", "--unknown-html", str(html), "--json"]
    )
    assert r.exit_code == 0, r.output
    u = json.loads(r.output)["unknown"]
    total = u["free_fraction"] + u["occupied_fraction"] + u["unknown_fraction"]
    assert abs(total - 1.0) < 1e-9
    assert 0.3 < u["free_fraction"] < 1.0 and u["unknown_fraction"] > 0.0
    assert u["unknown_cells_drawn"] > 0 and html.stat().st_size > 10_000
