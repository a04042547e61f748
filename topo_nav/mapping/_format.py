"""The map directory on disk: :func:`save_map` and :func:`load_map` (``docs/map-format.md``).

A map is a directory (format 3)::

    map.json               format name and version, camera, vision and localiser
                           settings, provenance, the graph as node-link data, and
                           "data": the name of the live generation below
    data-<pid>-<token>/    the generation: snapshots.npz (every node's keypoints,
                           bearings, descriptors and thumbnail, with per-node offsets;
                           loads with allow_pickle=False), experiences.npz (the
                           learned snapshots, laid out alike; optional), index.npz (the
                           place index, optional), keyframes/ (one JPEG per node,
                           optional)

Saving writes a new generation beside the live one, fsyncs it, and switches
``map.json`` to it with one ``os.replace`` (:mod:`._mapdir`), so a process killed at
any moment leaves the old map or the new one, complete; a save never writes over a
directory that is not a map, nor over a map unless asked to. Loading checks every
field's type, shape, range and finiteness once (:mod:`._mapcheck`), and a bad file
gets a one-line :class:`InputError` naming the file and the field. Format 1 and 2
maps (the files directly in the directory; version 1 with the vision settings under
``"features"`` and the localiser's under ``meta["localiser"]``, no node origins) still
load; saving over one writes format 3.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..errors import InputError
from ..vision.camera import Camera, camera_from_dict, camera_to_dict
from ..vision.features import (
    DESCRIPTOR_DTYPE,
    DESCRIPTOR_SIZE,
    kind_of_descriptors,
    same_family,
)
from ..vision.matching import VisionConfig
from . import _mapcheck as chk
from . import _mapdir
from .localise import LocaliserConfig, PlaceIndex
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


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays turned into plain Python values."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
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


def _graph_json(m: TopoMap) -> dict[str, Any]:
    g = nx.Graph()
    for n, d in m.graph.nodes(data=True):
        snap = d["snapshot"]
        pose = None if snap.pose is None else [float(v) for v in snap.pose]
        extra = {"experiences": len(d["experiences"])} if d.get("experiences") else {}
        extra.update({k: d[k] for k in NODE_LABELS if d.get(k) is not None})
        g.add_node(n, features=len(snap), pose=pose, image=d["image"], stamp=d["stamp"], **extra)
    for a, b, data in m.graph.edges(data=True):
        g.add_edge(a, b, **_plain(data))
    return _plain(nx.node_link_data(g, edges="edges"))


def _snapshot_arrays(m: TopoMap) -> dict[str, NDArray[Any]]:
    return _rows_arrays([(n, m.graph.nodes[n]["snapshot"]) for n in m.graph.nodes])


def _experience_arrays(m: TopoMap) -> dict[str, NDArray[Any]] | None:
    """The learned snapshots, one row per experience (a node's id once per experience,
    oldest first), or None when no node has one."""
    rows = [(n, s) for n, d in m.graph.nodes(data=True) for s in d.get("experiences", [])]
    return _rows_arrays(rows) if rows else None


def _rows_arrays(rows: list[tuple[str, Snapshot]]) -> dict[str, NDArray[Any]]:
    snaps = [s for _, s in rows]
    counts = np.array([len(s) for s in snaps], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if snaps:
        dtypes = {s.descriptors.dtype for s in snaps}
        widths = {s.descriptors.shape[1] for s in snaps}
        if len(dtypes) > 1 or len(widths) > 1:
            raise ValueError(
                f"all descriptors must share one dtype and width, got {dtypes}, {widths}"
            )
        desc = np.concatenate([s.descriptors for s in snaps])
        kp = np.concatenate([s.keypoints_px for s in snaps]).astype(np.float32)
        br = np.concatenate([s.bearings for s in snaps]).astype(np.float32)
    else:
        desc = np.zeros((0, 32), np.uint8)
        kp, br = np.zeros((0, 2), np.float32), np.zeros((0, 3), np.float32)
    thumbs = [s.thumbnail for s in snaps]
    shapes = np.array(
        [t.shape if t is not None else (0, 0, 0) for t in thumbs], dtype=np.int64
    ).reshape(-1, 3)
    flat = [t.reshape(-1) for t in thumbs if t is not None]
    data = np.concatenate(flat).astype(np.uint8) if flat else np.zeros(0, np.uint8)
    return {
        "node_ids": np.array([n for n, _ in rows], dtype=np.str_),
        "offsets": offsets,
        "keypoints_px": kp,
        "bearings": br,
        "descriptors": desc,
        "thumbnail_shapes": shapes,
        "thumbnail_data": data,
    }


def _write_npz(path: Path, arrays: dict[str, NDArray[Any]]) -> None:
    _mapdir.write_synced(path, lambda f: np.savez_compressed(f, **arrays))


def _write_keyframes(m: TopoMap, folder: Path) -> None:
    import cv2

    folder.mkdir()
    for n, snap in m.graph.nodes(data="snapshot"):
        if snap.thumbnail is not None:
            ok, buf = cv2.imencode(".jpg", snap.thumbnail)
            if ok:
                _mapdir.write_synced(folder / f"{n}.jpg", lambda f, b=buf: f.write(b.tobytes()))


def save_map(
    m: TopoMap, path: str | os.PathLike[str], keyframes: bool = False, *, overwrite: bool = False
) -> Path:
    """Write ``m`` to the map directory ``path``, crash-safely; returns the path.

    ``keyframes=True`` also writes each node's thumbnail as ``keyframes/<id>.jpg``.
    ``path`` may be absent, an empty directory or a map; replacing a map needs
    ``overwrite=True``. A directory holding anything else is refused
    (:class:`InputError`) and left as it is. A process killed during the save leaves
    the old map or the new one (the steps are :data:`._mapdir.SAVE_STEPS`).
    """
    root = Path(path)
    kind = _mapdir.target_kind(root)
    if kind == "map" and not overwrite:
        raise InputError(f"{root}: holds a map already (overwrite=True replaces it)")
    previous = _live_generation(root) if kind == "map" else None
    legacy = _legacy_files(root) if kind == "map" else []
    experiences = _experience_arrays(m)
    doc: dict[str, Any] = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "camera": None if m.camera is None else _plain(camera_to_dict(m.camera)),
        "vision": _plain(asdict(m.vision)),
        "localiser": _plain(asdict(m.localiser)),
        "meta": _plain(m.meta),
        "data": _mapdir.new_generation(),
        "index": None if m.index is None else {"file": "index.npz", "nodes": len(m.index.node_ids)},
        "graph": _graph_json(m),
    }
    if experiences is not None:
        doc["experiences"] = {"file": "experiences.npz", "count": len(experiences["node_ids"])}
    text = json.dumps(doc, indent=1, allow_nan=False) + "\n"  # fails here, before any write
    arrays = _snapshot_arrays(m)
    gen = _mapdir.begin(root, doc["data"])
    _mapdir.reached("generation-created")
    try:
        if legacy:  # what the old map.json named, for a save after a crash past the switch
            names = [str(f.relative_to(root)) for f in legacy]
            _mapdir.write_synced(gen / UPGRADED, lambda f: f.write(json.dumps(names).encode()))
        _write_npz(gen / "snapshots.npz", arrays)
        if experiences is not None:
            _write_npz(gen / "experiences.npz", experiences)
        _mapdir.reached("snapshots-written")
        if m.index is not None:
            _write_npz(gen / "index.npz", m.index.to_arrays())
        _mapdir.reached("index-written")
        if keyframes:
            _write_keyframes(m, gen / "keyframes")
        _mapdir.reached("keyframes-written")
        _mapdir.sync_tree(gen)
        _mapdir.fsync_dir(root)
        _mapdir.reached("generation-synced")
        _mapdir.commit(root, gen, text.encode("utf-8"))
    except BaseException:
        if _live_generation(root) != gen.name:  # never remove the generation just switched to
            _mapdir.remove(gen)
        raise
    finally:
        _mapdir.finish(gen)
    for p in legacy:  # the files the format 1 or 2 map.json named, unused once format 3
        _mapdir.remove(p)
    if legacy and (root / "keyframes").is_dir() and not any((root / "keyframes").iterdir()):
        (root / "keyframes").rmdir()
    _mapdir.reached("old-removed")
    live = _live_generation(root)
    mine = {previous or ""} | ({gen.name} if live != gen.name else set())
    _mapdir.remove_debris(root, live, mine)
    _mapdir.reached("debris-removed")
    return root


# -- the live generation, leniently (for saving and sizing) -------------------------------


def _document(root: Path) -> dict[str, Any] | None:
    try:
        doc = chk.parse_json((root / "map.json").read_bytes(), root / "map.json")
    except (OSError, InputError):
        return None
    return doc if isinstance(doc, dict) else None


def _live_generation(root: Path) -> str | None:
    """The generation ``root/map.json`` names, if it names one (no checks beyond that)."""
    doc = _document(root)
    name = None if doc is None else doc.get("data")
    return name if isinstance(name, str) and _mapdir.GENERATION.fullmatch(name) else None


def _legacy_files(root: Path) -> list[Path]:
    """The files of the format 1 or 2 map at ``root`` by its own ``map.json``: the
    snapshots, the index it names, and ``keyframes/<node>.jpg`` for its nodes (none for
    a format 3 map, whose files are all in its generation)."""
    doc = _document(root)
    gen = _live_generation(root)
    if gen:  # format 3: what an upgrade killed after its switch left to remove
        try:
            names = json.loads((root / gen / UPGRADED).read_bytes())
        except (OSError, ValueError):
            return []
        return [
            root / n
            for n in names
            if isinstance(n, str) and n in _legacy_names(doc) and (root / n).is_file()
        ]
    if doc is None or doc.get("version") not in (1, 2):
        return []
    files = [root / n for n in _legacy_names(doc)]
    return [f for f in files if f.is_file() and not f.is_symlink()]


def _legacy_names(doc: dict[str, Any] | None) -> list[str]:
    """The names (relative to the map directory) a format 1 or 2 ``map.json`` gives its
    files: ``snapshots.npz``, its index file, ``keyframes/<node>.jpg`` per node."""
    if doc is None:
        return []
    files = ["snapshots.npz"]
    index = doc.get("index")
    if isinstance(index, dict):
        name = index.get("file", "index.npz")
        if isinstance(name, str) and Path(name).name == name and name not in ("", ".", ".."):
            files.append(name)
    graph = doc.get("graph")
    nodes = graph.get("nodes") if isinstance(graph, dict) else None
    for node in nodes if isinstance(nodes, list) else []:
        if isinstance(node, dict) and isinstance(node.get("id"), int | str):
            files.append(f"keyframes/{node['id']}.jpg")
    return files


def data_dir(path: str | os.PathLike[str]) -> Path:
    """Where the map directory ``path`` keeps its arrays: the live generation (format 3),
    or the directory itself (formats 1 and 2, or when map.json names no generation)."""
    root = Path(path)
    gen = _live_generation(root)
    return root / gen if gen else root


def bytes_on_disk(path: str | os.PathLike[str]) -> int:
    """Total size in bytes of the live files of the map directory ``path``."""
    root = Path(path)
    gen = _live_generation(root)
    tops = [root / "map.json", *([root / gen] if gen else [root / n for n in LEGACY_FILES])]
    files = [t for t in tops if t.is_file()]
    files += [f for t in tops if t.is_dir() for f in t.rglob("*") if f.is_file()]
    return sum(f.stat().st_size for f in files)


# -- loading -----------------------------------------------------------------------------


def load_map(path: str | os.PathLike[str]) -> TopoMap:
    """Read the map directory ``path``; raises :class:`InputError` naming a bad file.

    A save that replaces the map while it is being read makes the reader start over
    (up to three times) with the new ``map.json``.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{root}: no such map directory")
    jpath = root / "map.json"
    for attempt in range(3):
        raw = _read_bytes(jpath)
        try:
            return _load(root, raw)
        except InputError:
            try:
                changed = jpath.read_bytes() != raw
            except OSError:
                changed = False
            if attempt == 2 or not changed:
                raise
    raise AssertionError("unreachable")


def _read_bytes(path: Path) -> bytes:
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


def _load(root: Path, raw: bytes) -> TopoMap:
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
