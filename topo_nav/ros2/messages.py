"""The ROS 2 messages we speak: definitions, their fields, schemas and RIHS01 type hashes.

The one table of message definitions of the package (:data:`STANDARD`, plus the
project's own ``topo_nav_msgs/msg/*`` in ``topo_nav/msg/*.msg``), read by the run log,
the live robot, the simulated robot and the bag writer alike. :func:`fields` is the
one parser of a definition; :func:`schema_text` joins a message with every definition
it depends on, each in its own ``MSG:`` section, as rosbag2 and MCAP store them.

The type hash (REP 2016, ``RIHS01_<sha256>``) that ``rmw_zenoh`` puts in every key
expression follows ``rosidl_generator_type_description``: the message and every type
it refers to become ``{"type_name", "fields": [{"name", "type": {"type_id",
"capacity", "string_capacity", "nested_type_name"}}]}`` (referenced types sorted by
name), dumped as JSON with ``", "`` and ``": "`` separators, and hashed with SHA-256;
``tests/test_ros2.py`` checks every definition here against rosbags' ``hash_rihs01``.
"""

from __future__ import annotations

import hashlib
import json
import re
from functools import cache
from importlib import resources
from typing import Any, NamedTuple

#: Standard ROS 2 definitions: the fields and constants of the official ``.msg`` files
#: (ros2/common_interfaces, rcl_interfaces, foxglove_msgs) in their order, without
#: comments.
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
    "sensor_msgs/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
    ),
    "geometry_msgs/PoseWithCovarianceStamped": (
        "std_msgs/Header header\nPoseWithCovariance pose\n"
    ),
    "std_msgs/String": "string data\n",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec\n",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance\n",
    "nav_msgs/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
    ),
    "rosgraph_msgs/Clock": "builtin_interfaces/Time clock\n",
    "sensor_msgs/RegionOfInterest": (
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
    ),
    "sensor_msgs/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nRegionOfInterest roi\n"
    ),
    "sensor_msgs/PointField": (
        "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\n"
        "uint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\n"
        "string name\nuint32 offset\nuint8 datatype\nuint32 count\n"
    ),
    "sensor_msgs/PointCloud2": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\n"
        "bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n"
    ),
    "visualization_msgs/UVCoordinate": "float32 u\nfloat32 v\n",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data\n",
    "visualization_msgs/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n"
        "int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n"
        "int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n"
        "int32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
        "builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n"
        "std_msgs/ColorRGBA[] colors\nstring texture_resource\n"
        "sensor_msgs/CompressedImage texture\nUVCoordinate[] uv_coordinates\nstring text\n"
        "string mesh_resource\nMeshFile mesh_file\nbool mesh_use_embedded_materials\n"
    ),
    "visualization_msgs/MarkerArray": "Marker[] markers\n",
    "foxglove_msgs/Point2": "float64 x\nfloat64 y\n",
    "foxglove_msgs/Color": "float64 r\nfloat64 g\nfloat64 b\nfloat64 a\n",
    "foxglove_msgs/CircleAnnotation": (
        "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nfloat64 diameter\n"
        "float64 thickness\nfoxglove_msgs/Color fill_color\nfoxglove_msgs/Color outline_color\n"
    ),
    "foxglove_msgs/PointsAnnotation": (
        "builtin_interfaces/Time timestamp\nuint8 UNKNOWN=0\nuint8 POINTS=1\nuint8 LINE_LOOP=2\n"
        "uint8 LINE_STRIP=3\nuint8 LINE_LIST=4\nuint8 type\nfoxglove_msgs/Point2[] points\n"
        "foxglove_msgs/Color outline_color\nfoxglove_msgs/Color[] outline_colors\n"
        "foxglove_msgs/Color fill_color\nfloat64 thickness\n"
    ),
    "foxglove_msgs/TextAnnotation": (
        "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nstring text\n"
        "float64 font_size\nfoxglove_msgs/Color text_color\nfoxglove_msgs/Color background_color\n"
    ),
    "foxglove_msgs/ImageAnnotations": (
        "foxglove_msgs/CircleAnnotation[] circles\nfoxglove_msgs/PointsAnnotation[] points\n"
        "foxglove_msgs/TextAnnotation[] texts\n"
    ),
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

