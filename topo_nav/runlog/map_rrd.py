"""A map as a rerun recording (``topo-nav map export --format rrd``).

The graph as rerun's ``GraphNodes``/``GraphEdges`` (entity ``map_graph``), the nodes,
edges and loop closures in 3-D (``world/map/...``, drawn as a replay draws a map),
and each keyframe's thumbnail (``keyframe/thumbnail``) with its taught position
(``world/map/keyframe``) on the ``node`` timeline, so scrubbing walks the map. rerun
is imported inside :func:`map_rrd_bytes` only.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from ._messages import _map
from .replay import APPLICATION_ID, C_TARGET, _log_map, _rr

if TYPE_CHECKING:
    from ..mapping.topomap import TopoMap


def _scale(m: TopoMap) -> float:
    """The extent of the node positions (metres), at least 1."""
    poses = np.asarray(list(m.node_poses().values()), dtype=float).reshape(-1, 4)
    if len(poses) < 2:
        return 1.0
    return max(1.0, float(np.max(np.ptp(poses[:, :3], axis=0))))


def map_rrd_bytes(m: TopoMap, name: str = "map") -> bytes:
    """The ``.rrd`` bytes of ``m`` (see the module text); ``name`` is the recording id."""
    from ..mapping.topomap import map_record

    rr = _rr()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"map-{name}")
    memory = rec.memory_recording()
    radius = 0.004 * _scale(m)
    graph = SimpleNamespace(**_map(map_record(m), 0.0)[0][2])
    rec.set_time("node", sequence=0)
    where = _log_map(rr, rec, graph, radius)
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
