"""``rmw_zenoh_cpp``'s names on the wire: key expressions, liveliness tokens, GIDs.

What a node running ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` expects, following the
package's ``docs/design.md`` and ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``:

- a topic is the key expression ``<domain_id>/<fully qualified name without the
  leading slash>/<DDS type name>/<type hash>``, e.g.
  ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...``; on Humble, whose
  ``rosidl`` has no type hashes, the hash chunk reads ``TypeHashNotSupported``
  (:data:`DISTROS`);
- a sample's payload is CDR, and its attachment 33 bytes: the sequence number (int64,
  little-endian), the source time stamp (int64 ns since the UNIX epoch, little-endian),
  the GID length (one byte, 16) and the 16-byte publisher GID;
- every node, publisher and subscription holds a liveliness token
  ``@ros2_lv/<domain>/<session id>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/
  <node>[/<topic>/<type>/<hash>/<qos>]`` with ``/`` mangled to ``%`` (``%`` alone when
  empty), which is how ``ros2 topic list`` and ``ros2 node list`` find them;
- an entity's GID is XXH3-128 of its liveliness key (:func:`make_gid`).

What was checked against what. Against the stored copy of ros2/rmw_zenoh
``docs/design.md`` (commit ``2feea92``, sections "Topic and Service name mapping to
Zenoh key expressions", "Graph Cache" and "Publishers"): the key expression format and
its two topic examples (``chatter`` and ``/robot1/chatter``, with the ``std_msgs/String``
type hash ``RIHS01_df66...``, which :mod:`.messages` computes by REP 2016); the
attachment layout, byte for byte as listed under "Publishers"; the node and entity
liveliness token formats and the design's ``listener`` (``NN``, ``MS``) and ``talker``
(``MP``) examples, QoS chunks ``::,10:,:,:,,`` and ``::,7:,:,:,,`` included; the entity
kinds ``NN MP MS SS SC``; ``%`` for an empty enclave and namespace. Against
``liveliness_utils.cpp`` and ``simplified_xxhash3.cpp`` (rolling, commit ``bfc065f``):
the GID, whose XXH3-128 ``tests/test_rmw_zenoh.py`` checks on published answers. The
Humble placeholder ``TypeHashNotSupported`` is taken from rmw_zenoh's Humble port as
described by its users (no Humble branch in the stored copy). Not checked here: the
QoS chunk for non-default reliability, durability, history, deadline, lifespan or
liveliness; type hashes against ``rosidl``'s own output (they are checked against
rosbags' ``hash_rihs01``); services (not implemented); and a live exchange with a real
``rmw_zenoh_cpp`` node (no ROS install on this machine).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

from ..errors import InputError
from .messages import short_name, type_hash

#: The ROS 2 releases whose ``rmw_zenoh`` keys we write, and the type-hash chunk each
#: puts in them (None: the message's RIHS01 hash). Rolling's keys are Jazzy's.
DISTROS = {"jazzy": None, "rolling": None, "humble": "TypeHashNotSupported"}
DEFAULT_DISTRO = "jazzy"
#: Where ``rmw_zenohd``, the router, listens by default (on loopback here): what a robot
#: session connects to unless told otherwise, and where ``sim serve`` listens.
ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"

ADMIN_SPACE = "@ros2_lv"
ENTITY_KINDS = ("NN", "MP", "MS", "SS", "SC")
GID_SIZE = 16
_ATTACHMENT = struct.Struct("<qqB")
_NAME = re.compile(r"^/?[A-Za-z_~][A-Za-z0-9_/~]*$")


def dds_type_name(name: str) -> str:
    """``pkg/msg/Type`` -> ``pkg::msg::dds_::Type_`` (the CDR type name in keys)."""
    package, base = short_name(name).split("/")
    return f"{package}::msg::dds_::{base}_"


def check_topic(topic: str) -> str:
    """The fully qualified topic ``/a/b`` (a missing leading slash is added)."""
    t = topic if topic.startswith("/") else "/" + topic
    if not _NAME.match(t) or "//" in t or t.endswith("/") or len(t) < 2:
        raise InputError(f"not a valid ROS 2 topic name: {topic!r}")
    return t


def check_distro(distro: str) -> str:
    """``distro`` if it is one of :data:`DISTROS`, else an ``InputError`` naming them."""
    if distro not in DISTROS:
        raise InputError(f"--ros-distro must be one of {', '.join(DISTROS)}, got {distro!r}")
    return distro


def key_type_hash(msg_type: str, distro: str = DEFAULT_DISTRO) -> str:
    """The type-hash chunk of ``msg_type``'s keys on ``distro``."""
    fixed = DISTROS[check_distro(distro)]
    return type_hash(msg_type) if fixed is None else fixed


