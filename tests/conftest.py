"""Shared fixtures. Real scans live in ../shared/scans beside the checkout (never in this repo)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_SCANS = REPO.parent / "shared" / "scans"


@pytest.fixture(scope="session")
def shared_scans() -> Path:
    """Folder of real scans. Missing: a failure under CI, else a skip that says why."""
    if not SHARED_SCANS.is_dir():
        msg = f"real scans not found at {SHARED_SCANS} (expected ../shared/scans beside the repo)"
        if os.environ.get("CI") or os.environ.get("FLEXDRAKE_REQUIRE_SHARED"):
            pytest.fail(msg)
        print(f"SKIP: {msg}")
        pytest.skip(msg)
    return SHARED_SCANS


def _wavy_cloud(n: int, seed: int = 0):
    """(n, 3) float, metres: noisy samples of a box and a sphere (planes, creases, corners and
    curvature)."""
    import numpy as np
    import trimesh

    rng = np.random.default_rng(seed)
    box = trimesh.creation.box(extents=(1.0, 0.8, 0.5))
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    ball.apply_translation([1.0, 0.0, 0.0])
    p = np.concatenate(
        [
            trimesh.sample.sample_surface(box, n // 2, seed=seed)[0],
            trimesh.sample.sample_surface(ball, n - n // 2, seed=seed + 1)[0],
        ]
    )
    return p + 0.001 * rng.standard_normal(p.shape)


def _wavy_prepared(n: int):
    """The wavy cloud of ``n`` points through the mesher's neighbour stage: (points (n, 3),
    oriented normals (n, 3), the neighbourhood, the valid (n,) bool mask, the MeshConfig)."""
    import numpy as np

    from flexdrake.environment import MeshConfig, prepare

    points = _wavy_cloud(n)
    cfg = MeshConfig().validated()
    hood = prepare.neighbours_kdtree(points, cfg.ks, cfg.fan_candidates)
    normals, _ = prepare.orient_normals(points, hood.normals, np.full_like(points, np.nan))
    valid = ~prepare.outlier_mask(hood.dist, hood.idx, cfg.outlier_k, cfg.outlier_ratio)
    return points, normals, hood, valid, cfg


@pytest.fixture(scope="session")
def wavy_prepared():
    """The function n -> :func:`_wavy_prepared` (a module-scoped fixture picks its size)."""
    return _wavy_prepared


def _closes(verts, faces, new_v, new_f, samples, tol_m: float = 0.01):
    """The share of ``samples`` (k, 3) within ``tol_m`` of the mesh (verts, faces) before and
    after the new vertices and faces ``new_v``, ``new_f`` are added: (before, after)."""
    from flexdrake.environment import quality as Q

    before = Q.distance(Q._scene(verts, faces), samples)
    allv = np.concatenate([verts, new_v])
    after = Q.distance(Q._scene(allv, np.concatenate([faces, new_f])), samples)
    return float((before <= tol_m).mean()), float((after <= tol_m).mean())


@pytest.fixture(scope="session")
def closes():
    """The function :func:`_closes`: how much of a surface a filling closes."""
    return _closes
