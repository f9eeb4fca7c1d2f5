"""The activity network as a networkx DiGraph: topological order, cycles found and named."""

from __future__ import annotations


def network(schedule):
    """``networkx.DiGraph`` with an edge pred -> succ per pair of related activities."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(schedule.activities)
    g.add_edges_from((r.pred, a.id) for a in schedule.activities.values() for r in a.preds)
    return g


def find_cycle(schedule, g=None) -> list[str]:
    """The activities of one cycle in order (empty when the network is acyclic)."""
    import networkx as nx

    g = network(schedule) if g is None else g
    try:
        edges = nx.find_cycle(g)
    except nx.NetworkXNoCycle:
        return []
    return [u for u, _v, *_ in edges]


def topological_order(schedule) -> list[str]:
    """Activity ids in a topological order; a cycle raises ScheduleError naming it."""
    import networkx as nx

    from flexdrake.errors import ScheduleError

    g = network(schedule)
    try:
        return list(nx.topological_sort(g))
    except nx.NetworkXUnfeasible:
        cycle = find_cycle(schedule, g)
        raise ScheduleError(
            f"{schedule.path or '<schedule>'}: the relationships form a cycle: "
            + " -> ".join([*cycle, cycle[0]])
        ) from None
