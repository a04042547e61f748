"""Reading a map directory, every field checked once (:mod:`._mapcheck`): the half of
:mod:`.store` that :func:`~topo_nav.mapping.store.load_map` runs, and the format's
constants both halves share."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..errors import InputError
from ..vision.camera import Camera, camera_from_dict
from ..vision.features import (
    DESCRIPTOR_DTYPE,
    DESCRIPTOR_SIZE,
    kind_of_descriptors,
    same_family,
)
from ..vision.matching import VisionConfig
from . import _mapcheck as chk
from . import _mapdir
from .place_index import LocaliserConfig, PlaceIndex
from .topomap import EDGE_KINDS, TopoMap

FORMAT_NAME = "topo_nav.map"
FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
#: In a generation that upgraded a format 1 or 2 map: the old map's files (JSON list).
UPGRADED = ".topo_nav-upgraded"
#: Files a format 1 or 2 map may keep directly in its directory (its map.json says which).
LEGACY_FILES = ("snapshots.npz", "index.npz", "keyframes")
#: Optional string attributes of a node, saved as they are: its place name, and the map
#: and node id it came from when maps were merged.
NODE_LABELS = ("name", "source_map", "source_node")


def plain_json(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into plain Python values."""
    if isinstance(value, dict):
        return {str(k): plain_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain_json(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def vision_from_json(d: Any, path: Path) -> VisionConfig:
    """The :class:`VisionConfig` of ``map.json``'s ``"vision"`` object (defaults where absent);
    :class:`InputError` naming ``path`` and the field when a value has the wrong type."""
    return chk.settings(VisionConfig, d, Path(path), "vision")


def localiser_from_json(d: Any, path: Path) -> LocaliserConfig:
    """The :class:`LocaliserConfig` of ``map.json``'s ``"localiser"`` object."""
    return chk.settings(LocaliserConfig, d, Path(path), "localiser")


# -- saving ------------------------------------------------------------------------------


def read_header_bytes(path: Path) -> bytes:
    if not path.is_file():
        raise InputError(f"{path}: missing (not a topo_nav map directory?)")
    size = path.stat().st_size
    if size > chk.MAX_JSON_BYTES:
        raise InputError(f"{path}: {size} bytes, more than the {chk.MAX_JSON_BYTES} a map reads")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc})") from None


def _header(raw: bytes, jpath: Path) -> dict[str, Any]:
    doc = chk.parse_json(raw, jpath)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"{jpath}: not a topo_nav map (format {got!r}, expected {FORMAT_NAME!r})")
    version = doc.get("version")
    if type(version) is not int or version not in READABLE_VERSIONS:  # True == 1 in Python
        raise InputError(
            f"{jpath}: unsupported map version {chk.show(version)} "
            f"(expected one of {READABLE_VERSIONS})"
        )
    for key in ("camera", "features" if version == 1 else "vision", "graph"):
        if key not in doc:
            raise InputError(f"{jpath}: field {key!r} is missing")
    return doc


def _inside(base: Path, name: Any, root: Path, jpath: Path, field: str) -> Path:
    """``base / name`` for a file name from map.json that must stay inside ``root``."""
    good = isinstance(name, str) and name and not os.path.isabs(name) and "\\" not in name
    if good:
        target = (base / name).resolve()
        good = target.is_relative_to(root.resolve())
    if not good:
        chk.fail(jpath, field, "a file name inside the map directory", name)
    return base / name


def _data_dir(root: Path, doc: dict[str, Any], jpath: Path) -> Path:
    if doc["version"] < 3:
        return root
    name = doc.get("data")
    if not isinstance(name, str) or not _mapdir.GENERATION.fullmatch(name):
        chk.fail(jpath, "data", 'the name of a generation "data-<pid>-<token>"', name)
    gen = root / name
    if not gen.is_dir() or gen.is_symlink():
        raise InputError(f"{gen}: missing (map.json names it as the map's data)")
    return gen


