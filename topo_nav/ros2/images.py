"""Camera frames out of ROS 2 image messages: the one decoder of ``CompressedImage`` and
``Image``, for bags (rosbags' message objects) and the live robot (decoded dicts).

Every frame's size is checked against ``TOPO_NAV_MAX_PIXELS`` before its pixels are
touched: a compressed frame's from its header (:func:`topo_nav.io.images.decode_image`),
a raw frame's from its ``width`` and ``height``.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..io import images

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"

#: ``sensor_msgs/Image`` encodings read: name -> (bytes per pixel, OpenCV conversion to
#: BGR or None). Bayer codes follow cv_bridge (OpenCV names a pattern by its second row).
ENCODINGS: dict[str, tuple[int, int | None]] = {
    "mono8": (1, cv2.COLOR_GRAY2BGR),
    "8uc1": (1, cv2.COLOR_GRAY2BGR),
    "bgr8": (3, None),
    "8uc3": (3, None),
    "rgb8": (3, cv2.COLOR_RGB2BGR),
    "bgra8": (4, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, cv2.COLOR_RGBA2BGR),
    "mono16": (2, cv2.COLOR_GRAY2BGR),
    "16uc1": (2, cv2.COLOR_GRAY2BGR),
    "bayer_rggb8": (1, cv2.COLOR_BayerBG2BGR),
    "bayer_bggr8": (1, cv2.COLOR_BayerRG2BGR),
    "bayer_gbrg8": (1, cv2.COLOR_BayerGR2BGR),
    "bayer_grbg8": (1, cv2.COLOR_BayerGB2BGR),
    "yuv422": (2, cv2.COLOR_YUV2BGR_UYVY),  # ROS's yuv422 is UYVY byte order
    "uyvy": (2, cv2.COLOR_YUV2BGR_UYVY),
    "yuv422_yuy2": (2, cv2.COLOR_YUV2BGR_YUY2),
    "yuyv": (2, cv2.COLOR_YUV2BGR_YUY2),
}


def image_from_ros(message: Any, msgtype: str, where: str) -> NDArray[np.uint8]:
    """A BGR ``(H, W, 3)`` uint8 image from a ``CompressedImage`` or ``Image`` message
    (an object with the fields as attributes, or a dict of them).

    :data:`ENCODINGS` lists the raw encodings; 16-bit mono is scaled to 8 bits over the
    full 16-bit range (``v * 255 / 65535``, rounded), honouring ``is_bigendian``.
    ``InputError`` naming ``where`` on an unknown encoding or too little data.
    """
    get = message.get if isinstance(message, dict) else lambda key: getattr(message, key)
    if msgtype in (COMPRESSED_IMAGE, "sensor_msgs/CompressedImage"):
        return images.decode_image(bytes(get("data")), where)
    h, w, enc = int(get("height")), int(get("width")), str(get("encoding")).lower()
    if w * h > images.max_pixels():  # refused before the pixels are touched
        images.check_size(w, h, where)
    if enc not in ENCODINGS:
        known = ", ".join(ENCODINGS)
        raise InputError(f"{where}: image encoding {get('encoding')!r} is not supported ({known})")
    c, code = ENCODINGS[enc]
    buf = np.frombuffer(bytes(get("data")), np.uint8)
    step = int(get("step")) or w * c
    if h < 1 or w < 1 or buf.size < h * step or step < w * c:
        raise InputError(
            f"{where}: {w}x{h} {enc} image data holds {buf.size} bytes, expected {h * step}"
        )
    rows = buf[: h * step].reshape(h, step)[:, : w * c]
    if c == 2 and enc in ("mono16", "16uc1"):
        dtype = ">u2" if int(get("is_bigendian")) else "<u2"
        wide = np.ascontiguousarray(rows).view(dtype).reshape(h, w).astype(np.float64)
        img = np.rint(wide * (255.0 / 65535.0)).astype(np.uint8)
    else:
        img = np.ascontiguousarray(rows.reshape(h, w, c) if c > 1 else rows)
        if c == 2:
            img = img.reshape(h, w, 2)
    if code is None:
        return np.ascontiguousarray(img)
    return cv2.cvtColor(img, code)
