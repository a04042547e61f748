"""Other tools' calibration fields, translated to the OpenCV-style fields that
:func:`topo_nav.io.calibration.camera_from_fields` reads.

- Kalibr ``camchain.yaml``: ``camN: {camera_model, distortion_model, intrinsics,
  distortion_coeffs, resolution}``; ``pinhole`` with ``radtan`` (OpenCV's ``k1, k2, p1,
  p2``), ``equidistant`` (OpenCV's fisheye ``k1..k4``) or ``none``.
- camodocal (VINS-Mono, VINS-Fusion): ``model_type: PINHOLE`` with
  ``distortion_parameters: {k1, k2, p1, p2}`` and ``projection_parameters: {fx, fy, cx,
  cy}``, or ``KANNALA_BRANDT`` with ``projection_parameters: {k2, k3, k4, k5, mu, mv, u0,
  v0}`` (``theta_d = theta + k2 theta^3 + ... + k5 theta^9``: OpenCV's fisheye model).

Both tools take pixel coordinates from OpenCV's corner detectors, so their
principal points are in OpenCV's convention (pixel centres at integers).
"""

from __future__ import annotations

import re
from typing import Any

KALIBR_CAMERA = re.compile(r"^cam\d+$")
KALIBR_DISTORTIONS = {
    "radtan": ("pinhole", 4),
    "equidistant": ("fisheye", 4),
    "none": ("pinhole", 0),
}
_KALIBR_SUPPORTED = (
    "supported: camera_model pinhole with distortion_model radtan, equidistant or none"
)
_CAMODOCAL = {
    "PINHOLE": ("pinhole", ("k1", "k2", "p1", "p2"), ("fx", "fy", "cx", "cy")),
    "KANNALA_BRANDT": ("fisheye", ("k2", "k3", "k4", "k5"), ("mu", "mv", "u0", "v0")),
}


def _k(f: tuple[Any, Any, Any, Any]) -> list[list[Any]]:
    fx, fy, cx, cy = f
    return [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]


def is_camchain(data: Any) -> bool:
    """Whether parsed fields look like a Kalibr camchain (``cam0: {...}``, ...)."""
    return isinstance(data, dict) and any(
        isinstance(k, str) and KALIBR_CAMERA.match(k) and isinstance(v, dict)
        for k, v in data.items()
    )


def camchain_camera(data: Any, camera: str | None) -> dict[str, Any]:
    """The fields of camera ``camera`` (default ``cam0``) of a Kalibr camchain."""
    names = sorted(k for k in data if isinstance(k, str)) if isinstance(data, dict) else []
    names = [k for k in names if KALIBR_CAMERA.match(k)]
    camera = camera or "cam0"
    if camera not in names:
        held = ", ".join(names) if names else "none (it is not a Kalibr camchain)"
        raise ValueError(f"has no camera {camera!r}; its cameras: {held}")
    if not isinstance(data[camera], dict):
        raise ValueError(f"{camera} must be a map of fields")
    return data[camera]


def kalibr_fields(cam: dict[str, Any]) -> dict[str, Any]:
    """OpenCV-style fields of one Kalibr camera (``camera_model``, ``intrinsics``, ...)."""
    model = cam.get("camera_model", "pinhole")
    if model != "pinhole":
        raise ValueError(f"Kalibr camera_model {model!r} is not supported ({_KALIBR_SUPPORTED})")
    dist = cam.get("distortion_model", "none")
    if not isinstance(dist, str) or dist not in KALIBR_DISTORTIONS:
        raise ValueError(f"Kalibr distortion_model {dist!r} is not supported ({_KALIBR_SUPPORTED})")
    for name in ("intrinsics", "resolution"):
        if name not in cam:
            raise ValueError(f"{name} is missing")
    f = cam["intrinsics"]
    if not isinstance(f, list) or len(f) != 4:
        got = f"{len(f)} values" if isinstance(f, list) else repr(f)
        raise ValueError(f"intrinsics of a pinhole camera must be [fu, fv, pu, pv], got {got}")
    res = cam["resolution"]
    if not (isinstance(res, list) and len(res) == 2):
        raise ValueError(f"resolution must be [width, height], got {res!r}")
    d = cam.get("distortion_coeffs") or []
    model, count = KALIBR_DISTORTIONS[dist]
    if not isinstance(d, list) or len(d) != count:
        got = f"{len(d)}" if isinstance(d, list) else repr(d)
        raise ValueError(f"distortion_model {dist} takes {count} distortion_coeffs, got {got}")
    return {
        "model": model,
        "image_size": res,
        "camera_matrix": _k(tuple(f)),  # type: ignore[arg-type]
        "distortion_coefficients": d,
    }


def camodocal_fields(data: dict[str, Any]) -> dict[str, Any]:
    """OpenCV-style fields of a camodocal (VINS) calibration (``model_type``, ...)."""
    kind = data["model_type"]
    if not isinstance(kind, str) or kind.upper() not in _CAMODOCAL:
        raise ValueError(
            f"camodocal model_type {kind!r} is not supported (supported: PINHOLE, KANNALA_BRANDT)"
        )
    model, dist_names, proj_names = _CAMODOCAL[kind.upper()]
    if model == "pinhole":
        groups = {"projection_parameters": proj_names, "distortion_parameters": dist_names}
    else:  # KANNALA_BRANDT keeps its k2..k5 with the projection
        groups = {"projection_parameters": dist_names + proj_names}
    values: dict[str, Any] = {}
    for group, names in groups.items():
        g = data.get(group)
        if not isinstance(g, dict):
            raise ValueError(f"{group} is missing")
        for n in names:
            if n not in g:
                raise ValueError(f"{group} has no {n}")
            values[n] = g[n]
    out = {k: data[k] for k in ("image_width", "image_height") if k in data}
    out["model"] = model
    out["camera_matrix"] = _k(tuple(values[n] for n in proj_names))  # type: ignore[arg-type]
    out["distortion_coefficients"] = [values[n] for n in dist_names]
    return out