#: ``.msg`` primitive -> the ``FieldType`` name of its type description (REP 2016).
PRIMITIVES = {
    "bool": "BOOLEAN",
    "byte": "BYTE",
    "char": "UINT8",  # .msg char is IDL uint8
    "int8": "INT8",
    "uint8": "UINT8",
    "int16": "INT16",
    "uint16": "UINT16",
    "int32": "INT32",
    "uint32": "UINT32",
    "int64": "INT64",
    "uint64": "UINT64",
    "float32": "FLOAT",
    "float64": "DOUBLE",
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
_SEPARATOR = "=" * 80


class Field(NamedTuple):
    """One field of a definition.

    ``base`` is a primitive, ``"string"`` or ``pkg/Type``; ``array`` is None (scalar),
    -1 (unbounded sequence), ``n`` (fixed array of n) or ``-n-2`` (sequence of at most
    n); ``default`` the scalar default written in the definition (None if none);
    ``string_bound`` the ``n`` of ``string<=n`` (0 if unbounded).
    """

    name: str
    base: str
    array: int | None
    default: Any = None
    string_bound: int = 0


@cache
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


@cache
def definition(name: str) -> str:
    """The field list of one message (``pkg/Type`` or ``pkg/msg/Type``), without deps.

    ``KeyError`` for a message we do not speak.
    """
    short = short_name(name)
    if short in STANDARD:
        return STANDARD[short]
    package, _, base = short.partition("/")
    if package == CUSTOM_PACKAGE and base in CUSTOM:
        return resources.files("topo_nav").joinpath("msg", f"{base}.msg").read_text()
    raise KeyError(f"no message definition for {name!r}")


@cache
def fields(name: str) -> tuple[Field, ...]:
    """The fields of ``name`` (constants skipped), nested types resolved to ``pkg/Type``."""
    short = short_name(name)
    package = short.split("/")[0]
    out = []
    for line in definition(short).splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2 or "=" in tokens[1] or (len(tokens) > 2 and tokens[2][0] == "="):
            continue  # blank, comment or constant
        m = re.fullmatch(r"([^\[<]+?)(<=(\d+))?(\[(<=)?(\d*)\])?", tokens[0])
        if m is None:
            raise ValueError(f"cannot parse field type {tokens[0]!r} of {short}")
        base, string_bound, bracket, bounded, size = m.group(1, 3, 4, 5, 6)
        if bracket is None:
            array = None
        elif not size:
            array = -1
        else:
            array = -int(size) - 2 if bounded else int(size)
        if base not in PRIMITIVES and base != "string":
            base = short_name(base if "/" in base else f"{package}/{base}")
            if base.endswith("/Header"):
                base = "std_msgs/Header"
        default: Any = None
        if len(tokens) > 2 and array is None and base in PRIMITIVES:
            default = float(tokens[2]) if "float" in base else int(tokens[2])
        out.append(Field(tokens[1], base, array, default, int(string_bound or 0)))
    return tuple(out)


def _dependencies(short: str) -> list[str]:
    """Message types a definition's fields refer to, as ``pkg/Type``, in field order."""
    return [f.base for f in fields(short) if "/" in f.base]


@cache
def schema_text(name: str) -> str:
    """The full ``ros2msg`` schema of ``name``: its fields, then every dependency."""
    short = short_name(name)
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


# -- type hashes (REP 2016, RIHS01) ---------------------------------------------------


def _field_type(f: Field) -> dict[str, Any]:
    if f.base in PRIMITIVES:
        kind = PRIMITIVES[f.base]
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
    stack = _dependencies(name)
    while stack:
        dep = stack.pop()
        if dep not in seen:
            seen.add(dep)
            stack.extend(_dependencies(dep))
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


def stamp_seconds(header: dict[str, Any]) -> float:
    """A ``std_msgs/Header``'s stamp in seconds."""
    t = header["stamp"]
    return float(t["sec"]) + 1e-9 * float(t["nanosec"])


def stamp_of(seconds: float) -> dict[str, int]:
    """``builtin_interfaces/Time`` of ``seconds`` (>= 0)."""
    ns = round(max(seconds, 0.0) * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
