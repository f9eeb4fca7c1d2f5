"""Distance-weighted PCA normals of point neighbourhoods, and the closed-form smallest
eigenvector of many symmetric 3x3 matrices (used by :mod:`.prepare` and :mod:`.sheets`)."""

from __future__ import annotations

import numpy as np

#: Points per chunk in the neighbour search and normal estimation: it bounds the memory of
#: the temporaries (fewer fresh pages to fault in; 2e4 against 5e4: the first mesh of a
#: process 0.3-0.6 s faster at 1e6 points, later ones alike or faster).
CHUNK = 20_000

#: A neighbour q whose PCA plane is trusted: planarity (smallest eigenvalue over trace) at
#: most this, a flat patch (see ``prepare.OFF_PLANE``).
TRUSTED_PLANARITY = 0.02


def pca_normals(cols: list[np.ndarray], rows: np.ndarray, nb: np.ndarray, d: np.ndarray, drop=None):
    """Distance-weighted PCA normals of ``centres`` from neighbour rows ``nb`` (self included).

    Weights are Gaussian in the distance, with sigma the mean neighbour distance of the row;
    entries of ``drop`` (c, k) bool (None: none) weigh nothing and are left out of sigma."""
    from flexdrake.environment.compiled_pca import (
        covariances,
        gauss_exponents,
        smallest_eigenvectors,
    )

    # Compiled (:mod:`.compiled_pca`), with the arithmetic of the numpy it replaced: the
    # weights' exponents, numpy's exp in place, the weighted covariances, their eigenvectors
    # (:func:`smallest_eigenvector`'s).
    d = np.ascontiguousarray(d, dtype=np.float32)
    masked = drop is not None
    drop = drop if masked else np.zeros((1, 1), dtype=bool)
    w = np.empty(d.shape, dtype=np.float32)
    gauss_exponents(d, drop, masked, w)
    np.exp(w, out=w)
    c = np.empty((6, len(rows)))
    covariances(cols[0], cols[1], cols[2], rows, nb, w, drop, masked, c)
    vec, planarity = np.empty((len(rows), 3)), np.empty(len(rows))
    smallest_eigenvectors(c, vec, planarity)
    return vec, planarity


def smallest_eigenvector(a00, a01, a02, a11, a12, a22):
    """Unit eigenvectors (c, 3) of the smallest eigenvalue of symmetric 3x3 matrices given by
    their upper entries (c,) each, and that eigenvalue over the trace (c,).

    Closed form (Smith 1961: the eigenvalues from the trigonometric solution of the
    characteristic cubic; the eigenvector as the largest cross product of two rows of
    A - lambda I), about 5 times faster than ``np.linalg.eigh`` on many small matrices."""
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    det = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    ) / safe**3
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    lam = np.where(p > 0, q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0), q)
    d0, d1, d2 = a00 - lam, a11 - lam, a22 - lam
    # Rows r0 = (d0, a01, a02), r1 = (a01, d1, a12), r2 = (a02, a12, d2); their crosses:
    cands = [
        (a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01),  # r0 x r1
        (a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02),  # r0 x r2
        (d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02),  # r1 x r2
    ]
    norms = [x * x + y * y + z * z for x, y, z in cands]
    best = np.where(norms[1] > norms[0], 1, 0)
    best = np.where(norms[2] > np.maximum(norms[0], norms[1]), 2, best)
    vec = np.stack([np.choose(best, [cd[i] for cd in cands]) for i in range(3)], axis=1)
    size = np.sqrt(np.choose(best, norms))
    # Isotropic (every direction an eigenvector) or degenerate: any unit vector.
    vec = np.where(size[:, None] > 0, vec / np.where(size > 0, size, 1.0)[:, None], [0, 0, 1.0])
    trace = a00 + a11 + a22
    planarity = np.maximum(lam, 0.0) / np.maximum(trace, 1e-30)
    return vec, planarity
