"""The one ``--json`` printer of every command: strict JSON, never ``NaN``.

``json.dumps`` writes ``NaN`` and ``Infinity`` for non-finite floats, which is not
JSON (RFC 8259) and breaks strict parsers (``jq``, JavaScript). Here non-finite
floats become ``null``, numpy scalars and arrays become numbers and lists, and the
text is checked with ``allow_nan=False``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def finite_or_none(value: Any) -> Any:
    """``value`` with every non-finite float (also inside dicts, lists, arrays) as ``None``."""
    if isinstance(value, bool | None | str | int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    np = sys.modules.get("numpy")  # numpy values exist only if numpy was imported
    if np is not None and isinstance(value, np.generic | np.ndarray):
        return finite_or_none(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [finite_or_none(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def dumps_json(obj: Any) -> str:
    """One line of strict JSON for ``obj`` (non-finite floats as ``null``)."""
    return json.dumps(finite_or_none(obj), allow_nan=False)
