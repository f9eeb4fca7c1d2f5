"""Merging the PCL room_scan1/room_scan2 pair with point-to-plane ICP."""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake import scans
from flexdrake.errors import ScanError


def _rz(theta, t):
    c, s = np.cos(theta), np.sin(theta)
    X = np.eye(4)
    X[:2, :2] = [[c, -s], [s, c]]
    X[:3, 3] = t
    return X


# Both PCD files are in their own scanner frames (VIEWPOINT 0 0 0). The PCL NDT tutorial
# gives this rough guess of scan2 in scan1's frame: 0.6931 rad about z, (1.79, 0.72, 0).
GUESS = _rz(0.6931, [1.79387, 0.720047, 0.0])


@pytest.fixture(scope="module")
def room_pair(shared_scans):
    return scans.read(shared_scans / "room_scan1.pcd"), scans.read(shared_scans / "room_scan2.pcd")


@pytest.fixture(scope="module")
def refined(room_pair):
    return scans.merge(list(room_pair), icp=True, voxel_m=0.05, initial=[np.eye(4), GUESS])


def test_icp_improves_alignment(room_pair, refined):
    r = refined
    assert r.status == "ok", r.reason
    assert len(r.cloud) == len(room_pair[0]) + len(room_pair[1])
    assert r.fitness_after[1] > r.fitness_before[1] + 0.2
    assert r.rmse_after[1] < r.rmse_before[1]
    # far better than the identity pose (which only lines up floor and ceiling)
    plain = scans.merge(list(room_pair), icp=False)
    assert plain.status == "ok" and not plain.refined and plain.fitness_after[1] is None
    import open3d as o3d

    reg = o3d.pipelines.registration
    a = room_pair[0].to_open3d().voxel_down_sample(0.05)
    b = room_pair[1].to_open3d().voxel_down_sample(0.05)
    identity_fit = reg.evaluate_registration(b, a, 0.1, np.eye(4)).fitness
    final_fit = reg.evaluate_registration(b, a, 0.1, r.transforms[1] @ GUESS).fitness
    assert final_fit > identity_fit + 0.2


def test_icp_recovers_known_perturbation(room_pair, refined):
    X_best = refined.transforms[1] @ GUESS  # scan2 in scan1's frame after ICP
    D = _rz(np.radians(4.0), [0.25, -0.15, 0.05])  # known error put on scan2
    r = scans.merge(list(room_pair), icp=True, voxel_m=0.05, initial=[np.eye(4), D @ X_best])
    X = r.transforms[1] @ D @ X_best
    err = np.linalg.inv(X_best) @ X
    angle = np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1)))
    assert np.linalg.norm(err[:3, 3]) < 0.02 and angle < 0.3, (err[:3, 3], angle)
    # the correction ICP found is the inverse of the perturbation
    np.testing.assert_allclose(r.transforms[1] @ D, np.eye(4), atol=0.02)


@pytest.mark.slow  # ~20 s on a loaded 2-core machine (FPFH + RANSAC)
def test_global_registration_without_a_guess(room_pair, refined):
    """FPFH + RANSAC then ICP finds the same pose as ICP from the PCL guess."""
    X_best = refined.transforms[1] @ GUESS
    r = scans.merge(list(room_pair), icp=True, voxel_m=0.05, coarse="fpfh", seed=0)
    assert r.status == "ok", r.reason
    err = np.linalg.inv(X_best) @ r.transforms[1]
    angle = np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1)))
    assert np.linalg.norm(err[:3, 3]) < 0.03 and angle < 0.5, (err[:3, 3], angle)
    assert r.fitness_after[1] == pytest.approx(refined.fitness_after[1], abs=0.02)
    with pytest.raises(ScanError, match=r"coarse='magic' unknown"):
        scans.merge(list(room_pair), icp=True, coarse="magic")


def test_icp_keeps_exact_virtual_poses():
    """Virtual scans have exact poses; on a dense scan ICP must not move them."""
    from flexdrake.scans import virtual

    clouds = virtual.generate_test_field(200_000, seed=4)
    r = scans.merge(clouds, icp=True, voxel_m=0.03)
    assert r.status == "ok", r.reason
    for T in r.transforms:
        assert np.abs(T[:3, 3]).max() < 0.003
        assert np.abs(T[:3, :3] - np.eye(3)).max() < 0.002  # ~0.1 degree
