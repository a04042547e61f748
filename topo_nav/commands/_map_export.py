"""``topo-nav map export``: the map for other tools (GraphML, tmap2, the Nav2 route graph,
rerun)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._json import dumps_json

#: ``map export --format``: :mod:`topo_nav.mapping.export` and, for rrd,
#: :mod:`topo_nav.runlog.map_rrd`.
EXPORT_FORMATS = ("graphml", "tmap2", "nav2", "geojson", "rrd")
#: ``map export --ros-distro``: the ROS 2 releases (tmap2 edges ``NavigateToPose``) and
#: ROS 1's last (``noetic``: ``move_base`` edges).
EXPORT_DISTROS = {"jazzy": 2, "rolling": 2, "humble": 2, "noetic": 1}


def register_export(sub: argparse._SubParsersAction) -> None:
    """Add ``map export``."""
    e = sub.add_parser(
        "export",
        help="write a map as GraphML, LCAS tmap2 YAML, a Nav2 route graph or a rerun .rrd",
        description="Export a map's graph and node poses for other tools: graphml (networkx, "
        "Gephi), tmap2 (LCAS topological_navigation, ROS 2 NavigateToPose edges; ROS 1 "
        "move_base with --ros-distro noetic), nav2 (the GeoJSON route graph the Nav2 Route "
        "Server loads; geojson is the same file) or rrd (rerun: graph, nodes, edges and "
        "keyframe thumbnails).",
    )
    e.add_argument("map", type=Path, metavar="MAP", help="map directory")
    e.add_argument("--format", required=True, choices=EXPORT_FORMATS, help="%(choices)s")
    e.add_argument(
        "--out",
        type=Path,
        metavar="FILE",
        help="file to write (default MAP.<format> beside MAP; MAP.geojson for nav2)",
    )
    e.add_argument(
        "--name", default=None, help="tmap2, nav2 and rrd: the map's name (its directory's)"
    )
    e.add_argument("--force", action="store_true", help="replace an earlier export at --out")
    e.add_argument("--frame", default=None, help="tmap2 and nav2: the map's TF frame (map)")
    e.add_argument(
        "--ros-distro",
        choices=tuple(EXPORT_DISTROS),
        default=None,
        help="tmap2: whose edges, a ROS 2 release's NavigateToPose (jazzy) or noetic's move_base",
    )
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=run_export)


def export_bytes(
    m: Any, fmt: str, name: str, frame: str = "map", ros_distro: str = "jazzy"
) -> bytes:
    """The file ``map export --format fmt`` writes for the map ``m``."""
    from ..mapping import export

    if fmt == "rrd":
        from ..runlog.map_rrd import map_rrd_bytes

        return map_rrd_bytes(m, name)
    if fmt == "graphml":
        return export.to_graphml(m).encode()
    if fmt == "tmap2":
        return export.to_tmap2(m, name, frame, ros=EXPORT_DISTROS[ros_distro]).encode()
    if fmt in ("nav2", "geojson"):
        return export.to_nav2(m, frame, name).encode()
    raise InputError(f"--format must be one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")


def export_kind(fmt: str) -> Any:
    """The :class:`~topo_nav.files.atomic.OutputKind` of ``map export --format fmt``: what
    ``--force`` may replace (an earlier export of that format, told by its first bytes)."""
    from ..files.atomic import OutputKind

    tests = {
        "rrd": lambda h: h.startswith(b"RRF"),
        "graphml": lambda h: b"<graphml" in h[:4096],
        "tmap2": lambda h: h.startswith(b"meta:") and b"\nnodes:" in h and b"\nmetric_map:" in h,
        "geojson": lambda h: h.lstrip().startswith(b"{") and b'"FeatureCollection"' in h[:4096],
    }
    tests["nav2"] = tests["geojson"]
    sniff = tests.get(fmt, lambda h: False)
    return OutputKind(f"{fmt} export", sniff)


def write_atomic(path: Path, data: bytes, flag: str = "--out") -> None:
    """Write ``data`` to ``path`` through a temporary file beside it and one rename."""
    from ..files.atomic import atomic_file

    if path.is_dir():
        raise InputError(f"{flag} {path} is a directory; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(path, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise InputError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None


def run_export(args: argparse.Namespace) -> int:
    """Run ``map export``."""
    import re

    from ..files.atomic import check_output
    from ..mapping.store import load_map

    for flag, value, formats in (
        ("--ros-distro", args.ros_distro, ("tmap2",)),
        ("--frame", args.frame, ("tmap2", "nav2", "geojson")),
        ("--name", args.name, ("tmap2", "nav2", "geojson", "rrd")),
    ):
        if value is not None and args.format not in formats:
            raise InputError(f"{flag} goes with --format {' or '.join(formats)}, not {args.format}")
    frame = "map" if args.frame is None else args.frame
    m = load_map(args.map)
    name = args.name or re.sub(r"\W+", "_", args.map.resolve().name).strip("_") or "topo_nav"
    suffix = "geojson" if args.format == "nav2" else args.format  # what GeoJSON tools open
    out = args.out or args.map.resolve().with_name(f"{args.map.resolve().name}.{suffix}")
    check_output(out, "--out", export_kind(args.format), force=args.force, inputs=[args.map])
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_/]*", frame):
        raise InputError(f"--frame must be a TF frame name, got {frame!r}")
    data = export_bytes(m, args.format, name, frame, args.ros_distro or "jazzy")
    write_atomic(out, data)
    result = {
        "map": str(args.map),
        "format": args.format,
        "out": str(out),
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "bytes": len(data),
    }
    if args.json:
        print(dumps_json(result))
    else:
        print(
            f"map {result['map']}: {result['nodes']} nodes, {result['edges']} edges -> "
            f"{result['out']} ({args.format}, {len(data) / 1e3:.1f} kB)"
        )
    return 0
