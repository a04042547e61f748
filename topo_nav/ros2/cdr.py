"""CDR (little-endian, with the 4-byte encapsulation header) of the messages we speak.

The one CDR encoder and decoder of the package, over the definitions and field parser
of :mod:`.messages`. ``mcap_ros2`` encodes numeric arrays one element at a time in
Python (about 1 us per number), which made a cycle with 1,000 keypoints cost ~5 ms to
log. This encoder writes each numeric array with one ``numpy.tobytes`` and produces
the same bytes (tests compare it with ``mcap_ros2``'s encoder on every message type,
and the decoder with rosbags' ``deserialize_cdr``). An array of a message made of one
numeric type (``geometry_msgs/Point``, ``foxglove_msgs/Point2``, ``std_msgs/ColorRGBA``)
may be given as a numpy array of shape ``(n, fields)`` and is written in one go as well.
"""

from __future__ import annotations

import struct
from functools import cache
from typing import Any, NamedTuple

import numpy as np

from .messages import Field, fields, short_name

_short = short_name

_SIZES = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "float32": 4,
    "int64": 8,
    "uint64": 8,
    "float64": 8,
}
_DTYPES = {
    "bool": "<u1",
    "byte": "<u1",
    "char": "<i1",
    "int8": "<i1",
    "uint8": "<u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "float32": "<f4",
    "int64": "<i8",
    "uint64": "<u8",
    "float64": "<f8",
}
_STRUCT = {k: struct.Struct("<" + np.dtype(v).char) for k, v in _DTYPES.items()}
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec


class Packed(NamedTuple):
    """Elements of a message array, each already encoded on its own (``element``).

    ``data`` is their CDR bytes joined, valid where the array's first element starts
    at an 8-aligned offset (each element is a multiple of 8 bytes long); elsewhere the
    encoder writes ``items`` one by one. Lets a growing array (the driven path) be
    encoded once per element instead of once per message.
    """

    data: bytes | None
    items: list[Any]


def element(name: str, msg: Any) -> bytes | None:
    """CDR bytes of ``msg`` as an array element starting 8-aligned; None if its length
    is not a multiple of 8 (then it cannot be joined to the next one as it is)."""
    buf = bytearray(b"\x00\x01\x00\x00")
    _write(buf, _short(name), msg)
    body = bytes(buf[4:])
    return body if len(body) % 8 == 0 else None


def packed(parts: list[tuple[bytes | None, Any]]) -> Packed:
    """A :class:`Packed` array from ``(element bytes, element)`` pairs."""
    items = [item for _, item in parts]
    if any(data is None for data, _ in parts):
        return Packed(None, items)
    return Packed(b"".join(data for data, _ in parts), items)  # type: ignore[misc]


class Stamped(dict):  # type: ignore[type-arg]
    """A message (a dict) whose first field is a ``std_msgs/Header`` and whose other
    fields equal those the CDR bytes ``template`` was encoded from, frame included:
    :func:`encode` writes it by patching the header's stamp into ``template``."""

    __slots__ = ("template",)

    def __init__(self, msg: dict[str, Any], template: bytes) -> None:
        super().__init__(msg)
        self.template = template


class Encoded(dict):  # type: ignore[type-arg]
    """A message (a dict) together with its CDR bytes ``cdr``, which :func:`encode`
    returns as they are (a message written on two topics, or also as an element)."""

    __slots__ = ("cdr",)

    def __init__(self, name: str, msg: dict[str, Any]) -> None:
        super().__init__(msg)
        self.cdr = encode(name, msg)

    def element(self) -> bytes | None:
        """The bytes as an 8-aligned array element (see :func:`element`), or None."""
        body = self.cdr[4:]
        return body if len(body) % 8 == 0 else None


def encode(name: str, msg: dict[str, Any]) -> bytes:
    """CDR bytes of ``msg`` (a dict, missing fields take their defaults)."""
    data = cdr(name, msg)
    return data if type(data) is bytes else bytes(data)


