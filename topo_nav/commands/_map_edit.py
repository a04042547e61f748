"""``topo-nav map merge|label|edit``: join maps taught apart, name places, remove or
block nodes and edges. Each loads the map(s), changes them in memory, rebuilds the
place index where the nodes changed, and saves with the crash-safe ``save_map``: bad
input is refused before anything is written, and the map on disk is the old one
whole until the new one is."""

from __future__ import annotations

import argparse
import collections
import os
from pathlib import Path
from typing import Any

from ..errors import InputError
from ._json import dumps_json


def register_edits(sub: argparse._SubParsersAction) -> None:
    """Add ``map merge``, ``map label`` and ``map edit``."""
    from ..runlog import add_log_arguments

    g = sub.add_parser(
        "merge",
        help="join maps taught apart where they overlap (verified loop closures)",
        description="One map from several: their nodes and edges, joined by the loop "
        "closures the map builder verifies (appearance, then geometry; node poses too "
        "where the maps share a frame). The first map's node ids are kept; the others' "
        "nodes are renumbered and keep their map and id as source_map and source_node. "
        "Maps of different cameras or feature kinds are refused; maps that do not overlap "
        "are refused unless --allow-disjoint.",
    )
    g.add_argument("maps", nargs="+", type=Path, metavar="MAP", help="map directories (2 or more)")
    g.add_argument("--out", required=True, type=Path, metavar="DIR", help="map directory to write")
    g.add_argument("--force", action="store_true", help="replace the map at --out if there is one")
    g.add_argument("--allow-disjoint", action="store_true", help="merge even maps no closure joins")
    g.add_argument(
        "--pose-radius",
        type=float,
        default=1.0,
        metavar="M",
        help="where the maps' poses share a frame, also try nodes this close (metres, 1.0; "
        "0: appearance only)",
    )
    g.add_argument("--keyframes", action="store_true", help="also write keyframes/<id>.jpg")
    g.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_arguments(g)
    g.set_defaults(func=run_merge)

    lab = sub.add_parser(
        "label",
        help="give a node a place name (or --remove it)",
        description="Store a place name on a node (node attribute 'name'); follow --goal "
        "and --start take it wherever they take a node id.",
    )
    lab.add_argument("map", type=Path, metavar="MAP", help="map directory (changed in place)")
    lab.add_argument("node", metavar="NODE", help="node id (or its current place name)")
    lab.add_argument("name", nargs="?", metavar="NAME", help="the place name")
    lab.add_argument("--remove", action="store_true", help="remove the node's name")
    lab.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_arguments(lab, opt_in=True)
    lab.set_defaults(func=run_label)

    e = sub.add_parser(
        "edit",
        help="remove nodes or edges, block or unblock edges, set the localiser's threshold",
        description="Change a map in place. A blocked edge (edge attribute 'blocked') stays "
        "in the map but no route is planned over it until it is unblocked. Removing nodes "
        "rebuilds the place index. Each flag but --min-inliers may be given more than "
        "once; nodes may be given by id or place name.",
    )
    e.add_argument("map", type=Path, metavar="MAP", help="map directory (changed in place)")
    for flag, metavar, what in (
        ("--remove-node", "N", "remove node N and its edges"),
        ("--remove-edge", "A,B", "remove the edge between A and B"),
        ("--block-edge", "A,B", "keep the edge A-B but plan no route over it"),
        ("--unblock-edge", "A,B", "open a blocked edge again"),
    ):
        e.add_argument(flag, action="append", default=[], metavar=metavar, help=what)
    e.add_argument(
        "--min-inliers",
        type=int,
        metavar="N",
        help="verified inliers a place candidate needs: localise's 'in the map', follow's "
        "relocalisation and the loop closures a merge or --extend adds (the map's own "
        "setting, 20 when built, shown by map info; choose it on images of places the map "
        "holds and of places it does not)",
    )
    e.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_arguments(e, opt_in=True)
    e.set_defaults(func=run_edit)


