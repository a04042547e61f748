"""A map in other tools' formats: GraphML, LCAS ``tmap2`` YAML and GeoJSON.

Pure functions from a :class:`~topo_nav.mapping.topomap.TopoMap` to text; the
command (``topo-nav map export``) writes the file. Positions are the nodes' taught
poses ``(x, y, z, yaw)`` in the map frame (metres, radians), where the source had
them. The ``.rrd`` export (rerun) lives with the other rerun code, in
:mod:`topo_nav.runlog.map_rrd`, since mapping never reaches the viewer.

- :func:`to_graphml`: the graph for networkx, Gephi, yEd; node attributes flattened
  to scalars (``x``, ``y``, ``z``, ``yaw``, ``source``, ``stamp``, ``features``, and
  ``name`` and ``source_map`` where set), edge attributes ``kind``, ``length`` (metres,
  where taught), ``matches``, ``inliers`` (and ``blocked`` on a blocked edge).
- :func:`to_tmap2`: the topological map of LCAS ``topological_navigation``, for ROS 2
  by default: laid out as the ``humble-dev`` branch's
  ``test/conf/network_autogen.tmap2.yaml`` (top-level ``meta.last_updated`` as
  ``YYYY-MM-DD_HH-MM-SS``, ``metric_map``, ``name``, ``nodes``, ``pointset``,
  ``transformation``; per node ``meta {map, node, pointset}`` and ``node {edges,
  localise_by_topic, name, parent_frame, pose, properties, restrictions_planning,
  restrictions_runtime, verts}``) with every edge's action, action type and goal as
  ``config/navigation_goal.yaml`` gives them (``NavigateToPose``,
  ``geometry_msgs/PoseStamped``, ``goal.target_pose {header.frame_id:
  $node.parent_frame, pose: $node.pose}``), which ``edge_action_manager2.py`` turns
  into a Nav2 ``NavigateToPose`` goal. ``ros=1`` writes ROS 1's ``move_base`` /
  ``move_base_msgs/MoveBaseGoal`` edges instead (the ``noetic`` branch's form; ROS 2
  says ``move_base`` is not supported). tmap2 edges are directed, so each map edge
  becomes one edge either way; our edge kind, length and inliers go in the edge's
  ``properties``. A node with a place name (node attribute ``"name"``) is named by it
  (else by its id) and tagged with it (``meta.tag``, which ``manager2.py`` looks nodes
  up by); a blocked edge has ``restrictions_planning: "False"``.
- :func:`to_nav2`: the route graph of the Nav2 Route Server (``nav2_route``), as its
  GeoJSON loader (``geojson_graph_file_loader.cpp``) reads one: a ``FeatureCollection``
  whose ``Point`` features are nodes and ``LineString`` features edges, every
  ``properties.id`` an unsigned integer unique across nodes and edges, each edge's
  ``startid`` and ``endid`` naming node ids, and each map edge written in both
  directions (the route server's edges are directed) with its ``cost`` in metres
  (the taught length, else the straight line). Nodes carry ``frame`` (the map frame)
  and, under ``metadata``, their ``name`` (the node attribute ``"name"`` where set,
  else the node id) and ``keyframe`` (our node id); edges carry their kind, inliers
  and, where set, ``blocked`` under ``metadata`` (the file format has no closed edge:
  the route server routes over a blocked one unless it is closed at run time). A map
  whose node ids are all integers keeps them as the route server's node ids.
  ``geojson`` is this format.
"""

from __future__ import annotations

import io
import json
import math
from datetime import UTC, datetime
from typing import Any

import networkx as nx

from ..errors import InputError
from ..records import PoseXYZYaw
from .topomap import TopoMap

#: The ``crs`` member of the GeoJSON export: the map's own frame, in metres.
LOCAL_CRS = {"type": "name", "properties": {"name": "topo_nav map frame, local metres"}}
#: tmap2 edge action, action type and goal template by ROS version: ROS 2 as LCAS
#: ``topological_navigation`` (humble-dev) ``config/navigation_goal.yaml``, ROS 1 as
#: its ``move_base`` edges.
TMAP2_ACTIONS = {
    2: ("NavigateToPose", "geometry_msgs/PoseStamped"),
    1: ("move_base", "move_base_msgs/MoveBaseGoal"),
}
_TMAP2_GOAL = {"target_pose": {"header": {"frame_id": "$node.parent_frame"}, "pose": "$node.pose"}}
#: Largest id the route server holds (its ids are C++ ``unsigned int``).
NAV2_MAX_ID = 2**32 - 1
#: tmap2 goal tolerances of every node (metres, radians).
XY_GOAL_TOLERANCE = 0.3
YAW_GOAL_TOLERANCE = 0.2
#: Corners of each node's tmap2 influence zone (a regular polygon about the node).
ZONE_CORNERS = 8
#: Largest radius of that zone, metres; less where nodes are closer (half the gap).
ZONE_RADIUS = 0.75


