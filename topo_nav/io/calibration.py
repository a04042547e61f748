"""Calibration files: read and write camera models.

Files read (YAML through PyYAML, JSON through :mod:`json`):

- OpenCV ``FileStorage`` YAML or JSON, as ``cv2.FileStorage`` and OpenCV's calibration
  samples write it: ``camera_matrix`` and ``distortion_coefficients`` as
  ``!!opencv-matrix`` with ``rows``, ``cols``, ``data``; ``image_width``,
  ``image_height``; an optional ``model``; the tutorial's ``fisheye_model: 1`` makes
  the camera a fisheye. Keys are read regardless of case (older samples wrote
  ``Camera_Matrix``).
- ROS ``camera_info`` YAML (``camera_calibration_parsers``: ``image_width``,
  ``camera_matrix: {rows, cols, data}``, ``distortion_model``, ...), and ROS 1 / ROS 2
  ``sensor_msgs/CameraInfo`` as ``rostopic echo``, ``ros2 topic echo`` or
  ``yaml.safe_dump`` of the message's fields write it (``width``, ``height``,
  ``distortion_model``, ``k``/``K`` with 9 numbers, ``d``/``D``).
- Kalibr ``camchain.yaml`` (``cam0: {camera_model: pinhole, distortion_model:
  radtan | equidistant | none, intrinsics: [fu, fv, pu, pv], distortion_coeffs,
  resolution: [w, h]}``): ``FILE`` takes ``cam0``, ``FILE#cam1`` another camera.
- camodocal (VINS-Mono, VINS-Fusion) ``model_type: PINHOLE`` or ``KANNALA_BRANDT``.
  Both are translated in :mod:`topo_nav.io._calibration_tools`.
- Our own small JSON, :func:`topo_nav.vision.camera.camera_to_dict` as an object:
  ``{"model", "width", "height", "camera_matrix": [[...]], "distortion_coefficients": [...]}``.

The model is ``pinhole`` (also ``radtan``, ``plumb_bob`` with 0, 4 or 5 coefficients,
``rational_polynomial`` with 8, ``none``), ``fisheye`` (also ``equidistant``,
``kannala_brandt``; 4 coefficients) or ``equirectangular``; without one a file is a
pinhole camera. Every error is one line that names the file and the wrong field.
"""

from __future__ import annotations

import itertools
import json
import numbers
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import InputError
from ..files.atomic import atomic_file
from ..files.images import MIN_SIDE
from ..files.inputs import read_text_input
from ..vision.camera import (
    Camera,
    Equirectangular,
    Fisheye,
    camera_from_dict,
    camera_to_dict,
    fisheye150,
)
from ._calibration_tools import camchain_camera, camodocal_fields, is_camchain, kalibr_fields

MODEL_ALIASES = {
    "pinhole": "pinhole",
    "plumb_bob": "pinhole",
    "radtan": "pinhole",
    "radial-tangential": "pinhole",
    "rational_polynomial": "pinhole",
    "none": "pinhole",
    "fisheye": "fisheye",
    "equidistant": "fisheye",
    "kannala_brandt": "fisheye",
    "kannala-brandt": "fisheye",
    "equirectangular": "equirectangular",
    "equirect": "equirectangular",
}
COEFFICIENT_COUNTS = {
    "plumb_bob": (0, 4, 5),
    "radtan": (0, 4, 5),
    "radial-tangential": (0, 4, 5),
    "rational_polynomial": (8,),
    "none": (0,),
}
"""Numbers of distortion coefficients a named distortion model holds (others: the camera's)."""
NAMED_CAMERAS = ("equirect", "equirectangular", "fisheye150")
DEFAULT_NAMED_SIZE = (512, 256)
_NAME = re.compile(r"^(equirect|equirectangular|fisheye150)(?:[:@](\d+)x(\d+))?$")


def bare_camera_name(spec: str | os.PathLike[str]) -> bool:
    """Whether ``spec`` names a camera without a size (``equirect``, ``fisheye150``): a
    file's images give it theirs (:func:`load_camera`'s ``image_size``), a live stream
    keeps :data:`DEFAULT_NAMED_SIZE`."""
    m = _NAME.match(str(spec).strip().lower())
    return bool(m) and not m.group(2) and not Path(spec).exists()