def label_lines(info: dict[str, Any]) -> list[str]:
    """``map info`` lines on place names, the maps nodes came from and blocked edges."""
    names = info["place_names"]
    shown = ", ".join(f"{n} {name}" for n, name in names.items())
    lines = [f"places       {len(names)} named" + (f": {shown}" if names else "")]
    if info["node_maps"]:
        counts = collections.Counter(info["node_maps"].values())
        lines.append(
            "from maps    " + ", ".join(f"{label} ({k} nodes)" for label, k in counts.items())
        )
    blocked = info["blocked_edges"]
    if blocked:
        lines.append(f"blocked      {len(blocked)}: " + ", ".join(f"{a}-{b}" for a, b in blocked))
    return lines


def _save_in_place(m: Any, path: Path) -> None:
    """Save ``m`` over the map ``path``, keeping its keyframe images if it had them."""
    from ..mapping.store import data_dir, save_map

    keyframes = (data_dir(path) / "keyframes").is_dir()
    save_map(m, path, keyframes=keyframes, overwrite=True)


def _print(result: dict[str, Any], as_json: bool, text: str) -> int:
    print(dumps_json(result) if as_json else text)
    return 0


def _log_change(observer: Any, m: Any, kind: str, text: str, data: dict[str, Any]) -> None:
    """Report a map change to the run log: an event, then the graph."""
    from ..mapping.topomap import map_record
    from ..records import EventRecord

    observer(EventRecord(0.0, kind, text, data=data))
    observer(map_record(m))


def run_merge(args: argparse.Namespace) -> int:
    """Run ``map merge``."""
    from ..mapping.merge import MergeConfig, merge_maps
    from ..mapping.store import load_map, save_map
    from ..runlog import open_run_log
    from ._map_build import check_map_path

    if len(args.maps) < 2:
        raise InputError(f"map merge needs two maps or more, got {len(args.maps)}")
    seen: dict[str, Path] = {}
    for p in args.maps:  # one map twice would be joined to itself everywhere
        first = seen.setdefault(os.path.realpath(p), p)
        if first is not p:
            same = f"{p} is given twice" if str(p) == str(first) else f"{first} and {p} are one map"
            raise InputError(f"map merge: {same}; give each map once")
    check_map_path(args.out, args.force, inputs=args.maps)
    try:
        config = MergeConfig(pose_radius_m=args.pose_radius, allow_disjoint=args.allow_disjoint)
    except ValueError as exc:
        raise InputError(f"--pose-radius: {exc}") from None
    maps = [load_map(p) for p in args.maps]
    labels = [str(p) for p in args.maps]
    run_config = {"maps": labels, "out": str(args.out), "pose_radius_m": args.pose_radius}
    with open_run_log(args, "map merge", run_config, None) as observer:
        result = merge_maps(maps, labels, config, observer)
    save_map(result.map, args.out, keyframes=args.keyframes, overwrite=args.force)
    out = {"map": str(args.out), **result.to_json()}
    between = ", ".join(
        f"{c['maps'][0]} - {c['maps'][1]}: {c['closures']}" for c in out["merge_closures"]
    )
    text = (
        f"map {args.out}: {out['nodes']} nodes, {out['edges']} edges from {len(labels)} maps; "
        f"loop closures between them: {between or 'none'}"
        + ("" if out["joined"] else " (the maps are not all joined: --allow-disjoint)")
    )
    return _print(out, args.json, text)


def run_label(args: argparse.Namespace) -> int:
    """Run ``map label``."""
    from ..mapping.store import load_map
    from ..mapping.topomap import check_place_name
    from ..runlog import open_run_log

    if args.remove == (args.name is not None):
        raise InputError("map label takes NODE NAME, or NODE --remove")
    if args.name is not None:
        check_place_name(args.name)
    m = load_map(args.map)
    node = m.resolve_node(args.node, "node")
    before = m.name(node)
    if args.remove and before is None:
        raise InputError(f"node {node!r} has no place name to remove")
    m.set_name(node, None if args.remove else args.name)
    config = {"map": str(args.map), "node": node, "name": args.name, "remove": args.remove}
    with open_run_log(args, "map label", config, None) as observer:
        _save_in_place(m, args.map)
        what = f"removed name {before!r}" if args.remove else f"named {args.name!r}"
        _log_change(observer, m, "info", f"node {node}: {what}", {"node": node, "name": args.name})
    result = {"map": str(args.map), "node": node, "name": m.name(node), "previous": before}
    return _print(result, args.json, f"map {args.map}: node {node} {what}")


