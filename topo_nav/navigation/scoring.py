"""How a route-following run went, scored against ground truth (evaluation only: the
follower never reads it): the goal error, the lateral error from the taught path, the
lengths driven. Used for simulated runs and for robots that report their true pose."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..mapping.topomap import TopoMap
from ._run_state import FollowResult


@dataclass
class FollowRun:
    """One simulated route-following run: the follower's result and the ground truth."""

    result: FollowResult
    goal_error_m: float | None
    path: list[tuple[float, float, float, float]]
    start_pose: tuple[float, float, float, float]
    lateral_error_m: dict[str, float] = field(default_factory=dict)
    path_length_m: float = 0.0
    straight_line_m: float = 0.0
    collisions: int = 0

    def to_json(self) -> dict[str, Any]:
        """The ``topo-nav follow --json`` object: the follower's result
        (:meth:`~topo_nav.navigation.follow.FollowResult.as_dict`) and the ground truth."""
        return {
            **self.result.as_dict(),
            "goal_error_m": self.goal_error_m,
            "lateral_error_m": self.lateral_error_m,
            "path_length_m": self.path_length_m,
            "straight_line_m": self.straight_line_m,
            "collisions": self.collisions,
        }


def lateral_errors(path: ArrayLike, taught: ArrayLike) -> NDArray[np.float64]:
    """Distance of each path point ``(P, >=3)`` to the taught path.

    ``taught`` is a polyline ``(T, >=3)`` of positions, or a set of segments
    ``(S, 2, >=3)``; distances are measured in 3D on columns 0..2.
    """
    a = np.asarray(path, dtype=np.float64)[:, :3]
    t = np.asarray(taught, dtype=np.float64)
    if t.ndim == 2:
        t = t[:, :3]
        if len(t) == 1:
            return np.linalg.norm(a - t[0], axis=1)
        s0, s1 = t[:-1], t[1:]
    else:
        s0, s1 = t[:, 0, :3], t[:, 1, :3]
    e = s1 - s0
    ee = np.maximum((e * e).sum(1), 1e-12)
    u = np.clip(np.einsum("psd,sd->ps", a[:, None] - s0[None], e) / ee, 0.0, 1.0)
    closest = s0[None] + u[..., None] * e[None]
    return np.linalg.norm(a[:, None] - closest, axis=2).min(axis=1)


def taught_segments(m: TopoMap, result: FollowResult) -> NDArray[np.float64]:
    """Segments ``(S, 2, 3)`` between the taught positions of every leg the run tried,
    and of its final route: what "the taught path" is for a run that replanned."""
    pairs = {(leg.from_node, leg.to_node) for leg in result.legs if leg.from_node is not None}
    route = result.planned_route or result.route
    pairs |= set(itertools.pairwise(route))
    segs = []
    for a, b in sorted(pairs):
        pa, pb = m.pose(a), m.pose(b)
        if pa is not None and pb is not None:
            segs.append([pa[:3], pb[:3]])
    if not segs and route and m.pose(route[0]) is not None:
        p = m.pose(route[0])[:3]
        segs.append([p, p])
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 3)


def measured_run(
    m: TopoMap,
    result: FollowResult,
    path: Sequence[Sequence[float]],
    start_pose: Sequence[float],
    collisions: int = 0,
) -> FollowRun:
    """A :class:`FollowRun` of ``result`` scored against the ground-truth ``path``
    ``(P, 4)`` the robot drove from ``start_pose``: the goal error, the lateral error
    from the taught segments (:func:`taught_segments`), the path and straight-line
    lengths in metres."""
    goal_pose = m.pose(result.goal)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 4)
    err = None
    if goal_pose is not None and len(p):
        err = float(math.dist(p[-1, :3], goal_pose[:3]))
    lateral: dict[str, float] = {}
    taught = taught_segments(m, result)
    if len(taught) and len(p):
        lat = lateral_errors(p, taught)
        lateral = {"median": float(np.median(lat)), "max": float(lat.max())}
    length = float(np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1).sum())
    straight = 0.0
    if goal_pose is not None and len(p):
        straight = float(math.dist(start_pose[:3], goal_pose[:3]))
    return FollowRun(
        result,
        err,
        [tuple(float(v) for v in q) for q in path],  # type: ignore[misc]
        tuple(float(v) for v in start_pose),  # type: ignore[arg-type]
        lateral,
        length,
        straight,
        collisions,
    )
