"""A lazy roadmap of the arm's postures (issue 20: paths in cluttered rooms).

Where the straight segment, the simple via paths and a short batched RRT fail, the arm must
usually be drawn in, turned and extended past the clutter, through postures that a uniform
sample of 14 positions rarely hits. The roadmap's nodes are such postures - a lattice of
compact shapes (the four arm joints bent alike to their per-axis limit, or straight; swing2
and swing3 over their ranges) at every turn1 of a grid - and uniform samples, each checked
once, in one ``check_many`` batch. Edges join every node to its nearest neighbours; their
cost is the rest-to-rest time bound of the straight motion over the joints (the largest
trapezoid time; the pump's flow is left to the shortcuts and the timing, which see it).

The search is lazy (Bohlin and Kavraki's Lazy PRM): the fastest path by Dijkstra's algorithm
(scipy.sparse.csgraph) over the edges not yet known to be blocked, then its unchecked edges
checked in one batch (:func:`flexdrake.world.paths.check_paths`, the field's bound alone) at
2 deg / 2 cm, and once they all pass, at the samples of ``World.check_path``; blocked edges
are removed and the search repeats. When no path is left, new nodes are drawn about the
midpoints of blocked edges and uniformly (node enhancement). An edge's verdict is kept for the
next step in the same world (the roadmap is built once per world, crawler pose and gripper
opening); the budget is a number of searches, not a wall time.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

# an edge is checked first at these steps (the field's bound alone), and at the path
# check's own steps (0.5 deg / 5 mm) only when it lies on a path whose edges all passed
COARSE = {"max_step_rad": math.radians(2.0), "max_step_m": 0.02}

# compact shapes: swing2 and swing3 as fractions of their ranges; bends (axis, sign)
SWING2_FRACTIONS = (0.0, 0.15, 0.3, 0.45, 0.6, 0.8, 0.95)
SWING3_FRACTIONS = (0.05, 0.5, 0.95)
BENDS = (None, ("x", 1.0), ("x", -1.0), ("y", 1.0), ("y", -1.0))


@dataclass
class Roadmap:
    """Nodes X (n, m) over the moving positions ``idx`` (m,), the fixed positions as in
    ``base`` (nq,); the first ``n_lattice`` nodes are the compact lattice. Edges: node pairs
    ``E`` (e, 2) with i < j, their ``cost`` (e,) s and ``state`` (e,): 0 not checked,
    1 free at the coarse steps, 2 free at the path check's steps, -1 blocked (kept for the
    next query). A query's start and goals are nodes after ``n_fixed``, with edges after
    ``e_fixed`` (removed by the next query)."""

    idx: np.ndarray
    base: np.ndarray
    X: np.ndarray
    weights: np.ndarray
    n_lattice: int = 0
    E: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))
    cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    n_fixed: int = 0
    e_fixed: int = 0
    time_bound: object = None  # cost(QA (e, nq), QB (e, nq)) -> (e,) s (shortcut.segment_time)
    world: object = None  # the world it was built in
    seed: int = 0

    def full(self, X) -> np.ndarray:
        Q = np.tile(self.base, (len(X), 1))
        Q[:, self.idx] = X
        return Q


def _lattice(robot, idx, base, n_turn: int, turns=None) -> np.ndarray:
    """The compact shapes (module) over the positions ``idx``, the others as in ``base``;
    at ``n_turn`` values of turn1 over its range, or at the values ``turns`` (rad)."""
    names = robot.position_names
    ix = {n: i for i, n in enumerate(names)}
    lo, hi = robot.q_lower, robot.q_upper
    arm = [n for n in names if n.startswith("arm") and n[-3:-1] == "_q"]
    out = []
    if turns is not None:
        t1 = np.asarray(turns, float)
    else:
        t1 = np.linspace(lo[ix["turn1"]], hi[ix["turn1"]], n_turn) if "turn1" in ix else np.zeros(1)
    for t in t1:
        for f2 in SWING2_FRACTIONS if "swing2" in ix else (None,):
            for f3 in SWING3_FRACTIONS if "swing3" in ix else (None,):
                for bend in BENDS:
                    c = base.copy()
                    if "turn1" in ix:
                        c[ix["turn1"]] = t
                    for n, f in (("swing2", f2), ("swing3", f3)):
                        if f is not None:
                            c[ix[n]] = lo[ix[n]] + f * (hi[ix[n]] - lo[ix[n]])
                    for n in arm:
                        c[ix[n]] = 0.0
                        if bend is not None and n.endswith("_q" + bend[0]):
                            c[ix[n]] = hi[ix[n]] if bend[1] > 0 else lo[ix[n]]
                    out.append(c[idx])
    return np.array(out)


def build_roadmap(
    world, base, idx, seed: int, n_uniform: int = 3000, n_turn: int = 25, k: int = 10
):
    """The roadmap (see module): the lattice and ``n_uniform`` uniform samples of the
    positions ``idx`` within the limits, the others as in ``base`` (nq,); the nodes the
    field's bound alone proves free (one ``check_many`` batch), each joined to its ``k``
    nearest nodes and its ``k`` nearest lattice nodes (the lattice and the uniform samples
    lie far apart in 14 dimensions: without the second set they would not meet)."""
    robot = world.robot
    base = np.asarray(base, float).copy()
    idx = np.asarray(idx)
    for i in idx:  # the lattice's other positions in the middle of their ranges
        base[i] = float(np.clip(0.0, robot.q_lower[i], robot.q_upper[i]))
    rng = np.random.default_rng(seed)
    lo, hi = robot.q_lower[idx], robot.q_upper[idx]
    L = _lattice(robot, idx, base, n_turn)
    X = np.vstack([L, rng.uniform(lo, hi, (n_uniform, len(idx)))])
    w = np.where(robot.angular_mask()[idx], 1.0, 5.0)
    rm = Roadmap(idx=idx, base=base, X=X, weights=w, seed=int(seed))
    free = world.check_many(rm.full(X), exact=False).free
    rm.X = X[free]
    rm.n_lattice = int(free[: len(L)].sum())
    rm.n_fixed = len(rm.X)
    from flexdrake.planning.shortcut import segment_time

    rm.time_bound = segment_time(robot)  # the joints' trapezoids (no pump: see module)
    _connect(rm, np.arange(rm.n_fixed), k)
    rm.e_fixed = len(rm.E)
    return rm


def _connect(rm: Roadmap, nodes: np.ndarray, k: int) -> None:
    """Edges from each of ``nodes`` to its k nearest nodes and its k nearest lattice nodes
    (weighted Euclidean), costed by the time bound; duplicates merged."""
    from scipy.spatial import cKDTree

    if len(rm.X) < 2 or len(nodes) == 0:
        return
    Y = rm.X * rm.weights
    pairs = []
    for sub in (np.arange(len(rm.X)), np.arange(rm.n_lattice)):
        if len(sub) < 2:
            continue
        kk = min(k + 1, len(sub))
        _, nb = cKDTree(Y[sub]).query(Y[nodes], k=kk)
        nb = sub[np.atleast_2d(nb).reshape(len(nodes), kk)]
        pairs.append(np.column_stack([np.repeat(nodes, kk), nb.ravel()]))
    P = np.vstack(pairs)
    P = P[P[:, 0] != P[:, 1]]
    P = np.unique(np.sort(P, axis=1), axis=0)
    if len(rm.E):  # not the edges there already
        have = set(map(tuple, rm.E.tolist()))
        P = np.array([p for p in P.tolist() if tuple(p) not in have], int).reshape(-1, 2)
    if len(P) == 0:
        return
    rm.E = np.vstack([rm.E, P])
    rm.cost = np.concatenate(
        [rm.cost, rm.time_bound(rm.full(rm.X[P[:, 0]]), rm.full(rm.X[P[:, 1]]))]
    )
    rm.state = np.concatenate([rm.state, np.zeros(len(P), np.int8)])


def _drop_query(rm: Roadmap) -> None:
    """Remove the last query's start and goal nodes and their edges."""
    rm.X = rm.X[: rm.n_fixed]
    rm.E, rm.cost, rm.state = rm.E[: rm.e_fixed], rm.cost[: rm.e_fixed], rm.state[: rm.e_fixed]


