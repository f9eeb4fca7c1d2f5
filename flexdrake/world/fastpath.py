"""The fast path of :class:`flexdrake.world.World`: sphere trees against the distance field.

A sphere's lower bound is the field's lower bound at its centre minus its radius; it is
refined (its children placed) only while that bound cannot decide. Mixed into ``World``,
which provides ``tree``, ``field``, ``floor_field``, ``_node_floor``, ``kin``, ``config``
and ``verifier``.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from flexdrake.world.reports import Contact, DeferredPoints, LazyContact
from flexdrake.world.spheres import group_min


class FastPath:
    """Robot-environment bounds for link poses (see the module docstring)."""

    def _field_bounds(self, c: np.ndarray, floor: np.ndarray, quick: bool = False):
        """(lower, upper) field bounds at the sphere centres c (n, 3) (the floor field for
        those marked ``floor``); ``quick``: the nearest node's looser bounds
        (:meth:`DistanceField.node_bounds`; a field seen through a view, such as the
        workpiece allowance's, gives its own)."""

        def of(fld, x):
            return fld.node_bounds(x) if quick else fld.bounds(x)

        # one field for every sphere: no split (same values as the split below)
        n_floor = int(np.count_nonzero(floor))
        if n_floor == 0 and self.field is not None:
            return of(self.field, c)
        if n_floor == len(c) and self.floor_field is not None:
            return of(self.floor_field, c)
        lo = np.full(len(c), np.inf)
        hi = np.full(len(c), np.inf)
        for fld, sel in ((self.field, ~floor), (self.floor_field, floor)):
            if fld is None or not sel.any():
                continue
            a, b = of(fld, c[sel])
            lo[sel], hi[sel] = a, b
        return lo, hi

    def _kernel_fields(self):
        """The fields as the compiled kernels take them, or None (a view's field: numpy)."""
        k = getattr(self, "_kernels", None)
        return None if k is None else k.fields(self.field, self.floor_field)

    def _env_one(self, R, p, horizon=None, keep_contacts=True):
        """:meth:`_env` of one configuration (R (1, nl, 3, 3), p (1, nl, 3)) with
        ``keep_contacts``, compiled (:mod:`.compiled`) where the fields allow it."""
        F = self._kernel_fields()
        if F is None:
            return self._env(R, p, keep_contacts=keep_contacts, horizon=horizon)
        h = self.config.horizon_m if horizon is None else horizon
        lo, up, raw = self._kernels.descend_one(
            R[0], p[0], F, float(self.config.margin_m), float(h), bool(keep_contacts)
        )
        return np.array([lo]), np.array([up]), raw

    def _env_many(self, R, p, horizon=None):
        """(lower (m,), upper (m,)) of :meth:`_env` with ``decide``, compiled where the fields
        allow it (the same verdicts and certain contacts)."""
        F = self._kernel_fields()
        if F is None:
            lo, up, _ = self._env(R, p, decide=True, horizon=horizon)
            return lo, up
        h = self.config.horizon_m if horizon is None else horizon
        return self._kernels.descend_many(R, p, F, float(self.config.margin_m), float(h))

    def _sphere_upper(self, node: np.ndarray, flo: np.ndarray, fhi: np.ndarray) -> np.ndarray:
        """(n,) upper bounds on the clearance of the shape pieces of sphere ``node`` (n,) from
        the field's bounds (flo, fhi) at their centres: at most d(c) + sd_S(c) when the
        centre is outside the shape; inside (depth delta), at most d(c) - min(delta, d(c))
        (walk towards the room)."""
        t = self.tree
        sd = t.overshoot[node] - t.radius[node]
        return np.where(sd >= 0, fhi + sd, fhi - np.clip(flo, 0.0, -sd))

    def _env(
        self, R, p, keep_contacts=False, decide=False, horizon=None, witness=None, certain=False
    ):
        """Robot-environment clearance bounds for link poses R (m, nl, 3, 3), p (m, nl, 3).

        A sphere is refined while its lower bound is below max(margin, U) (U: the config's
        best upper bound, capped at the horizon), unless its upper bound is already below the
        margin (a certain contact). With ``decide``, a configuration stops as soon as its
        verdict is fixed (a final sphere below the margin); its lower bound then is the
        minimum over its current spheres (still a valid lower bound). ``horizon`` overrides
        the config's (0: refine only to decide the verdict). With ``certain``, a
        configuration stops refining once its upper bound is below the margin (a certain
        contact: its lower bound stays valid).

        witness : a list that gets (config (k,), node (k,), centre_W (k, 3), lower (k,)) of
        the final spheres, one entry per level.

        Returns (lower (m,), upper (m,), contacts) where contacts is a list of arrays
        (config (k,), node (k,), centre_W (k, 3), lower (k,)) of final spheres below the
        margin, one entry per level."""
        m = len(R)
        t = self.tree
        margin = self.config.margin_m
        horizon = self.config.horizon_m if horizon is None else horizon
        lower = np.full(m, np.inf)
        upper = np.full(m, np.inf)
        contacts = []
        if self.field is None and self.floor_field is None:
            return lower, upper, contacts
        cfg = np.repeat(np.arange(m), len(t.roots))
        node = np.tile(t.roots, m)
        parent_lb = np.full(len(node), -np.inf)
        link_hit = np.zeros((m, len(self.kin.link_names)), bool) if keep_contacts else None
        first = True
        while len(node):
            lk = t.link[node]
            if first:  # the roots of every configuration: one gather of the links' poses
                rl = t.link[t.roots]
                c = np.einsum("mrij,rj->mri", R[:, rl], t.centre_L[t.roots]) + p[:, rl]
                c = c.reshape(-1, 3)
                first = False
            else:
                c = np.einsum("nij,nj->ni", R[cfg, lk], t.centre_L[node]) + p[cfg, lk]
            if decide and horizon <= 0.0:
                # the nearest node's bounds first; the full ones only for the spheres they
                # leave undecided (neither free nor a certain contact) in configurations
                # they leave undecided: the same verdicts, since the full bounds are never
                # looser
                floor = self._node_floor[node]
                flo, fhi = self._field_bounds(c, floor, quick=True)
                sub = self._sphere_upper(node, flo, fhi)
                open_ = (flo - t.radius[node] < margin) & (sub >= margin)
                # a configuration with a certain contact among these is decided: its other
                # spheres keep the quick bounds (valid, only looser: its lower bound may be
                # lower than with the full bounds)
                sure = np.zeros(m, bool)
                sure[cfg[sub < margin]] = True
                open_ = np.flatnonzero(open_ & ~sure[cfg])
                if len(open_):
                    flo[open_], fhi[open_] = self._field_bounds(c[open_], floor[open_])
            else:
                flo, fhi = self._field_bounds(c, self._node_floor[node])
            # a child holds part of its parent's piece of the shape, so the parent's bound
            # holds for it too: bounds only rise with refinement (verdicts are monotone)
            slb = np.maximum(flo - t.radius[node], parent_lb)
            # the shape's clearance is at most d(c) + sd_S(c) when c is outside the shape;
            # inside (depth delta), at most d(c) - min(delta, d(c)) (walk towards the room)
            sub = self._sphere_upper(node, flo, fhi)
            group_min(sub, cfg, upper)
            thr = np.maximum(margin, np.minimum(upper, horizon))[cfg]
            refine = (slb < thr) & ~t.leaf[node] & (sub >= margin)
            final = ~refine
            group_min(slb[final], cfg[final], lower)
            if witness is not None:
                witness.append((cfg[final], node[final], c[final], slb[final]))
            if keep_contacts:
                hit = final & (slb < margin)
                if hit.any():
                    contacts.append((cfg[hit], node[hit], c[hit], slb[hit]))
                    link_hit[cfg[hit], lk[hit]] = True
                # a link already in contact needs no finer spheres below the margin
                drop = refine & (slb < margin) & link_hit[cfg, lk]
                if drop.any():
                    group_min(slb[drop], cfg[drop], lower)
                    refine &= ~drop
            if certain:
                done = (upper < margin)[cfg]
                group_min(slb[refine & done], cfg[refine & done], lower)
                if witness is not None and (refine & done).any():
                    sel = refine & done
                    witness.append((cfg[sel], node[sel], c[sel], slb[sel]))
                refine &= ~done
            if decide:
                done = (lower < margin)[cfg]
                group_min(slb[refine & done], cfg[refine & done], lower)
                refine &= ~done
            ch = t.children[node[refine]]
            valid = ch >= 0
            k = valid.sum(axis=1)
            cfg = np.repeat(cfg[refine], k)
            parent_lb = np.repeat(slb[refine], k)
            node = ch[valid]
        return lower, upper, contacts

    def _env_contacts(self, raw) -> list[Contact]:
        """Group raw sphere contacts (one configuration) by (link, part); the part and the
        point come from the true mesh (closest point to the sphere centre; in a scene of one
        part, found when the point is first read: :class:`.reports.LazyContact`)."""
        import open3d as o3d

        if not raw:
            return []
        if len(raw) == 1:
            _, node, centre, lb = raw[0]
        else:
            node = np.concatenate([r[1] for r in raw])
            centre = np.concatenate([r[2] for r in raw])
            lb = np.concatenate([r[3] for r in raw])
        out = []
        floor_nodes = self._node_floor[node]
        link_all = self.tree.link[node]
        if getattr(self, "unknown_field", None) is not None:
            from flexdrake.world.unknown import unknown_contacts

            is_unknown, found = unknown_contacts(self, link_all, centre, lb, floor_nodes)
            for li, d, voxel in found:
                out.append(Contact(self.kin.link_names[li], "unknown", "unknown", d, voxel))
        else:
            is_unknown = None
        names = self.kin.link_names
        # plain lists: a check has about ten raw contacts (numpy's calls cost more)
        links, lows, floors = link_all.tolist(), lb.tolist(), floor_nodes.tolist()
        skip = is_unknown.tolist() if is_unknown is not None else [False] * len(links)
        for floor in (False, True):
            sc = self.verifier.floor if floor else self.verifier.full
            if sc is None:
                continue
            keep = [f == floor and not u for f, u in zip(floors, skip, strict=True)]
            if not any(keep):
                continue
            if len(sc.names) == 1:  # one part: each link's lowest sphere alone is kept
                sel = _lowest_per_key(links, lows, keep)
                # its name is known: the points on the mesh found when first read
                pts = DeferredPoints(sc.scene, centre[sel])
                part = sc.names[0]
                for j, k in enumerate(sel):
                    point = partial(pts.get, j)
                    out.append(LazyContact(names[links[k]], part, "environment", lows[k], point))
                continue
            sel = [k for k, w in enumerate(keep) if w]
            res = sc.scene.compute_closest_points(o3d.core.Tensor(centre[sel].astype(np.float32)))
            cp = res["points"].numpy().astype(float)
            gid = res["geometry_ids"].numpy().astype(np.int64).tolist()
            n = len(sc.names) + 1
            keys = [links[k] * n + g for k, g in zip(sel, gid, strict=True)]
            for i in _lowest_per_key(keys, [lows[k] for k in sel], None):
                k = sel[i]
                out.append(
                    Contact(names[links[k]], sc.names[gid[i]], "environment", lows[k], cp[i])
                )
        out.sort(key=lambda c: c.distance_m)
        return out


def _lowest_per_key(keys: list, lows: list, keep: list | None) -> list[int]:
    """Indices of the lowest entry of each distinct key (the first of equal lows), by key,
    over the entries ``keep`` marks (None: all)."""
    best: dict = {}
    for k, (key, d) in enumerate(zip(keys, lows, strict=True)):
        if keep is not None and not keep[k]:
            continue
        j = best.get(key)
        if j is None or d < lows[j]:
            best[key] = k
    return [best[key] for key in sorted(best)]
