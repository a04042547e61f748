"""Read an ``.rrd`` back with rerun's own reader (tests that check what rerun shows)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pytest


def rrd_rows(rrd: Path) -> dict[str, dict[str, list]]:
    """Entity -> component column -> rows; skips where rerun has no ``rerun.chunk``."""
    chunks = pytest.importorskip("rerun.chunk", reason="rerun.chunk needs a newer rerun-sdk")
    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in chunks.RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                out[chunk.entity_path][name] += batch.column(name).to_pylist()
    return out
