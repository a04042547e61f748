"""The ROS 2 wire format, in one place: message definitions and type hashes
(:mod:`.messages`), CDR (:mod:`.cdr`), camera frames out of image messages
(:mod:`.images`), default topic names (:mod:`.topics`) and ``rmw_zenoh``'s key
expressions, liveliness tokens and GIDs (:mod:`.zenoh_keys`).

The bag reader (:mod:`topo_nav.io.bags`), the live robot (:mod:`topo_nav.io.zenoh_robot`,
:mod:`topo_nav.io.zenoh_camera`), the simulated robot (:mod:`topo_nav.sim.serve`) and the
run log (:mod:`topo_nav.runlog`) all read and write ROS 2 through these modules. Pure
Python and numpy; opening a Zenoh session is :mod:`topo_nav.io.rmw_zenoh`'s.
"""

from .._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        ".messages": ("definition", "fields", "schema_text", "type_hash"),
        ".cdr": ("decode", "encode"),
        ".images": ("image_from_ros",),
        ".zenoh_keys": (
            "DISTROS",
            "Attachment",
            "QoS",
            "entity_token",
            "make_gid",
            "node_token",
            "topic_keyexpr",
        ),
    },
)
