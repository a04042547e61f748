"""A map as a rerun recording (``topo-nav map export --format rrd``).

The graph as rerun's ``GraphNodes``/``GraphEdges`` (entity ``map_graph``), the nodes,
edges and loop closures in 3-D (``world/map/...``, drawn as a replay draws a map),
and each keyframe's thumbnail (``keyframe/thumbnail``) with its taught position
(``world/map/keyframe``) on the ``node`` timeline, so scrubbing walks the map. rerun
is imported inside :func:`map_rrd_bytes` only.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from .replay import APPLICATION_ID, C_TARGET, log_map_graph, rerun_sdk

if TYPE_CHECKING:
    from ..mapping.topomap import TopoMap


def _scale(m: TopoMap) -> float:
    """The extent of the node positions (metres), at least 1."""
    poses = np.asarray(list(m.node_poses().values()), dtype=float).reshape(-1, 4)
    if len(poses) < 2:
        return 1.0
    return max(1.0, float(np.max(np.ptp(poses[:, :3], axis=0))))


def _graph(rec: Any) -> SimpleNamespace:
    """A :class:`~topo_nav.records.MapRecord` with the fields of a ``MapGraph`` message,
    as the replay's map drawing reads them."""
    posed = [n for n in rec.node_ids if n in rec.node_poses]
    loops = set(rec.loop_closures)
    sequential = [e for e in rec.edges if e not in loops]  # loop closures drawn apart
    return SimpleNamespace(
        node_ids=list(rec.node_ids),
        posed_nodes=posed,
        node_poses=[float(v) for n in posed for v in rec.node_poses[n][:4]],
        edge_from=[a for a, _ in sequential],
        edge_to=[b for _, b in sequential],
        loop_closure_from=[a for a, _ in rec.loop_closures],
        loop_closure_to=[b for _, b in rec.loop_closures],
    )


def map_rrd_bytes(m: TopoMap, name: str = "map") -> bytes:
    """The ``.rrd`` bytes of ``m`` (see the module text); ``name`` is the recording id."""
    from ..mapping.topomap import map_record

    rr = rerun_sdk()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"map-{name}")
    memory = rec.memory_recording()
    radius = 0.004 * _scale(m)
    graph = _graph(map_record(m))
    rec.set_time("node", sequence=0)
    where = log_map_graph(rr, rec, graph, radius)
    for i, n in enumerate(m.nodes):
        rec.set_time("node", sequence=i)
        thumb = m.snapshot(n).thumbnail
        if thumb is not None:
            rec.log("keyframe/thumbnail", rr.Image(thumb, color_model="BGR"))
        if n in where:
            point = rr.Points3D([where[n]], colors=C_TARGET, radii=radius * 3, labels=n)
            rec.log("world/map/keyframe", point)
    rec.flush()
    data = memory.drain_as_bytes()
    rec.disconnect()
    return bytes(data)