def _pose(m: TopoMap, node: str) -> PoseXYZYaw | None:
    p = m.pose(node)
    return None if p is None else tuple(float(v) for v in p)  # type: ignore[return-value]


def _length(value: Any) -> float | None:
    return None if value is None else float(value)


def to_graphml(m: TopoMap) -> str:
    """The map as GraphML text: nodes with scalar attributes, edges with kind and length.

    Attributes a node lacks (no pose, no stamp) are left out of that node rather than
    written as NaN; ``networkx.read_graphml`` reads the file back.
    """
    g = nx.Graph(name=str(m.meta.get("name", "topo_nav map")))
    for n in m.nodes:
        image, stamp = m.origin(n)
        attrs: dict[str, Any] = {"source": image, "features": len(m.snapshot(n))}
        if stamp is not None:
            attrs["stamp"] = float(stamp)
        pose = _pose(m, n)
        if pose is not None:
            attrs.update(zip(("x", "y", "z", "yaw"), pose, strict=True))
        attrs.update({k: v for k in ("name", "source_map") if (v := m.graph.nodes[n].get(k))})
        g.add_node(n, **attrs)
    for a, b, d in m.graph.edges(data=True):
        attrs = {"kind": d["kind"], "matches": int(d["matches"]), "inliers": int(d["inliers"])}
        if (length := _length(d.get("length"))) is not None:
            attrs["length"] = length
        if d.get("blocked"):
            attrs["blocked"] = True
        g.add_edge(a, b, **attrs)
    buf = io.BytesIO()
    nx.write_graphml(g, buf, encoding="utf-8")
    return buf.getvalue().decode("utf-8")


def _quaternion(yaw: float) -> dict[str, float]:
    return {"w": math.cos(yaw / 2), "x": 0.0, "y": 0.0, "z": math.sin(yaw / 2)}


def _require_poses(m: TopoMap, fmt: str) -> dict[str, PoseXYZYaw]:
    poses = {n: p for n in m.nodes if (p := _pose(m, n)) is not None}
    if len(poses) < len(m):
        raise InputError(
            f"--format {fmt} needs a pose on every node; {len(m) - len(poses)} of {len(m)} "
            "have none (build the map from a source with poses)"
        )
    return poses


def zone_radius(poses: dict[str, PoseXYZYaw]) -> float:
    """The tmap2 zone radius: :data:`ZONE_RADIUS`, or half the closest two nodes' gap."""
    xy = [p[:2] for p in poses.values()]
    gaps = [math.dist(a, b) for i, a in enumerate(xy) for b in xy[i + 1 :]]
    gap = min((g for g in gaps if g > 0), default=2 * ZONE_RADIUS)
    return min(ZONE_RADIUS, gap / 2)


def _tmap2_edge(a: str, b: str, d: dict[str, Any], ros: int) -> dict[str, Any]:
    """The tmap2 edge from node ``a`` to ``b`` (tmap2 names) with ROS ``ros``'s action; a
    blocked edge is never planned over (``restrictions_planning: "False"``)."""
    action, action_type = TMAP2_ACTIONS[ros]
    return {
        "action": action,
        "action_type": action_type,
        "config": [],
        "edge_id": f"{a}_{b}",
        "fail_policy": "fail",
        "fluid_navigation": True,
        "goal": json.loads(json.dumps(_TMAP2_GOAL)),  # a copy per edge
        "node": b,
        "properties": {
            "kind": d["kind"],
            "length_m": _length(d.get("length")),
            "inliers": int(d["inliers"]),
        },
        "recovery_behaviours_config": "",
        "restrictions_planning": "False" if d.get("blocked") else "True",
        "restrictions_runtime": "True",
    }