def search(
    world,
    rm: Roadmap,
    q0,
    goals,
    k: int = 16,
    time_s: float = 10.0,
    max_rounds: int = 100_000,
    n_near: int = 0,
    sigma_near: float = 0.2,
    n_end_lattice: int = 4,
):
    """The fastest free path (by the time bound) from q0 (nq,) to any of ``goals`` (g, nq)
    over the roadmap, lazily checked (see module), with the compact shapes at the start's
    and the first ``n_end_lattice`` goals' own turn1 added for this query. Returns
    ((p, nq) waypoints or None, figures)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from flexdrake.world.paths import check_paths

    t_end = time.perf_counter() + time_s
    q0 = np.asarray(q0, float)
    G = np.atleast_2d(np.asarray(goals, float))
    _drop_query(rm)
    ends = np.arange(len(rm.X), len(rm.X) + 1 + len(G))
    rm.X = np.vstack([rm.X, q0[rm.idx][None], G[:, rm.idx]])
    # the compact shapes at the start's and the goals' own turn1 and other positions: the
    # arm drawn in and extended where it stands, not at the lattice's nearest turn1
    X_end = _end_shapes(world, rm, np.vstack([q0[None], G[:n_end_lattice]]))
    if len(X_end):
        rm.X = np.vstack([rm.X, X_end])
        _connect(rm, np.arange(ends[-1] + 1, len(rm.X)), k)
    _connect(rm, ends, k)
    s, goal_nodes = int(ends[0]), ends[1:]
    Q_ends = np.vstack([q0[None], G])
    figures = {"nodes": int(rm.n_fixed), "rounds": 0, "edges_checked": 0}
    rng = np.random.default_rng(int(rm.seed) + len(rm.E))

    def full_q(i):
        return Q_ends[i - s] if s <= i < s + len(Q_ends) else rm.full(rm.X[[i]])[0]

    n = len(rm.X)
    rounds = 0
    while rounds < max_rounds and time.perf_counter() < t_end:
        rounds += 1
        live = np.flatnonzero(rm.state >= 0)
        a, b = rm.E[live, 0], rm.E[live, 1]
        c = np.maximum(rm.cost[live], 1e-9)
        M = csr_matrix(
            (np.concatenate([c, c]), (np.concatenate([a, b]), np.concatenate([b, a]))), shape=(n, n)
        )
        dist, pred = dijkstra(M, indices=s, return_predecessors=True)
        best = int(goal_nodes[np.argmin(dist[goal_nodes])])
        if not np.isfinite(dist[best]):
            # no path over the edges not known blocked: new nodes near the blocked edges
            # (Gaussian about their midpoints) and uniform ones, then search again
            n_new = _enhance(world, rm, rng, k)
            figures["added"] = figures.get("added", 0) + n_new
            if n_new == 0:
                break
            n = len(rm.X)
            continue
        path = [best]
        while path[-1] != s:
            path.append(int(pred[path[-1]]))
        path = path[::-1]
        ids = _edge_ids(rm, path)
        # unchecked edges first at the coarse steps (cheap), then the path's coarse-free
        # edges at the path check's own steps: blocked edges leave the graph at either
        blocked_any = False
        for want, steps in ((0, COARSE), (1, {})):
            todo = [e for e in ids if rm.state[e] == want]
            if not todo:
                continue
            segs = [np.array([full_q(int(rm.E[e, 0])), full_q(int(rm.E[e, 1]))]) for e in todo]
            ok = check_paths(world, segs, exact=False, **steps)
            is_end = (rm.E[todo] >= s) & (rm.E[todo] < s + len(Q_ends))
            at_end = [i for i in range(len(todo)) if not ok[i] and is_end[i].any()]
            if at_end:  # the start and goals may lie within the field's bound: exact
                ok[at_end] = check_paths(world, [segs[i] for i in at_end], exact=True, **steps)
            figures["edges_checked"] += len(todo)
            rm.state[todo] = np.where(ok, want + 1, -1)
            if not ok.all():
                blocked_any = True
                break
        if blocked_any:
            continue
        figures["rounds"] = rounds
        W = np.array([full_q(i) for i in path])
        return W, figures
    figures["rounds"] = rounds
    return None, figures


def _end_shapes(world, rm: Roadmap, Q_ends: np.ndarray) -> np.ndarray:
    """(n, m) the free compact shapes (the field's bound alone) with turn1 and the positions
    the lattice leaves alone as in each row of ``Q_ends`` (e, nq)."""
    robot = world.robot
    if "turn1" not in robot.position_names:
        return np.zeros((0, len(rm.idx)))
    it = robot.index("turn1")
    X = np.vstack([_lattice(robot, rm.idx, q, 0, turns=[q[it]]) for q in Q_ends])
    return X[world.check_many(rm.full(X), exact=False).free]


def _enhance(world, rm: Roadmap, rng, k: int, n_add: int = 600, sigma: float = 0.25) -> int:
    """Add up to ``n_add`` free nodes (after the query's own; the next query drops them):
    half Gaussian (``sigma`` rad, lengths / 5) about the midpoints of random blocked edges,
    half uniform. Returns how many were free."""
    robot = world.robot
    lo, hi = robot.q_lower[rm.idx], robot.q_upper[rm.idx]
    blocked = np.flatnonzero(rm.state < 0)
    parts = [rng.uniform(lo, hi, (n_add - n_add // 2, len(rm.idx)))]
    if len(blocked):
        e = rm.E[blocked[rng.integers(len(blocked), size=n_add // 2)]]
        mid = 0.5 * (rm.X[e[:, 0]] + rm.X[e[:, 1]])
        parts.append(np.clip(mid + rng.normal(0.0, sigma, mid.shape) / rm.weights, lo, hi))
    X = np.vstack(parts)
    X = X[world.check_many(rm.full(X), exact=False).free]
    if len(X) == 0:
        return 0
    new = np.arange(len(rm.X), len(rm.X) + len(X))
    rm.X = np.vstack([rm.X, X])
    _connect(rm, new, k)
    return len(X)


def _edge_ids(rm: Roadmap, path) -> list[int]:
    key = rm.E[:, 0] * len(rm.X) + rm.E[:, 1]
    order = np.argsort(key)
    out = []
    for a, b in itertools.pairwise(path):
        kq = min(a, b) * len(rm.X) + max(a, b)
        out.append(int(order[np.searchsorted(key[order], kq)]))
    return out
