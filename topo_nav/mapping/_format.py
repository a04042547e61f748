"""The map directory on disk: :func:`save_map` and :func:`load_map` (``docs/map-format.md``).

A map is a directory::

    map.json        format name and version, camera, vision and localiser settings,
                    provenance, and the graph as node-link data (node and edge
                    attributes, plain JSON values)
    snapshots.npz   every node's keypoints and bearings (float32), descriptors and
                    thumbnail, concatenated with per-node offsets; loads with
                    allow_pickle=False
    index.npz       the place index, when one was built (optional)
    keyframes/      one JPEG per node, for people (optional)

Saving writes a temporary directory beside the target, then renames it over, so a
crash never leaves a half-written map. Loading checks the format name, the version
and every array's shape, and a bad file gets a one-line :class:`InputError` that names
the file and the problem. Version 1 maps (vision settings under ``"features"``, the
localiser's under ``meta["localiser"]``, no node origins) still load.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from ..core.snapshot import Snapshot
from ..errors import InputError
from ..vision.camera import camera_from_dict, camera_to_dict
from ..vision.features import FeatureConfig
from ..vision.matching import VisionConfig
from .holistic import HolisticConfig
from .localise import LocaliserConfig, PlaceIndex
from .sequence import SequenceConfig
from .topomap import EDGE_KINDS, TopoMap

FORMAT_NAME = "topo_nav.map"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)


def bytes_on_disk(path: str | os.PathLike[str]) -> int:
    """Total size in bytes of the files of the map directory ``path``."""
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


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


def _fields(cls: type, d: Any, path: Path, key: str) -> dict[str, Any]:
    """The entries of ``d`` that name fields of the dataclass ``cls`` (others are dropped,
    so a map written before a field was removed still loads)."""
    if not isinstance(d, dict):
        raise InputError(f"{path}: {key} must be an object, got {type(d).__name__}")
    known = {f.name for f in fields(cls)}
    return {k: v for k, v in d.items() if k in known}


def vision_from_json(d: Any, path: Path) -> VisionConfig:
    """The :class:`VisionConfig` of ``map.json``'s ``"vision"`` object (defaults where absent)."""
    try:
        kw = _fields(VisionConfig, d, path, "vision")
        kw["features"] = FeatureConfig(
            **_fields(FeatureConfig, kw.get("features", {}), path, "vision.features")
        )
        return VisionConfig(**kw)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: vision settings are not valid ({exc})") from None


def localiser_from_json(d: Any, path: Path) -> LocaliserConfig:
    """The :class:`LocaliserConfig` of ``map.json``'s ``"localiser"`` object."""
    try:
        kw = _fields(LocaliserConfig, d, path, "localiser")
        h = _fields(HolisticConfig, kw.get("holistic", {}), path, "localiser.holistic")
        if "mask" in h:
            h["mask"] = tuple(tuple(float(v) for v in r) for r in h["mask"])
        kw["holistic"] = HolisticConfig(**h)
        kw["sequence"] = SequenceConfig(
            **_fields(SequenceConfig, kw.get("sequence", {}), path, "localiser.sequence")
        )
        return LocaliserConfig(**kw)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: localiser settings are not valid ({exc})") from None


def _graph_json(m: TopoMap) -> dict[str, Any]:
    g = nx.Graph()
    for n, d in m.graph.nodes(data=True):
        snap = d["snapshot"]
        pose = None if snap.pose is None else [float(v) for v in snap.pose]
        g.add_node(n, features=len(snap), pose=pose, image=d["image"], stamp=d["stamp"])
    for a, b, data in m.graph.edges(data=True):
        g.add_edge(a, b, **_plain(data))
    return _plain(nx.node_link_data(g, edges="edges"))


def _snapshot_arrays(m: TopoMap) -> dict[str, NDArray[Any]]:
    snaps = [m.graph.nodes[n]["snapshot"] for n in m.graph.nodes]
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
        "node_ids": np.array(list(m.graph.nodes), dtype=np.str_),
        "offsets": offsets,
        "keypoints_px": kp,
        "bearings": br,
        "descriptors": desc,
        "thumbnail_shapes": shapes,
        "thumbnail_data": data,
    }


