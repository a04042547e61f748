"""How alike the descriptors of an answer's inliers are: a pose fitted to chance matches.

Views that share little still give the estimator matches, and a wrong pose can gather a
confident consensus of them (issue 19: the real TUM photographs set into level panoramas
1-3 m apart, answers 104-172 deg off with every other figure clean). Its inliers are then
weak matches: their descriptors less alike than those of a right answer's inliers.
:func:`inlier_similarity` is the figure the panoramas' and fisheyes' flags read
(:attr:`~topo_nav.vision.confidence.FlagChecks.min_inlier_similarity`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..core.epipolar import angular_residuals, essential_from_pose
from ._kinds import descriptor_kind

if TYPE_CHECKING:  # matching imports OpenCV; the figure needs only its match's arrays
    from .matching import ViewMatch

#: The median cosine similarity of an answer's inliers' XFeat descriptors below which a
#: panorama's or a fisheye's answer is flagged
#: (:attr:`~topo_nav.vision.confidence.FlagChecks.min_inlier_similarity`; only XFeat's
#: unit descriptors have the figure, so a fisheye's RootSIFT default is not flagged). On
#: the real TUM photographs set into level panoramas 1-3 m apart (``tools/bench_gate.py``,
#: set ``tum-pano-far``), 6 of the 8 answers > 45 deg off (104-172 deg) that the other
#: flags missed had inliers of median similarity 0.78-0.79, where the right answers' have
#: a median of 0.82 (the pairs under 1 m 0.92, the rendered worlds 0.88-0.93). Chosen as
#: the reversed rival was (``UPRIGHT_MAX_RIVAL_SHARE``): on the pairs among the odd frames
#: of ``tum-pano`` and ``tum-pano-far`` together, the tightest level that flags at most 5%
#: of their right answers (0.801, rounded down); reported on the pairs among the even
#: frames (5 of 10 wrong answers flagged, both of the 2 the other flags missed, 0 of 34
#: right ones) and on the pairs between (4 of 12, 2 of the 4 missed, 5 of 72 right).
#: Through ``estimate_home_direction`` with ``flags_for``, ``tum-pano-far`` then leaves 2
#: of its 30 answers > 45 deg unflagged (8 before) and flags 16 of its 72 right answers
#: (14 before); ``tum-pano`` 6 of 58 (as before), ``house`` 7 of 88 and ``apartment`` 1 of
#: 89 (as before). Chosen on the even frames it would have been 0.807 (then 2 of 8 wrong
#: and 5 of 24 right flagged on the odd frames' pairs). The level sits at the edge of the
#: right answers' figures 1-3 m apart (at 0.81 it flags 15 of 72): a real scene whose
#: descriptors match less well will flag more, and no full real panorama has been
#: measured with it. Its cost: 0.2-0.5 ms an answer, under 1.5% of the gated direction.
UPRIGHT_MIN_INLIER_SIMILARITY = 0.80


def inlier_similarity(
    match: ViewMatch,
    rotation: NDArray[np.float64],
    vector: NDArray[np.float64],
    threshold_deg: float = 1.0,
    bearings: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> float:
    """Median cosine similarity of the descriptors of ``match``'s descriptor matches
    whose bearings lie within ``threshold_deg`` of the epipolar geometry of the answer
    ``(rotation, vector)`` (every match, as the answer's inliers were counted); nan where
    none do or the descriptors are not XFeat's (unit rows: their dot is the cosine).
    ``bearings``: the match's matched bearings ``(current, home)``, when gathered already."""
    if descriptor_kind(match.current) != "xfeat" or match.matches == 0:
        return math.nan
    E = essential_from_pose(np.asarray(rotation, np.float64), np.asarray(vector, np.float64))
    c, h = bearings or (match.matched_current_bearings, match.matched_home_bearings)
    near = angular_residuals(E, c, h) < math.radians(threshold_deg)
    if not near.any():
        return math.nan
    a = np.asarray(match.current.descriptors[match.pairs[near, 0]], dtype=np.float64)
    b = np.asarray(match.home.descriptors[match.pairs[near, 1]], dtype=np.float64)
    return float(np.median(np.einsum("ij,ij->i", a, b)))
