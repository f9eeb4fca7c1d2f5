"""The warm start's fast path: a weighted least-change Newton projection onto the target.

From a nearby posture (the solution of a nearby target, as a planner's inner loop has), the
tcp is moved onto the target by Newton steps on the position constraint, each the smallest
change in the metric of the IK's own posture cost (bend smoothness, bend, pull toward the
seed), ``dq = -W^-1 J^T (J W^-1 J^T)^-1 (p_WTcp(q) - target)``, with positions that reach a
limit pinned there. It converges quadratically near a solution and costs a few forward
kinematics and 3x3 solves, where a SNOPT solve pays its set-up on every call. The result is
checked exactly as every other attempt (tcp error, limits, free check); when the projection
does not converge, :func:`flexdrake.ik.solve` falls back to SNOPT and then to a cold solve.
"""

from __future__ import annotations

import numpy as np


def newton_project(
    chain,
    q,
    free,
    target,
    W,
    g=None,
    max_iter: int = 12,
    tol_m: float = 1e-7,
    step_tol: float = 1e-5,
):
    """Project ``q`` (nq,) onto the tcp target (3,) moving the ``free`` (nq,) positions.

    W : (nq, nq) positive definite metric (only the free rows and columns are used)
    g : (nq,) optional; with it, once on target, the steps become SQP steps of the cost
        0.5 q'Wq + g'q under the linearised target (Gauss-Newton: the constraint's curvature
        left out) until the step is below ``step_tol``; the cheapest on-target iterate is
        returned

    Returns (q (nq,) within the box, on target bool).
    """
    from pydrake.multibody.tree import JacobianWrtVariable

    plant, ctx = chain.plant, chain.context
    x = chain.project(q)
    active = free.copy()
    zero = np.zeros(3)
    best = None  # (cost, x) of the cheapest on-target iterate
    descend = False
    for _ in range(max_iter):
        chain.set_q(x)
        c = chain.tcp_frame.CalcPoseInWorld(ctx).translation() - target
        if np.linalg.norm(c) < tol_m:
            if g is None:
                return x, True
            cost = float(0.5 * x @ W @ x + g @ x)
            if best is None or cost < best[0]:
                best = (cost, x)
            descend = True
        if not active.any():
            break
        J = plant.CalcJacobianTranslationalVelocity(
            ctx, JacobianWrtVariable.kQDot, chain.tcp_frame, zero, chain.world, chain.world
        )[:, active]
        Wa = W[np.ix_(active, active)]
        WinvJt = np.linalg.solve(Wa, J.T)
        A = J @ WinvJt
        if descend:
            Winv_grad = np.linalg.solve(Wa, (W @ x + g)[active])
        else:
            Winv_grad = np.zeros(int(active.sum()))
        try:
            lam = np.linalg.solve(A, c - J @ Winv_grad)
        except np.linalg.LinAlgError:
            break
        dx = -Winv_grad - WinvJt @ lam
        big = np.max(np.abs(dx))
        if big > 0.3:  # keep the linearisation honest far from the target
            dx *= 0.3 / big
        if descend and big < step_tol:
            break
        xn = x.copy()
        xn[active] += dx
        clipped = (xn < chain.lower) | (xn > chain.upper)
        xn = chain.project(xn)
        active &= ~clipped
        x = xn
    if best is not None:
        return best[1], True
    chain.set_q(x)
    c = chain.tcp_frame.CalcPoseInWorld(ctx).translation() - target
    return x, bool(np.linalg.norm(c) < tol_m)
