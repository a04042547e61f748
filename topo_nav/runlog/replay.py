"""Replay a run log in rerun: log every message as rerun archetypes, with a blueprint.

This is the only module that imports ``rerun`` (when a function here runs, not at
import). Entities, all on the timelines ``cycle`` (sequence), ``time`` (run time)
and ``frame`` (map building):

- ``world/landmarks``, ``world/walls``: the scene (static)
- ``world/trajectories``: every trial's ground-truth path, faint (static)
- ``world/trajectory``: the current trial's path so far
- ``world/robot``: ground-truth pose; under it, in the robot frame, ``heading``,
  ``homing_vector`` (direction, fixed length), ``step`` (true length), ``bearings``
- ``world/sightlines``: robot to the landmarks picked this cycle (landmark simulation)
- ``world/target``: the home / target node pose; ``world/map/...``: nodes and edges
- ``world/start``, ``world/goal``: where the run started and the goal node (or home)
- ``camera/image`` (+ ``/keypoints``, ``/matches``)
- ``plots/...``: RMS separation-angle error (deg), matches, inliers, distance to goal
- ``events``: the event log
"""

from __future__ import annotations

import math
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from ..files.atomic import OutputKind
from . import _messages as m
from .rundata import RunData, event_data, finite, xyz

APPLICATION_ID = "topo_nav"
#: A rerun recording: every ``.rrd`` starts with ``RRF`` and a format digit.
RRD = OutputKind("rerun recording (.rrd)", lambda head: head.startswith(b"RRF"))
C_WALL = (150, 160, 180)
C_LANDMARK = (170, 170, 170)
C_USED = (255, 190, 40)
C_TRAJ = (60, 160, 255)
C_TRAJ_OLD = (90, 110, 140, 110)
C_ROBOT = (240, 240, 240)
C_HOMING = (255, 80, 80)
C_STEP = (80, 230, 120)
C_TARGET = (255, 80, 200)
C_NODE = (200, 200, 255)
C_EDGE = (120, 120, 200)
C_LOOP = (80, 200, 200)
C_KP = (255, 230, 80)
C_MATCH = (60, 255, 120)
C_START = (50, 215, 80)
C_GOAL = (240, 60, 50)
#: The time series: entity, colour, series name (with its unit).
PLOTS = (
    ("plots/matches", (120, 170, 255), "matches (count)"),
    ("plots/inliers", C_MATCH, "inliers (count)"),
    ("plots/rms_error_deg", C_HOMING, "RMS error (deg)"),
    ("plots/distance_to_goal", C_TRAJ, "distance to goal (m, ground truth)"),
)
MAX_RAYS = 48
LEVELS = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "CRITICAL"}


def rerun_sdk() -> Any:
    import rerun as rr

    return rr


def log_run(run: RunData, rec: Any) -> None:
    """Log every item of ``run`` into the recording stream ``rec``."""
    rr = rerun_sdk()
    rec.log("run", rr.TextDocument(run_summary(run), media_type="text/markdown"), static=True)
    replay = _Replay(rr, rec, run)
    replay.log_static()
    for item in run.items:
        rec.set_time("cycle", sequence=item.cycle)
        rec.set_time("time", duration=item.time_s)
        handler = HANDLERS.get(item.topic)
        if handler is not None:
            handler(replay, item)
    replay.cols.send(rr, rec)


