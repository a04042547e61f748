"""The ROS 2 messages a robot speaks to us: definitions, CDR decoding, RIHS01 type hashes.

Encoding goes through the run log's encoder (:func:`topo_nav.runlog._cdr.encode`) for
the types it knows (``Twist``, ``CompressedImage``, ``PoseStamped``); this module adds
the definitions a robot publishes and the log never writes (raw ``Image``,
``CameraInfo``, ``Odometry``), a decoder for all of them, and the type hash of REP 2016
(``RIHS01_<sha256>``) that ``rmw_zenoh`` puts in every key expression.

The hash follows ``rosidl_generator_type_description``: the message and every type it
refers to become ``{"type_name", "fields": [{"name", "type": {"type_id", "capacity",
"string_capacity", "nested_type_name"}}]}`` (referenced types sorted by name), dumped
as JSON with ``", "`` and ``": "`` separators, and hashed with SHA-256.
"""

from __future__ import annotations

import hashlib
import json
import re
import struct
from functools import cache
from typing import Any, NamedTuple

import numpy as np

from ..runlog import _cdr
from ..runlog._schemas import STANDARD

#: Definitions (fields only) of the messages beyond those the run log knows.
EXTRA = {
    "sensor_msgs/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
    ),
    "sensor_msgs/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    ),
    "sensor_msgs/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
    ),
    "geometry_msgs/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
    ),
    "std_msgs/String": "string data\n",
}

# .msg primitive -> (IDL name of the type-description field type id, CDR struct code)
_PRIMITIVES = {
    "bool": ("BOOLEAN", "?"),
    "byte": ("BYTE", "B"),
    "char": ("UINT8", "B"),  # .msg char is IDL uint8
    "int8": ("INT8", "b"),
    "uint8": ("UINT8", "B"),
    "int16": ("INT16", "h"),
    "uint16": ("UINT16", "H"),
    "int32": ("INT32", "i"),
    "uint32": ("UINT32", "I"),
    "int64": ("INT64", "q"),
    "uint64": ("UINT64", "Q"),
    "float32": ("FLOAT", "f"),
    "float64": ("DOUBLE", "d"),
}
# type_description_interfaces/msg/FieldType ids
_TYPE_IDS = {
    "NESTED_TYPE": 1,
    "INT8": 2,
    "UINT8": 3,
    "INT16": 4,
    "UINT16": 5,
    "INT32": 6,
    "UINT32": 7,
    "INT64": 8,
    "UINT64": 9,
    "FLOAT": 10,
    "DOUBLE": 11,
    "BOOLEAN": 15,
    "BYTE": 16,
    "STRING": 17,
    "BOUNDED_STRING": 21,
}
_ARRAY, _BOUNDED, _UNBOUNDED = 48, 96, 144  # offsets of fixed arrays and sequences


class Field(NamedTuple):
    """One field: ``base`` is a primitive, ``"string"`` or ``pkg/Type``; ``array`` is
    None (scalar), -1 (unbounded sequence), ``n`` (fixed array) or ``-n-2`` (``<=n``)."""

    name: str
    base: str
    array: int | None
    string_bound: int = 0


def short_name(name: str) -> str:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``pkg/Type``."""
    parts = name.split("/")
    if len(parts) not in (2, 3) or not all(parts):
        raise ValueError(f"not a message type name: {name!r}")
    return f"{parts[0]}/{parts[-1]}"


def full_name(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``."""
    package, base = short_name(name).split("/")
    return f"{package}/msg/{base}"


def definition(name: str) -> str:
    """The ``.msg`` field list of ``name`` (``KeyError`` if we do not speak it)."""
    short = short_name(name)
    if short in EXTRA:
        return EXTRA[short]
    if short in STANDARD:
        return STANDARD[short]
    raise KeyError(f"no message definition for {name!r}")


@cache
def fields(name: str) -> tuple[Field, ...]:
    """The fields of ``name`` (constants skipped), nested types as ``pkg/Type``."""
    short = short_name(name)
    package = short.split("/")[0]
    out = []
    for line in definition(short).splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2 or "=" in tokens[1] or "=" in tokens[0]:
            continue
        m = re.fullmatch(r"([^\[]+?)(<=(\d+))?(\[(<=)?(\d*)\])?", tokens[0])
        if m is None:
            raise ValueError(f"cannot parse field type {tokens[0]!r} of {short}")
        base, string_bound, bracket, bounded, size = m.group(1, 3, 4, 5, 6)
        if bracket is None:
            array = None
        elif not size:
            array = -1
        else:
            array = -int(size) - 2 if bounded else int(size)
        if base not in _PRIMITIVES and base != "string":
            base = short_name(base if "/" in base else f"{package}/{base}")
            if base.endswith("/Header"):
                base = "std_msgs/Header"
        out.append(Field(tokens[1], base, array, int(string_bound or 0)))
    return tuple(out)


# -- type hashes (REP 2016, RIHS01) ---------------------------------------------------


