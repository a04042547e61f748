"""The in-map hold of a locked route run: an answer stays "in the map" below ``min_score``
while the run stays locked and each frame's own differences back the held node.

The route HMM's score (:mod:`topo_nav.mapping.sequence`) falls below ``min_score`` where
the posterior spreads over look-alike nodes (a station both trains stood at), though
the answer is right. A hold on the score alone (hysteresis) keeps those, but also keeps
a run "in the map" through frames of a place the map does not hold, because the motion
model alone carries the belief there. So the hold asks the frame itself
(:func:`frame_backing`): the held node's difference stands out of the frame's row, no
nearby node matches the frame clearly better, and the node is not the route's last. A
view of elsewhere matches the node no better than chance; a station's view matches it
as well as its look-alikes.

Its settings (``SequenceConfig.hold_standout`` 1.0, ``hold_near`` 0.5) were chosen on
Nordland's choosing part alone (folds 1-4, ``tools/place_hold.py``: the most right
answers in the map with no real negative accepted, none wrong past the map's end, and
splices no worse than without the hold), on the differences of the ``nordland``
preset, XFeat's learned cells: right answers in the map 86.7% -> 92.5% (mean over the
folds). On the report part (folds 5-7): 94.8% -> 94.8%, 0 of 716 real negatives
accepted, 0 wrong past the map's end, 16 spliced frames in the map as without the
hold; through ``Localiser.localise_sequence`` on our whole half 93.8% -> 97.4%, none
wrong. The pre-set condition "right and in the map rises on the report folds" is not
met (it stays level), and the hold is shipped by the lead's decision for the whole
half's gain. Its cost: with the winter train standing at stops (a course the summer run
did not take) 286 answers already wrong by top-1 are put in the map over the seven
folds. Until 2026-12-22 the hold was 0.5 / 1.0, chosen the same way on the SeqSLAM
thumbnail (``nordland-thumbnail``); on the learned cells it is not admissible (42
spliced frames in the map on the choosing folds against 38 without a hold).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray


class HoldSettings(Protocol):
    """What :func:`backed_hold` reads of its settings (``sequence_config.SequenceConfig``)."""

    @property
    def min_score(self) -> float: ...
    @property
    def v_max(self) -> float: ...
    @property
    def exclude(self) -> int: ...
    @property
    def hold_standout(self) -> float | None: ...
    @property
    def hold_near(self) -> float: ...


def frame_backing(
    diff: NDArray[np.float64],
    node: NDArray[np.int64],
    exclude: int,
    standout: float,
    near: float,
) -> NDArray[np.bool_]:
    """Whether each frame's own differences back its answer, ``(Q,)`` bool.

    ``diff`` ``(Q, N)`` is the difference matrix the filter scored (before contrast
    enhancement), ``node`` ``(Q,)`` its answers. A frame backs its node when, with ``m``
    and ``s`` the mean and standard deviation of its row and ``d`` the node's
    difference: ``(m - d) / s >= standout`` (the node stands out); no node within
    ``exclude`` of it has a difference below ``d - near * s`` (a belief lagging behind
    the run is not backed); and the node is not the route's last (a run just past the
    map's end still looks like its last node). A row without spread (a textureless
    view) backs nothing.
    """
    d_all = np.asarray(diff, dtype=np.float64)
    q, n = d_all.shape
    node = np.asarray(node)
    if node.shape != (q,):
        raise ValueError(f"need one node per query, {q}, got shape {node.shape}")
    mean, sd = d_all.mean(axis=1), d_all.std(axis=1)
    d = d_all[np.arange(q), node]
    near_node = np.abs(np.arange(n)[None, :] - node[:, None]) <= exclude
    best_near = np.where(near_node, d_all, np.inf).min(axis=1)
    live = sd > 0.0
    s = np.where(live, sd, 1.0)
    return live & ((mean - d) / s >= standout) & (d <= best_near + near * s) & (node < n - 1)


def held(
    node: NDArray[np.int64],
    score: NDArray[np.float64],
    min_score: float,
    v_max: float,
    level: float = -np.inf,
    backed: NDArray[np.bool_] | None = None,
) -> NDArray[np.bool_]:
    """In-map flags ``(Q,)`` of answers ``node``, ``score`` with the hold.

    A frame is in the map when its score reaches ``min_score``, or when the frame before
    it was in the map, the run is still locked (the best node moved from back one node
    to ``ceil(v_max) + 1`` ahead, what the filter's speeds allow), its score is at
    ``level`` or above and, with ``backed`` ``(Q,)``, the frame backs its node
    (:func:`frame_backing`). ``level`` -inf and ``backed`` None: the hold on the lock
    alone.
    """
    node, score = np.asarray(node), np.asarray(score)
    out = np.zeros(node.size, dtype=bool)
    step_max = int(np.ceil(v_max)) + 1
    ok = np.ones(node.size, dtype=bool) if backed is None else np.asarray(backed, dtype=bool)
    for t in range(node.size):
        locked = t > 0 and out[t - 1] and -1 <= node[t] - node[t - 1] <= step_max
        out[t] = score[t] >= min_score or (locked and score[t] >= level and ok[t])
    return out


def backed_hold(
    diff: NDArray[np.float64],
    node: NDArray[np.int64],
    score: NDArray[np.float64],
    config: HoldSettings,
) -> NDArray[np.bool_]:
    """In-map flags ``(Q,)`` of the route HMM's answers ``node``, ``score`` on ``diff``
    with ``config``'s hold: :func:`held` at ``min_score``, no score floor, through the
    frames that back their node (:func:`frame_backing` with ``exclude``,
    ``hold_standout`` and ``hold_near``); ``hold_standout`` None: ``score >= min_score``."""
    if config.hold_standout is None:
        return np.asarray(score) >= config.min_score
    backed = frame_backing(diff, node, config.exclude, config.hold_standout, config.hold_near)
    return held(node, score, config.min_score, config.v_max, backed=backed)
