"""ROS 2's Zenoh middleware (``rmw_zenoh_cpp``) as a session, a node, its publishers.

The names on the wire (key expressions, liveliness tokens, attachments, GIDs, the
ROS 2 release's type-hash chunk) are :mod:`topo_nav.ros2.zenoh_keys`'s; this module
opens the Zenoh session and declares the entities on it. A session is set up as
``rmw_zenoh_cpp``'s default (``config/DEFAULT_RMW_ZENOH_SESSION_CONFIG.json5``): a
peer with multicast scouting off that connects to the router (``rmw_zenohd``,
``tcp/localhost:7447``) and listens on a port of its own (``tcp/localhost:0``, the
port the system picks; here on ``127.0.0.1``, loopback as ``localhost`` is), so that
peers the router gossips about can reach it.

The Zenoh session itself (:func:`session_config`, :func:`open_session`) is the only part
that needs the optional ``eclipse-zenoh`` package (``pip install topo-nav[robot]``).
"""

from __future__ import annotations

import json
import re
from typing import Any

from ..errors import InputError
from ..ros2.zenoh_keys import (
    DEFAULT_DISTRO,
    Attachment,
    QoS,
    check_distro,
    entity_token,
    make_gid,
    node_token,
    publisher_tokens,
    token_owner,
    topic_keyexpr,
)

#: What a peer session listens on unless told otherwise: a loopback port the system picks.
DEFAULT_LISTEN = ("tcp/127.0.0.1:0",)
__all__ = ["DEFAULT_LISTEN", "Node", "Publisher", "QoS", "open_session", "session_config"]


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

    Nothing is discovered beyond the ``connect`` endpoints and the peers they gossip
    about. A peer listens as ``rmw_zenoh``'s default session does (on
    :data:`DEFAULT_LISTEN` where ``listen`` is empty); a client never listens; a
    ``"router"`` (what ``rmw_zenohd`` runs) routes between the sessions connected to it.
    """
    if mode not in ("peer", "client", "router"):
        raise InputError(f"zenoh mode must be 'peer', 'client' or 'router', got {mode!r}")
    if mode == "client":
        listen = ()
    elif not listen:
        listen = DEFAULT_LISTEN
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

    def __init__(
        self,
        session: Any,
        name: str,
        domain_id: int = 0,
        namespace: str = "",
        distro: str = DEFAULT_DISTRO,
    ) -> None:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            raise InputError(f"not a valid ROS 2 node name: {name!r}")
        self.distro = check_distro(distro)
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

    def _token(self, kind: str, topic: str, msg_type: str, qos: QoS | None) -> str:
        """Declare an entity's liveliness token; its key (whose hash is the GID)."""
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
            self.distro,
        )
        self._tokens.append(self.session.liveliness().declare_token(key))
        return key

    def publisher(self, topic: str, msg_type: str, qos: QoS | None = None) -> Publisher:
        """A publisher of ``msg_type`` on ``topic``."""
        token = self._token("MP", topic, msg_type, qos)
        key = topic_keyexpr(topic, msg_type, self.domain_id, distro=self.distro)
        pub = Publisher(self.session.declare_publisher(key), make_gid(token))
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

    def watch_publishers(self, topic: str, msg_type: str, callback: Any) -> None:
        """Call ``callback(key: str, node: str, alive: bool)`` as other sessions'
        publishers of ``topic`` appear (those already there too) and go, from their
        liveliness tokens; ``node`` is the publishing node's ``/namespace/name``."""
        zenoh = require_zenoh()
        pattern = publisher_tokens(self.domain_id, topic, msg_type)

        def on_sample(sample: Any) -> None:
            key = str(sample.key_expr)
            try:
                session, node = token_owner(key)
            except ValueError:
                return
            if session != self.session_id:
                callback(key, node, sample.kind == zenoh.SampleKind.PUT)

        watch = self.session.liveliness().declare_subscriber(pattern, on_sample, history=True)
        self._entities.append(watch)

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
