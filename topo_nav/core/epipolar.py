"""Two-view geometry on unit bearings: essential matrix, RANSAC outlier rejection, pose.

Pure numpy. Bearings are unit rows ``(N, 3)`` in each view's body frame and may point
anywhere on the sphere (panoramas, fisheyes beyond 180 degrees), so nothing here
assumes ``z > 0`` the way pinhole solvers do.

Convention: a scene point ``P_h`` in the home frame is ``P_c = R @ P_h + t`` in the
current frame (``R`` = current_from_home). ``t`` is then the home camera centre seen
from the current one, so ``t`` (unit length, scale is unobservable) *is* the direction
to home in the current body frame. The epipolar constraint reads
``current^T E home = 0`` with ``E = [t]_x R``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .bearings import check_bearings
from .seeding import check_generator

GENERAL_SAMPLE = 8  # linear eight-point solver on unit bearings
PLANAR_SAMPLE = 3  # linear three-point solver for motion in the xy plane
_CHUNK = 128  # hypotheses drawn per batch
_PREVIEW = 40  # rows each hypothesis of a batch is first scored on
_SHORTLIST = 8  # hypotheses per batch then scored on every row


def check_bearing_pair(
    current: ArrayLike, home: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate matched 3-D bearings ``(N, 3)``; return both as unit rows."""
    c = check_bearings(current, "current")
    h = check_bearings(home, "home")
    if c.shape[1] != 3 or h.shape[1] != 3:
        raise ValueError(
            f"epipolar geometry needs 3-D bearings (N, 3), got {c.shape} and {h.shape}"
        )
    if c.shape != h.shape:
        raise ValueError(f"current has shape {c.shape} but home has shape {h.shape}")
    return c, h


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """The cross-product matrix ``[v]_x`` with ``[v]_x @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def essential_from_pose(R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """``E = [t]_x R`` for ``P_c = R P_h + t``."""
    return skew(t) @ np.asarray(R, dtype=np.float64)


def _project_essential(E: NDArray[np.float64]) -> NDArray[np.float64]:
    """Nearest essential matrices (singular values 1, 1, 0) to a batch ``(K, 3, 3)``."""
    U, _, Vt = np.linalg.svd(E)
    return U @ (np.array([1.0, 1.0, 0.0])[:, None] * Vt)


def _solve_general(c: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear (eight-point) essential matrices from batches ``(K, n, 3)``, n >= 8.

    Hartley's eight-point algorithm on unit bearings (which need no normalising
    transform), projected onto the essential manifold.
    """
    A = np.einsum("kni,knj->knij", c, h).reshape(c.shape[0], c.shape[1], 9)
    return _project_essential(_null_vectors(A).reshape(-1, 3, 3))