def save_map(m: TopoMap, path: str | os.PathLike[str], keyframes: bool = False) -> Path:
    """Write ``m`` to the directory ``path`` atomically; returns the path.

    ``keyframes=True`` also writes each node's thumbnail as ``keyframes/<id>.jpg``.
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    tmp.chmod(0o755)
    try:
        doc = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "camera": None if m.camera is None else _plain(camera_to_dict(m.camera)),
            "vision": _plain(asdict(m.vision)),
            "localiser": _plain(asdict(m.localiser)),
            "meta": _plain(m.meta),
            "index": None,
            "graph": _graph_json(m),
        }
        arrays = _snapshot_arrays(m)
        with open(tmp / "snapshots.npz", "wb") as f:
            np.savez_compressed(f, **arrays)
        if m.index is not None:
            with open(tmp / "index.npz", "wb") as f:
                np.savez_compressed(f, **m.index.to_arrays())
            doc["index"] = {"file": "index.npz", "nodes": len(m.index.node_ids)}
        with open(tmp / "map.json", "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        if keyframes:
            _write_keyframes(m, tmp / "keyframes")
        _replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_keyframes(m: TopoMap, folder: Path) -> None:
    import cv2

    folder.mkdir()
    for n, snap in m.graph.nodes(data="snapshot"):
        if snap.thumbnail is not None:
            ok, buf = cv2.imencode(".jpg", snap.thumbnail)
            if ok:
                (folder / f"{n}.jpg").write_bytes(buf.tobytes())


def _replace_dir(tmp: Path, out: Path) -> None:
    """Move directory ``tmp`` to ``out``, replacing an existing map there."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a directory")
    if not out.exists():
        os.replace(tmp, out)
        return
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    os.replace(out, old)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise InputError(f"{path}: missing (not a topo_nav map directory?)")
    try:
        doc = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"{path}: not a topo_nav map (format {got!r}, expected {FORMAT_NAME!r})")
    version = doc.get("version")
    if type(version) is not int or version not in READABLE_VERSIONS:  # True == 1 in Python
        raise InputError(
            f"{path}: unsupported map version {version!r} (expected one of {READABLE_VERSIONS})"
        )
    for key in ("camera", "features" if version == 1 else "vision", "graph"):
        if key not in doc:
            raise InputError(f"{path}: field {key!r} is missing")
    return doc


def _read_npz(path: Path) -> dict[str, NDArray[Any]]:
    if not path.is_file():
        raise InputError(f"{path}: missing")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: unreadable or truncated ({exc})") from None


def _check(cond: bool, path: Path, message: str) -> None:
    if not cond:
        raise InputError(f"{path}: {message}")


def _snapshots_from_arrays(
    a: dict[str, NDArray[Any]], path: Path, poses: dict[str, Any]
) -> dict[str, Snapshot]:
    need = (
        "node_ids",
        "offsets",
        "keypoints_px",
        "bearings",
        "descriptors",
        "thumbnail_shapes",
        "thumbnail_data",
    )
    for k in need:
        _check(k in a, path, f"array {k!r} is missing")
    ids, off = a["node_ids"], a["offsets"]
    n = ids.shape[0]
    _check(ids.ndim == 1, path, f"node_ids must have shape (N,), got {ids.shape}")
    _check(off.shape == (n + 1,), path, f"offsets must have shape ({n + 1},), got {off.shape}")
    total = int(off[-1]) if n else 0
    _check(bool(np.all(np.diff(off) >= 0)) and int(off[0]) == 0, path, "offsets must rise from 0")
    kp, br, desc = a["keypoints_px"], a["bearings"], a["descriptors"]
    _check(kp.shape == (total, 2), path, f"keypoints_px must be ({total}, 2), got {kp.shape}")
    _check(br.shape == (total, 3), path, f"bearings must be ({total}, 3), got {br.shape}")
    _check(
        desc.ndim == 2 and desc.shape[0] == total,
        path,
        f"descriptors must be ({total}, D), got {desc.shape}",
    )
    shapes, tdata = a["thumbnail_shapes"], a["thumbnail_data"]
    _check(shapes.shape == (n, 3), path, f"thumbnail_shapes must be ({n}, 3), got {shapes.shape}")
    sizes = np.prod(shapes, axis=1)
    _check(
        tdata.shape == (int(sizes.sum()),),
        path,
        f"thumbnail_data must be ({int(sizes.sum())},), got {tdata.shape}",
    )
    toff = np.concatenate([[0], np.cumsum(sizes)])
    out: dict[str, Snapshot] = {}
    for i, node in enumerate(ids.tolist()):
        s, e = int(off[i]), int(off[i + 1])
        thumb = None
        if sizes[i] > 0:
            thumb = tdata[toff[i] : toff[i + 1]].reshape(tuple(int(v) for v in shapes[i]))
        pose = poses.get(node)
        out[node] = Snapshot(
            keypoints_px=kp[s:e].astype(np.float64),
            bearings=br[s:e].astype(np.float64),
            descriptors=desc[s:e],
            thumbnail=thumb,
            pose=None if pose is None else tuple(float(v) for v in pose),
        )
    return out


