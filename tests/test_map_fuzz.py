"""Fuzzing a small real map: ``map info`` and ``localise`` fail in one line, read only.

A seeded generator mutates ``map.json`` (values swapped for wrong types, NaN, huge or
negative numbers, deleted keys, deep nesting, truncation, byte flips) and the arrays of
``snapshots.npz`` and ``index.npz`` (dtypes, shapes, NaN, zero, out-of-range values,
missing arrays, truncated or flipped bytes). Every mutant must give exit 0 (a mutation
that leaves a valid map) or exit 2 with one ``topo-nav: error:`` line, never a
traceback or an internal error, and leave every file of the map as it was.
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.mapping.store import data_dir

DATASET = Path(__file__).resolve().parent.parent / "datasets" / "apartment_seq"
CASES = {"map.json": 90, "snapshots.npz": 60, "index.npz": 60}


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> tuple[Path, Path]:
    """A real 8-node map built from the apartment sequence, and a query image."""
    work = tmp_path_factory.mktemp("fuzz")
    images = work / "images"
    images.mkdir()
    for f in sorted((DATASET / "images").iterdir())[:8]:
        shutil.copy(f, images / f.name)
    out = work / "base"
    argv = ["map", "build", "--images", str(images), "--poses", str(DATASET / "poses.csv")]
    argv += ["--camera", str(DATASET / "camera.json"), "--out", str(out)]
    assert main([*argv, "--features", "150", "--no-log", "--json"]) == 0
    return out, images / "000003.jpg"


EVIL: list[Any] = [
    "x", "", 5, -1, 0, 2**70, 1e308, -1e-9, float("nan"), float("inf"), None, True,
    False, [], {}, [1, 2, 3, 4], [[[[]]]], {"a": 1}, "../../../etc/passwd", [None] * 4,
]  # fmt: skip


def _paths(v: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(v, dict):
        for k, x in v.items():
            out += _paths(x, (*prefix, k))
    elif isinstance(v, list):
        for i, x in enumerate(v[:3]):  # a few entries of long lists are enough
            out += _paths(x, (*prefix, i))
    return out


def mutate_json(raw: bytes, rng: np.random.Generator) -> bytes:
    doc = json.loads(raw)
    how = rng.integers(0, 10)
    if how == 0:  # truncated
        return raw[: int(rng.integers(0, len(raw)))]
    if how == 1:  # a few bytes flipped
        b = bytearray(raw)
        for _ in range(int(rng.integers(1, 6))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        return bytes(b)
    paths = [p for p in _paths(doc) if p]
    path = paths[int(rng.integers(0, len(paths)))]
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if how == 2 and isinstance(parent, dict):
        del parent[path[-1]]
    elif how == 3:
        deep = int(rng.choice([100, 5_000, 200_000]))
        marker = "__DEEP__"
        parent[path[-1]] = marker
        text = json.dumps(doc)
        return text.replace(f'"{marker}"', "[" * deep + "]" * deep).encode()
    elif how == 4 and isinstance(parent, list):
        parent.append(EVIL[int(rng.integers(0, len(EVIL)))])
    else:
        parent[path[-1]] = EVIL[int(rng.integers(0, len(EVIL)))]
    return json.dumps(doc).encode()


def _array_variant(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    how = rng.integers(0, 9)
    if how == 0:
        return x.astype(rng.choice(["float32", "float64", "int64", "U5", "bool", "uint8"]))
    if how == 1 and x.ndim:
        return x[: int(rng.integers(0, max(x.shape[0], 1)))]
    if how == 2:
        return np.concatenate([x.reshape(-1), x.reshape(-1)[:3]])
    if how == 3:
        return np.zeros((0, *x.shape[1:]), x.dtype)
    if how == 4:
        return np.array(7)
    y = x.copy()
    if y.size == 0 or y.dtype.kind not in "iufb":
        return np.array(["a", "b"])
    flat = y.reshape(-1)
    i = int(rng.integers(0, flat.size))
    values = {"f": [np.nan, np.inf, 0.0, -1.0, 1e30], "i": [-1, 2**31 - 1, 10**6, 0]}
    values["u"] = [0, 255, np.iinfo(y.dtype).max if y.dtype.kind == "u" else 0]
    values["b"] = [True, False]
    choice = values[y.dtype.kind]
    if y.dtype.kind == "f" and how == 8 and y.ndim == 2:
        y[int(rng.integers(0, y.shape[0]))] = 0.0  # a zero bearing or keypoint row
    else:
        flat[i] = choice[int(rng.integers(0, len(choice)))]
    return y


def mutate_npz(raw: bytes, rng: np.random.Generator) -> bytes:
    how = rng.integers(0, 8)
    if how == 0:
        return raw[: int(rng.integers(0, len(raw)))]
    if how == 1:
        b = bytearray(raw)
        for _ in range(int(rng.integers(1, 6))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        return bytes(b)
    with np.load(io.BytesIO(raw), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    key = sorted(arrays)[int(rng.integers(0, len(arrays)))]
    if how == 2:
        del arrays[key]
    else:
        arrays[key] = _array_variant(arrays[key], rng)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def run_one(argv: list[str], capsys) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code in (0, 2), f"{argv}: exit {code}: {err[-500:]}"
    assert "Traceback" not in err and "internal error" not in err, err[-500:]
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("topo-nav: error: "), err[-500:]
    return code, lines[0] if lines else ""


@pytest.mark.parametrize("name", sorted(CASES))
def test_mutated_maps_fail_in_one_line_and_are_left_as_they_were(base, tmp_path, name, capsys):
    base_map, query = base
    rng = np.random.default_rng(sorted(CASES).index(name))
    mutate: Callable[[bytes, np.random.Generator], bytes]
    mutate = mutate_json if name.endswith(".json") else mutate_npz
    original = ((base_map if name == "map.json" else data_dir(base_map)) / name).read_bytes()
    outcomes: Counter[int] = Counter()
    for k in range(CASES[name]):
        m = tmp_path / f"m{k}"
        shutil.copytree(base_map, m)
        target = (m if name == "map.json" else data_dir(m)) / name
        target.write_bytes(mutate(original, rng))
        before = tree_digest(m)
        code, _ = run_one(["map", "info", str(m), "--json"], capsys)
        outcomes[code] += 1
        loc_code, _ = run_one(["localise", "--map", str(m), str(query), "--json"], capsys)
        assert loc_code == 2 or code == 0, "localise accepted a map that map info refused"
        assert tree_digest(m) == before, f"case {k} changed the map"
        shutil.rmtree(m)
        capsys.readouterr()
    assert outcomes[2] >= CASES[name] // 2, outcomes  # most mutants are refused