def cdr(name: str, msg: dict[str, Any]) -> bytes | bytearray:
    """:func:`encode` without the last copy: a new ``bytearray`` (or a message's own
    bytes), for a caller that copies it anyway (the log's chunk)."""
    if type(msg) is Encoded:
        return msg.cdr
    if type(msg) is Stamped:
        stamp = msg["header"]["stamp"]
        head = _TIME.pack(int(stamp["sec"]), int(stamp["nanosec"]))
        return b"".join((msg.template[:4], head, msg.template[12:]))
    buf = bytearray(b"\x00\x01\x00\x00")
    _write(buf, _short(name), msg)
    return buf


def _align(buf: bytearray, size: int) -> None:
    pad = -(len(buf) - 4) % size
    if pad:
        buf += b"\0" * pad


def _string(buf: bytearray, value: Any) -> None:
    data = str(value if value is not None else "").encode()
    _align(buf, 4)
    buf += _U32.pack(len(data) + 1)
    buf += data
    buf += b"\0"


def _header(buf: bytearray, msg: Any) -> None:
    """``std_msgs/Header`` given as ``{"stamp": {"sec", "nanosec"}, "frame_id"}``."""
    stamp = msg.get("stamp") or {}
    _align(buf, 4)
    buf += _TIME.pack(int(stamp.get("sec") or 0), int(stamp.get("nanosec") or 0))
    _string(buf, msg.get("frame_id"))


def _write(buf: bytearray, name: str, msg: Any) -> None:
    _writer(name)(buf, msg)


def _getter(msg: Any) -> Any:
    return msg.get if isinstance(msg, dict) else lambda key: getattr(msg, key, None)


@cache
def _writer(name: str) -> Any:
    """A function ``(buf, msg)`` that appends the CDR of message ``name``: its fields
    written in order without looking their types up (generated once per type)."""
    env: dict[str, Any] = {"_align": _align, "_string": _string, "_array": _array}
    code = ["def write(buf, msg):"]
    if name == "std_msgs/Header":
        code += ["    if type(msg) is dict:", "        return _header(buf, msg)"]
        env["_header"] = _header
    elif (packer := _scalars(name)) is not None:  # Point, Quaternion, ColorRGBA: one pack
        size, pack, names, defaults, cast = packer
        env.update(pack=pack, cast=cast)
        got = ", ".join(f"cast({d!r} if (v := msg.get({n!r})) is None else v)"
                        for n, d in zip(names, defaults, strict=True))  # fmt: skip
        code += ["    if type(msg) is dict:", f"        _align(buf, {size})"]
        code += [f"        buf += pack({got})", "        return"]
    code.append("    get = _getter(msg)")
    env["_getter"] = _getter
    for i, f in enumerate(fields(name)):
        code.append(f"    v = get({f.name!r})")
        if f.array is not None:
            env[f"F{i}"] = f
            code.append(f"    _array(buf, {name!r}, F{i}, v)")
        elif f.base == "string":
            code.append("    _string(buf, v)")
        elif f.base in _SIZES:
            default = f.default if f.default is not None else 0
            cast = "float" if "float" in f.base else "int"
            env[f"P{i}"] = _STRUCT[f.base].pack
            if _SIZES[f.base] > 1:
                code.append(f"    _align(buf, {_SIZES[f.base]})")
            code.append(f"    buf += P{i}({cast}({default!r} if v is None else v))")
        else:
            env[f"W{i}"] = _writer(f.base)
            code.append(f"    W{i}(buf, {{}} if v is None else v)")
    exec("\n".join(code), env)  # the source is built above from the schemas
    return env["write"]