def load_map_dir(root: Path, raw: bytes) -> TopoMap:
    jpath = root / "map.json"
    doc = _header(raw, jpath)
    data = _data_dir(root, doc, jpath)
    meta = doc.get("meta")
    meta = {} if meta is None else dict(chk.obj(meta, jpath, "meta"))
    if doc["version"] == 1:  # settings moved out of "features" and meta in version 2
        vision = chk.settings(VisionConfig, doc["features"], jpath, "features")
        old = meta.pop("localiser", {})
        localiser = chk.settings(LocaliserConfig, old, jpath, "meta.localiser")
    else:
        vision = vision_from_json(doc["vision"], jpath)
        localiser = localiser_from_json(doc.get("localiser", {}), jpath)
    camera = _camera(doc["camera"], jpath)
    nodes, edges = _graph(doc["graph"], jpath)
    npath = data / "snapshots.npz"
    snaps = _snapshots(_read_npz(npath), npath, vision, nodes)
    m = TopoMap(camera=camera, vision=vision, localiser=localiser, meta=meta)
    for n, (_, _, image, stamp) in nodes.items():
        m.add_node(n, snaps[n], image, stamp)
    learned = _experiences(doc, data, root, jpath, vision, nodes)
    for n, snap in learned:
        m.graph.nodes[n]["experiences"].append(snap)
    counts = _learned_counts(doc["graph"], jpath)
    for n in nodes:
        if len(m.graph.nodes[n]["experiences"]) != counts.get(n, 0):
            raise InputError(
                f"{jpath}: node {n!r} has {len(m.graph.nodes[n]['experiences'])} learned "
                f"experiences on disk, map.json says {counts.get(n, 0)}"
            )
    for (a, b), (kind, length, matches, inliers) in edges.items():
        m.add_edge(a, b, kind=kind, length=length, matches=matches, inliers=inliers)
    _labels_and_blocks(m, doc["graph"], jpath)
    index = doc.get("index")
    if index is not None:
        chk.obj(index, jpath, "index")
        ipath = _inside(data, index.get("file", "index.npz"), root, jpath, "index.file")
        if "nodes" in index:
            chk.integer(index["nodes"], jpath, "index.nodes", lo=0)
        arrays = _read_npz(ipath)
        desc = next((s.descriptors for s in snaps.values()), np.zeros((0, 32), np.uint8))
        code_bytes = desc.shape[1] if desc.dtype == np.uint8 else -(-desc.shape[1] // 8)
        chk.index_arrays(arrays, ipath, code_bytes)
        try:
            m.index = PlaceIndex.from_arrays(arrays)
        except ValueError as exc:
            raise InputError(f"{ipath}: not a place index ({exc})") from None
    return m


def _experiences(
    doc: dict[str, Any],
    data: Path,
    root: Path,
    jpath: Path,
    vision: VisionConfig,
    nodes: dict[str, Node],
) -> list[tuple[str, Snapshot]]:
    """The learned snapshots ``(node, snapshot)`` of ``experiences.npz`` (none when
    map.json names no such file: maps saved before experiences existed)."""
    ref = doc.get("experiences")
    if ref is None:
        return []
    chk.obj(ref, jpath, "experiences")
    epath = _inside(data, ref.get("file", "experiences.npz"), root, jpath, "experiences.file")
    rows = _rows(_read_npz(epath), epath, vision, unique=False)
    if "count" in ref and chk.integer(ref["count"], jpath, "experiences.count", lo=0) != len(rows):
        raise InputError(f"{epath}: holds {len(rows)} experiences, map.json says {ref['count']}")
    out = []
    for n, kp, br, desc, thumb in rows:
        if n not in nodes:
            raise InputError(f"{epath}: node_ids: {n!r} is not a node of map.json")
        out.append((n, Snapshot(kp, br, desc, thumb, nodes[n][1])))
    return out


def _learned_counts(g: dict[str, Any], jpath: Path) -> dict[str, int]:
    """Node -> learned experiences that map.json's graph says it has."""
    out = {}
    for i, d in enumerate(g["nodes"]):
        if d.get("experiences") is not None:
            out[d["id"]] = chk.integer(
                d["experiences"], jpath, f"graph.nodes[{i}].experiences", lo=0
            )
    return out


def _labels_and_blocks(m: TopoMap, g: dict[str, Any], jpath: Path) -> None:
    """Put map.json's node labels (:data:`NODE_LABELS`) and ``blocked`` edge marks on
    ``m``, each checked; a place name on two nodes is refused."""
    for i, d in enumerate(g["nodes"]):
        for key in NODE_LABELS:
            if d.get(key) is not None:
                value = chk.string(d[key], jpath, f"graph.nodes[{i}].{key}", nonempty=True)
                if key != "name":
                    m.graph.nodes[d["id"]][key] = value
        if d.get("name") is not None:
            try:
                m.set_name(d["id"], d["name"])
            except InputError as exc:
                raise InputError(f"{jpath}: graph.nodes[{i}].name: {exc}") from None
    for i, d in enumerate(g["edges"]):
        if d.get("blocked") is not None:
            if chk.boolean(d["blocked"], jpath, f"graph.edges[{i}].blocked"):
                m.set_blocked(d["source"], d["target"])


def _camera(d: Any, jpath: Path) -> Camera | None:
    if d is None:
        return None
    if not isinstance(d, dict) or "model" not in d:
        chk.fail(jpath, "camera", 'null or a camera object with a "model"', d)
    for key in ("width", "height"):
        if key in d:
            chk.integer(d[key], jpath, f"camera.{key}", lo=1)
    try:
        return camera_from_dict(d)
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{jpath}: camera is not valid ({' '.join(str(exc).split())})") from None


Pose = tuple[float, float, float, float]
Node = tuple[int | None, Pose | None, str, float | None]  # features, pose, image, stamp
Edge = tuple[str, float | None, int, int]  # kind, length, matches, inliers


def _graph(g: Any, jpath: Path) -> tuple[dict[str, Node], dict[tuple[str, str], Edge]]:
    """The nodes and edges of map.json's ``graph``, every field checked."""
    chk.obj(g, jpath, "graph")
    for key in ("directed", "multigraph"):
        if g.get(key, False) is not False:
            chk.fail(jpath, f"graph.{key}", "false", g[key])
    nodes: dict[str, Node] = {}
    for i, d in enumerate(chk.array(g.get("nodes"), jpath, "graph.nodes")):
        where = f"graph.nodes[{i}]"
        chk.obj(d, jpath, where)
        n = chk.string(d.get("id"), jpath, f"{where}.id", nonempty=True)
        if n in nodes:
            raise InputError(f"{jpath}: {where}.id: node {n!r} appears twice")
        feats = d.get("features")
        if feats is not None:
            chk.integer(feats, jpath, f"{where}.features", lo=0)
        pose = chk.pose(d.get("pose"), jpath, f"{where}.pose")
        image = d.get("image")
        image = "" if image is None else chk.string(image, jpath, f"{where}.image")
        stamp = d.get("stamp")
        stamp = None if stamp is None else chk.number(stamp, jpath, f"{where}.stamp")
        nodes[n] = (feats, pose, image, stamp)
    edges: dict[tuple[str, str], Edge] = {}
    for i, d in enumerate(chk.array(g.get("edges"), jpath, "graph.edges")):
        where = f"graph.edges[{i}]"
        chk.obj(d, jpath, where)
        ends = []
        for key in ("source", "target"):
            v = d.get(key)
            if not isinstance(v, str) or v not in nodes:
                chk.fail(jpath, f"{where}.{key}", "the id of a node in graph.nodes", v)
            ends.append(v)
        a, b = ends
        if a == b:
            chk.fail(jpath, where, "two different nodes", f"{a} -- {b}")
        if (a, b) in edges or (b, a) in edges:
            raise InputError(f"{jpath}: {where}: edge {a} -- {b} appears twice")
        kind = d.get("kind")
        if kind not in EDGE_KINDS:
            chk.fail(jpath, f"{where}.kind", " or ".join(f'"{k}"' for k in EDGE_KINDS), kind)
        length = d.get("length")
        length = None if length is None else chk.number(length, jpath, f"{where}.length", lo=0)
        matches = chk.integer(d.get("matches", 0), jpath, f"{where}.matches", lo=0)
        inliers = chk.integer(d.get("inliers", 0), jpath, f"{where}.inliers", lo=0)
        edges[(a, b)] = (kind, length, matches, inliers)
    return nodes, edges


def _read_npz(path: Path) -> dict[str, NDArray[Any]]:
    if not path.is_file():
        raise InputError(f"{path}: missing")
    try:
        with zipfile.ZipFile(path) as zf:
            chk.npz_sizes_ok({i.filename: i.file_size for i in zf.infolist()}, path)
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except InputError:
        raise
    except MemoryError:
        raise
    except Exception as exc:  # zip, zlib and .npy header errors of a damaged file
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise InputError(f"{path}: unreadable or truncated ({text})") from None


Row = tuple[str, NDArray[np.float64], NDArray[np.float64], NDArray[Any], NDArray[np.uint8] | None]


def _rows(a: dict[str, NDArray[Any]], npath: Path, vision: VisionConfig, unique: bool) -> list[Row]:
    """The ``(node, keypoints, bearings, descriptors, thumbnail)`` rows of a
    ``snapshots.npz`` layout, each array checked; node ids distinct if ``unique``."""
    raw = chk.arr(a, "node_ids", npath, "U", (None,))
    if unique:
        ids = chk.unique_ids(raw, "node_ids", npath)
    else:
        ids = [str(v) for v in raw.tolist()]
        if any(not v for v in ids):
            raise InputError(f"{npath}: node_ids: node ids must be non-empty strings")
    n = len(ids)
    off = chk.arr(a, "offsets", npath, "iu", (n + 1,))
    chk.offsets(off, "offsets", npath)
    total = int(off[-1])
    kp = chk.arr(a, "keypoints_px", npath, "f", (total, 2))
    chk.finite(kp, "keypoints_px", npath)
    br = chk.arr(a, "bearings", npath, "f", (total, 3))
    chk.unit_rows(br, "bearings", npath)
    detector = vision.features.detector
    floats = np.dtype(DESCRIPTOR_DTYPE[detector]).kind == "f"
    width = DESCRIPTOR_SIZE[detector]
    stored = kind_of_descriptors(a["descriptors"]) if "descriptors" in a else None
    if stored is not None and not same_family(stored, detector):
        raise InputError(
            f"{npath}: descriptors: the snapshots hold {stored} features but map.json says "
            f"the map was built with {detector} features; a map's features are of one kind"
        )
    desc = chk.arr(a, "descriptors", npath, "f" if floats else "u1", (total, width))
    if floats:
        chk.finite(desc, "descriptors", npath)
    shapes = chk.arr(a, "thumbnail_shapes", npath, "iu", (n, 3))
    none, some = np.all(shapes == 0, axis=1), np.all(shapes > 0, axis=1) & (shapes[:, 2] == 3)
    if not np.all(none | some) or (shapes.size and int(shapes.max()) > chk.MAX_THUMB_SIDE):
        i = int(np.flatnonzero(~(none | some) | np.any(shapes > chk.MAX_THUMB_SIDE, axis=1))[0])
        raise InputError(
            f"{npath}: thumbnail_shapes: row {i}: expected (0, 0, 0) or (h, w, 3) with sides "
            f"of at most {chk.MAX_THUMB_SIDE}, got {tuple(int(v) for v in shapes[i])}"
        )
    sizes = np.prod(shapes, axis=1)
    tdata = chk.arr(a, "thumbnail_data", npath, "u1", (int(sizes.sum()),))
    toff = np.concatenate([[0], np.cumsum(sizes)])
    out: list[Row] = []
    for i, node in enumerate(ids):
        s, e = int(off[i]), int(off[i + 1])
        thumb = None
        if sizes[i] > 0:
            thumb = tdata[toff[i] : toff[i + 1]].reshape(tuple(int(v) for v in shapes[i]))
        out.append((node, kp[s:e].astype(np.float64), br[s:e].astype(np.float64), desc[s:e], thumb))
    return out


def _snapshots(
    a: dict[str, NDArray[Any]], npath: Path, vision: VisionConfig, nodes: dict[str, Node]
) -> dict[str, Snapshot]:
    """Every node's snapshot from ``snapshots.npz``'s arrays, each array checked."""
    rows = _rows(a, npath, vision, unique=True)
    if {r[0] for r in rows} != set(nodes):
        raise InputError(
            f"{npath}: holds nodes that differ from map.json's ({len(rows)} vs {len(nodes)})"
        )
    out: dict[str, Snapshot] = {}
    for node, kp, br, desc, thumb in rows:
        feats = nodes[node][0]
        if feats is not None and feats != len(kp):
            raise InputError(
                f"{npath}: node {node!r} has {len(kp)} features, map.json says {feats}"
            )
        out[node] = Snapshot(kp, br, desc, thumb, nodes[node][1])
    return out
