"""Routes over the topological map: edge costs, blocked and failed edges, replanning.

Pure: a networkx graph in, a :class:`Route` or a :class:`NoRoute` out. No file I/O,
no randomness. The graph is the map's graph (``TopoMap.graph``) or any undirected
``networkx.Graph`` whose nodes are string ids.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Hashable, Iterable
from dataclasses import dataclass, field
from typing import Any

import networkx as nx

Edge = tuple[str, str]

#: Edge attributes that may hold the taught length in world units, tried in order.
LENGTH_ATTRS = ("length_m", "length", "taught_length", "odometry_length")


def edge_key(a: Hashable, b: Hashable) -> Edge:
    """The undirected key of the edge between ``a`` and ``b``: the ids, sorted."""
    x, y = str(a), str(b)
    return (x, y) if x <= y else (y, x)


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`Planner`.

    Attributes
    ----------
    length_attrs
        Edge attributes that may hold the taught length (world units), tried in order.
    default_cost
        Cost of an edge with no usable taught length (one "hop").
    min_cost
        Floor on every edge cost, so a zero-length edge still costs something and the
        shortest route also prefers fewer legs.
    failed_cost
        ``None`` (default): a failed edge is left out of every later route, like a
        blocked one. A number: a failed edge stays usable at this extra cost, so the
        planner falls back on it when nothing else reaches the goal.
    """

    length_attrs: tuple[str, ...] = LENGTH_ATTRS
    default_cost: float = 1.0
    min_cost: float = 1e-3
    failed_cost: float | None = None

    def __post_init__(self) -> None:
        if not self.length_attrs:
            raise ValueError("length_attrs must name at least one edge attribute")
        for name in ("default_cost", "min_cost"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.failed_cost is not None and not (
            math.isfinite(self.failed_cost) and self.failed_cost >= 0
        ):
            raise ValueError(f"failed_cost must be None or >= 0, got {self.failed_cost!r}")


@dataclass(frozen=True)
class Route:
    """A chain of nodes from ``nodes[0]`` to ``nodes[-1]`` and its total cost."""

    nodes: tuple[str, ...]
    cost: float

    @property
    def start(self) -> str:
        return self.nodes[0]

    @property
    def goal(self) -> str:
        return self.nodes[-1]

    @property
    def legs(self) -> tuple[Edge, ...]:
        """Directed ``(from, to)`` pairs, one per leg."""
        return tuple(itertools.pairwise(self.nodes))

    def __len__(self) -> int:
        return len(self.nodes)

    def __bool__(self) -> bool:
        return True


@dataclass(frozen=True)
class NoRoute:
    """The result when the goal cannot be reached: why, in words a person reads."""

    start: str
    goal: str
    reason: str

    def __bool__(self) -> bool:
        return False


def edge_cost(data: dict[str, Any], config: PlannerConfig) -> float:
    """Cost of one edge from its attributes: the taught length, or the default."""
    for name in config.length_attrs:
        value = data.get(name)
        if value is None:
            continue
        try:
            length = float(value)
        except (TypeError, ValueError):
            continue
        if math.isfinite(length) and length >= 0:
            return max(length, config.min_cost)
    return max(config.default_cost, config.min_cost)


def plan_route(
    graph: nx.Graph,
    start: Hashable,
    goal: Hashable,
    blocked: Iterable[Edge] = (),
    failed: Iterable[Edge] = (),
    config: PlannerConfig | None = None,
) -> Route | NoRoute:
    """Shortest route from ``start`` to ``goal`` avoiding blocked (and failed) edges.

    An edge whose attribute ``"blocked"`` is true (``topo-nav map edit --block-edge``)
    is avoided like one in ``blocked``.

    Dijkstra over :func:`edge_cost`; node ids are compared as strings. Returns a
    :class:`NoRoute` (never raises) when either node is not in the graph or no
    usable path joins them.
    """
    cfg = config or PlannerConfig()
    ids = {str(n): n for n in graph.nodes}
    s, g = str(start), str(goal)
    for name, node in (("start", s), ("goal", g)):
        if node not in ids:
            return NoRoute(s, g, f"{name} node {node!r} is not in the map")
    if s == g:
        return Route((s,), 0.0)
    blocked_keys = {edge_key(*e) for e in blocked}
    failed_keys = {edge_key(*e) for e in failed}

    def weight(a: Hashable, b: Hashable, data: dict[str, Any]) -> float | None:
        key = edge_key(a, b)
        if key in blocked_keys or data.get("blocked"):
            return None
        cost = edge_cost(data, cfg)
        if key in failed_keys:
            if cfg.failed_cost is None:
                return None
            cost += cfg.failed_cost
        return cost

    try:
        cost, path = nx.single_source_dijkstra(graph, ids[s], ids[g], weight=weight)
    except nx.NetworkXNoPath:
        avoided = len(blocked_keys) + (len(failed_keys) if cfg.failed_cost is None else 0)
        why = f" with {avoided} edge(s) blocked or failed" if avoided else ""
        in_map = sum(1 for _, _, v in graph.edges(data="blocked") if v)
        if in_map:
            why += f"{' and' if avoided else ' with'} {in_map} edge(s) blocked in the map"
        return NoRoute(s, g, f"no path from {s!r} to {g!r}{why}")
    return Route(tuple(str(n) for n in path), float(cost))


@dataclass
class Planner:
    """Plans and replans over one map for one run, remembering blocked and failed edges.

    ``blocked`` edges are known closed before the run starts (or closed by an
    operator); ``failed`` edges are ones a leg tried and could not traverse.
    """

    graph: nx.Graph
    config: PlannerConfig = field(default_factory=PlannerConfig)
    blocked: set[Edge] = field(default_factory=set)
    failed: set[Edge] = field(default_factory=set)

    def __post_init__(self) -> None:
        graph = self.graph
        if not isinstance(graph, nx.Graph):
            graph = getattr(graph, "graph", None)
        if not isinstance(graph, nx.Graph):
            raise ValueError(f"Planner needs a networkx graph or a map, got {type(self.graph)}")
        self.graph = graph
        self.blocked = {edge_key(*e) for e in self.blocked}
        self.failed = {edge_key(*e) for e in self.failed}

    def block(self, a: Hashable, b: Hashable) -> None:
        """Keep the edge ``a``–``b`` out of every route of this run."""
        self.blocked.add(edge_key(a, b))

    def mark_failed(self, a: Hashable, b: Hashable) -> None:
        """Record that a leg over ``a``–``b`` failed; later routes avoid it."""
        self.failed.add(edge_key(a, b))

    def plan(self, start: Hashable, goal: Hashable) -> Route | NoRoute:
        """The shortest usable route now, given what is blocked and what failed."""
        return plan_route(self.graph, start, goal, self.blocked, self.failed, self.config)

    def cost(self, a: Hashable, b: Hashable) -> float:
        """Cost of the edge ``a``–``b`` (ignoring blocked and failed marks)."""
        return edge_cost(self.graph.edges[a, b], self.config)
