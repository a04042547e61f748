"""Safe image reading: the size is read from the file's header before anything is decoded.

A small compressed file can hold a huge image (a 389 KB PNG of 20000 x 20000 zeros
decodes to 1.2 GB of BGR pixels), so :func:`read_image` and :func:`decode_image`
parse the header (PNG IHDR, JPEG SOF, BMP, PNM, TIFF, WebP) and refuse an image of
more than :func:`max_pixels` pixels, or smaller than :data:`MIN_SIDE` pixels on a
side, with a one-line ``InputError`` naming the file, before ``cv2.imdecode`` runs.

The limit is the environment variable ``TOPO_NAV_MAX_PIXELS`` (default
:data:`DEFAULT_MAX_PIXELS`), e.g. ``TOPO_NAV_MAX_PIXELS=200000000 topo-nav ...``.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .atomic import OutputKind
from .inputs import check_input, read_input

#: Default largest image, in pixels (50 Mpx: 150 MB as BGR uint8).
DEFAULT_MAX_PIXELS = 50_000_000
#: Environment variable that sets the largest image, in pixels.
MAX_PIXELS_ENV = "TOPO_NAV_MAX_PIXELS"
#: Smallest image side, in pixels (ORB's image pyramid fails on a side of 1).
MIN_SIDE = 16
#: Largest file per allowed pixel (16-bit RGBA stored raw is 8 bytes a pixel).
MAX_BYTES_PER_PIXEL = 8

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (every SOFn but DHT C4, JPG C8 and DAC CC).
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
FORMATS = "PNG, JPEG, BMP, PPM/PGM, TIFF or WebP"


def _is_image(head: bytes) -> bool:
    try:
        image_size(head, "")
    except InputError:
        return False
    return True


#: An image file (what ``world render --out`` may replace with ``--force``).
IMAGE_FILE = OutputKind("image file", lambda head: _is_image(head))


def max_pixels() -> int:
    """The largest image accepted, in pixels: ``$TOPO_NAV_MAX_PIXELS`` or the default."""
    text = os.environ.get(MAX_PIXELS_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_PIXELS
    try:
        value = int(float(text))
    except (ValueError, OverflowError):
        raise InputError(f"{MAX_PIXELS_ENV} must be a number of pixels, got {text!r}") from None
    if value < MIN_SIDE * MIN_SIDE:
        raise InputError(f"{MAX_PIXELS_ENV} must be at least {MIN_SIDE * MIN_SIDE}, got {text!r}")
    return value


def _png_size(head: bytes) -> tuple[int, int] | None:
    if len(head) < 24 or head[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", head[16:24])
    return w, h


def _jpeg_size(head: bytes) -> tuple[int, int] | None:
    i = 2
    while i + 4 <= len(head):
        if head[i] != 0xFF:
            return None
        marker = head[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length
            i += 2
            continue
        (length,) = struct.unpack(">H", head[i + 2 : i + 4])
        if marker in _SOF:
            if i + 9 > len(head):
                return None
            h, w = struct.unpack(">HH", head[i + 5 : i + 9])
            return w, h
        if marker == 0xD9 or length < 2:  # end of image before a frame
            return None
        i += 2 + length
    return None


def _bmp_size(head: bytes) -> tuple[int, int] | None:
    if len(head) < 26:
        return None
    (dib,) = struct.unpack("<I", head[14:18])
    if dib == 12:  # OS/2 BITMAPCOREHEADER
        w, h = struct.unpack("<HH", head[18:22])
        return w, h
    w, h = struct.unpack("<ii", head[18:26])
    return abs(w), abs(h)


def _pnm_size(head: bytes) -> tuple[int, int] | None:
    tokens: list[bytes] = []
    for line in head[2:].split(b"\n"):
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 2:
            break
    try:
        return int(tokens[0]), int(tokens[1])
    except (IndexError, ValueError):
        return None


def _tiff_size(head: bytes) -> tuple[int, int] | None:
    endian = "<" if head[:2] == b"II" else ">"
    try:
        (offset,) = struct.unpack(endian + "I", head[4:8])
        (count,) = struct.unpack(endian + "H", head[offset : offset + 2])
        size: dict[int, int] = {}
        for k in range(count):
            entry = head[offset + 2 + 12 * k : offset + 14 + 12 * k]
            tag, kind = struct.unpack(endian + "HH", entry[:4])
            if tag in (256, 257):  # ImageWidth, ImageLength: SHORT or LONG
                fmt = "H" if kind == 3 else "I"
                (size[tag],) = struct.unpack(endian + fmt, entry[8 : 8 + struct.calcsize(fmt)])
    except struct.error:
        return None
    if 256 in size and 257 in size:
        return size[256], size[257]
    return None


def _webp_size(head: bytes) -> tuple[int, int] | None:
    kind = head[12:16]
    try:
        if kind == b"VP8X":
            w = int.from_bytes(head[24:27], "little") + 1
            h = int.from_bytes(head[27:30], "little") + 1
            return w, h
        if kind == b"VP8L":
            bits = int.from_bytes(head[21:25], "little")
            return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
        if kind == b"VP8 ":
            w, h = struct.unpack("<HH", head[26:30])
            return w & 0x3FFF, h & 0x3FFF
    except struct.error:
        return None
    return None


def image_size(head: bytes, where: str) -> tuple[int, int]:
    """``(width, height)`` from the first bytes of an encoded image; ``InputError``.

    ``head`` is the file's bytes (its start is enough for every format but TIFF,
    whose directory may follow the pixels); ``where`` names it in errors.
    """
    if head.startswith(PNG_MAGIC):
        size, kind = _png_size(head), "PNG"
    elif head.startswith(b"\xff\xd8"):
        size, kind = _jpeg_size(head), "JPEG"
    elif head.startswith(b"BM"):
        size, kind = _bmp_size(head), "BMP"
    elif head[:2] in (b"P1", b"P2", b"P3", b"P4", b"P5", b"P6"):
        size, kind = _pnm_size(head), "PNM"
    elif head[:4] in (b"II*\x00", b"MM\x00*"):
        size, kind = _tiff_size(head), "TIFF"
    elif head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        size, kind = _webp_size(head), "WebP"
    elif not head:
        raise InputError(f"image {where} is empty (0 bytes)")
    else:
        raise InputError(f"image {where} is not an image this reads ({FORMATS})")
    if size is None:
        raise InputError(f"image {where}: its {kind} header is damaged or cut off")
    return size


def png_damage(data: bytes) -> str | None:
    """What is wrong with a PNG's chunks: ``"cut"`` (they end before ``IEND``), the name
    of the first chunk whose CRC does not match, or None (libpng would print its own
    line on stderr for a bad CRC; this finds it first)."""
    import zlib

    view = memoryview(data)
    i = len(PNG_MAGIC)
    while i + 8 <= len(data):
        length = int.from_bytes(data[i : i + 4], "big")
        name = bytes(data[i + 4 : i + 8])
        end = i + 8 + length
        if end + 4 > len(data):
            return "cut"
        if zlib.crc32(view[i + 4 : end]) != int.from_bytes(data[end : end + 4], "big"):
            return name.decode("latin-1")
        if name == b"IEND":
            return None
        i = end + 4
    return "cut"


def check_size(width: int, height: int, where: str, limit: int | None = None) -> None:
    """``InputError`` unless ``MIN_SIDE <= width, height`` and ``width * height <= limit``."""
    limit = max_pixels() if limit is None else int(limit)
    if min(width, height) < MIN_SIDE:
        raise InputError(
            f"image {where} is {width}x{height}: images must be at least "
            f"{MIN_SIDE}x{MIN_SIDE} pixels"
        )
    if width * height > limit:
        raise InputError(
            f"image {where} is {width}x{height} = {width * height} pixels, more than the "
            f"limit of {limit} (raise it with {MAX_PIXELS_ENV}=N)"
        )


#: ``sensor_msgs/Image`` encodings read: name -> (bytes per pixel, the OpenCV
#: conversion to BGR or None). Bayer codes follow cv_bridge (OpenCV names a pattern by
#: its second row).
ENCODINGS: dict[str, tuple[int, str | None]] = {
    "mono8": (1, "COLOR_GRAY2BGR"),
    "8uc1": (1, "COLOR_GRAY2BGR"),
    "bgr8": (3, None),
    "8uc3": (3, None),
    "rgb8": (3, "COLOR_RGB2BGR"),
    "bgra8": (4, "COLOR_BGRA2BGR"),
    "rgba8": (4, "COLOR_RGBA2BGR"),
    "mono16": (2, "COLOR_GRAY2BGR"),
    "16uc1": (2, "COLOR_GRAY2BGR"),
    "bayer_rggb8": (1, "COLOR_BayerBG2BGR"),
    "bayer_bggr8": (1, "COLOR_BayerRG2BGR"),
    "bayer_gbrg8": (1, "COLOR_BayerGR2BGR"),
    "bayer_grbg8": (1, "COLOR_BayerGB2BGR"),
    "yuv422": (2, "COLOR_YUV2BGR_UYVY"),  # ROS's yuv422 is UYVY byte order
    "uyvy": (2, "COLOR_YUV2BGR_UYVY"),
    "yuv422_yuy2": (2, "COLOR_YUV2BGR_YUY2"),
    "yuyv": (2, "COLOR_YUV2BGR_YUY2"),
}


@dataclass(frozen=True)
class RawLayout:
    """The header of a raw ``sensor_msgs/Image``: what its bytes are.

    ``step`` 0 means rows are packed (``width`` times the bytes per pixel).
    """

    width: int
    height: int
    encoding: str
    step: int = 0
    big_endian: bool = False


def _decode_raw(data: bytes, layout: RawLayout, where: str, limit: int | None) -> NDArray[np.uint8]:
    """A BGR image from raw pixel rows; the size is checked from ``layout`` first.

    16-bit mono is scaled to 8 bits over the full range (``v * 255 / 65535``, rounded),
    honouring ``big_endian``.
    """
    import cv2

    h, w, enc = layout.height, layout.width, layout.encoding.lower()
    if enc not in ENCODINGS:
        known = ", ".join(ENCODINGS)
        raise InputError(f"{where}: image encoding {layout.encoding!r} is not supported ({known})")
    check_size(w, h, where, limit)
    c, code = ENCODINGS[enc]
    buf = np.frombuffer(data, np.uint8)
    step = layout.step or w * c
    if buf.size < h * step or step < w * c:
        raise InputError(
            f"{where}: {w}x{h} {enc} image data holds {buf.size} bytes, expected {h * step}"
        )
    rows = buf[: h * step].reshape(h, step)[:, : w * c]
    if c == 2 and enc in ("mono16", "16uc1"):
        dtype = ">u2" if layout.big_endian else "<u2"
        wide = np.ascontiguousarray(rows).view(dtype).reshape(h, w).astype(np.float64)
        img = np.rint(wide * (255.0 / 65535.0)).astype(np.uint8)
    else:
        img = np.ascontiguousarray(rows.reshape(h, w, c) if c > 1 else rows)
    return np.ascontiguousarray(img) if code is None else cv2.cvtColor(img, getattr(cv2, code))


def decode_image(
    data: bytes,
    where: str,
    max_pixels: int | None = None,
    grey: bool = False,
    raw: RawLayout | None = None,
) -> NDArray[np.uint8]:
    """A BGR (or ``grey``) uint8 image from encoded or raw bytes, size-checked before
    decoding: the one decoder of every path (files, bags, live frames).

    Parameters
    ----------
    data : bytes
        The encoded image (PNG, JPEG, BMP, PNM, TIFF or WebP), or raw pixel rows.
    where : str
        What to call it in errors (a file name, a topic and index).
    max_pixels : int, optional
        Largest ``width * height``; default :func:`max_pixels` (``$TOPO_NAV_MAX_PIXELS``).
    grey : bool
        Decode to one channel, shape (H, W); otherwise BGR, shape (H, W, 3).
    raw : RawLayout, optional
        ``data`` is a raw ``sensor_msgs/Image`` laid out so (:data:`ENCODINGS`).
    """
    import cv2

    if raw is not None:
        img = _decode_raw(bytes(data), raw, where, max_pixels)
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if grey else img
    width, height = image_size(bytes(data), where)
    check_size(width, height, where, max_pixels)
    damage = png_damage(bytes(data)) if data[: len(PNG_MAGIC)] == PNG_MAGIC else None
    if damage == "cut":
        raise InputError(f"image {where} is cut off: the PNG ends before its last chunk")
    if damage is not None:
        raise InputError(f"image {where} is damaged: its PNG {damage} chunk fails its CRC check")
    flags = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error as exc:
        raise InputError(f"image {where} cannot be decoded ({exc.err})") from None
    if img is None:
        raise InputError(f"image {where} is damaged: OpenCV cannot decode it")
    if img.shape[:2] != (height, width):  # the header lied (e.g. an EXIF rotation)
        check_size(img.shape[1], img.shape[0], where, max_pixels)
    return img


def read_image(
    path: str | os.PathLike[str], max_pixels: int | None = None, grey: bool = False
) -> NDArray[np.uint8]:
    """Read an image file as BGR (or ``grey``) uint8, size-checked before decoding.

    ``InputError`` naming the file when it is missing, a directory, not an image,
    damaged, smaller than :data:`MIN_SIDE` on a side or larger than ``max_pixels``
    (default ``$TOPO_NAV_MAX_PIXELS`` or :data:`DEFAULT_MAX_PIXELS`).
    """
    p = Path(path)
    limit = globals()["max_pixels"]() if max_pixels is None else int(max_pixels)
    return decode_image(_image_bytes(p, limit), str(p), limit, grey)


def image_file_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """``(width, height)`` of an image file from its header, read as :func:`read_image`
    reads it and with its errors, without decoding the pixels: to check a batch of
    images before the work on the first."""
    p = Path(path)
    limit = globals()["max_pixels"]()
    width, height = image_size(_image_bytes(p, limit), str(p))
    check_size(width, height, str(p), limit)  # as decoding checks it
    return width, height


def _image_bytes(p: Path, limit: int) -> bytes:
    """The bytes of the image file ``p``, bounded by ``limit`` pixels; ``InputError``."""
    if p.is_dir():
        raise InputError(f"image {p} is a directory, not an image file")
    try:
        size = check_input(p, "image").st_size
        if size > MAX_BYTES_PER_PIXEL * limit:
            raise InputError(
                f"image {p}: the file is {size} bytes, too large for the limit of {limit} "
                f"pixels (raise it with {MAX_PIXELS_ENV}=N)"
            )
        data = read_input(p, "image", MAX_BYTES_PER_PIXEL * limit)
    except FileNotFoundError:
        raise InputError(f"image {p} not found") from None
    except OSError as exc:
        raise InputError(f"image {p}: cannot read it ({exc.strerror or exc})") from None
    return data


class FrameSkips:
    """Frames a live source could not use, counted; the first one logged as a warning.

    A live stream outlives its bad frames (garbage, undecodable, too large, the wrong
    size): each is skipped and counted (:attr:`count`, by reason in :attr:`reasons`),
    and only the first is logged, so a stream of them does not flood the terminal.
    """

    def __init__(self, what: str) -> None:
        self.what = what
        self.count = 0
        self.first: str | None = None
        self.reasons: dict[str, int] = {}

    def skip(self, reason: str) -> None:
        """Count one skipped frame; log ``reason`` the first time."""
        import logging

        self.count += 1
        self.first = self.first or reason
        key = reason.split(":")[0][:80]
        self.reasons[key] = self.reasons.get(key, 0) + 1
        if self.count == 1:
            logging.getLogger("topo_nav").warning(
                "%s: skipping a frame that cannot be used (%s); later ones are counted",
                self.what,
                reason,
            )
