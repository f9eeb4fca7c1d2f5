"""Many configurations at once: :meth:`World.check_many` (mixed into
:class:`flexdrake.world.World`, which provides the fast path's ``_env``, ``kin``,
``self_screen``, ``robot``, ``config``, ``query``, ``reach`` and ``env_box``).

The verdicts are those of :meth:`World.check`; spheres are refined only as far as each
verdict needs, the exact second opinion (:mod:`.exact`) runs only where the field's two
bounds straddle the margin (an upper bound below it is a certain contact), and Drake's exact
self distance only where the room says free, and there only for the link pairs whose sphere
bound (:mod:`.compiled`) is below the margin.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from flexdrake.results import Status, worst
from flexdrake.world import exact
from flexdrake.world.reports import ManyReport
from flexdrake.world.selfcheck import exact_rows


class ManyChecks:
    """:meth:`check_many` (see the module docstring)."""

    def _many_chunk(self, Q: np.ndarray, accurate: bool = False, second_opinion: bool = True):
        """Environment bounds for a chunk; self clearance exactly (Drake) where the
        environment says free, else the root-sphere-pair lower bound (the verdict is already
        colliding, and the minimum stays a valid lower bound)."""
        R, p = self.fk.many(Q)
        env, up = self._env_many(R, p, None if accurate else 0.0)
        self_d = np.empty(len(Q))
        col = env < self.margin_m
        # the exact pass only where the bounds straddle the margin: an upper bound below it
        # is a certain contact (the exact pass could not free it)
        ask = np.flatnonzero(
            col & (up >= self.margin_m) & (self.robot.limit_violation(Q) <= self.config.limit_tol)
        )
        if len(ask) and second_opinion:  # the exact second opinion where the field cannot decide
            e = exact.env_lower(self, R[ask], p[ask], verdict_only=not accurate)
            # only as far as the verdict needs (like the fast path's refinement), unless
            # ``accurate``: any value >= the margin is a valid lower bound
            env[ask] = np.maximum(env[ask], e if accurate else np.minimum(e, self.margin_m))
            col = env < self.margin_m
        if col.any():
            self_d[col] = self.self_screen.link_bound(R[col], p[col])
        horizon = max(self.config.self_horizon_m, self.margin_m)
        bound = col.copy()
        free = np.flatnonzero(~col)
        if len(free):
            # the sphere-pair bounds of every free row; Drake's exact distance only for the
            # link pairs they leave (below the margin; with ``accurate``, those that may hold
            # the smallest distance below the horizon, as in check)
            lo, thr, _ = self._kernels.self_many(R[free], p[free], self.margin_m, horizon)
            ask = lo <= thr[:, None] if accurate else lo < self.margin_m
            with self.query() as dm:
                for k, i in enumerate(free.tolist()):
                    rows = np.flatnonzero(ask[k])
                    if len(rows):
                        dm.set_positions(Q[i])
                    d = exact_rows(self, dm, rows, lo[k], R[i], p[i], horizon, -np.inf)[0]
                    others = lo[k][~ask[k]]
                    b = float(others.min()) if len(others) else np.inf
                    self_d[i] = min(b, d)
                    bound[i] = b < d or d >= horizon
        return env, self_d, bound, self._base(p)

    def check_many(self, Q, accurate: bool = False, exact: bool = True) -> ManyReport:
        """Check every row of Q (m, nq), in threads over chunks (one Drake context each).

        Returns a :class:`ManyReport` of (m,) arrays: ``statuses`` (ok | colliding |
        invalid), ``colliding`` (not free), ``min_clearance_m``, ``env_clearance_m``,
        ``self_clearance_m`` (lower bounds, m), ``self_clearance_is_bound``,
        ``limit_violation``. The verdicts are those of :meth:`check`. By default spheres are
        refined only as far as the verdict needs (fast; a clearance above the margin is then
        a loose bound), with ``accurate`` as far as :meth:`check` refines (within its
        deviation bound below the horizon). For colliding rows the self part of the bound is
        coarse (one sphere per link; ``self_clearance_is_bound`` is true); for free rows it is
        Drake's exact distance where a link pair's sphere bound is below the margin (with
        ``accurate``: where it may hold the smallest distance below the horizon), else that
        bound (``self_clearance_is_bound``). ``exact=False``
        skips the exact second opinion (:mod:`flexdrake.world.exact`): the field's bound
        alone, stricter and faster (a sampling planner's validity test, whose paths are then
        checked with it)."""
        Q = self.check_Q(Q)
        m = len(Q)
        n_threads = self.config.threads or os.cpu_count() or 1
        chunk = self.config.chunk
        pieces = [Q[s : s + chunk] for s in range(0, m, chunk)]
        if n_threads > 1 and len(pieces) > 1:
            with ThreadPoolExecutor(min(n_threads, len(pieces))) as pool:
                out = list(pool.map(lambda x: self._many_chunk(x, accurate, exact), pieces))
        else:
            out = [self._many_chunk(x, accurate, exact) for x in pieces]
        if out:
            env, self_d, bound, base = (np.concatenate([o[k] for o in out]) for k in range(4))
        else:
            env, self_d, bound, base = np.zeros(0), np.zeros(0), np.zeros(0, bool), np.zeros((0, 3))
        lower = np.minimum(env, self_d)
        violation = self.robot.limit_violation(Q) if m else np.zeros(0)
        invalid = violation > self.config.limit_tol
        contact = lower < self.margin_m
        statuses = np.where(
            invalid, Status.INVALID.value, np.where(contact, Status.COLLIDING.value, "ok")
        ).astype("<U9")
        n_inv, n_col = int(invalid.sum()), int((contact & ~invalid).sum())
        status = worst(([Status.INVALID] if n_inv else []) + ([Status.COLLIDING] if n_col else []))
        reason = (
            ""
            if status.ok
            else (
                f"of {m} configurations {m - n_inv - n_col} free, {n_col} colliding, "
                f"{n_inv} beyond the joint limits"
            )
        )
        warnings = list(self.warnings)
        if self.env_box is not None and self.reach.base_link >= 0 and m:
            gap = self.reach.gap_m(base, self.env_box)
            far = np.flatnonzero(gap > 0)
            if len(far):
                k = int(far[0])
                rows = ", ".join(str(int(i)) for i in far[:10]) + (" ..." if len(far) > 10 else "")
                warnings.append(
                    f"rows {rows}: " + self.reach.outside_warning(base[k], self.env_box, gap[k])
                )
        return ManyReport(
            status=status,
            reason=reason,
            statuses=statuses,
            min_clearance_m=lower,
            env_clearance_m=env,
            self_clearance_m=self_d,
            self_clearance_is_bound=bound,
            limit_violation=np.asarray(violation, float),
            margin_m=self.margin_m,
            warnings=warnings,
            clearance_kind=self.clearance_kind,
        )