def _pairs(m: Any, texts: list[str], flag: str) -> list[tuple[str, str]]:
    """``A,B`` arguments as edges of ``m`` (ends by id or place name)."""
    out = []
    for text in texts:
        ends = text.split(",")
        if len(ends) != 2 or not all(e.strip() for e in ends):
            raise InputError(f"{flag} takes A,B (two node ids or names), got {text!r}")
        a, b = (m.resolve_node(e.strip(), f"{flag} node") for e in ends)
        if not m.graph.has_edge(a, b):
            raise InputError(f"{flag} {text}: the map has no edge {a}-{b}")
        out.append((a, b))
    return out


def _with_min_inliers(m: Any, n: int) -> Any:
    """The map's localiser settings with ``min_inliers`` ``n`` (``--min-inliers``)."""
    import dataclasses

    if m.camera is None:
        raise InputError(
            "--min-inliers: this map has no camera; it localises by appearance alone "
            "(localise --sequence), with no inliers to count"
        )
    if m.localiser.verify_rule != "min-inliers":
        raise InputError(
            f"--min-inliers: this map verifies by {m.localiser.verify_rule!r}, not by a count"
        )
    try:
        return dataclasses.replace(m.localiser, min_inliers=n)
    except ValueError as exc:
        raise InputError(f"--min-inliers: {exc}") from None


def run_edit(args: argparse.Namespace) -> int:
    """Run ``map edit``."""
    from ..mapping.localise import ensure_index
    from ..mapping.store import load_map
    from ..runlog import open_run_log

    actions = (args.remove_node, args.remove_edge, args.block_edge, args.unblock_edge)
    if not any(actions) and args.min_inliers is None:
        raise InputError(
            "map edit needs --remove-node, --remove-edge, --block-edge, --unblock-edge "
            "or --min-inliers"
        )
    m = load_map(args.map)
    if args.min_inliers is not None:
        m.localiser = _with_min_inliers(m, args.min_inliers)
    unblock = _pairs(m, args.unblock_edge, "--unblock-edge")
    block = _pairs(m, args.block_edge, "--block-edge")
    cut = _pairs(m, args.remove_edge, "--remove-edge")
    drop = [m.resolve_node(n, "--remove-node node") for n in args.remove_node]
    if len(set(drop)) == len(m):
        raise InputError("map edit would remove every node of the map")
    for a, b in unblock:
        m.set_blocked(a, b, False)
    for a, b in block:
        m.set_blocked(a, b, True)
    for a, b in cut:
        m.remove_edge(a, b)
    for n in dict.fromkeys(drop):
        m.remove_node(n)
    if drop:
        m.index = ensure_index(m)  # the index of the nodes left
    import networkx as nx

    changes = {
        "removed_nodes": list(dict.fromkeys(drop)),
        "removed_edges": [list(e) for e in cut],
        "blocked": [list(e) for e in block],
        "unblocked": [list(e) for e in unblock],
        "min_inliers": args.min_inliers,
    }
    config = {"map": str(args.map), **changes}
    with open_run_log(args, "map edit", config, None) as observer:
        _save_in_place(m, args.map)
        _log_change(observer, m, "info", f"map edit: {changes}", changes)
    result = {
        "map": str(args.map),
        **changes,
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "blocked_edges": [list(e) for e in m.blocked_edges()],
        "parts": nx.number_connected_components(m.graph),
    }
    text = (
        f"map {args.map}: {result['nodes']} nodes, {result['edges']} edges, "
        f"{len(result['blocked_edges'])} blocked"
        + (f"; the graph is now in {result['parts']} parts" if result["parts"] > 1 else "")
        + (f"; localise needs {args.min_inliers} inliers" if args.min_inliers is not None else "")
    )
    return _print(result, args.json, text)
