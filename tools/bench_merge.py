"""Maps that grow (issue 23): teach runs taught apart and merged, against the map
taught in one run.

    python tools/bench_merge.py                   # apartment halves + office thirds
    python tools/bench_merge.py --pairs 2 --office-m 40 --no-write

The ``apartment`` teach route is cut in two halves that overlap by ``--overlap-m``
metres, the first ``--office-m`` metres of the ``office`` route in three parts alike.
Each part is taught as ``topo-nav map build --world`` teaches (512 x 256
equirectangular, a frame every 0.1 m, image-only keyframes, loop closures, place
index) and the parts are merged with :func:`topo_nav.mapping.merge.merge_maps`. The
whole route is also taught in one run. Routes start on a node taught in one part only
and end on one taught in another part only (no node of the other parts within 1 m);
the same start and goal places, as the nearest nodes, are followed on the one-run map.
Writes the ``merge`` section of ``BENCHMARKS.md``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from tools.kit import Benchmark  # noqa: E402
from topo_nav.mapping.builder import MapBuilderConfig, build_map  # noqa: E402
from topo_nav.mapping.merge import MergeConfig, merge_maps  # noqa: E402
from topo_nav.mapping.store import load_map, save_map  # noqa: E402
from topo_nav.mapping.topomap import TopoMap  # noqa: E402
from topo_nav.sim.floorplan import densify_route, make_world  # noqa: E402
from topo_nav.sim.source import CAMERA_HEIGHT_M, SimSource  # noqa: E402
from topo_nav.sim.sweep import load_once  # noqa: E402
from topo_nav.sim.teach_repeat import follow_in_sim  # noqa: E402
from topo_nav.vision.camera import Equirectangular  # noqa: E402

CAMERA = Equirectangular(512, 256)
STEP_M = 0.1
REACH_M = 0.25  # as tools/bench_follow.py: arrival reported and this close to the goal
ALONE_M = 1.0  # a node is "in one part only" when no node of another part is this close
FALSE_M = 2.0  # a closure between nodes taught farther apart is false (ground truth)


def route_poses(world: Any, metres: float | None) -> np.ndarray:
    """Poses ``(M, 4)`` every :data:`STEP_M` along the teach route (its first ``metres``)."""
    xy_yaw = densify_route(world.teach_route, STEP_M)
    if metres is not None:
        along = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(xy_yaw[:, :2], axis=0).T))])
        xy_yaw = xy_yaw[along <= metres]
    z = np.full((len(xy_yaw), 1), CAMERA_HEIGHT_M)
    return np.column_stack([xy_yaw[:, :2], z, xy_yaw[:, 2:]])


def split(poses: np.ndarray, parts: int, overlap_m: float) -> list[np.ndarray]:
    """``parts`` runs of about equal length, each reaching ``overlap_m`` into the next."""
    along = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
    cuts = np.linspace(0, along[-1], parts + 1)
    return [
        poses[(along >= cuts[k]) & (along <= cuts[k + 1] + (overlap_m if k < parts - 1 else 0))]
        for k in range(parts)
    ]


def teach(world: Any, poses: np.ndarray, seed: int) -> tuple[TopoMap, float]:
    """The map of one teach run along ``poses`` and its wall time (seconds)."""
    t0 = time.perf_counter()
    source = SimSource(world, CAMERA, step=STEP_M, seed=seed, poses=poses)
    meta = {"source": {"kind": "world", "world": world.name, "step": STEP_M}}
    m = build_map(source, CAMERA, MapBuilderConfig(), meta=meta)
    return m, time.perf_counter() - t0


def _dist(m: TopoMap, a: str, b: str) -> float:
    return math.dist(m.pose(a)[:2], m.pose(b)[:2])


def pick_routes(m: TopoMap, count: int, rng: np.random.Generator) -> list[tuple[str, str]]:
    """``count`` (start, goal) node pairs of the merged map: start and goal each taught in
    one part only, in two different parts, at least 2 m apart."""
    run = {n: d["source_map"] for n, d in m.graph.nodes(data=True)}
    alone = [
        n for n in m.nodes if all(run[o] == run[n] or _dist(m, n, o) > ALONE_M for o in m.nodes)
    ]
    pairs = [(s, g) for s, g in itertools.permutations(alone, 2) if run[s] != run[g]]
    pairs = [(s, g) for s, g in pairs if _dist(m, s, g) >= 2.0]
    if not pairs:
        return []
    pick = rng.choice(len(pairs), size=min(count, len(pairs)), replace=False)
    return [pairs[int(i)] for i in pick]


def nearest(m: TopoMap, pose: Any) -> str:
    return min(m.nodes, key=lambda n: math.dist(m.pose(n)[:2], pose[:2]))


def follow(map_dir: str, world: str, start: str, goal: str, seed: int) -> dict[str, Any]:
    """One route on the saved map ``map_dir`` (loaded once per worker process)."""
    t0 = time.perf_counter()
    m = load_once(load_map, map_dir)
    run = follow_in_sim(m, world, goal, start=start, seed=seed)
    err = run.goal_error_m
    return {
        "reached": bool(run.result.success and err is not None and err < REACH_M),
        "goal_error_m": err,
        "seconds": time.perf_counter() - t0,
        "reason": run.result.reason,
    }


def timed_merge(maps: list[TopoMap], config: MergeConfig, repeats: int) -> tuple[Any, float]:
    """The merge and the median wall time of ``repeats`` merges (seconds)."""
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = merge_maps(maps, [f"part {k + 1}" for k in range(len(maps))], config)
        times.append(time.perf_counter() - t0)
    return res, statistics.median(times)


def case(name: str, metres: float | None, parts: int, args: argparse.Namespace) -> dict[str, Any]:
    """Teach, merge and follow one world; the figures of one table row."""
    world = make_world(name)
    poses = route_poses(world, metres)
    whole, whole_s = teach(world, poses, args.seed)
    print(f"{name}: one run {len(whole)} nodes in {whole_s:.0f} s", flush=True)
    runs = [
        teach(world, p, args.seed + 1 + k)
        for k, p in enumerate(split(poses, parts, args.overlap_m))
    ]
    maps = [m for m, _ in runs]
    merged, merge_s = timed_merge(maps, MergeConfig(), args.repeats)
    appearance, _ = timed_merge(maps, MergeConfig(pose_radius_m=0.0), 1)
    m = merged.map
    run = {n: d["source_map"] for n, d in m.graph.nodes(data=True)}
    cross = [(a, b) for a, b in m.loop_closures() if run[a] != run[b]]
    print(f"{name}: {parts} runs {[len(x) for x in maps]} nodes, merged {merged.closures} "
          f"in {merge_s:.1f} s", flush=True)  # fmt: skip
    rng = np.random.default_rng(args.seed)
    routes = pick_routes(m, args.pairs, rng)
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.jobs) as pool:
        save_map(m, f"{tmp}/merged")
        save_map(whole, f"{tmp}/whole")
        jobs = {"merged": [], "one run": []}
        for i, (s, g) in enumerate(routes):
            seed = args.seed * 1000 + i
            jobs["merged"].append(pool.submit(follow, f"{tmp}/merged", name, s, g, seed))
            ws, wg = nearest(whole, m.pose(s)), nearest(whole, m.pose(g))
            jobs["one run"].append(pool.submit(follow, f"{tmp}/whole", name, ws, wg, seed))
        results = {k: [f.result() for f in v] for k, v in jobs.items()}
    for (s, g), a, b in zip(routes, results["merged"], results["one run"], strict=True):
        print(f"  {s}->{g}: merged {a['reached']}, one run {b['reached']}", flush=True)
    return {
        "world": name,
        "route_m": float(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum()),
        "parts": parts,
        "part_nodes": [len(x) for x in maps],
        "part_s": sum(s for _, s in runs),
        "whole_nodes": len(whole),
        "whole_closures": len(whole.loop_closures()),
        "whole_s": whole_s,
        "merge_s": merge_s,
        "closures": sum(merged.closures.values()),
        "by_pair": merged.closures,
        "from_poses": merged.from_poses,
        "appearance_only": sum(appearance.closures.values()),
        "false": sum(_dist(m, a, b) > FALSE_M for a, b in cross),
        "farthest": max((_dist(m, a, b) for a, b in cross), default=0.0),
        "whole_false": sum(_dist(whole, a, b) > FALSE_M for a, b in whole.loop_closures()),
        "results": results,
    }


def _share(rows: list[dict[str, Any]]) -> str:
    ok = sum(r["reached"] for r in rows)
    return f"{ok} of {len(rows)} ({100 * ok / len(rows):.0f}%)" if rows else "no routes"


def report(cases: list[dict[str, Any]], args: argparse.Namespace, wall_s: float) -> str:
    lines = [
        "## Maps that grow: teach runs merged (`tools/bench_merge.py`, issue 23)",
        "",
        f"Each world's teach route (the `apartment` whole, the first {args.office_m:g} m of "
        f"the `office`) is cut into parts of equal length, each reaching {args.overlap_m:g} m "
        "into the next, and each part is taught on its own (`map build --world` settings: "
        "512 x 256 equirectangular, a frame every 0.1 m, image-only keyframes); "
        "`merge_maps` joins them (the builder's loop-closure search between nodes of "
        "different parts; node poses, all in the world frame, propose partners within "
        "1 m too). The one-run map teaches the same route in one go. Routes: start on a "
        "node taught in one part only, goal on a node taught only in another part (no "
        "node of another part within 1 m, start and goal 2 m or more apart); the one-run "
        "map follows between its nodes nearest the same places. A route arrives when the "
        "follower reports arrival within 0.25 m of the goal node (ground truth). False "
        "closure: between nodes taught over 2 m apart.",
        "",
        "| world, parts | route m | nodes (parts / one run) | loop closures between parts"
        " (from poses; appearance only) | false, farthest m (one run: false of all closures) |"
        " routes across parts arrive: merged |"
        " one-run map | merge s (median of "
        f"{args.repeats}) | teach the whole route again s | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cases:
        pairs = ", ".join(f"{i + 1}-{j + 1}: {n}" for (i, j), n in sorted(c["by_pair"].items()))
        lines.append(
            f"| `{c['world']}`, {c['parts']} | {c['route_m']:.0f} | "
            f"{' + '.join(map(str, c['part_nodes']))} / {c['whole_nodes']} | "
            f"{c['closures']} ({pairs}; {c['from_poses']} from poses; {c['appearance_only']}) | "
            f"{c['false']}, {c['farthest']:.1f} ({c['whole_false']} of {c['whole_closures']}) | "
            f"{_share(c['results']['merged'])} | "
            f"{_share(c['results']['one run'])} | {c['merge_s']:.1f} | {c['whole_s']:.0f} | "
            f"{c['merge_s'] / c['whole_s']:.3f} |"
        )
    lines += [
        "",
        f"{args.pairs} routes asked per world (fewer where fewer pairs qualify), seed "
        f"{args.seed}. Teaching the parts took "
        + ", ".join(f"{c['part_s']:.0f} s ({c['world']})" for c in cases)
        + f". Wall time {wall_s / 60:.1f} min; routes followed by {args.jobs} processes.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    p = bench.parser
    p.add_argument("--pairs", type=int, default=4, help="routes per world")
    p.add_argument("--office-m", type=float, default=40.0, help="metres of the office route")
    p.add_argument("--jobs", type=int, default=2, help="processes following routes")
    p.add_argument("--overlap-m", type=float, default=1.5, help="each part reaches this far on")
    p.add_argument("--repeats", type=int, default=3, help="merges timed per world")
    p.add_argument("--seed", type=int, default=0)
    args = bench.parse(argv)
    t0 = time.perf_counter()
    cases = [case("apartment", None, 2, args), case("office", args.office_m, 3, args)]
    bench.publish(report(cases, args, time.perf_counter() - t0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
