"""ROS 2 message definitions (``ros2msg`` text) for the run log.

Standard messages are written here from their ROS 2 field lists; the project's own
``topo_nav_msgs/msg/*`` definitions live in ``topo_nav/msg/*.msg`` (package data).
:func:`schema_text` joins a message with all the definitions it depends on, each in
its own ``MSG:`` section, as rosbag2 stores them.
"""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

#: Standard ROS 2 definitions used by the log (the fields only, no comments).
STANDARD = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
    ),
    "geometry_msgs/Twist": "Vector3 linear\nVector3 angular\n",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "rcl_interfaces/Log": (
        "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
        "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\n"
        "string file\nstring function\nuint32 line\n"
    ),
}

#: The project's own message names (files ``topo_nav/msg/<Name>.msg``).
CUSTOM = (
    "HomingState",
    "NavEvent",
    "Keyframe",
    "MapGraph",
    "Landmarks",
    "Walls",
    "ImageFeatures",
)
CUSTOM_PACKAGE = "topo_nav_msgs"

_PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}
_SEPARATOR = "=" * 80


def _short(name: str) -> str:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``pkg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) >= 2 else name


@cache
def definition(name: str) -> str:
    """The field list of one message (``pkg/Type`` or ``pkg/msg/Type``), without deps."""
    short = _short(name)
    if short in STANDARD:
        return STANDARD[short]
    package, _, base = short.partition("/")
    if package == CUSTOM_PACKAGE and base in CUSTOM:
        return resources.files("topo_nav").joinpath("msg", f"{base}.msg").read_text()
    raise KeyError(f"no message definition for {name!r}")


def _dependencies(short: str) -> list[str]:
    """Message types a definition's fields refer to, as ``pkg/Type``."""
    package = short.split("/")[0]
    found: list[str] = []
    for line in definition(short).splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2 or "=" in tokens[1]:
            continue  # blank, comment or constant
        ftype = re.sub(r"\[.*\]$", "", tokens[0])
        if ftype in _PRIMITIVES or "<=" in ftype:
            continue
        dep = ftype if "/" in ftype else f"{package}/{ftype}"
        if dep == "Header" or dep.endswith("/Header"):
            dep = "std_msgs/Header"
        found.append(_short(dep))
    return found


@cache
def schema_text(name: str) -> str:
    """The full ``ros2msg`` schema of ``name``: its fields, then every dependency."""
    short = _short(name)
    order: list[str] = []
    stack = list(reversed(_dependencies(short)))
    while stack:
        dep = stack.pop()
        if dep in order or dep == short:
            continue
        order.append(dep)
        stack.extend(reversed(_dependencies(dep)))
    parts = [definition(short).rstrip("\n")]
    for dep in order:
        parts.append(f"{_SEPARATOR}\nMSG: {dep}\n{definition(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"