class _Replay:
    """The state of one replay: the stream, the scale, and what earlier items said."""

    def __init__(self, rr: Any, rec: Any, run: RunData) -> None:
        self.rr, self.rec, self.run = rr, rec, run
        self.radius = 0.004 * run.scale
        self.cols = _Columns(0.06 * run.scale)
        self.target_node = ""
        self.node_at: dict[str, np.ndarray] = {}
        self.path: list[list[float]] = []
        self.marked: set[str] = set()
        self.position_at = {
            it.cycle: np.array(xyz(it.msg.pose.position))
            for it in run.items
            if it.topic == m.TOPIC_POSE
        }

    def log_static(self) -> None:
        """The scene, the plots' names and units, and the styles of the per-cycle items."""
        rr, rec, run, radius = self.rr, self.rec, self.run, self.radius
        if run.landmarks is not None:
            rec.log(
                "world/landmarks",
                rr.Points3D(run.landmarks, colors=C_LANDMARK, radii=radius * 0.6),
                static=True,
            )
        if run.walls is not None:
            _log_walls(rr, rec, run, radius)
        if len(run.trajectories) > 1:
            rec.log(
                "world/trajectories",
                rr.LineStrips3D(run.trajectories, colors=C_TRAJ_OLD, radii=radius * 0.3),
                static=True,
            )
        for entity, colour, name in PLOTS:
            rec.log(entity, rr.SeriesLines(colors=colour, names=name), static=True)
        rec.log(
            "world/robot/heading",
            rr.Arrows3D(vectors=[[self.cols.arrow, 0, 0]], colors=C_ROBOT, radii=radius),
            static=True,
        )
        rec.log(  # the driven path: thicker than the map's edges, and blue
            "world/trajectory",
            rr.LineStrips3D.from_fields(colors=C_TRAJ, radii=radius * 1.4),
            static=True,
        )
        rec.log(
            "world/robot/homing_vector",
            rr.Arrows3D.from_fields(colors=C_HOMING, radii=radius * 1.2),
            static=True,
        )
        rec.log(
            "world/robot/step", rr.Arrows3D.from_fields(colors=C_STEP, radii=radius), static=True
        )
        rec.log(
            "world/sightlines",
            rr.LineStrips3D.from_fields(colors=C_USED, radii=radius * 0.35),
            static=True,
        )
        rec.log(
            "world/used_landmarks",
            rr.Points3D.from_fields(colors=C_USED, radii=radius * 2),
            static=True,
        )

    def mark(self, name: str, where: Any, colour: tuple[int, ...]) -> None:
        """``world/start`` or ``world/goal``, once a trial (static in a run of one)."""
        if name in self.marked or where is None:
            return
        self.marked.add(name)
        self.rec.log(
            f"world/{name}",
            self.rr.Points3D([where], colors=colour, radii=self.radius * 4, labels=name),
            static=len(self.run.trajectories) <= 1,
        )


def _on_pose(r: _Replay, item: Any) -> None:
    p = xyz(item.msg.pose.position)
    q = item.msg.pose.orientation
    r.path.append(p)
    r.mark("start", p, C_START)
    r.cols.add("pose", item, translation=p, quaternion=[q.x, q.y, q.z, q.w])
    r.rec.log("world/trajectory", r.rr.LineStrips3D([r.path]))


def _on_homing(r: _Replay, item: Any) -> None:
    r.target_node = item.msg.target_node
    _log_homing(r.rr, r.rec, r.run, item.msg, r.position_at.get(item.cycle), r.cols, item)


def _on_target(r: _Replay, item: Any) -> None:
    p = xyz(item.msg.pose.position)
    label = f"node {r.target_node}" if r.target_node else "home"
    if not r.target_node:  # plain homing: the home is the goal
        r.mark("goal", p, C_GOAL)
    r.rec.log("world/target", r.rr.Points3D([p], colors=C_TARGET, radii=r.radius * 3, labels=label))


def _on_image(r: _Replay, item: Any) -> None:
    r.rec.log(
        "camera/image", r.rr.EncodedImage(contents=bytes(item.msg.data), media_type="image/jpeg")
    )


def _on_features(r: _Replay, item: Any) -> None:
    kps = np.asarray(item.msg.keypoints_px, dtype=float).reshape(-1, 2)
    matched = np.asarray(item.msg.matched_px, dtype=float).reshape(-1, 2)
    r.rec.log("camera/image/keypoints", r.rr.Points2D(kps, colors=C_KP, radii=-1.5))
    r.rec.log("camera/image/matches", r.rr.Points2D(matched, colors=C_MATCH, radii=-2.5))


def _on_rosout(r: _Replay, item: Any) -> None:
    level = LEVELS.get(int(item.msg.level), "INFO")
    r.rec.log("events", r.rr.TextLog(item.msg.msg, level=level))


def _on_event(r: _Replay, item: Any) -> None:
    msg = item.msg
    if msg.kind == "trial_start":
        r.path = []
        r.marked.clear()  # each trial its own start and home
        r.rec.log("world/sightlines", r.rr.Clear(recursive=False))
    if msg.kind == "run_start":
        goal = event_data(msg).get("goal")
        r.mark("goal", r.node_at.get(str(goal)) if goal is not None else None, C_GOAL)
    _log_event_marks(r.rr, r.rec, msg, r.node_at, r.radius)


def _on_keyframe(r: _Replay, item: Any) -> None:
    _log_keyframe(r.rr, r.rec, item.msg, r.radius)


def _on_map(r: _Replay, item: Any) -> None:
    r.node_at.update(log_map_graph(r.rr, r.rec, item.msg, r.radius))


#: What replay does with each topic it reads.
HANDLERS = {
    m.TOPIC_POSE: _on_pose,
    m.TOPIC_HOMING: _on_homing,
    m.TOPIC_TARGET_POSE: _on_target,
    m.TOPIC_IMAGE: _on_image,
    m.TOPIC_FEATURES: _on_features,
    m.TOPIC_ROSOUT: _on_rosout,
    m.TOPIC_EVENTS: _on_event,
    m.TOPIC_KEYFRAMES: _on_keyframe,
    m.TOPIC_MAP: _on_map,
}


