"""Planner: shortest routes by taught length, blocked and failed edges, no-route results."""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest

from topo_nav.navigation.planner import (
    NoRoute,
    Planner,
    PlannerConfig,
    Route,
    edge_cost,
    plan_route,
)


def loop_graph() -> nx.Graph:
    """Two routes from "a" to "d": short a-b-d (2 m) and long a-c-e-d (3 m)."""
    g = nx.Graph()
    g.add_edge("a", "b", length_m=1.0)
    g.add_edge("b", "d", length_m=1.0)
    g.add_edge("a", "c", length_m=1.0)
    g.add_edge("c", "e", length_m=1.0)
    g.add_edge("e", "d", length_m=1.0)
    g.add_edge("d", "f")  # no taught length: default cost
    return g


def test_shortest_route_uses_taught_length():
    g = loop_graph()
    route = plan_route(g, "a", "d")
    assert isinstance(route, Route)
    assert route.nodes == ("a", "b", "d")
    assert route.cost == pytest.approx(2.0)
    assert route.legs == (("a", "b"), ("b", "d"))
    # Lengthen the short way: the planner takes the loop.
    g.edges["b", "d"]["length_m"] = 5.0
    assert plan_route(g, "a", "d").nodes == ("a", "c", "e", "d")


def test_default_cost_when_length_unknown():
    g = loop_graph()
    cfg = PlannerConfig(default_cost=4.0)
    assert edge_cost(g.edges["d", "f"], cfg) == 4.0
    assert edge_cost({"length_m": "not a number"}, cfg) == 4.0
    assert edge_cost({"length_m": 0.0}, cfg) == cfg.min_cost
    assert plan_route(g, "a", "f", config=cfg).cost == pytest.approx(6.0)


def test_blocked_edge_forces_the_loop():
    g = loop_graph()
    route = plan_route(g, "a", "d", blocked=[("d", "b")])
    assert route.nodes == ("a", "c", "e", "d")
    assert route.cost == pytest.approx(3.0)


def test_planner_replans_around_failed_edges_and_reports_no_route():
    planner = Planner(loop_graph())
    assert planner.plan("a", "d").nodes == ("a", "b", "d")
    planner.mark_failed("b", "d")
    assert planner.plan("a", "d").nodes == ("a", "c", "e", "d")
    planner.block("e", "d")
    result = planner.plan("a", "d")
    assert isinstance(result, NoRoute)
    assert not result
    assert "no path from 'a' to 'd'" in result.reason
    assert "2 edge(s) blocked or failed" in result.reason


def test_failed_cost_keeps_failed_edges_as_a_last_resort():
    planner = Planner(loop_graph(), PlannerConfig(failed_cost=10.0))
    planner.mark_failed("b", "d")
    assert planner.plan("a", "d").nodes == ("a", "c", "e", "d")
    planner.block("c", "e")
    route = planner.plan("a", "d")
    assert route.nodes == ("a", "b", "d")
    assert route.cost == pytest.approx(12.0)


def test_unknown_nodes_are_a_result_not_an_exception():
    g = loop_graph()
    r = plan_route(g, "a", "zz")
    assert isinstance(r, NoRoute)
    assert r.reason == "goal node 'zz' is not in the map"
    r = plan_route(g, "yy", "a")
    assert r.reason == "start node 'yy' is not in the map"
    g.add_node("island")
    assert isinstance(plan_route(g, "a", "island"), NoRoute)


def test_start_equals_goal_is_a_one_node_route():
    route = plan_route(loop_graph(), "c", "c")
    assert route.nodes == ("c",)
    assert route.legs == ()
    assert route.cost == 0.0


def test_integer_node_ids_are_compared_as_strings():
    g = nx.path_graph(4)
    route = plan_route(g, "0", 3)
    assert route.nodes == ("0", "1", "2", "3")


def test_planner_accepts_an_object_holding_a_graph():
    class FakeMap:
        graph = loop_graph()

    assert Planner(FakeMap()).plan("a", "b").nodes == ("a", "b")
    with pytest.raises(ValueError, match="needs a networkx graph"):
        Planner(object())


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"default_cost": 0.0}, "default_cost must be a positive number"),
        ({"min_cost": float("nan")}, "min_cost must be a positive number"),
        ({"failed_cost": -1.0}, "failed_cost must be None or >= 0"),
        ({"length_attrs": ()}, "length_attrs must name"),
    ],
)
def test_config_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PlannerConfig(**kwargs)


def test_random_graphs_match_brute_force_and_avoid_blocked_edges():
    rng = np.random.default_rng(5)
    for trial in range(30):
        g = nx.gnm_random_graph(8, 14, seed=trial)
        g = nx.relabel_nodes(g, {n: f"n{n}" for n in g.nodes})
        for a, b in g.edges:
            g.edges[a, b]["length_m"] = float(rng.uniform(0.5, 3.0))
        edges = list(g.edges)
        blocked = [edges[i] for i in rng.choice(len(edges), size=3, replace=False)]
        blocked_keys = {frozenset(e) for e in blocked}
        s, t = (f"n{i}" for i in rng.choice(8, size=2, replace=False))
        result = plan_route(g, s, t, blocked=blocked)
        best = np.inf
        for r in range(0, 7):
            for mid in itertools.permutations([n for n in g.nodes if n not in (s, t)], r):
                path = (s, *mid, t)
                pairs = list(itertools.pairwise(path))
                if all(g.has_edge(*p) and frozenset(p) not in blocked_keys for p in pairs):
                    best = min(best, sum(g.edges[p]["length_m"] for p in pairs))
        if np.isinf(best):
            assert isinstance(result, NoRoute)
        else:
            assert isinstance(result, Route)
            assert result.cost == pytest.approx(best)
            assert not any(frozenset(leg) in blocked_keys for leg in result.legs)
