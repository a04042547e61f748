"""Checks of a map directory's content, run once when it is loaded (``docs/map-format.md``).

Every value read from ``map.json``, ``snapshots.npz`` or ``index.npz`` goes through one
of these before anything uses it, so a bad file gives one :class:`InputError` naming
the file and the field, e.g. ``MAP/map.json: graph.nodes[3].pose: expected 4 finite
numbers, got "x"``, never a ``TypeError`` deep inside the localiser. JSON is limited
in size and nesting before it is parsed; arrays are checked for dtype, shape, range
and finiteness.
"""

from __future__ import annotations

import dataclasses
import json
import re
import types
import typing
from pathlib import Path
from typing import Any, Literal, NoReturn

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

#: Largest ``map.json`` read, in bytes (a 10,000-node map is about 3 MB).
MAX_JSON_BYTES = 64 << 20
#: Deepest nesting of JSON arrays and objects accepted (a map needs 5).
MAX_JSON_DEPTH = 64
#: Largest total uncompressed size of an ``.npz``'s arrays, in bytes.
MAX_NPZ_BYTES = 4 << 30
#: Largest thumbnail side in pixels.
MAX_THUMB_SIDE = 1 << 14
#: How far a stored bearing's norm may be from 1 (they are float32 unit vectors).
UNIT_TOLERANCE = 1e-3

_STRINGS = re.compile(rb'"(?:[^"\\]|\\.)*"')


def show(value: Any, width: int = 60) -> str:
    """``value`` as the JSON text it was read from, cut to ``width`` characters."""
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def fail(file: Path, field: str, expected: str, got: Any) -> NoReturn:
    """Raise the one-line error ``FILE: FIELD: expected EXPECTED, got GOT``."""
    raise InputError(f"{file}: {field}: expected {expected}, got {show(got)}")


def json_depth(raw: bytes) -> int:
    """The deepest nesting of arrays and objects in the JSON text ``raw`` (strings skipped)."""
    code = np.frombuffer(_STRINGS.sub(b'""', raw), dtype=np.uint8)
    step = np.zeros(code.shape, dtype=np.int64)
    step[(code == ord("[")) | (code == ord("{"))] = 1
    step[(code == ord("]")) | (code == ord("}"))] = -1
    return int(np.cumsum(step).max(initial=0))


def parse_json(raw: bytes, file: Path) -> Any:
    """The JSON value of ``raw`` after the size and nesting limits."""
    if len(raw) > MAX_JSON_BYTES:
        raise InputError(f"{file}: {len(raw)} bytes, more than the {MAX_JSON_BYTES} a map reads")
    depth = json_depth(raw)
    if depth > MAX_JSON_DEPTH:
        raise InputError(f"{file}: nested {depth} deep, more than the {MAX_JSON_DEPTH} allowed")
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise InputError(f"{file}: not valid JSON ({exc.__class__.__name__}: {exc})") from None


# -- JSON values -------------------------------------------------------------------------


