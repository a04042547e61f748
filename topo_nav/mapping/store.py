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
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..errors import InputError
from ..vision.camera import camera_to_dict
from . import _mapcheck as chk
from . import _mapdir
from ._load import (
    FORMAT_NAME,
    FORMAT_VERSION,
    LEGACY_FILES,
    NODE_LABELS,
    UPGRADED,
    load_map_dir,
    plain_json,
    read_header_bytes,
)
from ._mapdir import target_kind
from .topomap import TopoMap

__all__ = [
    "FORMAT_VERSION",
    "bytes_on_disk",
    "data_dir",
    "load_map",
    "save_map",
    "target_kind",
]


def _graph_json(m: TopoMap) -> dict[str, Any]:
    g = nx.Graph()
    for n, d in m.graph.nodes(data=True):
        snap = d["snapshot"]
        pose = None if snap.pose is None else [float(v) for v in snap.pose]
        extra = {"experiences": len(d["experiences"])} if d.get("experiences") else {}
        extra.update({k: d[k] for k in NODE_LABELS if d.get(k) is not None})
        g.add_node(n, features=len(snap), pose=pose, image=d["image"], stamp=d["stamp"], **extra)
    for a, b, data in m.graph.edges(data=True):
        g.add_edge(a, b, **plain_json(data))
    return plain_json(nx.node_link_data(g, edges="edges"))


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
        "camera": None if m.camera is None else plain_json(camera_to_dict(m.camera)),
        # how a run uses its cores is the run's (the features do not depend on it)
        "vision": plain_json(
            asdict(replace(m.vision, features=replace(m.vision.features, threads=1)))
        ),
        "localiser": plain_json(asdict(m.localiser)),
        "meta": plain_json(m.meta),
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
        raw = read_header_bytes(jpath)
        try:
            return load_map_dir(root, raw)
        except InputError:
            try:
                changed = jpath.read_bytes() != raw
            except OSError:
                changed = False
            if attempt == 2 or not changed:
                raise
    raise AssertionError("unreachable")