def load_camera(spec: str | os.PathLike[str], image_size: tuple[int, int] | None = None) -> Camera:
    """A camera from a calibration file or a name.

    Parameters
    ----------
    spec : str or path
        A calibration file (``.yaml``/``.yml``/``.json``; ``camchain.yaml#cam1`` picks a
        camera of a Kalibr camchain), or ``equirect`` / ``fisheye150`` with an optional
        size (``equirect:1024x512``, at least :data:`topo_nav.files.images.MIN_SIDE`
        pixels a side; an equirectangular panorama twice as wide as high, to a pixel).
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
        if m.group(1) == "equirect" and abs(size[0] - 2 * size[1]) > 1:
            raise InputError(
                f"camera {spec}: an equirectangular panorama spans 360 x 180 degrees, so it "
                f"is twice as wide as it is high; got {size[0]}x{size[1]}"
            )
        try:
            if m.group(1) == "fisheye150":
                return fisheye150(*size)
            return Equirectangular(*size)
        except ValueError as exc:
            raise InputError(f"camera {spec}: {exc}") from None
    return read_calibration(spec)


def read_calibration(path: str | os.PathLike[str]) -> Camera:
    """Read a calibration file (OpenCV YAML/JSON, ROS camera_info or CameraInfo YAML,
    Kalibr camchain, our JSON); ``FILE#camN`` picks camera ``camN`` of a camchain."""
    p, camera = Path(path), None
    if not p.exists() and "#" in p.name:
        name, _, camera = p.name.rpartition("#")
        p = p.with_name(name)
    try:
        text = read_text_input(p, "calibration file")
    except FileNotFoundError:
        raise InputError(
            f"calibration file {p} not found (or give a camera name: {', '.join(NAMED_CAMERAS)})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"calibration file {p}: cannot read it ({exc})") from None
    try:
        if text.lstrip().startswith("{"):
            try:
                data = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"not valid JSON ({exc})") from None
        else:
            data = parse_yaml(text)
        check_numbers(data)
        if camera is None and not is_camchain(data):
            return camera_from_fields(data)
        cam = camchain_camera(data, camera)
        try:
            return camera_from_fields(cam)
        except ValueError as exc:
            raise ValueError(f"{camera or 'cam0'}: {exc}") from None
    except ValueError as exc:
        raise InputError(f"calibration file {p}: {exc}") from None


#: Largest magnitude of a number in a calibration file (no field of one comes near).
MAX_NUMBER = 1e15


def check_numbers(data: Any, where: str = "") -> None:
    """``ValueError`` naming the field if any number in ``data`` (parsed JSON or YAML)
    is beyond :data:`MAX_NUMBER` in size (a 400-digit integer, say): no calibration
    holds one, and float arithmetic cannot take it."""
    if isinstance(data, dict):
        for k, v in data.items():
            check_numbers(v, f"{where}.{k}" if where else str(k))
    elif isinstance(data, list | tuple):
        for i, v in enumerate(data):
            check_numbers(v, f"{where}[{i}]")
    elif isinstance(data, int | float) and not isinstance(data, bool):
        if (isinstance(data, int) and data.bit_length() > 64) or abs(data) > MAX_NUMBER:
            digits = len(str(abs(data))) if isinstance(data, int) else None
            shown = f"a {digits}-digit integer" if digits and digits > 20 else f"{data:g}"
            raise ValueError(f"{where or 'a value'} is {shown}, beyond any calibration's values")