def _log_walls(rr: Any, rec: Any, run: RunData, radius: float) -> None:
    starts, ends, height = run.walls  # type: ignore[misc]
    strips = [np.stack([a, b]) for a, b in zip(starts, ends, strict=True)]
    rec.log("world/walls", rr.LineStrips3D(strips, colors=C_WALL, radii=radius * 0.5), static=True)
    if height > 0 and run.dim == 3:  # the walls' tops and corners, for flyers
        up = np.array([0.0, 0.0, height])
        tops = [np.stack([a + up, b + up]) for a, b in zip(starts, ends, strict=True)]
        tops += [np.stack([a, a + up]) for a in starts]
        rec.log(
            "world/walls/tops",
            rr.LineStrips3D(tops, colors=(*C_WALL, 70), radii=radius * 0.3),
            static=True,
        )


class _Columns:
    """Per-cycle values gathered while replaying, sent as columns (much faster)."""

    def __init__(self, arrow: float) -> None:
        self.arrow = arrow
        self.rows: dict[str, dict[str, list[Any]]] = {}

    def add(self, name: str, item: Any, **values: Any) -> None:
        row = self.rows.setdefault(name, {"cycle": [], "time": [], "frame": []})
        row["cycle"].append(item.cycle)
        row["time"].append(item.time_s)
        row["frame"].append(item.frame)
        for key, value in values.items():
            row.setdefault(key, []).append(value)

    def send(self, rr: Any, rec: Any) -> None:
        def times(row: dict[str, list[Any]]) -> list[Any]:
            out = [
                rr.TimeColumn("cycle", sequence=row["cycle"]),
                rr.TimeColumn("time", duration=row["time"]),
            ]
            if all(f is not None for f in row["frame"]):
                out.append(rr.TimeColumn("frame", sequence=row["frame"]))
            return out

        if "pose" in self.rows:
            row = self.rows["pose"]
            rec.send_columns(
                "world/robot",
                times(row),
                rr.Transform3D.columns(
                    translation=np.array(row["translation"]), quaternion=np.array(row["quaternion"])
                ),
            )
        for name, entity, archetype in (
            ("homing_vector", "world/robot/homing_vector", "arrow"),
            ("step", "world/robot/step", "arrow"),
            ("rms_error_deg", "plots/rms_error_deg", "scalar"),
            ("matches", "plots/matches", "scalar"),
            ("inliers", "plots/inliers", "scalar"),
            ("distance_to_goal", "plots/distance_to_goal", "scalar"),
        ):
            row = self.rows.get(name)
            if not row:
                continue
            values = np.array(row["value"], dtype=float)
            if archetype == "arrow":
                rec.send_columns(entity, times(row), rr.Arrows3D.columns(vectors=values))
            else:
                rec.send_columns(entity, times(row), rr.Scalars.columns(scalars=values))


def run_summary(run: RunData) -> str:
    """Markdown: the command line, seed, version, what the log holds, a legend."""
    info = run.info
    status = "**truncated** (a crashed run?)" if run.truncated else "complete"
    counts = [f"{run.cycles} cycles"] if run.cycles else []
    if len(run.trajectories) > 1:
        counts.append(f"{len(run.trajectories)} trials")
    if run.frames:
        counts.append(f"{run.frames} frames")
    counts.append(f"{len(run.events)} events")
    argv = info.get("argv") or []
    line = shlex.join([Path(argv[0]).name, *argv[1:]]) if argv else info.get("command_line", "")
    return "\n".join(
        [
            f"**{info.get('command', '?')}** · seed {info.get('seed')} · "
            f"topo-nav {info.get('version', '?')} · {info.get('start_time_utc', '')} · "
            f"{', '.join(counts)} · log {status}",
            "",
            f"`{line}`",
            "",
            "thick blue: driven path (faint: other trials) · thin lilac: map edges (teal: "
            "loop closures) · green / red dot: start / goal · red arrow: homing vector · "
            "green arrow: step · white: heading · orange: bearings used · magenta: home / "
            "target node and current leg · time in s, distances in m",
        ]
    )