def tmap2_document(
    m: TopoMap,
    name: str = "topo_nav",
    frame: str = "map",
    updated: datetime | None = None,
    ros: int = 2,
) -> dict[str, Any]:
    """The tmap2 document of ``m`` (a dict, see the module text) named ``name``.

    ``frame`` is every node's ``parent_frame``; ``updated`` (default now, UTC) is
    ``meta.last_updated``; ``ros`` (2 or 1) chooses the edges' action
    (:data:`TMAP2_ACTIONS`). ``InputError`` when a node has no pose.
    """
    if not name or any(c.isspace() for c in name):
        raise InputError(f"a tmap2 name must be one word, got {name!r}")
    if ros not in TMAP2_ACTIONS:
        raise InputError(f"tmap2 edges are for ROS 1 or 2, got {ros!r}")
    poses = _require_poses(m, "tmap2")
    r = zone_radius(poses)
    verts = [
        {
            "x": round(r * math.cos(2 * math.pi * (k + 0.5) / ZONE_CORNERS), 6),
            "y": round(r * math.sin(2 * math.pi * (k + 0.5) / ZONE_CORNERS), 6),
        }
        for k in range(ZONE_CORNERS)
    ]
    nodes = []
    tname = {n: m.name(n) or n for n in m.nodes}  # a node's place name where it has one
    for n in m.nodes:
        x, y, z, yaw = poses[n]
        edges = [_tmap2_edge(tname[n], tname[b], d, ros) for _, b, d in m.graph.edges(n, data=True)]
        meta: dict[str, Any] = {"map": name, "node": tname[n], "pointset": name}
        if place := m.graph.nodes[n].get("name"):
            meta["tag"] = [str(place)]  # a place name, as topological_navigation tags nodes
        nodes.append(
            {
                "meta": meta,
                "node": {
                    "edges": edges,
                    "localise_by_topic": "",
                    "name": tname[n],
                    "parent_frame": frame,
                    "pose": {
                        "orientation": _quaternion(yaw),
                        "position": {"x": x, "y": y, "z": z},
                    },
                    "properties": {
                        "xy_goal_tolerance": XY_GOAL_TOLERANCE,
                        "yaw_goal_tolerance": YAW_GOAL_TOLERANCE,
                    },
                    "restrictions_planning": "True",
                    "restrictions_runtime": "True",
                    "verts": [dict(v) for v in verts],
                },
            }
        )
    when = (updated or datetime.now(UTC)).strftime("%Y-%m-%d_%H-%M-%S")
    return {
        "meta": {"last_updated": when},
        "metric_map": name,
        "name": name,
        "nodes": nodes,
        "pointset": name,
        "transformation": {
            "child": "topo_map",
            "parent": frame,
            "rotation": {"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0},
            "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
        },
    }


def to_tmap2(
    m: TopoMap,
    name: str = "topo_nav",
    frame: str = "map",
    updated: datetime | None = None,
    ros: int = 2,
) -> str:
    """:func:`tmap2_document` as YAML (block style, no anchors)."""
    import yaml

    class _NoAliases(yaml.SafeDumper):
        def ignore_aliases(self, data: Any) -> bool:
            return True

    doc = tmap2_document(m, name, frame, updated, ros)
    return yaml.dump(doc, Dumper=_NoAliases, sort_keys=False, default_flow_style=False)


def nav2_node_ids(m: TopoMap) -> dict[str, int]:
    """The route server's id of each node: the node id itself where every node id is
    a canonical unsigned integer (``"40"``, not ``"040"``), else the node's index."""
    if all(n.isdigit() and str(int(n)) == n and int(n) <= NAV2_MAX_ID for n in m.nodes):
        return {n: int(n) for n in m.nodes}
    return {n: i for i, n in enumerate(m.nodes)}


def _nav2_metadata(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` without None: the loader cannot read a null metadata value."""
    return {k: v for k, v in values.items() if v is not None}


def nav2_document(m: TopoMap, frame: str = "map", name: str = "topo_nav") -> dict[str, Any]:
    """The Nav2 route graph of ``m`` (a GeoJSON dict, see the module text).

    ``InputError`` when a node has no pose (the route server needs coordinates) or the
    map has no edge (its loader refuses a graph without one).
    """
    poses = _require_poses(m, "nav2")
    if m.graph.number_of_edges() == 0:
        raise InputError("--format nav2 needs at least one edge (the route server refuses none)")
    ids = nav2_node_ids(m)
    features: list[dict[str, Any]] = []
    for n in m.nodes:
        image, stamp = m.origin(n)
        x, y, z, yaw = poses[n]
        meta = {"name": str(m.graph.nodes[n].get("name") or n), "keyframe": n, "z": z}
        meta |= {"yaw": yaw, "source": image, "stamp": stamp, "features": len(m.snapshot(n))}
        features.append(
            {
                "type": "Feature",
                "properties": {"id": ids[n], "frame": frame, "metadata": _nav2_metadata(meta)},
                "geometry": {"type": "Point", "coordinates": [x, y]},
            }
        )
    next_id = max(ids.values()) + 1
    for a, b, d in m.graph.edges(data=True):
        length = _length(d.get("length"))
        cost = length if length is not None else math.dist(poses[a][:2], poses[b][:2])
        meta = {"kind": d["kind"], "inliers": int(d["inliers"]), "matches": int(d["matches"])}
        if "blocked" in d:
            meta["blocked"] = bool(d["blocked"])
        for start, end in ((a, b), (b, a)):
            props = {"id": next_id, "startid": ids[start], "endid": ids[end], "cost": cost}
            props |= {"overridable": True, "metadata": dict(meta)}
            line = [list(poses[start][:2]), list(poses[end][:2])]
            features.append(
                {
                    "type": "Feature",
                    "properties": props,
                    "geometry": {"type": "LineString", "coordinates": line},
                }
            )
            next_id += 1
    if next_id - 1 > NAV2_MAX_ID:
        raise InputError(f"the map's ids run past the route server's largest ({NAV2_MAX_ID})")
    return {"type": "FeatureCollection", "name": name, "crs": LOCAL_CRS, "features": features}


def to_nav2(m: TopoMap, frame: str = "map", name: str = "topo_nav") -> str:
    """:func:`nav2_document` as JSON text."""
    return json.dumps(nav2_document(m, frame, name), indent=1, allow_nan=False) + "\n"
