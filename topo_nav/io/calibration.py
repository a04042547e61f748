"""Calibration files: read and write camera models.

Two formats are read:

- OpenCV ``FileStorage`` YAML or JSON, as ``cv2.FileStorage`` and OpenCV's
  calibration samples write it (``camera_matrix`` and ``distortion_coefficients``
  as ``!!opencv-matrix`` with ``rows``, ``cols``, ``data``; ``image_width`` and
  ``image_height``; an optional ``model``). ROS ``camera_info`` YAML files (same
  fields, plain maps, ``distortion_model``) read the same way.
- Our own small JSON, :func:`topo_nav.vision.camera.camera_to_dict` as an object:
  ``{"model", "width", "height", "camera_matrix": [[...]], "distortion_coefficients": [...]}``.

The model is ``pinhole`` (also ``plumb_bob``, ``radtan``), ``fisheye`` (also
``equidistant``, ``kannala_brandt``) or ``equirectangular``; without one a file is a
pinhole camera. Every error is one line that names the file and the wrong field.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..vision.camera import (
    Camera,
    Equirectangular,
    Fisheye,
    camera_from_dict,
    camera_to_dict,
    fisheye150,
)
from .images import MIN_SIDE

MODEL_ALIASES = {
    "pinhole": "pinhole",
    "plumb_bob": "pinhole",
    "radtan": "pinhole",
    "radial-tangential": "pinhole",
    "rational_polynomial": "pinhole",
    "fisheye": "fisheye",
    "equidistant": "fisheye",
    "kannala_brandt": "fisheye",
    "kannala-brandt": "fisheye",
    "equirectangular": "equirectangular",
    "equirect": "equirectangular",
}
NAMED_CAMERAS = ("equirect", "equirectangular", "fisheye150")
DEFAULT_NAMED_SIZE = (512, 256)
_NAME = re.compile(r"^(equirect|equirectangular|fisheye150)(?:[:@](\d+)x(\d+))?$")


def load_camera(spec: str | os.PathLike[str], image_size: tuple[int, int] | None = None) -> Camera:
    """A camera from a calibration file or a name.

    Parameters
    ----------
    spec : str or path
        A calibration file (``.yaml``/``.yml``/``.json``), or ``equirect`` /
        ``fisheye150`` with an optional size (``equirect:1024x512``, at least
        :data:`topo_nav.io.images.MIN_SIDE` pixels a side).
    image_size : (width, height) or None
        Size for a name given without one (default 512 x 256).

    Raises
    ------
    InputError
        One line naming the file and the field that is missing or wrong.
    """
    m = _NAME.match(str(spec).strip().lower())
    if m and not Path(spec).exists():
        if m.group(2):
            size = (int(m.group(2)), int(m.group(3)))
        else:
            size = image_size or DEFAULT_NAMED_SIZE
        if min(size) < MIN_SIDE:
            raise InputError(
                f"camera {spec}: images must be at least {MIN_SIDE}x{MIN_SIDE} pixels, "
                f"got {size[0]}x{size[1]}"
            )
        try:
            if m.group(1) == "fisheye150":
                return fisheye150(*size)
            return Equirectangular(*size)
        except ValueError as exc:
            raise InputError(f"camera {spec}: {exc}") from None
    return read_calibration(spec)


def read_calibration(path: str | os.PathLike[str]) -> Camera:
    """Read a calibration file (OpenCV YAML/JSON, ROS camera_info YAML or our JSON)."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise InputError(
            f"calibration file {p} not found (or give a camera name: {', '.join(NAMED_CAMERAS)})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"calibration file {p}: cannot read it ({exc})") from None
    stripped = text.lstrip()
    try:
        if stripped.startswith("{"):
            try:
                data = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"not valid JSON ({exc})") from None
        else:
            data = parse_opencv_yaml(text)
        return camera_from_fields(data)
    except ValueError as exc:
        raise InputError(f"calibration file {p}: {exc}") from None


def camera_from_fields(data: Any) -> Camera:
    """A camera from the fields of any supported format (already parsed)."""
    if not isinstance(data, dict):
        raise ValueError(f"expected a map of fields, got {type(data).__name__}")
    raw_model = data.get("model", data.get("distortion_model", data.get("camera_model", "pinhole")))
    if not isinstance(raw_model, str) or raw_model.strip().lower() not in MODEL_ALIASES:
        raise ValueError(
            f"unknown camera model {raw_model!r}; expected pinhole, fisheye or equirectangular"
        )
    model = MODEL_ALIASES[raw_model.strip().lower()]
    width, height = _size(data)
    out: dict[str, Any] = {"model": model, "width": width, "height": height}
    if model != "equirectangular":
        if "camera_matrix" not in data:
            raise ValueError("camera_matrix is missing")
        k = _matrix(data["camera_matrix"], "camera_matrix")
        if k.shape != (3, 3):
            raise ValueError(f"camera_matrix must be 3x3, got shape {k.shape}")
        out["camera_matrix"] = k.tolist()
        if "distortion_coefficients" in data:
            d = _matrix(data["distortion_coefficients"], "distortion_coefficients")
            if d.ndim == 2 and 1 not in d.shape:
                raise ValueError(
                    f"distortion_coefficients must be a row or a column, got shape {d.shape}"
                )
            out["distortion_coefficients"] = d.reshape(-1).tolist()
        if "max_angle_deg" in data:
            out["max_angle_deg"] = data["max_angle_deg"]
    return camera_from_dict(out)