def topic_keyexpr(
    topic: str,
    msg_type: str,
    domain_id: int = 0,
    hash_: str | None = None,
    distro: str = DEFAULT_DISTRO,
) -> str:
    """The key expression ``rmw_zenoh`` uses for ``topic`` carrying ``msg_type``.

    ``hash_`` overrides the type hash (``"*"`` subscribes to any hash of the type).
    """
    if not (isinstance(domain_id, int) and 0 <= domain_id <= 232):
        raise InputError(f"ROS domain id must be an integer in [0, 232], got {domain_id!r}")
    h = key_type_hash(msg_type, distro) if hash_ is None else hash_
    return f"{domain_id}/{check_topic(topic)[1:]}/{dds_type_name(msg_type)}/{h}"


def parse_topic_keyexpr(key: str) -> tuple[int, str, str, str]:
    """``(domain_id, "/topic", "pkg/msg/Type", hash)`` of a topic key expression."""
    parts = str(key).split("/")
    m = (
        re.fullmatch(r"([A-Za-z0-9_]+)::msg::dds_::([A-Za-z0-9_]+)_", parts[-2])
        if len(parts) >= 4
        else None
    )
    if m is None or not parts[0].isdigit():
        raise ValueError(f"not an rmw_zenoh topic key expression: {key!r}")
    return int(parts[0]), "/" + "/".join(parts[1:-2]), f"{m[1]}/msg/{m[2]}", parts[-1]


def mangle(name: str) -> str:
    """``/`` -> ``%`` (``%`` for an empty name), as liveliness tokens carry names."""
    return name.replace("/", "%") if name else "%"


@dataclass(frozen=True)
class QoS:
    """A QoS profile; None means the RMW default (an empty field in the token).

    ``reliability`` 1 reliable / 2 best effort; ``durability`` 1 transient local /
    2 volatile; ``history`` 1 keep last / 2 keep all (the ``rmw/types.h`` enums).
    """

    depth: int | None = 10
    reliability: int | None = None
    durability: int | None = None
    history: int | None = None

    def __post_init__(self) -> None:
        for name in ("reliability", "durability", "history"):
            v = getattr(self, name)
            if v is not None and v not in (1, 2):
                raise ValueError(f"QoS {name} must be 1, 2 or None, got {v!r}")
        if self.depth is not None and not (isinstance(self.depth, int) and self.depth >= 0):
            raise ValueError(f"QoS depth must be an integer >= 0, got {self.depth!r}")

    def keyexpr(self) -> str:
        """``<rel>:<dur>:<hist>,<depth>:<deadline s,ns>:<lifespan s,ns>:<liveliness,s,ns>``."""

        def s(v: int | None) -> str:
            return "" if v is None else str(v)

        return (
            f"{s(self.reliability)}:{s(self.durability)}:{s(self.history)},{s(self.depth)}:,:,:,,"
        )


def node_token(
    domain_id: int, session_id: str, node_id: int, node: str, namespace: str = ""
) -> str:
    """The liveliness key of a node (kind ``NN``)."""
    return (
        f"{ADMIN_SPACE}/{domain_id}/{session_id}/{node_id}/{node_id}/NN/%/"
        f"{mangle(namespace)}/{node}"
    )


