"""The pipes laid on their fitted cylinders (flexdrake.environment.cylinders)."""

import numpy as np

from flexdrake.environment import cylinders as C
from flexdrake.environment import laying as L
from flexdrake.environment import quality as Q
from flexdrake.environment.planes import plane_axes

AXIS = np.array([1.0, 0.0, 0.0])
CENTRE = np.array([0.0, 0.0, 1.5])
R = 0.035


def _patches(ranges_deg, length=2.0, step=0.01, radius=R, seed=0):
    """Vertices (n, 3) and outward faces (f, 3) of strips of the cylinder (AXIS through
    CENTRE, ``radius``) over the bearings ``ranges_deg`` ((lo, hi), degrees round the axis
    from +y towards +z), ``length`` metres along it, with 1 mm of noise on the radius."""
    rng = np.random.default_rng(seed)
    e1, e2 = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])  # e1 x e2 = AXIS
    verts, faces = [], []
    ts = np.arange(0.0, length + 1e-9, step)
    for lo, hi in ranges_deg:
        th = np.radians(np.arange(lo, hi + 1e-9, np.degrees(0.5 * step / radius)))
        r = radius + rng.normal(0.0, 0.001, (len(ts), len(th)))
        v = (
            CENTRE
            + ts[:, None, None] * AXIS
            + r[..., None] * (np.cos(th)[None, :, None] * e1 + np.sin(th)[None, :, None] * e2)
        ).reshape(-1, 3)
        n0 = sum(len(x) for x in verts)
        m = len(th)
        i = np.arange(len(ts) - 1)[:, None] * m
        j = np.arange(m - 1)[None, :]
        a = (i + j).ravel()
        b, c, d = a + 1, a + m, a + m + 1
        # Round the axis (a -> b), then along it (a -> c): outward.
        faces += [np.stack([a, b, d], 1) + n0, np.stack([a, d, c], 1) + n0]
        verts.append(v)
    return np.concatenate(verts), np.concatenate(faces)


def _flank_samples(ranges_deg, length=2.0, radius=R, n=4000, seed=1):
    rng = np.random.default_rng(seed)
    e1, e2 = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    lo, hi = np.radians(np.array(ranges_deg, dtype=float)).T
    k = rng.integers(0, len(lo), n)
    th = rng.uniform(lo[k], hi[k])
    t = rng.uniform(0.1, length - 0.1, n)
    return (
        CENTRE + t[:, None] * AXIS + radius * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    )


def test_refine_cylinder_recovers_a_tilted_pipe():
    rng = np.random.default_rng(3)
    axis = np.array([1.0, 0.3, 0.1])
    axis /= np.linalg.norm(axis)
    e1, e2 = plane_axes(axis)
    th = rng.uniform(-1.2, 1.2, 500)  # a 140-degree strip seen from one side
    t = rng.uniform(-1.0, 1.0, 500)
    p = np.array([0.2, -0.1, 1.0]) + t[:, None] * axis
    p = p + 0.08 * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    p += rng.normal(0, 0.001, p.shape)
    # A first guess 4 degrees and 1 cm off.
    guess = axis + 0.07 * e1
    a, c, r = C.refine_cylinder(p, guess / np.linalg.norm(guess), np.array([0.21, -0.1, 1.0]), 0.07)
    assert abs(abs(a @ axis) - 1.0) < 1e-4
    assert abs(r - 0.08) < 0.001
    d = c - np.array([0.2, -0.1, 1.0])
    assert np.linalg.norm(d - (d @ axis) * axis) < 0.001