def camera_from_fields(data: Any) -> Camera:
    """A camera from the fields of any supported format (already parsed).

    Takes OpenCV and ROS camera_info names (``camera_matrix``,
    ``distortion_coefficients``, ``image_width``, ...) and those of a ROS 1 / ROS 2
    ``sensor_msgs/CameraInfo`` decoded to a dict (``k`` or ``K`` with 9 numbers, ``d``,
    ``distortion_model``, ``width``, ``height``), as lists or numpy arrays.
    """
    if not isinstance(data, dict):
        raise ValueError(f"expected a map of fields, got {type(data).__name__}")
    data = _lower_keys(data)
    if "model_type" in data:
        data = camodocal_fields(data)
    elif "intrinsics" in data or "camera_model" in data:
        data = kalibr_fields(data)
    raw_model = data.get("model", data.get("distortion_model", "pinhole"))
    key = raw_model.strip().lower() if isinstance(raw_model, str) else None
    if key not in MODEL_ALIASES:
        raise ValueError(
            f"unknown camera model {raw_model!r}; expected pinhole (or plumb_bob, radtan, "
            "rational_polynomial), fisheye (or equidistant, kannala_brandt) or equirectangular"
        )
    model = MODEL_ALIASES[key]
    if "fisheye_model" in data:  # OpenCV's calibration tutorial: 0 or 1
        flag = _fisheye_flag(data)
        explicit = "model" in data or "distortion_model" in data
        if explicit and flag != (model == "fisheye"):
            raise ValueError(
                f"fisheye_model {int(flag)} contradicts the camera model {raw_model!r}"
            )
        model = "fisheye" if flag else "pinhole"
    _no_binning(data)
    width, height = _size(data)
    out: dict[str, Any] = {"model": model, "width": width, "height": height}
    if model != "equirectangular":
        name = next((n for n in ("camera_matrix", "k") if n in data), None)
        if name is None:
            raise ValueError("camera_matrix is missing")
        k = _matrix(data[name], name)
        if k.shape == (9,):
            k = k.reshape(3, 3)
        if k.shape != (3, 3):
            raise ValueError(f"{name} must be 3x3, got shape {k.shape}")
        if not np.any(k):
            raise ValueError(f"{name} is all zeros: the camera is not calibrated")
        out["camera_matrix"] = k.tolist()
        name = next((n for n in ("distortion_coefficients", "d") if n in data), None)
        if name is not None:
            d = _matrix(data[name], name)
            if d.ndim == 2 and 1 not in d.shape:
                raise ValueError(f"{name} must be a row or a column, got shape {d.shape}")
            if d.ndim > 2:
                raise ValueError(f"{name} must be a row or a column, got shape {d.shape}")
            counts = COEFFICIENT_COUNTS.get(key)
            if counts is not None and d.size not in counts:
                raise ValueError(
                    f"distortion model {key} takes {_either(counts)} coefficients, got {d.size}"
                )
            out["distortion_coefficients"] = d.reshape(-1).tolist()
        if "max_angle_deg" in data:
            out["max_angle_deg"] = data["max_angle_deg"]
    return camera_from_dict(out)


def _either(counts: tuple[int, ...]) -> str:
    """``(0, 4, 5)`` as ``0, 4 or 5``."""
    head = ", ".join(map(str, counts[:-1]))
    return f"{head} or {counts[-1]}" if head else str(counts[-1])


def _lower_keys(data: dict[Any, Any]) -> dict[Any, Any]:
    out: dict[Any, Any] = {}
    for k, v in data.items():
        low = k.lower() if isinstance(k, str) else k
        if low in out:
            raise ValueError(f"fields {low!r} and {k!r} differ only in case")
        out[low] = v
    return out


def _fisheye_flag(data: dict[str, Any]) -> bool:
    """OpenCV's calibration tutorial writes ``fisheye_model: 0`` or ``1``."""
    v = data["fisheye_model"]
    if isinstance(v, bool | int) and v in (0, 1):
        return bool(v)
    raise ValueError(f"fisheye_model must be 0 or 1, got {v!r}")


