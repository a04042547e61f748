"""TUM RGB-D sequences: colour frames with motion-capture poses.

A sequence directory (a full TUM download, or a cut-down copy) holds

- ``rgb/<timestamp>.png`` colour frames, listed in ``rgb.txt``
  (``timestamp filename`` per line) when that file exists;
- ``groundtruth.txt``: ``timestamp tx ty tz qx qy qz qw`` per line, the position of
  the colour camera's optical centre and its orientation (camera-to-world) in metres;
- optionally ``camera.yaml`` (any calibration :mod:`topo_nav.io.calibration` reads).
  Without one, the published intrinsics of the sensor named in the directory name
  (``freiburg1``, ``freiburg2``, ``freiburg3``) are used.

Lines starting with ``#`` are comments. Each frame gets the pose with the nearest
timestamp when it lies within ``max_gap`` seconds; frames further from any pose are
left out and counted. The camera frame is OpenCV's optical frame (x right, y down,
z forward).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.rotations import rotation_from_quaternion_xyzw
from ..errors import InputError
from ..files.inputs import read_text_input
from ..vision.camera import Camera, Pinhole
from .calibration import read_calibration

DEFAULT_MAX_GAP_S = 0.1
"""Largest frame-to-pose time gap accepted by default (seconds).

TUM's ground truth runs at about 100 Hz, so gaps are normally a few milliseconds;
the default also keeps a frame taken just before the first pose (the shared
17-frame excerpt's first frame lies 67 ms before it)."""

# Published intrinsics of TUM's colour cameras (fx, fy, cx, cy, k1, k2, p1, p2, k3).
TUM_INTRINSICS = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3, 0.2624, -0.9531, -0.0054, 0.0026, 1.1633),
    "freiburg2": (520.9, 521.0, 325.1, 249.7, 0.2312, -0.7849, -0.0033, -0.0001, 0.9172),
    "freiburg3": (535.4, 539.2, 320.1, 247.6, 0.0, 0.0, 0.0, 0.0, 0.0),
}


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Timestamped poses: ``timestamps`` (N,) s, ``positions_xyz`` (N, 3) m,
    ``orientations_quat_xyzw`` (N, 4) unit quaternions (world_from_camera)."""

    timestamps: NDArray[np.float64]
    positions_xyz: NDArray[np.float64]
    orientations_quat_xyzw: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.timestamps.shape[0])


@dataclass(frozen=True, eq=False)
class TumFrame:
    """One colour frame with its ground-truth pose.

    ``position`` (3,) is the optical centre in the world, ``world_from_camera`` (3, 3)
    the orientation, ``gap_s`` the time between the frame and the pose used.
    """

    timestamp: float
    image_path: Path
    position: NDArray[np.float64]
    world_from_camera: NDArray[np.float64]
    gap_s: float


@dataclass(frozen=True, eq=False)
class TumSequence:
    """Frames with poses, the camera, and how many frames had no pose near enough."""

    root: Path
    frames: tuple[TumFrame, ...]
    camera: Camera
    unmatched: int

    def __len__(self) -> int:
        return len(self.frames)


def _rows(path: Path, columns: int, what: str) -> list[list[str]]:
    try:
        text = read_text_input(path, what)
    except FileNotFoundError:
        raise InputError(f"{what} {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{what} {path}: cannot read it ({exc})") from None
    rows = []
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) < columns:
            raise InputError(f"{path} line {no}: expected {columns} columns, got {len(parts)}")
        rows.append([str(no), *parts[:columns]])
    return rows


def read_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """Read a TUM trajectory file (``timestamp tx ty tz qx qy qz qw`` per line), sorted by time."""
    p = Path(path)
    rows = _rows(p, 8, "trajectory file")
    if not rows:
        raise InputError(f"trajectory file {p} holds no poses")
    try:
        values = np.array([[float(x) for x in r[1:]] for r in rows])
    except ValueError:
        bad = next(r for r in rows if not _all_floats(r[1:]))
        raise InputError(f"{p} line {bad[0]}: expected numbers") from None
    try:
        return make_trajectory(values[:, 0], values[:, 1:4], values[:, 4:8])
    except ValueError as exc:
        raise InputError(f"{p}: {exc}") from None


def make_trajectory(
    timestamps: ArrayLike, positions_xyz: ArrayLike, orientations_quat_xyzw: ArrayLike
) -> Trajectory:
    """A :class:`Trajectory` from samples in any order: sorted by time (stably), the
    quaternions normalised; ``ValueError`` on non-finite values or a zero quaternion."""
    t = np.asarray(timestamps, dtype=np.float64).reshape(-1)
    p = np.asarray(positions_xyz, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(orientations_quat_xyzw, dtype=np.float64).reshape(-1, 4)
    if not (len(t) == len(p) == len(q)):
        raise ValueError(f"{len(t)} stamps, {len(p)} positions and {len(q)} orientations")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError("non-finite values")
    n = np.linalg.norm(q, axis=1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("a zero quaternion")
    order = np.argsort(t, kind="stable")
    return Trajectory(t[order], p[order], (q / n)[order])


def slerp_xyzw(q0: ArrayLike, q1: ArrayLike, fraction: ArrayLike) -> NDArray[np.float64]:
    """Spherical linear interpolation of unit quaternions ``(N, 4)`` (``x y z w``) at
    ``fraction`` ``(N,)`` in ``[0, 1]``, along the shorter arc (``q1`` is flipped when
    ``q0 . q1 < 0``)."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64).copy()
    f = np.asarray(fraction, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    angle = np.arccos(dot)
    small = angle < 1e-6
    s = np.sin(np.where(small, 1.0, angle))
    wa = np.where(small, 1.0 - f, np.sin((1.0 - f) * angle) / s)
    wb = np.where(small, f, np.sin(f * angle) / s)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def interpolate_trajectory(
    trajectory: Trajectory, stamps: ArrayLike, tolerance_s: float = DEFAULT_MAX_GAP_S
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Poses at ``stamps`` ``(N,)`` s: positions ``(N, 3)`` m (linear), orientations
    ``(N, 4)`` ``x y z w`` (slerp) and ``ok`` ``(N,)``.

    A stamp between two poses gets the pose interpolated between them, however far
    apart they are; one at most ``tolerance_s`` before the first or after the last pose
    gets that end pose; one further outside the poses' span has ``ok`` false (its
    position and orientation are the nearest end's, to be ignored).
    """
    t = np.asarray(stamps, dtype=np.float64).reshape(-1)
    ref = trajectory.timestamps
    if len(trajectory) == 0:
        raise ValueError("an empty trajectory")
    if not (np.isfinite(tolerance_s) and tolerance_s >= 0):
        raise ValueError(f"tolerance_s must be a non-negative number, got {tolerance_s!r}")
    ok = (t >= ref[0] - tolerance_s) & (t <= ref[-1] + tolerance_s)
    clamped = np.clip(t, ref[0], ref[-1])
    hi = np.clip(np.searchsorted(ref, clamped, side="right"), 1, len(ref) - 1)
    lo = hi - 1
    if len(ref) == 1:
        lo = hi = np.zeros_like(hi)
    span = ref[hi] - ref[lo]
    f = np.where(span > 0, (clamped - ref[lo]) / np.where(span > 0, span, 1.0), 0.0)
    p = trajectory.positions_xyz
    positions = p[lo] + f[:, None] * (p[hi] - p[lo])
    q = trajectory.orientations_quat_xyzw
    return positions, slerp_xyzw(q[lo], q[hi], f), ok


def _all_floats(parts: list[str]) -> bool:
    try:
        [float(x) for x in parts]
    except ValueError:
        return False
    return True


def associate(
    query: ArrayLike, reference: ArrayLike, max_gap: float = DEFAULT_MAX_GAP_S
) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Nearest reference timestamp for each query: indices ``(N,)`` and ``|gap| <= max_gap``.

    ``reference`` must be sorted ascending.
    """
    q = np.asarray(query, dtype=np.float64).reshape(-1)
    r = np.asarray(reference, dtype=np.float64).reshape(-1)
    if r.size == 0:
        raise ValueError("no reference timestamps")
    if not (np.isfinite(max_gap) and max_gap >= 0):
        raise ValueError(f"max_gap must be a non-negative number, got {max_gap!r}")
    right = np.clip(np.searchsorted(r, q), 0, r.size - 1)
    left = np.clip(right - 1, 0, r.size - 1)
    idx = np.where(np.abs(r[left] - q) <= np.abs(r[right] - q), left, right)
    return idx.astype(np.intp), np.abs(r[idx] - q) <= max_gap


_STAMP = re.compile(r"^(\d+(?:\.\d+)?)\.(?:png|jpg|jpeg)$", re.I)


def read_image_list(root: str | os.PathLike[str]) -> list[tuple[float, Path]]:
    """``(timestamp, path)`` of every colour frame, from ``rgb.txt`` or the ``rgb/`` folder."""
    base = Path(root)
    listing = base / "rgb.txt"
    if listing.exists():
        out = []
        for r in _rows(listing, 2, "image list"):
            try:
                out.append((float(r[1]), base / r[2]))
            except ValueError:
                raise InputError(f"{listing} line {r[0]}: bad timestamp {r[1]!r}") from None
        return sorted(out, key=lambda x: x[0])
    folder = base / "rgb"
    if not folder.is_dir():
        raise InputError(f"{base} is not a TUM sequence: it has neither rgb.txt nor rgb/")
    out = [(float(m.group(1)), p) for p in folder.iterdir() if (m := _STAMP.match(p.name))]
    if not out:
        raise InputError(f"{folder} holds no <timestamp>.png images")
    return sorted(out, key=lambda x: x[0])


def tum_camera(root: str | os.PathLike[str]) -> Camera:
    """The sequence's camera: ``camera.yaml`` if present, else TUM's published intrinsics."""
    base = Path(root)
    for name in ("camera.yaml", "camera.yml", "camera.json"):
        if (base / name).exists():
            return read_calibration(base / name)
    key = next((k for k in TUM_INTRINSICS if k in base.resolve().name.lower()), None)
    if key is None:
        raise InputError(
            f"{base}: no camera.yaml and the name says no sensor (freiburg1/2/3); "
            "add a calibration file"
        )
    fx, fy, cx, cy, *dist = TUM_INTRINSICS[key]
    return Pinhole(640, 480, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dist)


def load_tum(
    root: str | os.PathLike[str],
    max_gap: float = DEFAULT_MAX_GAP_S,
    camera: Camera | None = None,
) -> TumSequence:
    """Frames of a TUM RGB-D sequence, each with its nearest ground-truth pose."""
    base = Path(root)
    if not base.is_dir():
        raise InputError(f"TUM sequence {base} is not a directory")
    images = read_image_list(base)
    traj = read_trajectory(base / "groundtruth.txt")
    stamps = np.array([t for t, _ in images])
    idx, ok = associate(stamps, traj.timestamps, max_gap)
    rotations = rotation_from_quaternion_xyzw(traj.orientations_quat_xyzw[idx])
    frames = tuple(
        TumFrame(
            timestamp=float(stamps[k]),
            image_path=images[k][1],
            position=traj.positions_xyz[idx[k]].copy(),
            world_from_camera=rotations[k],
            gap_s=float(abs(traj.timestamps[idx[k]] - stamps[k])),
        )
        for k in np.flatnonzero(ok)
    )
    cam = camera if camera is not None else tum_camera(base)
    return TumSequence(base, frames, cam, int((~ok).sum()))


def true_direction(current: TumFrame, home: TumFrame) -> NDArray[np.float64]:
    """Unit direction ``R_c^T (C_h - C_c)`` from the current to the home optical centre,
    in the current camera's optical frame (zeros when the centres coincide)."""
    d = current.world_from_camera.T @ (home.position - current.position)
    n = float(np.linalg.norm(d))
    return d / n if n > 0 else np.zeros(3)
