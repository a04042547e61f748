"""A small synthetic run, one record of every kind, for tests and benchmarks.

A robot homes in a straight line from ``(1, 1)`` to ``(3, 2)`` in a 4 x 3 m room of
four walls, with a landmark set, a three-node map and (optionally) a camera frame
per cycle. Nothing here is navigation: it only exercises the log.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from ..records import (
    CycleRecord,
    EventRecord,
    KeyframeRecord,
    MapRecord,
    Record,
    WorldRecord,
)

ROOM = np.array(
    [[[0, 0], [4, 0]], [[4, 0], [4, 3]], [[4, 3], [0, 3]], [[0, 3], [0, 0]]], dtype=float
)


def random_image(rng: np.random.Generator, width: int = 64, height: int = 32) -> NDArray[np.uint8]:
    """A BGR image of random 8-pixel blocks."""
    small = rng.integers(0, 255, size=(max(height // 8, 1), max(width // 8, 1), 3), dtype=np.uint8)
    rows = np.repeat(small, 8, axis=0)[:height]
    return np.ascontiguousarray(np.repeat(rows, 8, axis=1)[:, :width])


def synthetic_records(
    cycles: int, rng: np.random.Generator, *, image: bool = True, trials: int = 1
) -> Iterator[Record]:
    """World, map, events, ``cycles`` cycles per trial and a keyframe decision."""
    yield WorldRecord(
        name="room",
        dim=2,
        walls_xy=ROOM,
        wall_height=2.5,
        landmarks=rng.uniform([0, 0], [4, 3], size=(40, 2)),
    )
    yield MapRecord(
        node_ids=("0", "1", "2"),
        node_poses={"0": (1.0, 1.0, 0.0, 0.0), "2": (3.0, 2.0, 0.0, 1.0)},
        edges=(("0", "1"), ("1", "2")),
        loop_closures=(("2", "0"),),
    )
    frame = random_image(rng) if image else None
    start, goal = np.array([1.0, 1.0]), np.array([3.0, 2.0])
    for trial in range(trials):
        t0 = float(trial * cycles)
        yield EventRecord(t0, "trial_start", f"trial {trial}", data={"trial": trial})
        yield EventRecord(
            t0, "leg_start", "leg 0 -> 2", data={"from": "0", "to": "2", "route": ["0", "1", "2"]}
        )
        for k in range(cycles):
            frac = k / max(cycles - 1, 1)
            xy = start + frac * (goal - start)
            errors = rng.normal(0.0, 0.1 * (1 - frac) + 1e-3, size=3)
            yield CycleRecord(
                cycle=k,
                stamp=t0 + k * 0.1,
                pose=(float(xy[0]), float(xy[1]), 0.0, 0.3 * frac),
                home_pose=(3.0, 2.0, 0.0, 1.0),
                target_node="2",
                matches=max(200 - k, 0),
                inliers=max(150 - k, 0),
                errors_rad=errors,
                rms_error_rad=float(np.sqrt(np.mean(errors**2))),
                homing_vector=goal - xy + 1e-3,
                step=(goal - start) / max(cycles, 1),
                image_bgr=frame,
                keypoints_px=rng.uniform(0, 32, size=(50, 2)) if image else None,
                matched_px=rng.uniform(0, 32, size=(20, 2)) if image else None,
                bearings=rng.normal(size=(3, 2)),
                landmark_ids=np.array([1, 5, 9], dtype=np.int64),
                distance_to_goal=float(np.linalg.norm(goal - xy)),
                odometry=(float(xy[0]) + 0.01 * k, float(xy[1]), 0.0, 0.3 * frac),
            )
        yield EventRecord(t0 + cycles * 0.1, "arrival", "reached node 2", data={"node": "2"})
        yield EventRecord(t0 + cycles * 0.1, "trial_end", f"trial {trial}", data={"trial": trial})
    yield KeyframeRecord(
        frame=7,
        stamp=trials * cycles * 0.1 + 0.1,
        pose=(2.0, 1.5, 0.0, 0.5),
        is_keyframe=True,
        node="3",
        matches=40,
        inliers=30,
        rms_error_rad=0.2,
        reason="few matches",
        image_bgr=frame,
        keypoints_px=np.array([[1.0, 2.0], [3.0, 4.0]]),
    )
    yield EventRecord(trials * cycles * 0.1 + 0.2, "lost", "too few matches", level="warn")