def _size(data: dict[str, Any]) -> tuple[int, int]:
    if "image_size" in data:
        s = data["image_size"]
        if isinstance(s, dict) and "data" in s:
            s = s["data"]
        if not (isinstance(s, list) and len(s) == 2):
            raise ValueError(f"image_size must be [width, height], got {s!r}")
        pairs = (("image_size width", s[0]), ("image_size height", s[1]))
    else:
        pairs = []
        for names in (("width", "image_width"), ("height", "image_height")):
            key = next((k for k in names if k in data), None)
            if key is None:
                raise ValueError(f"{names[1]} is missing")
            pairs.append((key, data[key]))
    out = []
    for name, v in pairs:
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
        out.append(v)
    return out[0], out[1]


def _matrix(value: Any, name: str) -> np.ndarray:
    """An array from a nested list, or an OpenCV/ROS matrix map ``{rows, cols, data}``."""
    if isinstance(value, dict):
        if "data" not in value:
            raise ValueError(f"{name} has no 'data'")
        data = value["data"]
        rows, cols = value.get("rows"), value.get("cols")
        arr = _numbers(data, name)
        if rows is None or cols is None:
            return arr
        if not all(isinstance(x, int) and x > 0 for x in (rows, cols)):
            raise ValueError(f"{name} rows and cols must be positive integers")
        if arr.size != rows * cols:
            raise ValueError(f"{name} says {rows}x{cols} but holds {arr.size} values")
        return arr.reshape(rows, cols)
    return _numbers(value, name)


def _numbers(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must hold numbers only") from None
    if arr.ndim == 0:
        raise ValueError(f"{name} must be an array, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite values")
    return arr


# --- a small reader for the YAML subset OpenCV and ROS write -------------------------

_KEY = re.compile(r"^([A-Za-z_][\w\-]*)\s*:\s*(.*)$")


def _scalar(token: str, where: str) -> Any:
    t = token.strip()
    if t.startswith("!!"):
        t = t.split(None, 1)[1] if " " in t else ""
    if t == "":
        return None
    if t.startswith("["):
        if not t.endswith("]"):
            raise ValueError(f"{where}: unterminated list")
        inner = t[1:-1].strip()
        return [] if not inner else [_scalar(x, where) for x in inner.split(",")]
    if (t[0] == t[-1]) and t[0] in "'\"" and len(t) >= 2:
        return t[1:-1]
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        return t


def parse_opencv_yaml(text: str) -> dict[str, Any]:
    """Parse OpenCV FileStorage YAML (and ROS camera_info YAML) into nested dicts.

    Handles ``key: value``, ``key: [a, b, ...]`` (over several lines), and one level
    of indented maps under ``key:`` or ``key: !!opencv-matrix``.
    """
    lines: list[tuple[int, int, str]] = []
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].rstrip() if not raw.lstrip().startswith("%") else ""
        if not line.strip() or line.strip() == "---":
            continue
        lines.append((no, len(line) - len(line.lstrip()), line.strip()))
    # join lists that continue over several lines
    joined: list[tuple[int, int, str]] = []
    for no, ind, s in lines:
        if joined and joined[-1][2].count("[") > joined[-1][2].count("]"):
            pno, pind, ps = joined[-1]
            joined[-1] = (pno, pind, ps + " " + s)
        else:
            joined.append((no, ind, s))
    if joined and joined[-1][2].count("[") > joined[-1][2].count("]"):
        raise ValueError(f"line {joined[-1][0]}: unterminated list")
    root: dict[str, Any] = {}
    parent: dict[str, Any] | None = None
    base = 0
    for no, ind, s in joined:
        m = _KEY.match(s)
        if not m:
            raise ValueError(f"line {no}: expected 'key: value', got {s[:40]!r}")
        key, rest = m.group(1), m.group(2).strip()
        if parent is not None and ind > base:
            parent[key] = _scalar(rest, f"line {no}")
            continue
        if ind != 0 and parent is None:
            raise ValueError(f"line {no}: unexpected indentation")
        parent = None
        if rest == "" or (rest.startswith("!!") and " " not in rest):
            child: dict[str, Any] = {}
            root[key] = child
            parent, base = child, ind
        else:
            root[key] = _scalar(rest, f"line {no}")
    if not root:
        raise ValueError("no fields found (empty file?)")
    return root


# --- writing -------------------------------------------------------------------------


def _atomic_write(path: Path, text: str) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent or ".", prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_calibration_json(camera: Camera, path: str | os.PathLike[str]) -> Path:
    """Write our calibration JSON atomically; returns the path written."""
    p = Path(path)
    _atomic_write(p, json.dumps(camera_to_dict(camera), indent=2) + "\n")
    return p


def write_opencv_yaml(camera: Camera, path: str | os.PathLike[str]) -> Path:
    """Write an OpenCV FileStorage YAML that ``cv2.FileStorage`` reads; returns the path."""
    d = camera_to_dict(camera)
    out = ["%YAML:1.0", "---", f"model: {d['model']}"]
    out += [f"image_width: {d['width']}", f"image_height: {d['height']}"]
    if isinstance(camera, Fisheye | Equirectangular) and "max_angle_deg" in d:
        out.append(f"max_angle_deg: {d['max_angle_deg']!r}")
    for name in ("camera_matrix", "distortion_coefficients"):
        if name not in d:
            continue
        arr = np.atleast_2d(np.array(d[name], dtype=np.float64))
        values = ", ".join(repr(float(x)) for x in arr.ravel())
        out += [
            f"{name}: !!opencv-matrix",
            f"   rows: {arr.shape[0]}",
            f"   cols: {arr.shape[1]}",
            "   dt: d",
            f"   data: [ {values} ]",
        ]
    p = Path(path)
    _atomic_write(p, "\n".join(out) + "\n")
    return p
