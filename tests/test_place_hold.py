"""tools/place_hold.py: how the backed in-map hold is chosen and judged."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from place_hold import CANDIDATE, admissible, adoption, cells, verdict  # noqa: E402

from topo_nav.mapping.sequence import SequenceConfig  # noqa: E402


def figures(right: list[float], negatives: int, past: list[int], splice: list[int]) -> dict:
    """Figures as ``place_hold.figures`` gives them: delays are not judged, so 0."""
    return {
        "right": right,
        "negatives": np.array([negatives, 500, 450, 480, 0]),
        "past the end": np.array([[0] * len(past), past]),
        "spliced in": np.array([[0] * len(splice), splice]),
    }


def test_admissible_needs_no_negative_no_wrong_past_the_end_and_no_worse_splices() -> None:
    base = figures([0.8, 0.9], 0, [0, 0], [6, 8])
    assert admissible(figures([0.9, 0.9], 0, [0, 0], [7, 7]), base)  # 14 against 14
    assert not admissible(figures([0.9, 0.9], 1, [0, 0], [6, 8]), base)
    assert not admissible(figures([0.9, 0.9], 0, [0, 1], [6, 8]), base)
    assert not admissible(figures([0.9, 0.9], 0, [0, 0], [7, 8]), base)


def test_verdict_names_each_condition_that_fails() -> None:
    base = figures([0.878, 0.971, 0.962], 0, [0, 0, 0], [0, 9, 11])
    cand = figures([0.903, 0.971, 0.962], 0, [0, 0, 0], [0, 9, 12])
    ok, text = verdict(base, cand, (0.920, 0.971))
    assert not ok and text == "not met (splices no worse than without the hold)"
    said = adoption(base, cand, (0.920, 0.971), ok)
    assert "by the lead's decision" in said and "+1 spliced frame(s)" in said
    assert "(21 against 20)" in said and "+5.1 points" in said
    ok, text = verdict(base, figures([0.9, 0.98, 0.97], 0, [0, 0, 0], [0, 9, 11]), (0.92, 0.95))
    assert ok and text == "met" and adoption(base, base, (0.9, 0.95), ok).startswith("Ad")
    ok, text = verdict(base, figures([0.8, 0.9, 0.9], 2, [0, 0, 0], [0, 9, 11]), (0.92, 0.9))
    assert text.count(";") == 2 and "no real negative in the map" in text


def test_cells_and_the_candidate() -> None:
    row = cells(figures([0.5, 0.75], 0, [0, 0], [3, 4]))
    assert row.startswith("50.0%, 75.0% (mean **62.5%**) | 0 of 500 | 93.8%, 0 wrong")
    assert row.endswith("0 / 0 (0, 0) | 0 / 7 (3, 4)")
    assert (CANDIDATE.standout, CANDIDATE.near, CANDIDATE.level) == (1.0, 0.5, -np.inf)
    shipped = SequenceConfig()  # the shipped hold is the candidate
    assert (shipped.hold_standout, shipped.hold_near) == (CANDIDATE.standout, CANDIDATE.near)