def _field_type(f: Field) -> dict[str, Any]:
    if f.base in _PRIMITIVES:
        kind = _PRIMITIVES[f.base][0]
    elif f.base == "string":
        kind = "BOUNDED_STRING" if f.string_bound else "STRING"
    else:
        kind = "NESTED_TYPE"
    type_id = _TYPE_IDS[kind]
    capacity = 0
    if f.array is not None:
        if f.array == -1:
            type_id += _UNBOUNDED
        elif f.array >= 0:
            type_id, capacity = type_id + _ARRAY, f.array
        else:
            type_id, capacity = type_id + _BOUNDED, -f.array - 2
    nested = full_name(f.base) if kind == "NESTED_TYPE" else ""
    return {
        "type_id": type_id,
        "capacity": capacity,
        "string_capacity": f.string_bound,
        "nested_type_name": nested,
    }


def _individual(name: str) -> dict[str, Any]:
    return {
        "type_name": full_name(name),
        "fields": [{"name": f.name, "type": _field_type(f)} for f in fields(name)],
    }


def type_description(name: str) -> dict[str, Any]:
    """The hashable ``TypeDescription`` of ``name``: itself and every referenced type."""
    seen: set[str] = set()
    stack = [f.base for f in fields(name) if "/" in f.base]
    while stack:
        dep = stack.pop()
        if dep not in seen:
            seen.add(dep)
            stack.extend(f.base for f in fields(dep) if "/" in f.base)
    refs = sorted(seen, key=full_name)
    return {
        "type_description": _individual(name),
        "referenced_type_descriptions": [_individual(r) for r in refs],
    }


@cache
def type_hash(name: str) -> str:
    """``RIHS01_<64 hex>``: the REP 2016 type hash of message ``name``."""
    text = json.dumps(type_description(name), ensure_ascii=True, separators=(", ", ": "))
    return "RIHS01_" + hashlib.sha256(text.encode("utf-8")).hexdigest()


# -- CDR ------------------------------------------------------------------------------


def encode(name: str, msg: dict[str, Any]) -> bytes:
    """CDR (little-endian, with the 4-byte encapsulation header) of ``msg``.

    Only for the types the run log's encoder knows (``KeyError`` otherwise).
    """
    short = short_name(name)
    if short not in STANDARD:
        raise KeyError(f"no encoder for {name!r}")
    return _cdr.encode(short, msg)


class _Reader:
    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[1] != 1:
            raise ValueError("not a little-endian CDR payload")
        self.data = memoryview(data)
        self.pos = 4

    def align(self, size: int) -> None:
        self.pos += -(self.pos - 4) % size

    def need(self, n: int) -> None:
        if self.pos + n > len(self.data):
            raise ValueError(f"CDR payload ends early (needs {self.pos + n}, has {len(self.data)})")

    def scalar(self, code: str) -> Any:
        size = struct.calcsize(code)
        self.align(size)
        self.need(size)
        (value,) = struct.unpack_from("<" + code, self.data, self.pos)
        self.pos += size
        return value

    def string(self) -> str:
        n = self.scalar("I")
        self.need(n)
        raw = bytes(self.data[self.pos : self.pos + n])
        self.pos += n
        return raw.rstrip(b"\0").decode("utf-8", errors="replace")

    def array(self, code: str, n: int) -> Any:
        size = struct.calcsize(code)
        if n and size > 1:
            self.align(size)
        self.need(n * size)
        if code == "B":
            out: Any = bytes(self.data[self.pos : self.pos + n])
        else:
            dtype = np.dtype("<" + ("u1" if code == "?" else code))
            out = np.frombuffer(self.data, dtype=dtype, count=n, offset=self.pos).copy()
        self.pos += n * size
        return out


def _read(r: _Reader, name: str) -> dict[str, Any]:
    msg: dict[str, Any] = {}
    for f in fields(name):
        if f.array is None:
            n = None
        elif f.array >= 0:
            n = f.array
        else:
            n = r.scalar("I")
        if f.base in _PRIMITIVES:
            code = _PRIMITIVES[f.base][1]
            msg[f.name] = r.scalar(code) if n is None else r.array(code, n)
        elif f.base == "string":
            msg[f.name] = r.string() if n is None else [r.string() for _ in range(n)]
        else:
            msg[f.name] = _read(r, f.base) if n is None else [_read(r, f.base) for _ in range(n)]
    return msg


def decode(name: str, data: bytes) -> dict[str, Any]:
    """The message ``name`` in CDR ``data`` as nested dicts.

    ``uint8[]`` fields come back as ``bytes``, other numeric arrays as numpy arrays.
    Raises ``ValueError`` on a truncated or big-endian payload.
    """
    return _read(_Reader(bytes(data)), short_name(name))


def stamp_seconds(header: dict[str, Any]) -> float:
    """A ``std_msgs/Header``'s stamp in seconds."""
    t = header["stamp"]
    return float(t["sec"]) + 1e-9 * float(t["nanosec"])


def stamp_of(seconds: float) -> dict[str, int]:
    """``builtin_interfaces/Time`` of ``seconds`` (>= 0)."""
    ns = round(max(seconds, 0.0) * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