def _log_homing(
    rr: Any, rec: Any, run: RunData, msg: Any, position: Any, cols: _Columns, item: Any
) -> None:
    dim = int(msg.dim) or 3
    v = np.zeros(3)
    v[:dim] = np.asarray(msg.homing_vector, dtype=float)[:dim]
    step = np.zeros(3)
    step[:dim] = np.asarray(msg.step, dtype=float)[:dim]
    norm = float(np.linalg.norm(v))
    cols.add("homing_vector", item, value=v / norm * cols.arrow * 1.6 if norm > 0 else v)
    cols.add("step", item, value=step)
    bearings = np.asarray(msg.bearings, dtype=float)
    ids = np.asarray(msg.landmark_ids, dtype=int)
    if (
        run.landmarks is not None
        and len(ids)
        and position is not None
        and ids.max() < len(run.landmarks)
    ):
        targets = run.landmarks[ids]
        rec.log("world/sightlines", rr.LineStrips3D([np.stack([position, t]) for t in targets]))
        rec.log("world/used_landmarks", rr.Points3D(targets))
    elif len(bearings) and len(bearings) % dim == 0:
        b = np.zeros((len(bearings) // dim, 3))
        b[:, :dim] = bearings.reshape(-1, dim)
        b = b[:: max(1, len(b) // MAX_RAYS)]  # a readable sample of the bearings used
        rec.log(
            "world/robot/bearings",
            rr.Arrows3D(
                vectors=b * cols.arrow * 0.8, colors=(*C_USED, 140), radii=cols.arrow * 0.02
            ),
        )
    if finite(msg.rms_error_rad):
        cols.add("rms_error_deg", item, value=math.degrees(msg.rms_error_rad))
    cols.add("matches", item, value=float(msg.matches))
    cols.add("inliers", item, value=float(msg.inliers))
    if finite(msg.distance_to_goal):
        cols.add("distance_to_goal", item, value=float(msg.distance_to_goal))


def _log_event_marks(
    rr: Any, rec: Any, msg: Any, node_at: dict[str, np.ndarray], radius: float
) -> None:
    """Draw the current leg (leg_start) or the new route (replanned) over the map."""
    data = event_data(msg)
    nodes: list[str] = []
    if msg.kind == "leg_start":
        nodes = [str(data.get("from")), str(data.get("to"))]
    elif msg.kind == "replanned" and isinstance(data.get("route"), list):
        nodes = [str(n) for n in data["route"]]
    points = [node_at[n] for n in nodes if n in node_at]
    if len(points) >= 2:
        rec.log(
            "world/map/current_leg",
            rr.LineStrips3D([np.stack(points)], colors=C_TARGET, radii=radius * 1.2),
        )


def _log_keyframe(rr: Any, rec: Any, msg: Any, radius: float) -> None:
    rec.set_time("frame", sequence=int(msg.frame))
    rec.log("plots/rms_error_deg", rr.Scalars(math.degrees(msg.rms_error_rad)))
    rec.log("plots/matches", rr.Scalars(float(msg.matches)))
    rec.log("plots/inliers", rr.Scalars(float(msg.inliers)))
    if msg.is_keyframe and msg.has_pose:
        rec.log(
            f"world/keyframes/{msg.node or msg.frame}",
            rr.Points3D([list(msg.pose[:3])], colors=C_NODE, radii=radius * 2, labels=msg.node),
        )


def log_map_graph(rr: Any, rec: Any, msg: Any, radius: float) -> dict[str, np.ndarray]:
    """Log the map's graph; returns the positions of the nodes that have one."""
    nodes = list(msg.node_ids)
    rec.log("map_graph", rr.GraphNodes(nodes, labels=nodes))
    pairs = list(zip(msg.edge_from, msg.edge_to, strict=True))
    pairs += list(zip(msg.loop_closure_from, msg.loop_closure_to, strict=True))
    if pairs:
        rec.log("map_graph", rr.GraphEdges(pairs, graph_type="undirected"))
    poses = np.asarray(msg.node_poses, dtype=float).reshape(-1, 4)
    where = {n: poses[i, :3] for i, n in enumerate(msg.posed_nodes)}
    if where:
        names = list(where)
        rec.log(
            "world/map/nodes",
            rr.Points3D(
                [where[n] for n in names],
                colors=C_NODE,
                radii=radius * 1.6,
                labels=names,
                show_labels=len(names) <= 60,
            ),
        )
    edges = [
        np.stack([where[a], where[b]])
        for a, b in zip(msg.edge_from, msg.edge_to, strict=True)
        if a in where and b in where
    ]
    loops = [
        np.stack([where[a], where[b]])
        for a, b in zip(msg.loop_closure_from, msg.loop_closure_to, strict=True)
        if a in where and b in where
    ]
    if edges:
        rec.log("world/map/edges", rr.LineStrips3D(edges, colors=C_EDGE, radii=radius * 0.5))
    if loops:
        rec.log(
            "world/map/loop_closures", rr.LineStrips3D(loops, colors=C_LOOP, radii=radius * 0.5)
        )
    return where


def recording(run: RunData) -> Any:
    """A new recording stream for ``run`` (application id ``topo_nav``)."""
    rr = rerun_sdk()
    name = Path(run.path).stem
    return rr.RecordingStream(APPLICATION_ID, recording_id=name)
