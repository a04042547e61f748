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
- ``camera/image`` (+ ``/keypoints``, ``/matches``)
- ``plots/...``: RMS separation-angle error (deg), matches, inliers, distance to goal
- ``events``: the event log
"""

from __future__ import annotations

import math
import os
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from . import _messages as m
from ._rundata import RunData, event_data, finite, load_run, parse_seek, xyz

APPLICATION_ID = "topo_nav"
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
C_LOOP = (255, 170, 60)
C_KP = (255, 230, 80)
C_MATCH = (60, 255, 120)
MAX_RAYS = 48
LEVELS = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "CRITICAL"}


def _rr() -> Any:
    import rerun as rr

    return rr


def blueprint(run: RunData, seek: tuple[str, float | int] | None = None) -> Any:
    """The layout: the world beside the camera, plots and the event log."""
    import rerun.blueprint as rrb

    lo, hi = run.bounds()
    centre = (lo + hi) / 2
    s = run.scale
    if run.dim == 2 or (hi[2] - lo[2]) < 0.3 * s:
        eye = rrb.EyeControls3D(
            position=[centre[0], centre[1] - 0.6 * s, lo[2] + 1.35 * s],
            look_target=[centre[0], centre[1] - 0.02 * s, lo[2]],
            eye_up=[0.0, 0.0, 1.0],
        )
    else:
        eye = rrb.EyeControls3D(
            position=[centre[0] - 1.1 * s, centre[1] - 1.3 * s, centre[2] + 1.0 * s],
            look_target=list(centre),
            eye_up=[0.0, 0.0, 1.0],
        )
    title = f"World: {run.world_name}" if run.world_name else "World"
    world = rrb.Spatial3DView(name=title, origin="world", eye_controls=eye, line_grid=False)
    side: list[Any] = []
    if run.has_images:
        side.append(rrb.Spatial2DView(name="Camera: keypoints, matched (green)", origin="camera"))
    plots: list[Any] = []
    if run.has_homing or run.has_keyframes:
        plots.append(
            rrb.TimeSeriesView(
                name="RMS angle error (deg)",
                origin="plots/rms_error_deg",
                plot_legend=rrb.PlotLegend(visible=False),
            )
        )
    if run.has_images or run.has_keyframes:
        plots.append(
            rrb.TimeSeriesView(
                name="Matches, inliers",
                contents=["plots/matches", "plots/inliers"],
                plot_legend=rrb.PlotLegend(corner="LeftTop"),
            )
        )
    if run.has_homing:
        plots.append(
            rrb.TimeSeriesView(
                name="Distance to goal",
                origin="plots/distance_to_goal",
                plot_legend=rrb.PlotLegend(visible=False),
            )
        )
    import rerun.blueprint.encodings as rbe
    import rerun.encodings as rre

    events = rrb.TextLogView(
        name="Events",
        origin="events",
        columns=rrb.TextLogColumns(
            text_log_columns=[
                rbe.TextLogColumn(rbe.TextLogColumnKind.LogLevel),
                rbe.TextLogColumn(rbe.TextLogColumnKind.Body),
            ]
        ),
    )
    info = rrb.TextDocumentView(name="Run", origin="run")
    if side:
        shares = [2.6, 5, 3, 2]
        right = rrb.Vertical(info, side[0], rrb.Horizontal(*plots), events, row_shares=shares)
    else:
        right = rrb.Vertical(info, *plots, events, row_shares=[2] + [2] * len(plots) + [2])
    timeline = "cycle" if run.has_homing else ("frame" if run.has_keyframes else "time")
    panel: dict[str, Any] = {"timeline": timeline, "state": "collapsed", "play_state": "following"}
    if seek is not None:
        panel = {"timeline": seek[0], "state": "collapsed", "play_state": "playing"}
        start = seek[1]
        panel["time_selection"] = rre.AbsoluteTimeRange(
            min=_time_int(seek[0], start), max=_time_int(seek[0], _seek_end(run, seek))
        )
        panel["loop_mode"] = "selection"
    return rrb.Blueprint(
        rrb.Horizontal(world, right, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(**panel),
    )


def _time_int(timeline: str, value: float | int) -> int:
    """A time on ``timeline`` as rerun stores it: a sequence number or nanoseconds."""
    return int(value) if timeline in ("cycle", "frame") else round(float(value) * 1e9)


def _seek_end(run: RunData, seek: tuple[str, float | int]) -> float | int:
    return max(run.cycles - 1, int(seek[1])) if seek[0] == "cycle" else max(run.t_end, seek[1])


def log_run(run: RunData, rec: Any) -> None:
    """Log every item of ``run`` into the recording stream ``rec``."""
    rr = _rr()
    rec.log("run", rr.TextDocument(run_summary(run), media_type="text/markdown"), static=True)
    scale = run.scale
    arrow = 0.06 * scale
    radius = 0.004 * scale
    if run.landmarks is not None:
        rec.log(
            "world/landmarks",
            rr.Points3D(run.landmarks, colors=C_LANDMARK, radii=radius * 0.6),
            static=True,
        )
    if run.walls is not None:
        starts, ends, height = run.walls
        strips = [np.stack([a, b]) for a, b in zip(starts, ends, strict=True)]
        rec.log(
            "world/walls", rr.LineStrips3D(strips, colors=C_WALL, radii=radius * 0.5), static=True
        )
        if height > 0 and run.dim == 3:  # the walls' tops and corners, for flyers
            up = np.array([0.0, 0.0, height])
            tops = [np.stack([a + up, b + up]) for a, b in zip(starts, ends, strict=True)]
            tops += [np.stack([a, a + up]) for a in starts]
            rec.log(
                "world/walls/tops",
                rr.LineStrips3D(tops, colors=(*C_WALL, 70), radii=radius * 0.3),
                static=True,
            )
    if len(run.trajectories) > 1:
        rec.log(
            "world/trajectories",
            rr.LineStrips3D(run.trajectories, colors=C_TRAJ_OLD, radii=radius * 0.3),
            static=True,
        )
    rec.log("plots/matches", rr.SeriesLines(colors=(120, 170, 255), names="matches"), static=True)
    rec.log("plots/inliers", rr.SeriesLines(colors=C_MATCH, names="inliers"), static=True)
    rec.log("plots/rms_error_deg", rr.SeriesLines(colors=C_HOMING, names="RMS error"), static=True)
    rec.log("plots/distance_to_goal", rr.SeriesLines(colors=C_TRAJ, names="distance"), static=True)
    rec.log(
        "world/robot/heading",
        rr.Arrows3D(vectors=[[arrow, 0, 0]], colors=C_ROBOT, radii=radius),
        static=True,
    )
    rec.log(
        "world/trajectory",
        rr.LineStrips3D.from_fields(colors=C_TRAJ, radii=radius * 0.7),
        static=True,
    )
    rec.log(
        "world/robot/homing_vector",
        rr.Arrows3D.from_fields(colors=C_HOMING, radii=radius * 1.2),
        static=True,
    )
    rec.log("world/robot/step", rr.Arrows3D.from_fields(colors=C_STEP, radii=radius), static=True)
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
    cols = _Columns(arrow)
    target_node = ""
    path: list[list[float]] = []
    position_at = {
        it.cycle: np.array(xyz(it.msg.pose.position))
        for it in run.items
        if it.topic == m.TOPIC_POSE
    }
    for item in run.items:
        msg = item.msg
        rec.set_time("cycle", sequence=item.cycle)
        rec.set_time("time", duration=item.time_s)
        topic = item.topic
        if topic == m.TOPIC_POSE:
            p = xyz(msg.pose.position)
            q = msg.pose.orientation
            path.append(p)
            cols.add("pose", item, translation=p, quaternion=[q.x, q.y, q.z, q.w])
            rec.log("world/trajectory", rr.LineStrips3D([path]))
        elif topic == m.TOPIC_HOMING:
            target_node = msg.target_node
            _log_homing(rr, rec, run, msg, position_at.get(item.cycle), cols, item)
        elif topic == m.TOPIC_TARGET_POSE:
            p = xyz(msg.pose.position)
            label = f"node {target_node}" if target_node else "home"
            rec.log(
                "world/target", rr.Points3D([p], colors=C_TARGET, radii=radius * 3, labels=label)
            )
        elif topic == m.TOPIC_IMAGE:
            rec.log(
                "camera/image", rr.EncodedImage(contents=bytes(msg.data), media_type="image/jpeg")
            )
        elif topic == m.TOPIC_FEATURES:
            kps = np.asarray(msg.keypoints_px, dtype=float).reshape(-1, 2)
            matched = np.asarray(msg.matched_px, dtype=float).reshape(-1, 2)
            rec.log("camera/image/keypoints", rr.Points2D(kps, colors=C_KP, radii=1.5))
            rec.log("camera/image/matches", rr.Points2D(matched, colors=C_MATCH, radii=3.0))
        elif topic == m.TOPIC_ROSOUT:
            rec.log("events", rr.TextLog(msg.msg, level=LEVELS.get(int(msg.level), "INFO")))
        elif topic == m.TOPIC_EVENTS:
            if msg.kind == "trial_start":
                path = []
                rec.log("world/sightlines", rr.Clear(recursive=False))
            _log_event_marks(rr, rec, msg)
        elif topic == m.TOPIC_KEYFRAMES:
            _log_keyframe(rr, rec, msg, radius)
        elif topic == m.TOPIC_MAP:
            _log_map(rr, rec, msg, radius)
    cols.send(rr, rec)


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
            "blue: path (faint: other trials) · red: homing vector · green: step · "
            "white: heading · orange: bearings used · magenta: home / target · lilac: map",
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


def _log_event_marks(rr: Any, rec: Any, msg: Any) -> None:
    data = event_data(msg)
    if msg.kind in ("leg_start", "replanned") and "route" in data:
        rec.log("world/route_text", rr.TextDocument(" -> ".join(map(str, data["route"]))))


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


def _log_map(rr: Any, rec: Any, msg: Any, radius: float) -> None:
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
            "world/map/loop_closures", rr.LineStrips3D(loops, colors=C_LOOP, radii=radius * 0.8)
        )


def recording(run: RunData) -> Any:
    """A new recording stream for ``run`` (application id ``topo_nav``)."""
    rr = _rr()
    name = Path(run.path).stem
    return rr.RecordingStream(APPLICATION_ID, recording_id=name)


def save_rrd(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    seek: str | None = None,
) -> RunData:
    """Replay the log at ``path`` into the ``.rrd`` file ``out`` (atomic); returns the run."""
    run = load_run(path)
    where = parse_seek(seek, run) if seek else None
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    rec = recording(run)
    rec.save(tmp, default_blueprint=blueprint(run, where))
    log_run(run, rec)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, out)
    return run