def obj(v: Any, file: Path, field: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        fail(file, field, "an object", v)
    return v


def array(v: Any, file: Path, field: str) -> list[Any]:
    if not isinstance(v, list):
        fail(file, field, "an array", v)
    return v


def string(v: Any, file: Path, field: str, nonempty: bool = False) -> str:
    if not isinstance(v, str) or (nonempty and not v):
        fail(file, field, "a non-empty string" if nonempty else "a string", v)
    return v


def boolean(v: Any, file: Path, field: str) -> bool:
    if not isinstance(v, bool):
        fail(file, field, "true or false", v)
    return v


def integer(v: Any, file: Path, field: str, lo: int | None = None) -> int:
    if type(v) is not int or (lo is not None and v < lo):
        fail(file, field, "an integer" + ("" if lo is None else f" >= {lo}"), v)
    return v


def number(v: Any, file: Path, field: str, lo: float | None = None) -> float:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
    if not ok or (lo is not None and v < lo):
        fail(file, field, "a finite number" + ("" if lo is None else f" >= {lo:g}"), v)
    return float(v)


def pose(v: Any, file: Path, field: str) -> tuple[float, float, float, float] | None:
    """A node pose: null or ``[x, y, z, yaw]``, four finite numbers."""
    if v is None:
        return None
    good = isinstance(v, list) and len(v) == 4
    good = good and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    if not good or not all(np.isfinite(x) for x in v):
        fail(file, field, "null or 4 finite numbers [x, y, z, yaw]", v)
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


_UNIONS = (typing.Union, types.UnionType)


def _type_ok(value: Any, hint: Any) -> tuple[bool, str]:
    """Whether ``value`` (a JSON value) fits the annotation ``hint``, and its description."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        choices = typing.get_args(hint)
        return value in choices and type(value) is type(choices[0]), " or ".join(
            json.dumps(c) for c in choices
        )
    if origin in _UNIONS:
        results = [_type_ok(value, h) for h in typing.get_args(hint)]
        return any(ok for ok, _ in results), " or ".join(d for _, d in results)
    if hint is type(None):
        return value is None, "null"
    if hint is bool:
        return isinstance(value, bool), "true or false"
    if hint is int:
        return type(value) is int, "an integer"
    if hint is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        return ok and bool(np.isfinite(value)), "a finite number"
    if hint is str:
        return isinstance(value, str), "a string"
    return True, ""  # anything else is left to the dataclass's own checks


def settings(cls: type, d: Any, file: Path, field: str) -> Any:
    """The frozen settings dataclass ``cls`` from the JSON object ``d``.

    Every known field must have its annotated type (nested settings are objects);
    unknown fields are dropped (a map written before a field was removed still
    loads) and missing ones take their defaults, or the value their ``metadata`` gives
    as ``"absent"`` (a default changed since: a map written before the field existed
    keeps what it was built with; an absent nested object is read as ``{}`` so its own
    fields follow the same rule). The dataclass checks the values.
    """
    obj(d, file, field)
    hints = typing.get_type_hints(cls)
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in d:
            if "absent" in f.metadata:
                kw[f.name] = f.metadata["absent"]
            elif isinstance(f.default_factory, type) and dataclasses.is_dataclass(
                f.default_factory
            ):
                kw[f.name] = settings(f.default_factory, {}, file, f"{field}.{f.name}")
            continue
        value, hint, where = d[f.name], hints[f.name], f"{field}.{f.name}"
        arms = typing.get_args(hint) if typing.get_origin(hint) in _UNIONS else (hint,)
        nested = [h for h in arms if dataclasses.is_dataclass(h)]
        if nested and not (value is None and type(None) in arms):
            if not isinstance(value, dict):
                fail(file, where, "an object" + (" or null" if type(None) in arms else ""), value)
            kw[f.name] = settings(nested[0], value, file, where)
            continue
        ok, expected = _type_ok(value, hint)
        if not ok:
            fail(file, where, expected, value)
        kw[f.name] = value
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{file}: {field}: {' '.join(str(exc).split())}") from None


# -- arrays ------------------------------------------------------------------------------


def npz_sizes_ok(sizes: dict[str, int], file: Path) -> None:
    """Refuse an ``.npz`` whose arrays would decompress to more than :data:`MAX_NPZ_BYTES`."""
    total = sum(sizes.values())
    if total > MAX_NPZ_BYTES:
        raise InputError(f"{file}: arrays of {total} bytes, more than the {MAX_NPZ_BYTES} read")


def arr(
    a: dict[str, NDArray[Any]],
    key: str,
    file: Path,
    kind: str,
    shape: tuple[int | None, ...],
) -> NDArray[Any]:
    """The array ``key`` of ``a``, checked for its dtype kind and shape (None: any size).

    ``kind`` is numpy's kind letters allowed: ``"iu"`` integers, ``"f"`` floats, ``"U"``
    unicode, ``"b"`` bool, ``"u"`` unsigned (with ``"u1"`` meaning uint8 only).
    """
    if key not in a:
        raise InputError(f"{file}: array {key!r} is missing")
    x = a[key]
    if kind == "u1":
        dtype_ok = x.dtype == np.uint8
    else:
        dtype_ok = x.dtype.kind in kind
    if not dtype_ok:
        names = {"iu": "integer", "f": "float", "U": "unicode", "b": "bool", "u1": "uint8"}
        want = names.get(kind, kind)
        raise InputError(f"{file}: {key}: expected {want} values, got dtype {x.dtype}")
    good = x.ndim == len(shape)
    good = good and all(s is None or s == n for s, n in zip(shape, x.shape, strict=True))
    if not good:
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{file}: {key}: expected shape {want}, got {x.shape}")
    return x


def finite(x: NDArray[Any], key: str, file: Path, lo: float | None = None) -> None:
    if not np.all(np.isfinite(x)):
        i = int(np.flatnonzero(~np.isfinite(x.reshape(-1)))[0])
        raise InputError(f"{file}: {key}: holds non-finite values (the first at flat index {i})")
    if lo is not None and x.size and float(x.min()) < lo:
        raise InputError(f"{file}: {key}: values must be >= {lo:g}, got {float(x.min()):g}")


def offsets(x: NDArray[Any], key: str, file: Path, end: int | None = None) -> None:
    """``x`` rises from 0 (and ends at ``end`` when given)."""
    if x.size == 0 or int(x[0]) != 0 or bool(np.any(np.diff(x) < 0)):
        raise InputError(f"{file}: {key}: expected offsets rising from 0")
    if end is not None and int(x[-1]) != end:
        raise InputError(f"{file}: {key}: expected offsets ending at {end}, got {int(x[-1])}")


def unique_ids(x: NDArray[Any], key: str, file: Path) -> list[str]:
    ids = [str(s) for s in x.tolist()]
    if len(set(ids)) != len(ids) or any(not s for s in ids):
        raise InputError(f"{file}: {key}: node ids must be distinct, non-empty strings")
    return ids


def unit_rows(x: NDArray[Any], key: str, file: Path) -> None:
    """Every row of ``x (F, 3)`` is a finite unit vector."""
    finite(x, key, file)
    if x.shape[0]:
        norms = np.linalg.norm(x.astype(np.float64), axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > UNIT_TOLERANCE)
        if bad.size:
            i = int(bad[0])
            raise InputError(f"{file}: {key}: row {i} has length {norms[i]:.6g}, expected 1")


def index_arrays(a: dict[str, NDArray[Any]], file: Path, code_bytes: int) -> None:
    """Check a place index's arrays (``docs/map-format.md``); ``code_bytes`` is B."""
    from .place_index import INDEX_KIND

    kind = arr(a, "index_kind", file, "U", ())
    if str(kind) != INDEX_KIND:
        raise InputError(f"{file}: index_kind: expected {INDEX_KIND!r}, got {str(kind)!r}")
    n = len(unique_ids(arr(a, "node_ids", file, "U", (None,)), "node_ids", file))
    shape = arr(a, "vocab_shape", file, "iu", (2,))
    k, depth = int(shape[0]), int(shape[1])
    if k < 2 or depth < 1 or k**depth > 2_000_000:
        raise InputError(
            f"{file}: vocab_shape: expected [branching >= 2, depth >= 1] with at most "
            f"2e6 words, got {[k, depth]}"
        )
    for level in range(depth):
        size = k ** (level + 1)
        arr(a, f"vocab_centres_{level}", file, "u1", (size, code_bytes))
        arr(a, f"vocab_valid_{level}", file, "b", (size,))
    words = k**depth
    idf = arr(a, "inv_idf", file, "f", (words,))
    finite(idf, "inv_idf", file, lo=0.0)
    ptr = arr(a, "inv_word_ptr", file, "iu", (words + 1,))
    place = arr(a, "inv_place", file, "iu", (None,))
    offsets(ptr, "inv_word_ptr", file, end=place.shape[0])
    weight = arr(a, "inv_weight", file, "f", (place.shape[0],))
    finite(weight, "inv_weight", file, lo=0.0)
    places = arr(a, "inv_places", file, "iu", (1,))
    if int(places[0]) != n:
        raise InputError(f"{file}: inv_places: expected [{n}] (the node count), got {places}")
    if place.size and (int(place.min()) < 0 or int(place.max()) >= n):
        raise InputError(
            f"{file}: inv_place: expected places in [0, {n}), got "
            f"{int(place.min())}..{int(place.max())}"
        )