def load_map(path: str | os.PathLike[str]) -> TopoMap:
    """Read the map directory ``path``; raises :class:`InputError` naming a bad file."""
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{root}: no such map directory")
    jpath = root / "map.json"
    doc = _read_json(jpath)
    try:
        g = nx.node_link_graph(doc["graph"], edges="edges")
    except (KeyError, TypeError, nx.NetworkXError) as exc:
        raise InputError(f"{jpath}: graph is not node-link data ({exc})") from None
    poses = {str(n): d.get("pose") for n, d in g.nodes(data=True)}
    for n, p in poses.items():
        _check(p is None or len(p) == 4, jpath, f"node {n!r} pose must be [x, y, z, yaw]")
    npath = root / "snapshots.npz"
    snaps = _snapshots_from_arrays(_read_npz(npath), npath, poses)
    _check(
        set(snaps) == {str(n) for n in g.nodes},
        npath,
        f"holds nodes that differ from map.json's ({len(snaps)} vs {g.number_of_nodes()})",
    )
    meta = dict(doc.get("meta") or {})
    if doc["version"] == 1:  # settings moved out of "features" and meta in version 2
        vision = vision_from_json(doc["features"], jpath)
        localiser = localiser_from_json(meta.pop("localiser", {}), jpath)
    else:
        vision = vision_from_json(doc["vision"], jpath)
        localiser = localiser_from_json(doc.get("localiser", {}), jpath)
    m = TopoMap(vision=vision, localiser=localiser, meta=meta)
    for n, d in g.nodes(data=True):
        snap = snaps[str(n)]
        _check(
            d.get("features", len(snap)) == len(snap),
            npath,
            f"node {n!r} has {len(snap)} features, map.json says {d.get('features')}",
        )
        stamp = d.get("stamp")
        _check(
            stamp is None or (isinstance(stamp, int | float) and np.isfinite(stamp)),
            jpath,
            f"node {n!r} stamp must be a number or null, got {stamp!r}",
        )
        m.add_node(str(n), snap, str(d.get("image") or ""), stamp)
    for a, b, d in g.edges(data=True):
        _check(d.get("kind") in EDGE_KINDS, jpath, f"edge {a}-{b} has kind {d.get('kind')!r}")
        m.add_edge(
            str(a),
            str(b),
            kind=d["kind"],
            length=d.get("length"),
            matches=d.get("matches", 0),
            inliers=d.get("inliers", 0),
        )
    m.camera = _camera_from_doc(doc["camera"], jpath)
    if doc.get("index"):
        ipath = root / str(doc["index"].get("file", "index.npz"))
        try:
            m.index = PlaceIndex.from_arrays(_read_npz(ipath))
        except ValueError as exc:
            raise InputError(f"{ipath}: not a place index ({exc})") from None
    return m


def _camera_from_doc(d: Any, path: Path) -> Any:
    if not d:
        return None
    try:
        return camera_from_dict(d)
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: camera is not valid ({exc})") from None
