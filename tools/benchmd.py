"""Kept while tools move to :mod:`tools.kit`: ``write_section`` lives there now."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.kit import BENCHMARKS, HEADER, write_section

__all__ = ["BENCHMARKS", "HEADER", "write_section"]
