"""Transform chains of ``/tf``: the hops from one frame to another, composed at given
stamps (each hop interpolated as :func:`topo_nav.io.tum.interpolate_trajectory` does).

An edge ``(a, b)`` holds the pose of frame ``b`` in frame ``a`` (``a_from_b``), as a
``geometry_msgs/TransformStamped`` with ``header.frame_id = a`` and ``child_frame_id = b``
gives it.

The heading convention of every pose read from a bag (:func:`heading`), stated here
once: frames follow REP-103 and REP-105. The parent (``map``, ``odom``, ``world``) has
z up; a node's pose is ``(x, y, z, yaw)`` of the child frame's origin in the parent,
and ``yaw`` the heading of the child's *forward* axis projected on the parent's ground
plane, counter-clockwise from the parent's x axis. The forward axis is x for a body
frame (``base_link``: x forward, y left, z up) and z for a camera's optical frame
(``*_optical_frame``: z forward, x right, y down). Which one a frame is comes from its
rotation, not its name: a frame whose y axis points down more than its z axis points
up or down is optical. So ``--tf-frames odom,camera_optical`` and ``--tf-frames
odom,base_link`` give the same headings for a camera looking along the body's x axis.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from ..core.rotations import rotation_from_quaternion_xyzw
from ..errors import InputError
from .tum import Trajectory, interpolate_trajectory


def is_optical(rot: NDArray[np.float64]) -> bool:
    """Whether rotations ``rot`` ``(N, 3, 3)`` (child axes in a z-up parent, as
    columns) are those of an optical frame: over the poses, the child's y axis points
    down (mean z component below -0.5) and is more vertical than its z axis."""
    r = np.asarray(rot, dtype=np.float64).reshape(-1, 3, 3)
    y_up, z_up = r[:, 2, 1], r[:, 2, 2]
    return (
        bool(r.size)
        and float(y_up.mean()) < -0.5
        and float(np.abs(z_up).mean()) < float(np.abs(y_up).mean())
    )


def heading(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw (rad) of the forward axis of each rotation ``(N, 3, 3)``: z for an optical
    frame (:func:`is_optical`), x otherwise; the convention of the module text."""
    r = np.asarray(rot, dtype=np.float64).reshape(-1, 3, 3)
    forward = r[:, :, 2] if is_optical(r) else r[:, :, 0]
    return np.arctan2(forward[:, 1], forward[:, 0])


def tf_chain(
    edges: dict[tuple[str, str], Trajectory], parent: str, child: str, where: str
) -> list[tuple[tuple[str, str], bool]]:
    """The transforms from ``parent`` to ``child``: ``((a, b), inverted)`` per hop, found
    breadth-first through the frames between them."""
    links: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
    for a, b in edges:
        links.setdefault(a, []).append((b, (a, b), False))
        links.setdefault(b, []).append((a, (a, b), True))
    if parent not in links or child not in links:
        missing = parent if parent not in links else child
        raise InputError(
            f"{where}: no frame {missing!r} in /tf (frames: {', '.join(sorted(links)) or 'none'})"
        )
    came: dict[str, tuple[str, tuple[str, str], bool] | None] = {parent: None}
    todo = deque([parent])
    while todo:
        f = todo.popleft()
        for g, pair, inv in links[f]:
            if g not in came:
                came[g] = (f, pair, inv)
                todo.append(g)
    if child not in came:
        raise InputError(f"{where}: no chain of transforms from {parent!r} to {child!r} in /tf")
    hops = []
    f = child
    while (step := came[f]) is not None:
        hops.append((step[1], step[2]))
        f = step[0]
    return hops[::-1]


def poses_along_chain(
    edges: dict[tuple[str, str], Trajectory],
    static: set[tuple[str, str]],
    hops: list[tuple[tuple[str, str], bool]],
    stamps: NDArray[np.float64],
    tolerance_s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """``parent_from_child`` at ``stamps``: positions ``(N, 3)``, rotations ``(N, 3, 3)``
    and ``ok`` ``(N,)`` (every dynamic hop within its span)."""
    n = len(stamps)
    pos, rot = np.zeros((n, 3)), np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    ok = np.ones(n, dtype=bool)
    for pair, inverted in hops:
        t, q, inside = interpolate_trajectory(edges[pair], stamps, tolerance_s)
        if pair not in static:
            ok &= inside
        r = rotation_from_quaternion_xyzw(q)
        if inverted:  # b_from_a = (a_from_b)^-1
            r = np.swapaxes(r, 1, 2)
            t = -np.einsum("nij,nj->ni", r, t)
        pos = pos + np.einsum("nij,nj->ni", rot, t)
        rot = rot @ r
    return pos, rot, ok