def entity_token(
    kind: str,
    domain_id: int,
    session_id: str,
    node_id: int,
    entity_id: int,
    node: str,
    topic: str,
    msg_type: str,
    qos: QoS | None = None,
    namespace: str = "",
    distro: str = DEFAULT_DISTRO,
) -> str:
    """The liveliness key of a publisher (``MP``) or subscription (``MS``) of ``topic``."""
    if kind not in ENTITY_KINDS[1:]:
        raise ValueError(f"entity kind must be one of {ENTITY_KINDS[1:]}, got {kind!r}")
    q = qos if qos is not None else QoS()
    return (
        f"{ADMIN_SPACE}/{domain_id}/{session_id}/{node_id}/{entity_id}/{kind}/%/"
        f"{mangle(namespace)}/{node}/{mangle(check_topic(topic))}/{dds_type_name(msg_type)}/"
        f"{key_type_hash(msg_type, distro)}/{q.keyexpr()}"
    )


def publisher_tokens(domain_id: int, topic: str, msg_type: str) -> str:
    """The key expression matching every publisher token of ``topic`` carrying
    ``msg_type``, on any session and of any type hash (a liveliness subscription's)."""
    return (
        f"{ADMIN_SPACE}/{domain_id}/*/*/*/MP/*/*/*/{mangle(check_topic(topic))}/"
        f"{dds_type_name(msg_type)}/**"
    )


def token_owner(key: str) -> tuple[str, str]:
    """``(session id, "/namespace/node")`` of an entity's liveliness token;
    ``ValueError`` for a key that is not one."""
    parts = str(key).split("/")
    if len(parts) < 9 or parts[0] != ADMIN_SPACE or parts[5] not in ENTITY_KINDS:
        raise ValueError(f"not an rmw_zenoh liveliness token: {key!r}")
    namespace = "" if parts[7] == "%" else parts[7].replace("%", "/")
    return parts[2], f"{namespace}/{parts[8]}"


@dataclass(frozen=True)
class Attachment:
    """What ``rmw_zenoh`` attaches to every sample: sequence number, source time, GID."""

    sequence: int
    stamp_ns: int
    gid: bytes

    def __post_init__(self) -> None:
        if len(self.gid) != GID_SIZE:
            raise ValueError(f"a GID has {GID_SIZE} bytes, got {len(self.gid)}")

    def encode(self) -> bytes:
        """33 bytes: ``<q`` sequence, ``<q`` time stamp in ns, GID length, GID."""
        return _ATTACHMENT.pack(self.sequence, self.stamp_ns, GID_SIZE) + bytes(self.gid)

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        """The attachment in ``data``; ``ValueError`` if it is not 33 well-formed bytes."""
        b = bytes(data)
        if len(b) < _ATTACHMENT.size:
            raise ValueError(f"an rmw_zenoh attachment has 33 bytes, got {len(b)}")
        seq, stamp, n = _ATTACHMENT.unpack_from(b)
        if n != GID_SIZE or len(b) != _ATTACHMENT.size + n:
            raise ValueError(f"bad GID length {n} in a {len(b)}-byte attachment")
        return cls(seq, stamp, b[_ATTACHMENT.size :])


def make_gid(liveliness_key: str) -> bytes:
    """The 16-byte GID of the entity whose liveliness token is ``liveliness_key``.

    As ``rmw_zenoh_cpp`` computes it (``liveliness_utils.cpp``, ``Entity``'s
    constructor): XXH3-128 (seed 0) of the key's bytes, its low 64 bits then its high
    64 bits, each little-endian, i.e. the 128-bit value's 16 little-endian bytes.
    """
    try:
        import xxhash  # here: only a node on a Zenoh session needs it
    except ImportError as exc:
        raise InputError(
            "rmw_zenoh's entity GIDs need the 'xxhash' package: pip install 'topo-nav[robot]'"
        ) from exc

    return xxhash.xxh3_128_intdigest(liveliness_key.encode()).to_bytes(GID_SIZE, "little")