def _no_binning(data: dict[str, Any]) -> None:
    """Refuse a CameraInfo whose image is binned or cropped (its K is the full sensor's)."""
    for name in ("binning_x", "binning_y"):
        v = data.get(name, 0)
        if v not in (0, 1):
            raise ValueError(
                f"{name} is {v!r}: binned images are not supported, calibrate the image as sent"
            )
    roi = data.get("roi")
    if isinstance(roi, dict):
        offsets = [roi.get(n, 0) for n in ("x_offset", "y_offset")]
        size = [roi.get(n, 0) for n in ("width", "height")]
        full = [data.get("width"), data.get("height")]
        if any(offsets) or (any(size) and size != full):
            raise ValueError(
                "roi crops the image: cropped images are not supported, calibrate the image as sent"
            )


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
        if isinstance(v, numbers.Integral) and not isinstance(v, bool):
            v = int(v)
        elif isinstance(v, float | np.floating) and float(v).is_integer():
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
        if not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in (rows, cols)):
            raise ValueError(f"{name} rows and cols must be positive integers")
        if arr.size != rows * cols:
            raise ValueError(f"{name} says {rows}x{cols} but holds {arr.size} values")
        return arr.reshape(rows, cols)
    return _numbers(value, name)


def _numbers(value: Any, name: str) -> np.ndarray:
    """A float array of a (nested) list or array of real numbers, all finite."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        arr = value.astype(np.float64)
    else:
        try:
            obj = np.array(value, dtype=object)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must hold numbers only") from None
        if obj.ndim == 0:
            raise ValueError(f"{name} must be an array, got {value!r}")
        if not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in obj.flat):
            raise ValueError(f"{name} must hold numbers only")
        arr = obj.astype(np.float64)
    if arr.ndim == 0:
        raise ValueError(f"{name} must be an array, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds non-finite values")
    return arr


# --- YAML ------------------------------------------------------------------------------


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, plus OpenCV's ``!!opencv-*`` tags and YAML 1.2 floats
    (``1e-05`` without a dot); aliases are refused (no calibration file needs them)."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.composer.ComposerError(None, None, "aliases are not allowed", mark)
        return super().compose_node(parent, index)


def _opencv_node(loader: _Loader, suffix: str, node: yaml.Node) -> Any:
    """``!!opencv-matrix`` (and any other ``!!opencv-*`` tag): the node as plain YAML."""
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)


_Loader.add_multi_constructor("tag:yaml.org,2002:opencv-", _opencv_node)
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def parse_yaml(text: str) -> dict[str, Any]:
    """Parse calibration YAML into nested dicts and lists (the first document).

    OpenCV ``FileStorage`` files start with ``%YAML:1.0`` (or ``%YAML 1.2``), which is
    dropped; ``ros2 topic echo`` ends each message with ``---``.
    """
    lines = text.splitlines()
    while lines and lines[0].lstrip().startswith("%"):
        lines.pop(0)
    try:  # the first document only: what follows may be cut off (an echo stopped by Ctrl-C)
        stream = yaml.load_all("\n".join(lines), Loader=_Loader)
        docs = list(itertools.islice((d for d in stream if d is not None), 1))
    except yaml.MarkedYAMLError as exc:
        raise ValueError(_yaml_error(exc, len(text.splitlines()) - len(lines))) from None
    except (yaml.YAMLError, RecursionError) as exc:
        raise ValueError(f"not valid YAML ({' '.join(str(exc).split())})") from None
    if not docs:
        raise ValueError("no fields found (empty file?)")
    if not isinstance(docs[0], dict):
        first = next(
            (
                (n, s.strip())
                for n, s in enumerate(text.splitlines(), 1)
                if s.strip() and not s.lstrip().startswith(("%", "#", "---"))
            ),
            (1, " ".join(text.split())),
        )
        raise ValueError(f"line {first[0]}: expected 'key: value', got {first[1][:40]!r}")
    return docs[0]


def _yaml_error(exc: yaml.MarkedYAMLError, skipped: int) -> str:
    """One line for a PyYAML error, with line numbers of the file as given."""
    if exc.context and "flow sequence" in exc.context and exc.context_mark is not None:
        return f"line {exc.context_mark.line + 1 + skipped}: unterminated list"
    mark = exc.problem_mark or exc.context_mark
    where = f"line {mark.line + 1 + skipped}: " if mark is not None else ""
    what = " ".join(f"{exc.context or ''} {exc.problem or ''}".split())
    return f"{where}not valid YAML ({what})"


# --- writing -------------------------------------------------------------------------


def _atomic_write(path: Path, text: str) -> None:
    with atomic_file(path) as f:
        f.write(text)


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