def test_grazing_flanks_are_closed_on_the_cylinder(closes):
    # A 7 cm pipe seen from two sides (bearings -50..50 and 130..230 degrees, as two stations
    # across the room see it); its flanks round 90 and 270 degrees, seen at grazing
    # incidence or not at all, are open: two long slots of the mesh.
    seen = [(-50, 50), (130, 230)]
    verts, faces = _patches(seen)
    stations = np.array([[0.0, 3.0, 1.5], [0.0, -3.0, 1.5]])
    # The rays: each station to the vertices it faces (returns on the pipe itself).
    ends = verts[::3]
    origins = stations[(ends[:, 1] < CENTRE[1]).astype(int)]
    stats = {}
    new_v, new_f = L.cylinder_fillings(verts, faces, origins, ends, 0.02, stats)
    assert stats["cylinder_tubes"] == 1
    # The new vertices lie on the true cylinder, within a millimetre.
    d = new_v - CENTRE
    rr = np.linalg.norm(d - np.outer(d @ AXIS, AXIS), axis=1)
    assert np.abs(rr - R).max() < 0.001
    flanks = [(60, 120), (240, 300)]
    samples = _flank_samples(flanks)
    before, after = closes(verts, faces, new_v, new_f, samples)
    assert before < 0.5  # open without it
    assert after >= 0.99


def test_a_ray_through_the_laid_pipe_drops_its_faces():
    # A ray from a station to a return beyond the pipe's line (it saw through there: no
    # pipe) takes out the faces it crosses, and only those.
    verts, faces = _patches([(-50, 50), (130, 230)])
    ends = np.array([[1.0, -3.0, 1.5]])
    origins = np.array([[1.0, 3.0, 1.5]])  # crosses the pipe's axis at x = 1
    stats = {}
    new_v, new_f = L.cylinder_fillings(verts, faces, origins, ends, 0.02, stats)
    allv = np.concatenate([verts, new_v])
    hit = Q.cast(Q._scene(allv, new_f), origins, (ends - origins) / 6.0)
    assert not np.isfinite(hit).any()
    # The flanks elsewhere are closed (0.3 m away from the ray).
    samples = _flank_samples([(60, 120), (240, 300)])
    samples = samples[np.abs(samples[:, 0] - 1.0) > 0.3]
    after = Q.distance(Q._scene(allv, np.concatenate([faces, new_f])), samples)
    assert (after <= 0.01).mean() >= 0.99


def test_the_edge_of_a_box_gets_no_pipe():
    # Two faces of a box meeting at a right angle (its top and front, 1 m long), with a slot
    # open along the edge between them: their normals turn by 90 degrees round the edge,
    # but no cylinder holds them (the faces go on flat past any that touches them).
    step = 0.01
    xs = np.arange(0.0, 1.0 + 1e-9, step)
    s = np.arange(0.02, 0.3 + 1e-9, step)
    top = np.stack(np.meshgrid(xs, -s, indexing="ij"), -1).reshape(-1, 2)
    top = np.c_[top, np.zeros(len(top))]  # z = 0, y < 0: normal +z
    front = np.stack(np.meshgrid(xs, -s, indexing="ij"), -1).reshape(-1, 2)
    front = np.c_[front[:, 0], np.zeros(len(front)), front[:, 1]]  # y = 0, z < 0: normal +y
    m = len(s)
    i = np.arange(len(xs) - 1)[:, None] * m
    j = np.arange(m - 1)[None, :]
    a = (i + j).ravel()
    b, c, d = a + 1, a + m, a + m + 1
    f_top = np.concatenate([np.stack([a, d, b], 1), np.stack([a, c, d], 1)])
    f_front = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]) + len(top)
    verts = np.concatenate([top, front])
    faces = np.concatenate([f_top, f_front])
    # Orient both faces outward (+z and +y) whichever way the grids ran.
    for sel, want in ((slice(0, len(f_top)), [0, 0, 1.0]), (slice(len(f_top), None), [0, 1.0, 0])):
        f = faces[sel]
        n = np.cross(verts[f[:, 1]] - verts[f[:, 0]], verts[f[:, 2]] - verts[f[:, 0]])
        flip = n @ np.array(want) < 0
        f[flip] = f[flip][:, [0, 2, 1]]
        faces[sel] = f
    origins = np.array([[0.5, 2.0, 2.0]])
    ends = verts[::5]
    stats = {}
    _, new_f = L.cylinder_fillings(
        verts, faces, np.repeat(origins, len(ends), 0), ends, 0.02, stats
    )
    assert stats["cylinder_tubes"] == 0
    assert len(new_f) == 0
