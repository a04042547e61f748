"""The log's clock and what it knows of the robot: :class:`LogSetup`, :class:`RunClock`."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Stamps from this many seconds on are a robot's own (Unix) clock, not simulated time.
ROBOT_CLOCK_S = 1e9
KINEMATICS = ("holonomic", "unicycle", "flyer")
_XYZ = struct.Struct("<3f")


@dataclass(frozen=True)
class LogSetup:
    """What the log needs to know about the robot that the records do not say.

    Attributes
    ----------
    kinematics : {"holonomic", "unicycle", "flyer"}
        How a step becomes a ``/cmd_vel`` Twist (see :func:`._standard.twist`).
    max_turn_rad : float
        The most a unicycle or flyer turns in one cycle, radians.
    cycle_time : float or None
        Seconds per control cycle. None: the gap between cycle stamps (the first
        cycle's Twist then waits for the second cycle).
    camera : camera model or None
        A ``topo_nav.vision.camera`` model, for ``CameraInfo`` and ``/tf_static``;
        None logs an uncalibrated CameraInfo and an identity ``base_link -> camera``.
    """

    kinematics: str = "holonomic"
    max_turn_rad: float = math.pi / 4
    cycle_time: float | None = None
    camera: Any = None

    @classmethod
    def for_sim(cls, robot_config: Any, camera: Any = None) -> LogSetup:
        """The setup of a ``topo_nav.sim.robot.SimRobotConfig`` (one step per ``dt``)."""
        kin = robot_config.kinematics
        return cls(kin.kind, kin.max_turn_rad, float(robot_config.dt), camera)

    def __post_init__(self) -> None:
        if self.kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {KINEMATICS}, got {self.kinematics!r}")
        if not (math.isfinite(self.max_turn_rad) and self.max_turn_rad > 0):
            raise ValueError(f"max_turn_rad must be > 0, got {self.max_turn_rad!r}")
        if self.cycle_time is not None and not (
            math.isfinite(self.cycle_time) and self.cycle_time > 0
        ):
            raise ValueError(f"cycle_time must be > 0 s, got {self.cycle_time!r}")


@dataclass
class RunClock:
    """Run-time bookkeeping shared by consecutive records.

    ``run_time`` never decreases: when a loop restarts its clock (a new trial), later
    stamps are shifted to continue after the last one.

    One clock for stamps and log times: in a simulated run (stamps below
    :data:`ROBOT_CLOCK_S`) a message's header stamp, its MCAP log time and ``/clock``
    are all ``start_ns`` (the wall clock when the log was opened) plus the simulated
    time since the run's first stamp (a simulator that was already running, as ``sim
    serve`` is when a follower joins it, starts the log at its first frame, not at its
    own start); on a robot (Unix stamps) they are the robot's own stamps and no
    ``/clock`` is written.
    """

    offset: float = 0.0
    last: float = 0.0
    sequence: int = 0
    trial: int = 0
    last_cycle_stamp: float | None = None
    last_target: tuple[float, ...] | None = None
    setup: LogSetup = field(default_factory=LogSetup)
    start_ns: int = 0
    epoch_ns: int | None = None
    simulated: bool = True
    static_sent: bool = False
    node_at: dict[str, tuple[float, ...]] = field(default_factory=dict)
    goal: str | None = None
    start_node: str | None = None
    route: list[str] = field(default_factory=list)
    path: list[dict[str, Any]] = field(default_factory=list)  # PoseStamped per cycle
    path_cdr: bytearray | None = field(default_factory=bytearray)  # their CDR, joined
    path_xyz: bytearray = field(default_factory=bytearray)  # float32 x, y, z per pose
    path_sent_t: float | None = None
    path_sent_n: int = 0
    pending_twist: tuple[int, np.ndarray] | None = None
    camera_info: Any = None  # a _cdr.Stamped CameraInfo of the last image size

    def add_to_path(self, pose: Any, element: bytes | None, xyz: tuple[float, ...]) -> None:
        """One more pose of the driven path: the ``PoseStamped``, its CDR as an array
        element (None if it cannot be joined) and its position."""
        self.path.append(pose)
        if element is None:
            self.path_cdr = None
        elif self.path_cdr is not None:
            self.path_cdr += element
        self.path_xyz += _XYZ.pack(*xyz)

    def clear_path(self) -> None:
        self.path, self.path_cdr, self.path_xyz = [], bytearray(), bytearray()
        self.path_sent_t, self.path_sent_n = None, 0

    def run_time(self, stamp: float) -> float:
        if self.epoch_ns is None:
            self.simulated = float(stamp) < ROBOT_CLOCK_S
            first_ns = max(0, round(float(stamp) * 1e9))
            self.epoch_ns = self.start_ns - first_ns if self.simulated else 0
        t = float(stamp) + self.offset
        if t < self.last:
            self.offset += self.last - t
            t = self.last
        self.last = t
        return t

    def ns(self, t: float) -> int:
        """Nanoseconds on the log's clock of run time ``t``."""
        base = self.start_ns if self.epoch_ns is None else self.epoch_ns
        return base + max(0, round(t * 1e9))


def stamp_msg(ns: int) -> dict[str, int]:
    """``builtin_interfaces/Time`` of ``ns`` nanoseconds."""
    ns = max(0, int(ns))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(ns: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": stamp_msg(ns), "frame_id": frame_id}
