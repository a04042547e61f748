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
- :func:`to_tmap2`: the topological map of LCAS ``topological_navigation`` (ROS 2).
  Checked field by field against that repository's ``config/tmap-schema.yaml`` (the
  required keys: top-level ``meta.last_updated`` as ``YYYY-MM-DD_HH-MM-SS``,
  ``metric_map``, ``name``, ``nodes``, ``pointset``; per node ``meta {map, node,
  pointset}`` and ``node {edges, name, parent_frame}``; per edge ``edge_id``, ``node``)
  and laid out as its ``maps/test.tmap2`` example (``transformation``, ``pose
  {position, orientation}``, ``properties`` with the goal tolerances, ``verts``, the
  ``move_base`` edge fields ``action_type``, ``config``, ``fail_policy``,
  ``fluid_navigation``, ``goal``, ``recovery_behaviours_config``,
  ``restrictions_planning``, ``restrictions_runtime``). tmap2 edges are directed, so
  each map edge becomes one edge either way; our edge kind, length and inliers go in
  the edge's ``properties``. A node with a place name is named by it (else by its id),
  and a blocked edge has ``restrictions_planning: "False"``.
- :func:`to_geojson`: a ``FeatureCollection`` of ``Point`` nodes and ``LineString``
  edges with coordinates ``[x, y, z]`` in the map frame; the (pre-RFC 7946) ``crs``
  member names the frame as local metres, not WGS 84.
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


def _tmap2_edge(a: str, b: str, d: dict[str, Any]) -> dict[str, Any]:
    """The tmap2 edge from node ``a`` to ``b`` (tmap2 names); a blocked edge is never
    planned over (``restrictions_planning: "False"``)."""
    return {
        "action": "move_base",
        "action_type": "move_base_msgs/MoveBaseGoal",
        "config": [],
        "edge_id": f"{a}_{b}",
        "fail_policy": "fail",
        "fluid_navigation": True,
        "goal": {
            "target_pose": {"header": {"frame_id": "$node.parent_frame"}, "pose": "$node.pose"}
        },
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
    m: TopoMap, name: str = "topo_nav", frame: str = "map", updated: datetime | None = None
) -> dict[str, Any]:
    """The tmap2 document of ``m`` (a dict, see the module text) named ``name``.

    ``frame`` is every node's ``parent_frame``; ``updated`` (default now, UTC) is
    ``meta.last_updated``. ``InputError`` when a node has no pose.
    """
    if not name or any(c.isspace() for c in name):
        raise InputError(f"a tmap2 name must be one word, got {name!r}")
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
        edges = [_tmap2_edge(tname[n], tname[b], d) for _, b, d in m.graph.edges(n, data=True)]
        nodes.append(
            {
                "meta": {"map": name, "node": tname[n], "pointset": name},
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
    m: TopoMap, name: str = "topo_nav", frame: str = "map", updated: datetime | None = None
) -> str:
    """:func:`tmap2_document` as YAML (block style, no anchors)."""
    import yaml

    class _NoAliases(yaml.SafeDumper):
        def ignore_aliases(self, data: Any) -> bool:
            return True

    doc = tmap2_document(m, name, frame, updated)
    return yaml.dump(doc, Dumper=_NoAliases, sort_keys=False, default_flow_style=False)


def geojson_document(m: TopoMap) -> dict[str, Any]:
    """The GeoJSON ``FeatureCollection`` of ``m`` (a dict, see the module text).

    A node without a pose gets ``"geometry": null`` (GeoJSON's unlocated feature), as
    does an edge with such an end.
    """
    poses = {n: _pose(m, n) for n in m.nodes}
    features: list[dict[str, Any]] = []
    for n in m.nodes:
        image, stamp = m.origin(n)
        p = poses[n]
        features.append(
            {
                "type": "Feature",
                "id": f"node/{n}",
                "geometry": None if p is None else {"type": "Point", "coordinates": list(p[:3])},
                "properties": {
                    "kind": "node",
                    "node": n,
                    "yaw_rad": None if p is None else p[3],
                    "source": image,
                    "stamp": stamp,
                    "features": len(m.snapshot(n)),
                },
            }
        )
    for a, b, d in m.graph.edges(data=True):
        pa, pb = poses[a], poses[b]
        line = None
        if pa is not None and pb is not None:
            line = {"type": "LineString", "coordinates": [list(pa[:3]), list(pb[:3])]}
        features.append(
            {
                "type": "Feature",
                "id": f"edge/{a}/{b}",
                "geometry": line,
                "properties": {
                    "kind": d["kind"],
                    "from": a,
                    "to": b,
                    "length_m": _length(d.get("length")),
                    "matches": int(d["matches"]),
                    "inliers": int(d["inliers"]),
                },
            }
        )
    return {"type": "FeatureCollection", "crs": LOCAL_CRS, "features": features}


def to_geojson(m: TopoMap) -> str:
    """:func:`geojson_document` as JSON text."""
    return json.dumps(geojson_document(m), indent=1, allow_nan=False) + "\n"