def _array(buf: bytearray, name: str, f: Field, value: Any) -> None:
    """Field ``f`` of message ``name``: a dynamic or fixed array."""
    write_item = _writer(f.base) if f.base not in _SIZES and f.base != "string" else None
    items = value if value is not None else []
    if isinstance(items, Packed):
        _align(buf, 4)
        buf += _U32.pack(len(items.items))
        if items.data is not None and (len(buf) - 4) % 8 == 0:
            buf += items.data
        else:
            for item in items.items:
                write_item(buf, item)
        return
    if f.array < 0:  # a sequence, unbounded or bounded
        if f.array < -1 and len(items) > -f.array - 2:
            most = -f.array - 2
            raise ValueError(f"{name}.{f.name} holds at most {most} values, got {len(items)}")
        _align(buf, 4)
        buf += _U32.pack(len(items))
    elif len(items) != f.array:
        raise ValueError(f"{name}.{f.name} needs {f.array} values, got {len(items)}")
    if f.base in ("uint8", "byte") and isinstance(items, bytes | bytearray | memoryview):
        buf += items
    elif f.base in _SIZES:
        if len(items):
            if _SIZES[f.base] > 1:
                _align(buf, _SIZES[f.base])
            buf += np.asarray(items).astype(_DTYPES[f.base], copy=False).tobytes()
    elif f.base == "string":
        for item in items:
            _string(buf, item)
    elif isinstance(items, np.ndarray) and (flat := _flat_struct(f.base)) is not None:
        if len(items):  # rows of a struct of one primitive type, e.g. Point[] as (n, 3)
            _align(buf, _SIZES[flat[0]])
            buf += np.asarray(items).astype(_DTYPES[flat[0]], copy=False).tobytes()
    else:
        for item in items:
            write_item(buf, item)


@cache
def _flat_struct(name: str) -> tuple[str, int] | None:
    """``(primitive, count)`` when message ``name`` is just scalars of one numeric type."""
    fs = fields(name)
    kinds = {f.base for f in fs}
    if len(kinds) != 1 or any(f.array is not None for f in fs):
        return None
    (kind,) = kinds
    return (kind, len(fs)) if kind in _SIZES else None


@cache
def _scalars(name: str) -> tuple[int, Any, tuple[str, ...], tuple[Any, ...], type] | None:
    """For a message of scalars of one numeric type: ``(size, pack, names, defaults,
    cast)`` that write it with one ``struct`` pack; None for other messages."""
    flat = _flat_struct(name)
    if flat is None:
        return None
    kind, count = flat
    fs = fields(name)
    pack = struct.Struct("<" + np.dtype(_DTYPES[kind]).char * count).pack
    defaults = tuple(0 if f.default is None else f.default for f in fs)
    cast = float if "float" in kind else int
    return _SIZES[kind], pack, tuple(f.name for f in fs), defaults, cast


# -- decoding -------------------------------------------------------------------------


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

    def scalar(self, base: str) -> Any:
        s = _STRUCT["uint8" if base == "char" else base]
        self.align(s.size)
        self.need(s.size)
        (value,) = s.unpack_from(self.data, self.pos)
        self.pos += s.size
        return bool(value) if base == "bool" else value

    def string(self) -> str:
        n = self.scalar("uint32")
        self.need(n)
        raw = bytes(self.data[self.pos : self.pos + n])
        self.pos += n
        return raw.rstrip(b"\0").decode("utf-8", errors="replace")

    def array(self, base: str, n: int) -> Any:
        size = _SIZES[base]
        if n and size > 1:
            self.align(size)
        self.need(n * size)
        if base in ("uint8", "byte", "char"):
            out: Any = bytes(self.data[self.pos : self.pos + n])
        else:
            dtype = np.dtype(_DTYPES[base])
            out = np.frombuffer(self.data, dtype=dtype, count=n, offset=self.pos).copy()
        self.pos += n * size
        return out


def _read(r: _Reader, name: str) -> dict[str, Any]:
    msg: dict[str, Any] = {}
    for f in fields(name):
        n = None if f.array is None else f.array if f.array >= 0 else r.scalar("uint32")
        if f.base in _SIZES:
            msg[f.name] = r.scalar(f.base) if n is None else r.array(f.base, n)
        elif f.base == "string":
            msg[f.name] = r.string() if n is None else [r.string() for _ in range(n)]
        else:
            msg[f.name] = _read(r, f.base) if n is None else [_read(r, f.base) for _ in range(n)]
    return msg


def decode(name: str, data: bytes) -> dict[str, Any]:
    """The message ``name`` in CDR ``data`` as nested dicts.

    ``uint8[]`` fields come back as ``bytes``, other numeric arrays as numpy arrays.
    Raises ``ValueError`` on a truncated or big-endian payload, ``KeyError`` for a
    message we have no definition of.
    """
    return _read(_Reader(bytes(data)), short_name(name))
