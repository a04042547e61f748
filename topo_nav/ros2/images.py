"""Camera frames out of ROS 2 image messages, for bags (rosbags' message objects) and
the live robot (decoded dicts).

The pixels go through the one decoder of every path,
:func:`topo_nav.files.images.decode_image`: a ``CompressedImage``'s size is read from its
header and a raw ``Image``'s from its ``width`` and ``height``, and checked against
``TOPO_NAV_MAX_PIXELS`` before a pixel is touched; the raw encodings read are
:data:`topo_nav.files.images.ENCODINGS`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..files import images

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"


def image_from_ros(message: Any, msgtype: str, where: str) -> NDArray[np.uint8]:
    """A BGR ``(H, W, 3)`` uint8 image from a ``CompressedImage`` or ``Image`` message
    (an object with the fields as attributes, or a dict of them); ``InputError`` naming
    ``where`` on a frame that cannot be read."""
    get = message.get if isinstance(message, dict) else lambda key: getattr(message, key)
    if msgtype in (COMPRESSED_IMAGE, "sensor_msgs/CompressedImage"):
        return images.decode_image(bytes(get("data")), where)
    layout = images.RawLayout(
        int(get("width")),
        int(get("height")),
        str(get("encoding")),
        int(get("step") or 0),
        bool(int(get("is_bigendian") or 0)),
    )
    return images.decode_image(bytes(get("data")), where, raw=layout)
