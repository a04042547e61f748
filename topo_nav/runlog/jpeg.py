"""The one JPEG encoder of the package: camera frames as ``CompressedImage`` payloads."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: JPEG quality of logged camera frames (OpenCV's 0-100 scale).
JPEG_QUALITY = 80


def encode_jpeg(image_bgr: NDArray[np.uint8], quality: int = JPEG_QUALITY) -> bytes:
    """JPEG bytes of a BGR (or grey) ``uint8`` image, as ``cv2.imdecode`` reads them back.

    Raises
    ------
    ValueError
        If the image is not a 2-D or 3-channel ``uint8`` array, or OpenCV cannot encode it.
    """
    import cv2  # here, so that building the command line does not load OpenCV

    img = np.asarray(image_bgr)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"image must be uint8 (H, W) or (H, W, 3), got {img.dtype} {img.shape}")
    ok, buf = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError(f"OpenCV could not encode a {img.shape} image as JPEG")
    return buf.tobytes()
