"""The follow cycle's fast paths give what the plain definitions give, exactly."""

from __future__ import annotations

import numpy as np
import pytest

from topo_nav.vision import features as feats
from topo_nav.vision.features import FeatureConfig, Features, match_features


def _mutual_by_definition(a: np.ndarray, b: np.ndarray, rows: int) -> np.ndarray:
    """Mutual nearest neighbours by the largest dot product over the whole matrix (the
    same blocks of rows, which is how BLAS rounds them), ties to the lowest index."""
    d = np.concatenate([a[s : s + rows] @ b.T for s in range(0, len(a), rows)])
    best, col = np.argmax(d, axis=1), np.argmax(d, axis=0)
    i = np.flatnonzero(col[best] == np.arange(len(a)))
    return np.stack([i, best[i]], axis=1)


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-6)).astype(np.float32)


@pytest.mark.parametrize("cells", [64, 4096, 1 << 18])
def test_unit_mutual_matching_is_the_definition_with_ties(
    cells: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Duplicated and rounded descriptors make exact ties within and across blocks."""
    monkeypatch.setattr(feats, "_BLOCK_CELLS", cells)
    rng = np.random.default_rng(7)
    cfg = FeatureConfig(detector="xfeat")
    found = 0
    for trial in range(24):
        n, m = (int(v) for v in rng.integers(1, 400, 2))
        a, b = rng.standard_normal((n, 64)), rng.standard_normal((m, 64))
        if trial % 2:
            a, b = np.round(a), np.round(b)
        a[rng.integers(0, n, n // 3)] = a[rng.integers(0, n, n // 3)]
        b[rng.integers(0, m, m // 3)] = b[rng.integers(0, m, m // 3)]
        if trial % 3 == 0:
            a[: n // 2] = b[rng.integers(0, m, n // 2)]
        a, b = _unit(a), _unit(b)
        got = match_features(
            Features(np.zeros((n, 2)), a, "xfeat"), Features(np.zeros((m, 2)), b, "xfeat"), cfg
        )
        assert np.array_equal(got, _mutual_by_definition(a, b, max(1, cells // m)))
        found += len(got)
    assert found > 1000


def test_unit_matching_without_the_mutual_check_keeps_every_row() -> None:
    rng = np.random.default_rng(3)
    a, b = _unit(rng.standard_normal((50, 64))), _unit(rng.standard_normal((70, 64)))
    cfg = FeatureConfig(detector="xfeat", mutual=False)
    got = match_features(
        Features(np.zeros((50, 2)), a, "xfeat"), Features(np.zeros((70, 2)), b, "xfeat"), cfg
    )
    assert np.array_equal(got[:, 0], np.arange(50))
    assert np.array_equal(got[:, 1], np.argmax(a @ b.T, axis=1))
