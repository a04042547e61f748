"""A run log read into memory, message by message, with what replay needs to lay it out.

No rerun here: :func:`load_run` turns the decoded ROS 2 messages of a log into plain
Python / numpy values, and works out the world's extent, the trials' trajectories
and which panels have anything to show.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from . import _messages as m
from ._reader import read_run_log

#: Topics replay shows (``/tf`` and ``/cmd_vel`` repeat ``/ground_truth/pose`` and the step).
REPLAYED_TOPICS = (
    m.TOPIC_IMAGE,
    m.TOPIC_FEATURES,
    m.TOPIC_POSE,
    m.TOPIC_TARGET_POSE,
    m.TOPIC_ROSOUT,
    m.TOPIC_HOMING,
    m.TOPIC_EVENTS,
    m.TOPIC_KEYFRAMES,
    m.TOPIC_MAP,
    m.TOPIC_LANDMARKS,
    m.TOPIC_WALLS,
)


@dataclass
class Item:
    """One message to replay: its topic, run time (s), cycle index and payload."""

    topic: str
    time_s: float
    cycle: int
    msg: Any
    frame: int | None = None


@dataclass
class RunData:
    """Everything a replay shows, in file order, plus summaries for the layout."""

    path: str
    items: list[Item] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    truncated: bool = False
    warning: str | None = None
    dim: int = 3
    world_name: str = ""
    landmarks: np.ndarray | None = None
    walls: tuple[np.ndarray, np.ndarray, float] | None = None
    trajectories: list[np.ndarray] = field(default_factory=list)
    topics: set[str] = field(default_factory=set)
    events: list[tuple[float, int, str]] = field(default_factory=list)
    cycles: int = 0
    frames: int = 0
    unposed_map: bool = False
    t_end: float = 0.0

    @property
    def has_images(self) -> bool:
        return m.TOPIC_IMAGE in self.topics

    @property
    def has_map(self) -> bool:
        return m.TOPIC_MAP in self.topics

    @property
    def has_homing(self) -> bool:
        return m.TOPIC_HOMING in self.topics

    @property
    def has_keyframes(self) -> bool:
        return m.TOPIC_KEYFRAMES in self.topics

    def points_for_extent(self) -> np.ndarray:
        parts = [np.zeros((0, 3))]
        if self.landmarks is not None:
            parts.append(self.landmarks)
        if self.walls is not None:
            parts += [self.walls[0], self.walls[1]]
        parts += self.trajectories
        return np.concatenate(parts)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned ``(lo, hi)`` of the world, 3 numbers each."""
        pts = self.points_for_extent()
        if len(pts) == 0:
            return np.zeros(3), np.ones(3)
        return pts.min(axis=0), pts.max(axis=0)

    @property
    def scale(self) -> float:
        """The world's size: the largest side of its bounds (at least 1e-3)."""
        lo, hi = self.bounds()
        return float(max(np.max(hi - lo), 1e-3))


