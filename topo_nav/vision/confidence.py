"""How far to trust a home direction, and the gate that refuses the rest.

:class:`Confidence` holds the figures an estimator's answer comes with: its inliers and
the first-order spread of the direction, and the figures that tell a confident wrong
answer from a right one (issue 19): the cheirality sign votes of the translation, a
second solver's angle on the same inliers, how the inliers cover the sphere and, when
asked for, forward-backward consistency (:func:`topo_nav.vision.direction.backward_deg`)
and how well an upright pose pointing the other way fits (:mod:`topo_nav.core.rival`).
:class:`ConfidenceGate` refuses an answer below any of its thresholds; :func:`gate_for`
gives the one measured for each kind of camera (``tools/bench_real_pairs.py``,
``tools/bench_gate.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..core.bearings import sphere_spread
from ..core.epipolar import (
    GENERAL_SAMPLE,
    angular_residuals,
    cheirality_votes,
    essential_from_pose,
    relative_pose,
)
from ..core.rival import inlier_parallax_deg, reversed_rival_share
from ..errors import TopoNavError
from .camera import Camera, Equirectangular, Fisheye, Pinhole
from .similarity import UPRIGHT_MIN_INLIER_SIMILARITY

SIGN_PARALLAX_DEG = 1.0  # inliers whose rays differ by more vote on the sign of t


@dataclass(frozen=True)
class Confidence:
    """How far to trust a direction.

    Attributes
    ----------
    inliers : int
        Correspondences the estimator kept.
    inlier_ratio : float
        Those over the correspondences it was given (0 to 1).
    spread_deg : float
        First-order standard deviation of the direction, degrees
        (:func:`topo_nav.core.epipolar.direction_std_deg`, or the planar solver's own):
        large when the inliers leave it poorly conditioned; ``inf`` when undetermined,
        ``nan`` for the bisector law, which has no such figure.
    front_share : float
        Of the inliers with parallax (``sign_votes``), the share that triangulates in
        front of both views for the sign of ``t`` chosen
        (:func:`topo_nav.core.epipolar.cheirality_votes`): near 0.5 the sign, hence
        the way home, is a guess.
    sign_votes : int
        Inliers with enough parallax (above the matching threshold) to vote on the
        sign; -1 where the method has no such figure.
    agreement_deg : float
        Angle between the direction and a second solver's on the same inliers, the
        general linear eight-point fit (beside the planar, five-point or refined
        answer; ``nan`` for the eight-point answer itself), degrees.
    sphere_spread : float
        How widely the inliers cover the sphere in the current view
        (:func:`topo_nav.core.bearings.sphere_spread`): near 0 on one patch.
    backward_deg : float
        Forward-backward consistency: the angle between the direction and the
        opposite of the home-to-current direction estimated with the views swapped,
        brought into the current frame (:func:`backward_deg`); ``nan`` unless asked for.
    rival_share : float
        The inliers of the best upright pose whose way home points more than 90 deg
        from this one, over this answer's (:func:`~topo_nav.core.rival.reversed_rival_share`):
        near 1 where the matches support the opposite way home as well; ``nan`` unless
        a flag asks for it (:attr:`FlagChecks.max_rival_share`) and the answer's inliers
        show the parallax it needs (:attr:`FlagChecks.rival_min_parallax_deg`).
    inlier_similarity : float
        The median cosine similarity of the descriptors of the matches within the
        matching threshold of the answer's epipolar geometry
        (:func:`~topo_nav.vision.similarity.inlier_similarity`): low where the pose is
        fitted to weak, chance matches; ``nan`` unless a flag asks for it
        (:attr:`FlagChecks.min_inlier_similarity`) and the descriptors are XFeat's.
    flags : tuple of str
        Why the direction, given all the same, may be wrong: one line per
        :class:`FlagChecks` check it fails; empty when clean (or not checked).
    """

    inliers: int
    inlier_ratio: float
    spread_deg: float
    front_share: float = float("nan")
    sign_votes: int = -1
    agreement_deg: float = float("nan")
    sphere_spread: float = float("nan")
    backward_deg: float = float("nan")
    rival_share: float = float("nan")
    inlier_similarity: float = float("nan")
    flags: tuple[str, ...] = ()


@dataclass(frozen=True)
class ConfidenceGate:
    """The least confidence that still gives a direction (:func:`gate_for` per camera).

    Attributes
    ----------
    min_inliers : int
        Fewer inliers is no direction.
    min_inlier_ratio : float
        A lower inlier ratio is no direction (0 disables).
    max_spread_deg : float
        A larger direction standard deviation is no direction (a ``nan`` spread passes).
    min_front_share : float
        A sign of the translation that fewer of the voting inliers put in front of both
        views is no direction (0 disables; see :attr:`Confidence.front_share`).
    max_disagreement_deg : float
        Two solvers further apart than this is no direction (inf disables).
    min_sphere_spread : float
        Inliers covering less of the sphere is no direction (0 disables).
    max_backward_deg : float
        Forward and backward estimates further from opposite than this is no
        direction (inf disables; when finite the estimate is made twice).

    A figure that is ``nan`` (the method has none) passes its check.
    """

    min_inliers: int = 15
    min_inlier_ratio: float = 0.0
    max_spread_deg: float = 5.0
    min_front_share: float = 0.0
    max_disagreement_deg: float = math.inf
    min_sphere_spread: float = 0.0
    max_backward_deg: float = math.inf

    def __post_init__(self) -> None:
        if int(self.min_inliers) != self.min_inliers or self.min_inliers < 0:
            raise ValueError(
                f"min_inliers must be a non-negative integer, got {self.min_inliers!r}"
            )
        if not 0.0 <= self.min_inlier_ratio <= 1.0:
            raise ValueError(f"min_inlier_ratio must lie in [0, 1], got {self.min_inlier_ratio!r}")
        for name in ("max_spread_deg", "max_disagreement_deg", "max_backward_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        for name, top in (("min_front_share", 1.0), ("min_sphere_spread", 2.0)):
            if not 0.0 <= getattr(self, name) <= top:
                raise ValueError(f"{name} must lie in [0, {top:g}], got {getattr(self, name)!r}")

    def refusal(self, c: Confidence) -> str | None:
        """Why ``c`` gives no direction, or None when it passes."""
        if c.inliers < self.min_inliers:
            return f"{c.inliers} inliers, fewer than {self.min_inliers}"
        if c.inlier_ratio < self.min_inlier_ratio:
            return f"inlier ratio {c.inlier_ratio:.2f} below {self.min_inlier_ratio:g}"
        if c.spread_deg > self.max_spread_deg or c.spread_deg == math.inf:
            return (
                f"direction standard deviation {c.spread_deg:.1f} deg above {self.max_spread_deg:g}"
            )
        if c.front_share < self.min_front_share:
            return (
                f"only {c.front_share:.0%} of {c.sign_votes} inliers with parallax in front "
                f"of both views, below {self.min_front_share:.0%}: the way home may be reversed"
            )
        if c.agreement_deg > self.max_disagreement_deg:
            return f"a second solver points {c.agreement_deg:.0f} deg away"
        if c.sphere_spread < self.min_sphere_spread:
            return f"inliers cover one patch (spread {c.sphere_spread:.2f})"
        if c.backward_deg > self.max_backward_deg:
            return f"the views swapped point {c.backward_deg:.0f} deg off the opposite way"
        return None


def sign_p_value(ahead: int, behind: int) -> float:
    """One-sided sign test of the cheirality votes: ``P(X >= ahead)``, ``X ~ B(n, 1/2)``.

    ``n = ahead + behind``: the chance that votes with no preference for either sign of
    the translation put at least ``ahead`` of them in front of both views. 1 with no
    votes. The upper tail is summed from its first term by the ratio of neighbours,
    ``C(n, k + 1) / C(n, k) = (n - k) / (k + 1)``, in floating point (to about 1e-15).
    """
    if ahead < 0 or behind < 0:
        raise ValueError(f"votes must be non-negative, got ahead={ahead}, behind={behind}")
    n = ahead + behind
    if n == 0:
        return 1.0
    if 2 * ahead <= n:  # the shorter tail by symmetry: P(X >= a) = 1 - P(X >= n - a + 1)
        return 1.0 - (sign_p_value(behind + 1, ahead - 1) if ahead > 0 else 0.0)
    log_first = math.lgamma(n + 1) - math.lgamma(ahead + 1) - math.lgamma(behind + 1)
    total, term = 0.0, 1.0
    for k in range(ahead, n + 1):
        total += term
        term *= (n - k) / (k + 1)
        if term < 1e-17 * total:
            break
    return min(1.0, math.exp(log_first - n * math.log(2.0)) * total)


@dataclass(frozen=True)
class FlagChecks:
    """Checks that flag a direction instead of refusing it (the answer is still given).

    For the checks whose cost in right answers is not known on real panoramas: a
    flagged direction carries one line per failed check in :attr:`Confidence.flags`;
    a caller that has a next try may take it as no direction (the follower's
    ``FollowConfig.on_flagged``).

    Attributes
    ----------
    max_sign_p : float
        Flag the sign of the translation (the way home against the way away) when the
        one-sided sign test of its cheirality votes (:func:`sign_p_value`) gives a
        p-value above this: the votes do not significantly support it (1 disables).
    min_front_share : float
        Flag a sign that fewer of the voting inliers than this share put in front of
        both views (0 disables; :attr:`Confidence.front_share`).
    min_inlier_ratio : float
        Flag a pose whose inliers are a smaller share of the matches given than this
        (0 disables; :attr:`Confidence.inlier_ratio`): views that share little, whose
        false matches a pose fits by chance.
    max_rival_share : float
        Flag an upright answer when a pose whose way home points the other way fits more
        than this share of its inliers (:attr:`Confidence.rival_share`; inf disables):
        the matches do not tell the way home from the opposite one.
    rival_min_parallax_deg : float
        Look for that rival only where the answer's inliers show this much parallax that
        no turn explains (:func:`~topo_nav.core.rival.inlier_parallax_deg`): below it a
        small turn absorbs the move's parallax within the matching threshold, and a pose
        pointing any way fits nearly every match.
    min_inlier_similarity : float
        Flag an answer whose inliers' descriptors are on median less similar than this
        cosine (:attr:`Confidence.inlier_similarity`; 0 disables, a ``nan`` figure
        passes): the pose is fitted to weak matches, of views that may share nothing.

    A method with no votes (``sign_votes`` -1, the bisector law) is not flagged by the
    sign checks.
    """

    max_sign_p: float = 0.01
    min_front_share: float = 0.0
    min_inlier_ratio: float = 0.0
    max_rival_share: float = math.inf
    rival_min_parallax_deg: float = 0.0
    min_inlier_similarity: float = 0.0

    def __post_init__(self) -> None:
        for name in ("max_sign_p", "min_front_share", "min_inlier_ratio", "min_inlier_similarity"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)!r}")
        if not self.max_rival_share > 0.0:
            raise ValueError(f"max_rival_share must be positive, got {self.max_rival_share!r}")
        if not 0.0 <= self.rival_min_parallax_deg < math.inf:
            raise ValueError(
                "rival_min_parallax_deg must be finite and non-negative, "
                f"got {self.rival_min_parallax_deg!r}"
            )

    def flags(self, c: Confidence) -> tuple[str, ...]:
        """The one-line reasons to doubt ``c``'s direction; empty when clean."""
        out = []
        if c.inlier_ratio < self.min_inlier_ratio:
            out.append(
                f"the views may share nothing: only {c.inlier_ratio:.0%} of the matches fit "
                f"the pose, below {self.min_inlier_ratio:.0%}"
            )
        if c.inlier_similarity < self.min_inlier_similarity:
            out.append(
                f"the pose may fit chance matches: its inliers' descriptors have a median "
                f"similarity of {c.inlier_similarity:.3f}, below {self.min_inlier_similarity:g}"
            )
        if c.sign_votes < 0:
            return tuple(out)
        ahead = round(c.front_share * c.sign_votes)
        behind = c.sign_votes - ahead
        p = sign_p_value(ahead, behind)
        if p > self.max_sign_p:
            out.append(
                f"the way home may be reversed: {ahead} of {c.sign_votes} inliers with "
                f"parallax in front of both views, sign test p = {p:.2g} above "
                f"{self.max_sign_p:g}"
            )
        if c.sign_votes and c.front_share < self.min_front_share:  # no votes: no share
            out.append(
                f"the pose may be wrong: only {c.front_share:.0%} of {c.sign_votes} "
                f"inliers with parallax in front of both views, below "
                f"{self.min_front_share:.0%}"
            )
        if c.rival_share > self.max_rival_share:
            out.append(
                f"the way home may be reversed: a pose pointing the other way fits "
                f"{c.rival_share:.0%} as many matches, above {self.max_rival_share:.0%}"
            )
        return tuple(out)


#: The flags of :func:`topo_nav.vision.direction.estimate_home_direction` by default
#: (``tools/bench_gate.py``, the flags rows): the sign test at the 1% level, and a front
#: share below 0.8. With the planar solver's cheirality-aware model choice the sign test
#: flagged none of the answers the gate passes on any set (PoseLib's five-point keeps
#: only inliers in front, so on TUM its votes are all ahead); over three draws of 30
#: rendered pairs the share flags the answers the panorama gate passes > 45 deg off: the
#: `house` stand-in's one, with 3 right ones there, and the apartment's one (159.4 deg,
#: 55% of its votes ahead) with no right one; none on TUM. As a refusal it cost right
#: answers (house 100% -> 94% answered), and its cost on real panoramas is not known: so
#: it flags.
DEFAULT_FLAGS = FlagChecks(max_sign_p=0.01, min_front_share=0.8)
#: The inlier share below which a pinhole's direction is flagged (``tools/bench_gate.py``,
#: sets ``tum-xfeat`` and ``tum``): on real TUM pairs matched by XFeat's mutual nearest
#: neighbours the gate passes answers > 45 deg off between views that share little, all
#: with at most 11.2% of their matches as inliers. Chosen on the pairs among the odd
#: frames (just above their wrong answers' largest share, 0.12), reported on the pairs
#: among the even ones: 11 of 11 wrong answers flagged and 16 of 51 right ones; chosen on
#: the even frames instead it would have been 0.10 and missed 2 of 10 on the odd ones.
#: The pinhole default (RootSIFT, ratio-tested) has every answer above it. A pinhole's
#: narrow field puts a larger share of false matches near a chance epipolar line than a
#: panorama's sphere does, and rendered panoramas give right answers with 8% of their
#: matches as inliers: so pinholes only.
PINHOLE_MIN_INLIER_RATIO = 0.12
#: The reversed rival's share above which an upright answer (a panorama's, a fisheye's)
#: is flagged (:mod:`topo_nav.core.rival`; ``tools/bench_gate.py``, section
#: ``gate-tum-pano-far``). The real TUM photographs set into level panoramas, 1-3 m apart,
#: give answers that point the opposite way (120-178 deg off) with every other figure
#: clean, as the held-back real panoramas did; the share fits them. Chosen on the pairs
#: among the odd frames of the real panorama sets (under 1 m and 1-3 m together) as the
#: smallest share that flags at most 5% of their right answers, and reported on the
#: pairs among the even frames (5 of 10 wrong answers flagged, 4 of 34 right ones) and on
#: the pairs between (8 of 12, 12 of 72); chosen on the even frames it would have been
#: 0.77. On `tum-pano-far` the answers > 45 deg off left unflagged fall from 26 to 8 of 30.
UPRIGHT_MAX_RIVAL_SHARE = 0.68
#: The least parallax no turn explains (of the answer's inliers) at which the reversed
#: rival is looked for, twice the matching threshold: below it a pose pointing any way
#: fits nearly every match, as on the real pairs under 1 m apart, where with it the
#: reversed rival flags 6 of 58 right answers (section ``gate``, ``tum-pano``; a probe
#: without the cut flagged more, not recorded there). Set looking at those pairs; it has
#: no held-out report.
UPRIGHT_RIVAL_MIN_PARALLAX_DEG = 2.0
#: The flags of each kind of camera (:func:`flags_for`).
FLAGS: dict[str, FlagChecks] = {
    "pinhole": replace(DEFAULT_FLAGS, min_inlier_ratio=PINHOLE_MIN_INLIER_RATIO),
    **{
        kind: replace(
            DEFAULT_FLAGS,
            max_rival_share=UPRIGHT_MAX_RIVAL_SHARE,
            rival_min_parallax_deg=UPRIGHT_RIVAL_MIN_PARALLAX_DEG,
            min_inlier_similarity=UPRIGHT_MIN_INLIER_SIMILARITY,
        )
        for kind in ("fisheye", "equirectangular")
    },
}


#: The gate against a confident wrong answer (``tools/bench_gate.py``, section ``gate``):
#: on every ordered pair of the real TUM frames a second solver further than 60 deg
#: away or a forward-backward gap above 45 deg refused every answer more than 45 deg
#: off that the inliers and the spread passed, at the cost of 3 of 131 answers; the
#: rendered worlds lost none. The cheirality share and the sphere spread caught none
#: there, so they are off.
WRONG_ANSWER_CHECKS = {"max_disagreement_deg": 60.0, "max_backward_deg": 45.0}
#: The gate of each kind of camera, chosen on ``tools/bench_real_pairs.py`` (section
#: ``gates``: the loosest inliers and spread that keep the answered pairs' errors
#: small) with :data:`WRONG_ANSWER_CHECKS`.
#:
#: A panorama's and a fisheye's gate has no second-solver check. Their estimator is an
#: upright one (``planar-2pt-refined``) and the second solver, the linear eight-point fit
#: on the same inliers, has five degrees of freedom to its three: where the inliers span
#: a narrow field (one wall, one desk) it is ill-posed, not the answer wrong. On the real
#: TUM photographs set into level views (``tools/bench_real_panoramas.py``: 62 x 48 deg of
#: real pixels in each, 58 pairs) it refused 12 pairs of 2048 x 1024 panoramas and 25 of
#: 1024 x 512 ones, 15 of 640 x 480 fisheye images and 6 of 1280 x 960 ones, every one of
#: them right (0.3-12.5 deg off) and no wrong answer; on the rendered panoramas
#: (``tools/bench_gate.py``) it refused nothing.
UPRIGHT_WRONG_ANSWER_CHECKS = {**WRONG_ANSWER_CHECKS, "max_disagreement_deg": math.inf}
GATES: dict[str, ConfidenceGate] = {
    "pinhole": ConfidenceGate(min_inliers=15, max_spread_deg=5.0, **WRONG_ANSWER_CHECKS),
    **{
        kind: ConfidenceGate(min_inliers=15, max_spread_deg=5.0, **UPRIGHT_WRONG_ANSWER_CHECKS)
        for kind in ("fisheye", "equirectangular")
    },
}
#: The gate of :func:`topo_nav.vision.direction.estimate_home_direction` by default: the
#: pinhole's. The follower takes its camera's (:func:`gate_for`), as ``homing-vector``
#: does.
DEFAULT_GATE = GATES["pinhole"]


def with_rival_share(
    c: Confidence,
    current: NDArray[np.float64],
    home: NDArray[np.float64],
    rotation: NDArray[np.float64],
    vector: NDArray[np.float64],
    seed: int | Sequence[int],
    flag: FlagChecks,
    threshold_deg: float = 1.0,
) -> Confidence:
    """``c`` with the :attr:`Confidence.rival_share` that ``flag`` asks for, of the upright
    answer ``(rotation, vector)`` to matched bearings ``current``, ``home``. ``seed`` (an
    entropy of ``numpy.random.default_rng``) seeds the search, which looks for a rival as
    strong as ``flag.max_rival_share``; none below ``flag.rival_min_parallax_deg`` of its
    inliers' parallax. Inliers lie within ``threshold_deg`` of a pose's epipolar
    geometry, as the answer's did (``DirectionConfig.threshold_deg``)."""
    if not math.isfinite(flag.max_rival_share):
        return c
    parallax = inlier_parallax_deg(rotation, vector, current, home, threshold_deg)
    if not parallax >= flag.rival_min_parallax_deg:
        return c
    heading = math.atan2(float(vector[1]), float(vector[0]))
    rng = np.random.default_rng(seed)
    share = reversed_rival_share(
        current, home, heading, c.inliers, rng, at_least=flag.max_rival_share,
        threshold_deg=threshold_deg,
    )  # fmt: skip
    return replace(c, rival_share=share)


def camera_kind(camera: Camera) -> str:
    """``"equirectangular"``, ``"pinhole"`` or ``"fisheye"``; ``TypeError`` for anything
    else (a new camera model chooses its gate, flags and estimator, it is not given a
    fisheye's by default)."""
    for kind, model in (("equirectangular", Equirectangular), ("pinhole", Pinhole),
                        ("fisheye", Fisheye)):  # fmt: skip
        if isinstance(camera, model):
            return kind
    raise TypeError(f"no gate is measured for a {type(camera).__name__} camera")


def gate_for(camera: Camera) -> ConfidenceGate:
    """The confidence gate measured for this kind of camera (:data:`GATES`)."""
    return GATES[camera_kind(camera)]


def flags_for(camera: Camera) -> FlagChecks:
    """The flags measured for this kind of camera (:data:`FLAGS`)."""
    return FLAGS[camera_kind(camera)]


class NoDirection(TopoNavError):
    """No direction home: the estimator found none, or its confidence is below the gate.

    ``confidence`` is the refused answer's, None when there was no answer. It is an
    answer, not a fault: an estimator raises it on purpose (too few inliers, no pose),
    and any other error inside one is a bug that reaches the caller as it is.
    """

    def __init__(self, message: str, confidence: Confidence | None = None) -> None:
        super().__init__(message)
        self.confidence = confidence


def with_checks(
    base: Confidence,
    R: NDArray[np.float64],
    t: NDArray[np.float64],
    c: NDArray[np.float64],
    h: NDArray[np.float64],
    second_solver: bool,
    votes: tuple[int, int] | None = None,
) -> Confidence:
    """``base`` with the figures that tell a confident wrong answer (inliers ``c``, ``h``).

    The sign votes of cheirality (``votes`` = ``(ahead, behind)`` when the solver
    counted them; else counted here over the rows that fit the epipolar geometry of
    ``(R, t)`` whatever their side), the angle to a second solver on the same inliers
    (the general linear eight-point fit, when ``second_solver``: the answer came from
    another) and the inliers' spread over the sphere.
    """
    if votes is None:
        fit = angular_residuals(essential_from_pose(R, t), c, h) < math.radians(SIGN_PARALLAX_DEG)
        _, ahead, behind = cheirality_votes(R, t, c[fit], h[fit], SIGN_PARALLAX_DEG)
    else:
        ahead, behind = votes
    votes_n = ahead + behind
    agreement = float("nan")
    if second_solver and len(c) >= GENERAL_SAMPLE:
        try:
            t2 = relative_pose(c, h)[1]
            cos = float(np.dot(t2, t) / max(np.linalg.norm(t2) * np.linalg.norm(t), 1e-12))
            agreement = math.degrees(math.acos(min(1.0, max(-1.0, cos))))
        except (ValueError, np.linalg.LinAlgError):
            pass
    return replace(
        base,
        front_share=ahead / votes_n if votes_n else 0.0,
        sign_votes=votes_n,
        agreement_deg=agreement,
        sphere_spread=sphere_spread(c),
    )
