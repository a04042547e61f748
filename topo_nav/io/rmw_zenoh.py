"""ROS 2's Zenoh middleware (``rmw_zenoh_cpp``) on the wire, without ROS.

What a node running ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` expects, following the
package's ``docs/design.md``:

- a topic is the key expression ``<domain_id>/<fully qualified name without the
  leading slash>/<DDS type name>/<type hash>``, e.g.
  ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...``;
- a sample's payload is CDR, and its attachment 33 bytes: the sequence number (int64,
  little-endian), the source time stamp (int64 ns since the UNIX epoch, little-endian),
  the GID length (one byte, 16) and the 16-byte publisher GID;
- every node, publisher and subscription holds a liveliness token
  ``@ros2_lv/<domain>/<session id>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/
  <node>[/<topic>/<type>/<hash>/<qos>]`` with ``/`` mangled to ``%`` (``%`` alone when
  empty), which is how ``ros2 topic list`` and ``ros2 node list`` find them.

What was checked against what. Against the stored copy of ros2/rmw_zenoh
``docs/design.md`` (commit ``2feea92``, sections "Topic and Service name mapping to
Zenoh key expressions", "Graph Cache" and "Publishers"): the key expression format and
its two topic examples (``chatter`` and ``/robot1/chatter``, with the ``std_msgs/String``
type hash ``RIHS01_df66...``, which :mod:`.ros2_messages` computes by REP 2016); the
attachment layout, byte for byte as listed under "Publishers"; the node and entity
liveliness token formats and the design's ``listener`` (``NN``, ``MS``) and ``talker``
(``MP``) examples, QoS chunks ``::,10:,:,:,,`` and ``::,7:,:,:,,`` included; the entity
kinds ``NN MP MS SS SC``; ``%`` for an empty enclave and namespace. The tests in
``tests/test_rmw_zenoh.py`` hold those examples. Not checked here: the QoS chunk for
non-default reliability, durability, history, deadline, lifespan or liveliness (the
design names ``qos_to_keyexpr`` but gives no example; ours follows the field order of
its examples); type hashes of other types against ``rosidl``'s output; services (not
implemented); and a live exchange with a real ``rmw_zenoh_cpp`` node or its router
(no ROS install on this machine). Sessions are peers with multicast scouting off and
explicit endpoints, as the design's default session configuration has them; it
connects to a router at ``tcp/localhost:7447``, and ``sim serve`` listens there itself.

The Zenoh session itself (:func:`session_config`, :func:`open_session`) is the only part
that needs the optional ``eclipse-zenoh`` package (``pip install topo-nav[robot]``).
"""

from __future__ import annotations

import hashlib
import json
import re
import struct
from dataclasses import dataclass
from typing import Any

from ..errors import InputError
from .ros2_messages import short_name, type_hash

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


def topic_keyexpr(topic: str, msg_type: str, domain_id: int = 0, hash_: str | None = None) -> str:
    """The key expression ``rmw_zenoh`` uses for ``topic`` carrying ``msg_type``.

    ``hash_`` overrides the type hash (``"*"`` subscribes to any hash of the type).
    """
    if not (isinstance(domain_id, int) and 0 <= domain_id <= 232):
        raise InputError(f"ROS domain id must be an integer in [0, 232], got {domain_id!r}")
    h = type_hash(msg_type) if hash_ is None else hash_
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
) -> str:
    """The liveliness key of a publisher (``MP``) or subscription (``MS``) of ``topic``."""
    if kind not in ENTITY_KINDS[1:]:
        raise ValueError(f"entity kind must be one of {ENTITY_KINDS[1:]}, got {kind!r}")
    q = qos if qos is not None else QoS()
    return (
        f"{ADMIN_SPACE}/{domain_id}/{session_id}/{node_id}/{entity_id}/{kind}/%/"
        f"{mangle(namespace)}/{node}/{mangle(check_topic(topic))}/{dds_type_name(msg_type)}/"
        f"{type_hash(msg_type)}/{q.keyexpr()}"
    )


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


def make_gid(session_id: str, entity_id: int) -> bytes:
    """A stable 16-byte GID for an entity of a session (a hash of both)."""
    return hashlib.sha256(f"{session_id}/{entity_id}".encode()).digest()[:GID_SIZE]


# -- the Zenoh session ----------------------------------------------------------------


def parse_endpoint(text: str) -> str:
    """``tcp/HOST:PORT`` (``HOST:PORT`` and ``udp/...`` accepted); ``InputError`` otherwise."""
    t = text if "/" in text else f"tcp/{text}"
    if not re.fullmatch(r"(tcp|udp|quic|tls)/(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.\-]+):\d{1,5}", t):
        raise InputError(f"not a Zenoh endpoint (tcp/HOST:PORT): {text!r}")
    return t