def stamp_s(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def xyz(p: Any) -> list[float]:
    return [p.x, p.y, p.z]


def load_run(path: str | os.PathLike[str]) -> RunData:
    """Read a run log (complete or truncated) into a :class:`RunData`."""
    reader = read_run_log(path, topics=REPLAYED_TOPICS)
    run = RunData(path=str(path))
    cycle = 0
    frame: int | None = None
    t0_ns: int | None = None
    base: float | None = None
    traj: list[list[float]] = []
    for topic, log_time, msg in reader:
        if t0_ns is None:
            t0_ns = log_time
        run.topics.add(topic)
        if topic == m.TOPIC_HOMING:
            cycle = int(msg.sequence)
            run.cycles = max(run.cycles, cycle + 1)
            run.dim = int(msg.dim) or run.dim
        elif topic == m.TOPIC_KEYFRAMES:
            run.frames += 1
            frame = int(msg.frame)
        stamp = None
        if hasattr(msg, "header"):
            stamp = msg.header.stamp
        elif hasattr(msg, "stamp"):
            stamp = msg.stamp
        elif getattr(msg, "transforms", None):
            stamp = msg.transforms[0].header.stamp
        if stamp is not None:  # run time: seconds since the first stamp of the log
            s = stamp_s(stamp)
            base = s if base is None else base
            t = s - base
        else:  # Twist: no stamp, it belongs to the cycle just written
            t = run.items[-1].time_s if run.items else (log_time - t0_ns) / 1e9
        run.t_end = max(run.t_end, t)
        if topic == m.TOPIC_LANDMARKS:
            run.landmarks = np.array([xyz(p) for p in msg.points], dtype=float).reshape(-1, 3)
            run.dim, run.world_name = int(msg.dim), msg.world
        elif topic == m.TOPIC_WALLS:
            starts = np.array([xyz(p) for p in msg.starts], dtype=float).reshape(-1, 3)
            ends = np.array([xyz(p) for p in msg.ends], dtype=float).reshape(-1, 3)
            run.walls = (starts, ends, float(msg.height))
            run.dim, run.world_name = int(msg.dim), msg.world
        elif topic == m.TOPIC_EVENTS:
            if msg.kind == "trial_start" and traj:
                run.trajectories.append(np.array(traj))
                traj = []
            run.events.append((t, cycle, msg.kind))
        elif topic == m.TOPIC_POSE:
            traj.append(xyz(msg.pose.position))
        elif topic == m.TOPIC_MAP:
            run.unposed_map = len(msg.posed_nodes) < len(msg.node_ids)
        run.items.append(Item(topic, t, cycle, msg, frame))
    if traj:
        run.trajectories.append(np.array(traj))
    run.truncated, run.warning = reader.truncated, reader.warning
    run.info = reader.run_info
    return run


def check_has_run(run: RunData) -> RunData:
    """``run``, unless its file holds none of a run log's topics and is not a torn log
    (an MCAP file of another tool, a ROS bag: its replay would be empty): ``InputError``."""
    if run.truncated and not run.topics:
        raise InputError(f"{run.path}: holds no message before its cut; nothing to replay")
    if not run.items and not run.truncated:
        raise InputError(
            f"{run.path}: holds no topo_nav run (none of a run log's topics); rerun opens "
            f"other MCAP files itself: rerun {run.path}"
        )
    return run


def event_data(msg: Any) -> dict[str, Any]:
    """The ``data_json`` of a NavEvent, decoded ({} when broken)."""
    try:
        data = json.loads(msg.data_json or "{}")
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


def finite(x: float) -> bool:
    return x is not None and math.isfinite(x)


def parse_seek(spec: str, run: RunData) -> tuple[str, float | int]:
    """``--seek`` to a timeline and a position within the log.

    ``spec`` is a cycle number (``120``), a run time (``12.5s``), or an event kind
    (``lost``, ``arrival``...; its first occurrence, ``lost#2`` for the second).
    ``ValueError`` (one line) for a bad spec or a place past the end of the log.
    """
    spec = spec.strip()
    if spec.endswith("s") and _is_number(spec[:-1]):
        t = float(spec[:-1])
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"--seek time must be a finite number of seconds >= 0, got {spec!r}")
        if t > run.t_end:
            raise ValueError(f"--seek {spec!r} is past the end of the log ({run.t_end:.2f} s)")
        return "time", t
    if _is_number(spec):
        value = float(spec)
        if not math.isfinite(value) or value != int(value) or value < 0:
            raise ValueError(f"--seek cycle must be a whole number >= 0, got {spec!r}")
        if not run.cycles:
            raise ValueError(
                f"--seek {spec!r}: this log has no cycles (give a time like 1.5s or an event)"
            )
        if value >= run.cycles:
            raise ValueError(
                f"--seek {spec!r} is past the end of the log (cycles 0 to {run.cycles - 1})"
            )
        return "cycle", int(value)
    kind, _, nth = spec.partition("#")
    if nth and not nth.isdigit():
        raise ValueError(f"--seek {spec!r}: expected KIND or KIND#N")
    hits = [(t, c) for t, c, k in run.events if k == kind]
    n = int(nth or 1)
    if len(hits) < n or n < 1:
        kinds = sorted({k for _, _, k in run.events})
        raise ValueError(
            f"--seek {spec!r}: no such cycle, time or event in this log "
            f"(events here: {', '.join(kinds) or 'none'})"
        )
    t, c = hits[n - 1]
    return ("cycle", c) if run.has_homing else ("time", t)


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def log_contents(path: str | os.PathLike[str]) -> dict[str, Any]:
    """What a run log holds: ``topics`` (topic -> message count), ``messages`` and
    ``duration_s`` (first to last log time), from the MCAP summary of a complete file
    or, for a truncated one, by reading its records (``complete`` says which)."""
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    first = last = None
    complete = False
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            names = {cid: ch.topic for cid, ch in summary.channels.items()}
            for cid, n in stats.channel_message_counts.items():
                counts[names[cid]] = counts.get(names[cid], 0) + int(n)
            if stats.message_count:
                first, last = stats.message_start_time, stats.message_end_time
            complete = True
    except Exception:  # a torn file: no summary; read what is there
        complete = False
    if not complete:
        counts = {}
        for topic, log_time, _ in read_run_log(path):
            counts[topic] = counts.get(topic, 0) + 1
            first = log_time if first is None else min(first, log_time)
            last = log_time if last is None else max(last, log_time)
    duration = 0.0 if first is None or last is None else (last - first) / 1e9
    return {
        "topics": dict(sorted(counts.items())),
        "messages": sum(counts.values()),
        "duration_s": round(duration, 6),
        "complete": complete,
    }
