"""The activity network as a networkx DiGraph: topological order, cycles named."""

from __future__ import annotations


def network(schedule):
    """``networkx.DiGraph`` with an edge pred -> succ per relationship (the edge keeps the
    relation list in ``rels``)."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(schedule.activities)
    for a in schedule.activities.values():
        for r in a.preds:
            if g.has_edge(r.pred, a.id):
                g[r.pred][a.id]["rels"].append(r)
            else:
                g.add_edge(r.pred, a.id, rels=[r])
    return g


def find_cycle(schedule) -> list[str]:
    """The activities of one cycle in order (empty when the network is acyclic)."""
    import networkx as nx

    g = network(schedule)
    try:
        edges = nx.find_cycle(g)
    except nx.NetworkXNoCycle:
        return []
    return [u for u, _v, *_ in edges]


def topological_order(schedule) -> list[str]:
    """Activity ids in a topological order (ties in file order). Assumes no cycle."""
    import networkx as nx

    pos = {k: i for i, k in enumerate(schedule.activities)}
    return list(nx.lexicographical_topological_sort(network(schedule), key=pos.__getitem__))
