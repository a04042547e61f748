"""Unit bearing vectors, separation angles and the choice of landmark pairs.

Bearings are rows of an ``(N, d)`` array, ``d`` in {2, 3}, in the observer's frame
(REP 103: x forward, y left, z up). Row i of a current and a home array is the same
landmark.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

PairSpec = Literal["ring", "all"] | ArrayLike
MIN_LANDMARKS = {2: 3, 3: 4}


def row_dots(
    a: NDArray[np.float64], b: NDArray[np.float64], out: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Row-wise dot products ``(N,)`` of two ``(N, d)`` arrays.

    Column by column: for d of 2 or 3 this is several times faster than ``einsum``,
    and it sits on the homing law's hot path.
    """
    out = np.multiply(a[:, 0], b[:, 0], out=out)
    for k in range(1, a.shape[1]):
        out += a[:, k] * b[:, k]
    return out


def check_bearings(bearings: ArrayLike, name: str = "bearings") -> NDArray[np.float64]:
    """Validate an ``(N, d)`` array of bearings and return it normalised to unit rows.

    Raises
    ------
    ValueError
        If the array is not 2-D with d in {2, 3}, holds a non-finite value or a
        zero-length row.
    """
    b = np.asarray(bearings, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have shape (N, 2) or (N, 3), got {b.shape}")
    # One pass for both checks: a NaN or inf anywhere in a row makes its squared norm
    # non-finite. Squares that overflow or underflow (|row| beyond about 1e154 or below
    # 1e-154) take the slow path: each row divided by its largest component first.
    with np.errstate(over="ignore", under="ignore"):
        sq = row_dots(b, b)
    tiny = np.finfo(np.float64).tiny
    if np.isfinite(sq).all() and (sq > tiny).all():
        return b / np.sqrt(sq)[:, None]
    if not np.isfinite(b).all():
        raise ValueError(f"{name} holds non-finite values")
    big = np.abs(b).max(axis=1)
    if not big.all():
        raise ValueError(f"{name} row {int(np.argmin(big))} has zero length")
    scaled = b / big[:, None]
    return scaled / np.sqrt(row_dots(scaled, scaled))[:, None]


def check_pair_bearings(
    current: ArrayLike, home: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate matched current and home bearings; return both as unit rows.

    Raises
    ------
    ValueError
        If the shapes differ, or there are fewer landmarks than the dimension needs
        (3 in 2D, 4 in 3D), or :func:`check_bearings` rejects either array.
    """
    c = check_bearings(current, "current")
    h = check_bearings(home, "home")
    if c.shape != h.shape:
        raise ValueError(f"current has shape {c.shape} but home has shape {h.shape}")
    d = c.shape[1]
    if c.shape[0] < MIN_LANDMARKS[d]:
        raise ValueError(
            f"{d}D homing needs at least {MIN_LANDMARKS[d]} landmarks, got {c.shape[0]}"
        )
    return c, h


def pair_indices(n: int, pairs: PairSpec = "ring") -> NDArray[np.intp]:
    """Index pairs ``(K, 2)`` over ``n`` landmarks.

    ``"ring"`` gives (i, i+1 mod n), the paper's consecutive pairs (Eq. 11, 18);
    ``"all"`` gives every i < j; an integer array is checked and returned.
    """
    if isinstance(pairs, str):
        if pairs == "ring":
            i = np.arange(n)
            return np.stack([i, (i + 1) % n], axis=1)
        if pairs == "all":
            a, b = np.triu_indices(n, k=1)
            return np.stack([a, b], axis=1)
        raise ValueError(f"pairs must be 'ring', 'all' or an index array, got {pairs!r}")
    p = np.asarray(pairs)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
        raise ValueError(f"pair index array must have shape (K, 2), got {p.shape}")
    if not np.issubdtype(p.dtype, np.integer):
        raise ValueError(f"pair indices must be integers, got dtype {p.dtype}")
    if p.min() < 0 or p.max() >= n:
        raise ValueError(f"pair indices must lie in [0, {n - 1}], got [{p.min()}, {p.max()}]")
    return p.astype(np.intp)


def separation_angles(unit: NDArray[np.float64], pairs: NDArray[np.intp]) -> NDArray[np.float64]:
    """Angles ``beta_k`` in radians between the unit bearings of each pair (Fig. 1)."""
    dots = row_dots(unit[pairs[:, 0]], unit[pairs[:, 1]])
    return np.arccos(np.clip(dots, -1.0, 1.0))


def planar_pair(
    current: ArrayLike, home: ArrayLike, min_horizontal: float = 0.3
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Matched 3-D bearings ``(N, 3)`` as the 2-D law takes them: unit rows ``(M, 2)``.

    The horizontal (x, y) part of each row, normalised. A row pair is dropped when
    either bearing's horizontal part is shorter than ``min_horizontal`` (0.3: within
    about 17 degrees of straight up or down), where noise decides the azimuth; row i
    of both outputs is still one landmark.
    """
    c = np.asarray(current, dtype=np.float64)
    h = np.asarray(home, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape != h.shape:
        raise ValueError(f"planar_pair needs two (N, 3) arrays, got {c.shape} and {h.shape}")
    nc = np.hypot(c[:, 0], c[:, 1])
    nh = np.hypot(h[:, 0], h[:, 1])
    keep = (nc >= min_horizontal * np.linalg.norm(c, axis=1)) & (
        nh >= min_horizontal * np.linalg.norm(h, axis=1)
    )
    keep &= (nc > 0) & (nh > 0)
    return c[keep, :2] / nc[keep, None], h[keep, :2] / nh[keep, None]


def sphere_spread(bearings: ArrayLike) -> float:
    """How widely unit bearings ``(N, 3)`` cover the sphere: twice the middle eigenvalue
    of their second-moment matrix ``mean(b b^T)``.

    0 for bearings on one small patch (or one point), 1 for a full ring (a panorama's
    walls at the horizon), 2/3 for bearings uniform over the sphere; a pinhole's
    60-degree view gives about 0.1. Bearings from one patch leave the translation
    ill-conditioned however many there are; NaN for fewer than 3 rows.
    """
    b = check_bearings(bearings)
    if b.shape[0] < 3 or b.shape[1] != 3:
        return float("nan")
    moment = b.T @ b / b.shape[0]
    return float(2.0 * np.linalg.eigvalsh(moment)[1])


def azimuth_sectors(bearings: ArrayLike, sectors: int = 12) -> int:
    """How many of ``sectors`` equal sectors of azimuth (about the camera's z axis; 12:
    30 degrees each, the first starting at azimuth 0) hold at least one of the bearings
    ``(N, 2)`` or ``(N, 3)``.

    A panorama's bearings reach all 12; a pinhole's 60-degree view at most 4; inliers
    crowded on one object, one or two.
    """
    b = check_bearings(bearings)
    if sectors < 1:
        raise ValueError(f"sectors must be at least 1, got {sectors!r}")
    if b.shape[0] == 0:
        return 0
    turns = np.mod(np.arctan2(b[:, 1], b[:, 0]) / (2.0 * np.pi), 1.0)
    return int(np.unique(np.minimum((turns * sectors).astype(np.intp), sectors - 1)).size)