def session_config(
    mode: str = "peer", connect: tuple[str, ...] = (), listen: tuple[str, ...] = ()
) -> dict[str, Any]:
    """A Zenoh configuration: explicit endpoints, multicast scouting off.

    Nothing listens unless ``listen`` says so, and nothing is discovered beyond the
    ``connect`` endpoints and the peers they gossip about.
    """
    if mode not in ("peer", "client"):
        raise InputError(f"zenoh mode must be 'peer' or 'client', got {mode!r}")
    return {
        "mode": mode,
        "connect/endpoints": [parse_endpoint(e) for e in connect],
        "listen/endpoints": [parse_endpoint(e) for e in listen],
        "scouting/multicast/enabled": False,
    }


def require_zenoh() -> Any:
    """The ``zenoh`` module, or an ``InputError`` saying how to install it."""
    try:
        import zenoh
    except ImportError as exc:
        raise InputError(
            "talking to a robot needs the 'eclipse-zenoh' package: pip install 'topo-nav[robot]'"
        ) from exc
    return zenoh


def open_session(config: dict[str, Any]) -> Any:
    """Open a Zenoh session with :func:`session_config`'s settings."""
    zenoh = require_zenoh()
    cfg = zenoh.Config()
    for key, value in config.items():
        cfg.insert_json5(key, json.dumps(value))
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:  # e.g. the --listen port is in use: the endpoint's fault
        text = " ".join(str(exc).split())
        text = re.sub(r"\s+at \S+?\.rs:\d+\.?|\s+at \(zenoh source\)", "", text)
        raise InputError(f"cannot open a Zenoh session: {text}") from None


class Node:
    """A ROS 2 node on a Zenoh session: its liveliness, its publishers and subscriptions.

    Publishers put CDR payloads with the ``rmw_zenoh`` attachment; every entity
    declares its liveliness token, so the robot's ROS graph shows the node and topics.
    """

    def __init__(self, session: Any, name: str, domain_id: int = 0, namespace: str = "") -> None:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            raise InputError(f"not a valid ROS 2 node name: {name!r}")
        self.session = session
        self.name = name
        self.domain_id = domain_id
        self.namespace = namespace
        self.session_id = str(session.zid())
        self._next_id = 1
        self._tokens = [
            session.liveliness().declare_token(
                node_token(domain_id, self.session_id, 0, name, namespace)
            )
        ]
        self._entities: list[Any] = []

    def _token(self, kind: str, topic: str, msg_type: str, qos: QoS | None) -> int:
        entity_id = self._next_id
        self._next_id += 1
        key = entity_token(
            kind,
            self.domain_id,
            self.session_id,
            0,
            entity_id,
            self.name,
            topic,
            msg_type,
            qos,
            self.namespace,
        )
        self._tokens.append(self.session.liveliness().declare_token(key))
        return entity_id

    def publisher(self, topic: str, msg_type: str, qos: QoS | None = None) -> Publisher:
        """A publisher of ``msg_type`` on ``topic``."""
        entity_id = self._token("MP", topic, msg_type, qos)
        key = topic_keyexpr(topic, msg_type, self.domain_id)
        pub = Publisher(self.session.declare_publisher(key), make_gid(self.session_id, entity_id))
        self._entities.append(pub.publisher)
        return pub

    def subscribe(self, topic: str, msg_type: str, callback: Any, qos: QoS | None = None) -> None:
        """Call ``callback(payload: bytes, attachment: bytes | None)`` on each sample.

        The key matches any type hash, so robots on older ROS 2 releases (whose hash
        chunk reads ``TypeHashNotSupported``) are heard too.
        """
        self._token("MS", topic, msg_type, qos)
        key = topic_keyexpr(topic, msg_type, self.domain_id, hash_="*")

        def on_sample(sample: Any) -> None:
            att = sample.attachment
            callback(sample.payload.to_bytes(), None if att is None else att.to_bytes())

        self._entities.append(self.session.declare_subscriber(key, on_sample))

    def close(self) -> None:
        """Withdraw every token and entity (the session stays open)."""
        for e in [*self._entities, *self._tokens]:
            try:
                e.undeclare()
            except Exception:  # closing is best effort
                pass
        self._entities.clear()
        self._tokens.clear()


class Publisher:
    """Puts CDR payloads with the ``rmw_zenoh`` attachment (sequence, time, GID)."""

    def __init__(self, publisher: Any, gid: bytes) -> None:
        self.publisher = publisher
        self.gid = gid
        self.sequence = 0

    def put(self, payload: bytes, stamp_ns: int) -> None:
        """Publish one serialized message stamped ``stamp_ns`` (ns since the epoch)."""
        self.sequence += 1
        att = Attachment(self.sequence, int(stamp_ns), self.gid).encode()
        self.publisher.put(payload, attachment=att)