def _null_vectors(A: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit least-squares null vectors ``(K, m)`` of a batch ``(K, n, m)``.

    With fewer rows than columns (minimal samples) the last column of the complete QR
    factor of ``A^T`` spans the null space, several times faster than an SVD; otherwise
    the right singular vector of the smallest singular value.
    """
    n, m = A.shape[1:]
    if n < m:
        q, _ = np.linalg.qr(np.swapaxes(A, 1, 2), mode="complete")
        return q[:, :, -1]
    return np.linalg.svd(A, full_matrices=False)[2][:, -1]


def _planar_from_coeffs(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Essential matrices of planar motion from ``(K, 4)`` coefficients ``(a, b, c, d)``.

    For ``R = Rz(theta)``, ``t = (tx, ty, 0)``: ``E = [[0, 0, ty], [0, 0, -tx],
    [-ty cos + tx sin, ty sin + tx cos, 0]]``. The four linear coefficients are
    turned back into ``theta`` and a unit ``t`` so the result is an exact planar
    essential matrix.
    """
    a, b, cc, d = v.T
    theta = np.arctan2(b, a) - np.arctan2(-d, -cc)
    tx, ty = -b, a
    norm = np.hypot(tx, ty)
    norm = np.where(norm > 0, norm, 1.0)
    tx, ty = tx / norm, ty / norm
    cs, sn = np.cos(theta), np.sin(theta)
    E = np.zeros((v.shape[0], 3, 3))
    E[:, 0, 2] = ty
    E[:, 1, 2] = -tx
    E[:, 2, 0] = -ty * cs + tx * sn
    E[:, 2, 1] = ty * sn + tx * cs
    return E


def planar_rows(c: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
    """The planar epipolar constraint's rows ``(..., 4)`` over ``(E02, E12, E20, E21)``
    for bearing pairs ``(..., 3)``."""
    return np.stack(
        [
            c[..., 0] * h[..., 2],
            c[..., 1] * h[..., 2],
            c[..., 2] * h[..., 0],
            c[..., 2] * h[..., 1],
        ],
        axis=-1,
    )


def _solve_planar(c: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear planar essential matrices from batches ``(K, n, 3)``, n >= 3."""
    return _planar_from_coeffs(_null_vectors(planar_rows(c, h)))


def estimate_essential(
    current: ArrayLike, home: ArrayLike, *, planar: bool = False
) -> NDArray[np.float64]:
    """Least-squares essential matrix ``(3, 3)`` from all given correspondences.

    General motion needs at least 8 correspondences, planar motion (rotation about z,
    translation in the xy plane) at least 3 with a non-zero elevation.
    """
    c, h = check_bearing_pair(current, home)
    need = PLANAR_SAMPLE if planar else GENERAL_SAMPLE
    if c.shape[0] < need:
        kind = "planar" if planar else "general"
        raise ValueError(
            f"{kind} essential matrix needs at least {need} bearings, got {c.shape[0]}"
        )
    solve = _solve_planar if planar else _solve_general
    return solve(c[None], h[None])[0]


def angular_residuals(
    E: NDArray[np.float64], current: NDArray[np.float64], home: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Angular epipolar residuals in radians, ``(..., N)`` for ``E`` of shape ``(..., 3, 3)``.

    The arcsine of the mean of two sines: of the angle between the current bearing and
    the epipolar plane of the home bearing (normal ``E h``), and of the angle between
    the home bearing and the plane of the current one (normal ``E^T c``). For small
    residuals this is the mean of the two angles.
    """
    return np.arcsin(np.minimum(1.0, _sine_residuals(np.asarray(E), current, home)))


def _sine_residuals(
    E: NDArray[np.float64], current: NDArray[np.float64], home: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Like :func:`angular_residuals` with sines of the two angles in place of the angles.

    The three-term sums are written out, in the order a sum over the last axis takes,
    so no ``(..., N, 3)`` product is made and reduced.
    """
    Eh = home @ np.swapaxes(E, -1, -2)  # (..., N, 3): rows E h_n
    Etc = current @ E  # rows E^T c_n
    s = np.abs(_dot3(Eh, current))
    tiny = 1e-12
    inv = 1.0 / np.maximum(np.sqrt(_dot3(Eh, Eh)), tiny)
    inv += 1.0 / np.maximum(np.sqrt(_dot3(Etc, Etc)), tiny)
    s *= 0.5
    s *= inv
    return s


def _dot3(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(x0 y0 + x1 y1) + x2 y2`` over the last axis (of length 3)."""
    out = x[..., 0] * y[..., 0]
    out += x[..., 1] * y[..., 1]
    out += x[..., 2] * y[..., 2]
    return out


def sample_indices(rng: np.random.Generator, n: int, k: int, size: int) -> NDArray[np.intp]:
    """``k`` rows of ``size`` distinct indices in ``[0, n)``."""
    return np.argsort(rng.random((k, n)), axis=1)[:, :size] if n <= 64 else _draw(rng, n, k, size)


def _draw(rng: np.random.Generator, n: int, k: int, size: int) -> NDArray[np.intp]:
    idx = rng.integers(0, n, size=(k, size))
    for _ in range(8):  # redraw rows holding a repeated index
        s = np.sort(idx, axis=1)
        bad = np.any(s[:, 1:] == s[:, :-1], axis=1)
        if not bad.any():
            break
        idx[bad] = rng.integers(0, n, size=(int(bad.sum()), size))
    return idx


def check_ransac_settings(threshold_deg: float, confidence: float, max_iterations: int) -> None:
    """``ValueError`` unless the RANSAC settings are a positive threshold (degrees), a
    confidence in (0, 1) and at least one iteration."""
    if not (np.isfinite(threshold_deg) and threshold_deg > 0):
        raise ValueError(f"threshold_deg must be a positive number, got {threshold_deg!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if int(max_iterations) < 1:
        raise ValueError(f"max_iterations must be at least 1, got {max_iterations!r}")


def reject_outliers(
    current: ArrayLike,
    home: ArrayLike,
    rng: np.random.Generator,
    *,
    threshold_deg: float = 1.0,
    planar: bool = False,
    max_iterations: int = 2000,
    confidence: float = 0.999,
    cheirality: bool = True,
) -> NDArray[np.bool_]:
    """Inlier mask ``(N,)`` of matched bearings of a static scene seen from two poses.

    RANSAC on the epipolar constraint ``c^T E h = 0``: minimal-size linear samples
    (the eight-point solver on bearings, Hartley, "In defense of the eight-point
    algorithm", PAMI 1997, with 8 bearings for general 3-D motion; 3 for planar
    motion: yaw about z and translation in the xy plane), MSAC scoring (Torr &
    Zisserman, "MLESAC", CVIU 2000) of the angular residual
    (:func:`angular_residuals`; each batch of hypotheses is first scored on a random
    subset of 40 rows and only its best 8 on all rows), an adaptive iteration count
    for ``confidence``, then two least-squares refits on the inliers, and (with
    ``cheirality``) the removal of rows that fit the epipolar plane but triangulate
    behind a camera. Fewer rows than a sample needs give an all-False mask; a
    sample's worth of rows always fits, so only counts well above it verify a match.

    Parameters
    ----------
    current, home : array_like, shape (N, 3)
        Matched bearings; row i of both is one putative correspondence.
    rng : numpy.random.Generator
        Source of the random samples.
    threshold_deg : float
        Largest angular residual of an inlier, degrees.
    planar : bool
        Use the planar-motion model (ground robots, camera height unchanged).
    max_iterations : int
        Upper bound on hypotheses.
    confidence : float
        Probability, in (0, 1), of drawing at least one all-inlier sample.
    cheirality : bool
        Also reject rows whose rays meet behind either camera (with more parallax
        than ``threshold_deg``, so that the sign is not noise).
    """
    check_ransac_settings(threshold_deg, confidence, max_iterations)
    check_generator(rng)
    c, h = check_bearing_pair(current, home)
    n = c.shape[0]
    size = PLANAR_SAMPLE if planar else GENERAL_SAMPLE
    if n < size:
        return np.zeros(n, dtype=bool)
    solve = _solve_planar if planar else _solve_general
    thr = np.sin(np.deg2rad(threshold_deg))  # residuals are scored as sines

    best_cost, best_E = np.inf, None
    needed, done = int(max_iterations), 0
    while done < needed:
        k = min(_CHUNK, needed - done)
        idx = sample_indices(rng, n, k, size)
        E = solve(c[idx], h[idx])
        if n > 2 * _PREVIEW:  # score on a random subset first, in full only the best few
            sub = rng.choice(n, _PREVIEW, replace=False)
            pre = np.minimum(_sine_residuals(E, c[sub], h[sub]), thr).sum(axis=1)
            E = E[np.argsort(pre)[:_SHORTLIST]]
        r = _sine_residuals(E, c, h)
        cost = np.minimum(r, thr).sum(axis=1)  # MSAC, truncated linear cost
        j = int(np.argmin(cost))
        if cost[j] < best_cost:
            best_cost, best_E = cost[j], E[j]
            w = float(np.mean(r[j] < thr))
            needed = min(int(max_iterations), ransac_iterations(w, size, confidence))
        done += k

    E_fit = best_E
    mask = _sine_residuals(E_fit, c, h) < thr
    for _ in range(2):  # refit on the inliers, keep it if it explains at least as many
        if mask.sum() < size:
            break
        E = solve(c[mask][None], h[mask][None])[0]
        refit = _sine_residuals(E, c, h) < thr
        if refit.sum() < mask.sum():
            break
        E_fit, mask = E, refit
    if cheirality and mask.sum() >= size:
        mask &= ~_behind(E_fit, c, h, mask, np.deg2rad(threshold_deg))
    return mask


def _behind(
    E: NDArray[np.float64],
    c: NDArray[np.float64],
    h: NDArray[np.float64],
    mask: NDArray[np.bool_],
    min_parallax_rad: float,
) -> NDArray[np.bool_]:
    """Rows that triangulate behind either camera with a parallax too large to be noise.

    The pose is the candidate of ``E`` that puts most ``mask`` rows in front. Rows whose
    rays (current and rotated home) differ by less than ``min_parallax_rad`` are never
    flagged: far points and near-zero baselines give depth signs that noise decides.
    """
    R, t = pose_from_essential(E, c[mask], h[mask], np.degrees(min_parallax_rad))
    dc, dh = triangulated_depths(R, t, c, h)
    wide = np.einsum("ni,ni->n", c, h @ R.T) < np.cos(min_parallax_rad)
    return wide & ~((dc > 0) & (dh > 0))


def ransac_iterations(inlier_ratio: float, size: int, confidence: float) -> int:
    """Samples needed to draw one all-inlier sample with probability ``confidence``."""
    p = inlier_ratio**size
    if p <= 0.0:
        return np.iinfo(np.int32).max
    if p >= 1.0:
        return 1
    return int(np.ceil(np.log(1.0 - confidence) / np.log1p(-p)))


def decompose_essential(
    E: ArrayLike,
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The four ``(R, t)`` candidates (``R`` proper, ``t`` unit) of an essential matrix."""
    U, _, Vt = np.linalg.svd(np.asarray(E, dtype=np.float64))
    if np.linalg.det(U) < 0:
        U = -U
    if np.linalg.det(Vt) < 0:
        Vt = -Vt
    W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    t = U[:, 2]
    out = []
    for R in (U @ W @ Vt, U @ W.T @ Vt):
        out.extend([(R, t), (R, -t)])
    return out


def triangulated_depths(
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    current: NDArray[np.float64],
    home: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Depths along each bearing, ``(N,)`` current and ``(N,)`` home, by midpoint triangulation.

    Solves ``d_c c ~= d_h R h + t`` in least squares. Depths are scale factors on unit
    vectors, so their sign says in front of or behind the ray whatever way the bearing
    points (cheirality for panoramas). Parallel rays give NaN.
    """
    a = current
    b = home @ R.T
    ab = np.einsum("ni,ni->n", a, b)
    at, bt = a @ t, b @ t
    det = 1.0 - ab * ab
    with np.errstate(divide="ignore", invalid="ignore"):
        dc = np.where(det > 1e-12, (at - ab * bt) / det, np.nan)
        dh = np.where(det > 1e-12, (ab * at - bt) / det, np.nan)
    return dc, dh


def cheirality_votes(
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    min_parallax_deg: float = 1.0,
) -> tuple[NDArray[np.bool_], int, int]:
    """The sign of ``t`` by cheirality on the sphere: ``(wide, ahead, behind)``.

    ``wide`` ``(N,)`` marks the rows whose two rays (current and rotated home) differ
    by more than ``min_parallax_deg``: only they say on which side the point lies.
    ``ahead`` counts those that triangulate in front of both views
    (:func:`triangulated_depths`), ``behind`` those behind both: ``-t`` turns one into
    the other. A sign that ``ahead`` barely outvotes is a guess.
    """
    dc, dh = triangulated_depths(R, t, current, home)
    wide = np.einsum("ni,ni->n", current, home @ R.T) < np.cos(np.deg2rad(min_parallax_deg))
    ahead = int(np.sum(wide & (dc > 0) & (dh > 0)))
    behind = int(np.sum(wide & (dc < 0) & (dh < 0)))
    return wide, ahead, behind


def pose_from_essential(
    E: ArrayLike, current: ArrayLike, home: ArrayLike, min_parallax_deg: float = 0.5
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ``(R, t)`` candidate of ``E`` that the most correspondences agree with.

    A correspondence agrees when it triangulates in front of both views, or when its
    two rays (current and rotated home) are within ``min_parallax_deg``: with no
    parallax the depth's sign is noise, but the rotation still has to map one ray
    onto the other. That keeps the rotation right as the baseline goes to zero (at
    home), where every depth is undefined. Ties go to the most points in front.
    """
    c, h = check_bearing_pair(current, home)
    cos_min = np.cos(np.deg2rad(min_parallax_deg))
    best, best_score = None, (-1, -1)
    for R, t in decompose_essential(E):
        dc, dh = triangulated_depths(R, t, c, h)
        front = (dc > 0) & (dh > 0)
        small = np.einsum("ni,ni->n", c, h @ R.T) > cos_min
        score = (int(np.sum(front | small)), int(np.sum(front)))
        if score > best_score:
            best, best_score = (R, t), score
    return best  # type: ignore[return-value]


def relative_pose(
    current: ArrayLike,
    home: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    planar: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Relative pose ``(R, t)`` with ``P_c = R P_h + t``, ``t`` unit, from inlier bearings.

    ``R`` is current_from_home; ``t`` is the direction from the current camera centre
    to the home camera centre in the current body frame (the home direction). Refits
    the essential matrix on the rows selected by ``mask`` (all rows when None).
    """
    c, h = check_bearing_pair(current, home)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (c.shape[0],):
            raise ValueError(f"mask must have shape ({c.shape[0]},), got {m.shape}")
        c, h = c[m], h[m]
    E = estimate_essential(c, h, planar=planar)
    return pose_from_essential(E, c, h)


def direction_std_deg(
    R: ArrayLike, t: ArrayLike, current: ArrayLike, home: ArrayLike, *, planar: bool = False
) -> float:
    """First-order standard deviation of the direction ``t`` of a pose, degrees.

    The Gauss-Newton normal matrix ``J^T J`` of the signed sine residuals of
    ``c^T [t]_x R h`` over inlier bearings ``(N, 3)``, with respect to a small rotation
    (three angles; yaw only when ``planar``) and two tangent moves of the unit ``t``
    (one, in the horizontal plane, when ``planar``), scaled by the residuals'
    variance, gives the covariance of the pose; the answer is the square root of the
    largest eigenvalue of its translation block. Large when the inliers leave the
    direction poorly conditioned (few, clustered or distant features, a short
    baseline); ``inf`` when it is not determined at all.
    """
    c, h = check_bearing_pair(current, home)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    t = t / np.linalg.norm(t)
    if planar:
        rot_axes = [np.array([0.0, 0.0, 1.0])]
        e1 = np.cross([0.0, 0.0, 1.0], t)
        moves = [e1 / max(np.linalg.norm(e1), 1e-12)]
    else:
        rot_axes = list(np.eye(3))
        a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(t, a)
        e1 /= np.linalg.norm(e1)
        moves = [e1, np.cross(t, e1)]
    k = len(rot_axes) + len(moves)
    if c.shape[0] <= k:
        return float("inf")

    def residual(Rm: NDArray[np.float64], tm: NDArray[np.float64]) -> NDArray[np.float64]:
        E = skew(tm / np.linalg.norm(tm)) @ Rm
        Eh, Etc = h @ E.T, c @ E
        s = np.sum(Eh * c, axis=1)
        n1 = np.maximum(np.linalg.norm(Eh, axis=1), 1e-12)
        n2 = np.maximum(np.linalg.norm(Etc, axis=1), 1e-12)
        return 0.5 * s * (1.0 / n1 + 1.0 / n2)

    eps = 1e-6
    r0 = residual(R, t)
    cols = [(residual(R + eps * (skew(w) @ R), t) - r0) / eps for w in rot_axes]
    cols += [(residual(R, t + eps * m) - r0) / eps for m in moves]
    J = np.stack(cols, axis=1)  # (N, k)
    var = float(r0 @ r0) / (c.shape[0] - k)
    try:
        cov = np.linalg.inv(J.T @ J) * var
    except np.linalg.LinAlgError:
        return float("inf")
    block = cov[len(rot_axes) :, len(rot_axes) :]
    top = float(np.max(np.linalg.eigvalsh(block))) if block.size else 0.0
    if not np.isfinite(top) or top < 0.0:
        return float("inf")
    return float(np.degrees(np.sqrt(top)))
