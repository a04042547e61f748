"""A building, not an apartment: the ``office`` world (issue 12 §4).

Stages (each caches its result as JSON in ``--cache``, so a rerun resumes):

1. ``build``: the office map, built as ``topo-nav map build --world office`` builds it
   (:func:`topo_nav.sim.world_maps.ensure_world_map`: the simulated teach run, a
   512 x 256 equirectangular frame every 0.1 m, the image-only keyframe choice, loop
   closures, the place index), in a child process: wall time, peak memory (the child's
   peak resident set), nodes, edges, size on disk.
2. ``closures``: the loop-closure search run again on the built map's keyframes
   (:func:`topo_nav.mapping.merge.close_loops`) without and with the spread test
   (``loop_min_spread``): closures, false ones (nodes taught over 2 m apart), true ones
   kept.
3. ``localise``: top-1 accuracy and query time for views rendered at random poses on
   the taught route (random heading) and off it (0.5 to 1.5 m from the route, in a
   room the route visits). Correct = the node nearest the query in the query's room
   (by ground truth), or a graph neighbour of it.
4. ``follow``: the route follower between nodes over 100 m apart along the map
   (:func:`true_route_m`): with every door open, with a door on the route closed (one
   that leaves a way round in the map), and from starts away from the map (0.8 to 2 m
   from every node, random heading, in a room the map covers; the follower localises
   first). A run reaches the goal when the follower reports arrival and the
   ground-truth distance to the goal node's taught position is under 0.25 m. Each
   run's result is appended to ``follow.jsonl``.

    python tools/bench_building.py                  # everything (an hour or more)
    python tools/bench_building.py --quick          # a 60 m section, a few queries and runs
    nohup python tools/bench_building.py > /tmp/bench_building.log 2>&1 &

Writes the ``building`` section of ``BENCHMARKS.md`` (not with ``--quick``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import resource
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402
from topo_nav.mapping import load_map  # noqa: E402
from topo_nav.mapping.builder import MapBuilderConfig  # noqa: E402
from topo_nav.mapping.localise import Localiser  # noqa: E402
from topo_nav.mapping.merge import close_loops  # noqa: E402
from topo_nav.navigation.planner import NoRoute, edge_key, plan_route  # noqa: E402
from topo_nav.sim.floorplan import World, densify_route, make_world  # noqa: E402
from topo_nav.sim.office import room_kind, route_length  # noqa: E402
from topo_nav.sim.source import CAMERA_HEIGHT_M, render_view  # noqa: E402
from topo_nav.sim.teach_repeat import follow_in_sim  # noqa: E402
from topo_nav.sim.world_maps import ensure_world_map  # noqa: E402

REACH_M = 0.25
FALSE_M = 2.0  # a loop closure between nodes taught further apart than this is false
LONG_M = 100.0
QUICK_ROUTE_M = 60.0  # --quick teaches only the first this many metres of the route
DEFAULT_CACHE = Path(os.environ.get("TMPDIR", "/tmp")) / "topo_nav_bench_building"


def _rss_mb() -> float:
    """Peak resident set of this process, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _dir_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 2**20


def quick_route(world: World, metres: float) -> list[tuple[float, float, float]]:
    """The first waypoints of the teach route covering about ``metres`` metres."""
    out, total = [world.teach_route[0]], 0.0
    for p, q in itertools.pairwise(world.teach_route):
        if total >= metres:
            break
        total += math.dist(p[:2], q[:2])
        out.append(q)
    return out


def _build(map_dir: str, quick: bool) -> dict[str, Any]:
    """Build the map in this (child) process; its time and peak memory."""
    t0 = time.perf_counter()
    if quick:
        from topo_nav.mapping import MapBuilderConfig, build_map, save_map
        from topo_nav.sim.source import SimSource
        from topo_nav.vision.camera import Equirectangular

        # What ensure_world_map does, on a section of the route.
        world = make_world("office")
        camera = Equirectangular(512, 256)
        source = SimSource(world, camera, step=0.1, route=quick_route(world, QUICK_ROUTE_M))
        meta = {"source": {"kind": "world", "world": "office", "step": 0.1}}
        m = build_map(source, camera, MapBuilderConfig(), meta=meta)
        save_map(m, map_dir)
        frames = len(source)
    else:
        m, _ = ensure_world_map(map_dir, "office", force=True, show_progress=True)
        frames = int(m.meta.get("frames", 0))
    seconds = time.perf_counter() - t0
    return {
        "seconds": seconds,
        "cpu_seconds": time.process_time(),
        "peak_rss_mb": _rss_mb(),
        "frames": frames,
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "loop_closures": len(m.loop_closures()),
        "disk_mb": _dir_mb(Path(map_dir)),
        "quick": quick,
    }


def stage_build(cache: Path, map_dir: Path, quick: bool) -> dict[str, Any]:
    out = cache / "build.json"
    if out.exists() and (map_dir / "map.json").exists():
        return json.loads(out.read_text())
    with ProcessPoolExecutor(max_workers=1) as ex:
        stats = ex.submit(_build, str(map_dir), quick).result()
    world = make_world("office")
    stats["route_m"] = (
        route_length(world.plan)
        if not quick
        else float(
            np.hypot(*np.diff(np.array(quick_route(world, QUICK_ROUTE_M))[:, :2], axis=0).T).sum()
        )
    )
    out.write_text(json.dumps(stats, indent=1))
    return stats


# -- loop closures -----------------------------------------------------------------------


def _closure_stats(m: Any) -> dict[str, Any]:
    poses = m.node_poses()
    pairs = [(a, b, math.dist(poses[a][:2], poses[b][:2])) for a, b in m.loop_closures()]
    return {
        "closures": len(pairs),
        "false": sum(d > FALSE_M for _, _, d in pairs),
        "false_over_4m": sum(d > 4.0 for _, _, d in pairs),
        "false_max_m": max((d for _, _, d in pairs if d > FALSE_M), default=None),
        "true": sorted(sorted((a, b)) for a, b, d in pairs if d <= FALSE_M),
    }


def stage_closures(cache: Path, map_dir: Path) -> dict[str, Any]:
    """The built map's loop-closure search run again on its keyframes with the spread
    check off (the check before it, ``loop_min_spread=0``) and with the defaults:
    closures, false ones (taught over ``FALSE_M`` apart), and the true ones kept."""
    out = cache / "closures.json"
    if out.exists():
        return json.loads(out.read_text())
    result: dict[str, Any] = {}
    for name, spread in (("before", 0), ("after", MapBuilderConfig().loop_min_spread)):
        m = load_map(map_dir)
        config = MapBuilderConfig(vision=m.vision, localiser=m.localiser, loop_min_spread=spread)
        t = time.perf_counter()
        close_loops(m, config)
        result[name] = {**_closure_stats(m), "seconds": time.perf_counter() - t}
        print(f"closures {name}: {result[name]['closures']} ({result[name]['false']} false)")
    before = {tuple(p) for p in result["before"]["true"]}
    result["true_kept"] = len(before & {tuple(p) for p in result["after"]["true"]})
    out.write_text(json.dumps(result, indent=1))
    return result


# -- localiser ---------------------------------------------------------------------------


def _room_of_nodes(m: Any, world: World) -> dict[str, str | None]:
    return {n: world.room_at(*p[:2]) for n, p in m.node_poses().items()}


def _truth_node(pose, ids, xy, rooms, world) -> str:
    """The node nearest ``pose`` in the same room (any room when none is there)."""
    d = np.hypot(*(xy - np.asarray(pose[:2])).T)
    room = world.room_at(*pose[:2])
    same = np.array([rooms[i] == room for i in ids])
    if same.any():
        d = np.where(same, d, np.inf)
    return ids[int(np.argmin(d))]


def query_poses(world: World, route, n: int, off: bool, rng) -> list[tuple[float, ...]]:
    """``n`` poses on the route (``off=False``) or 0.5-1.5 m off it in a room it visits."""
    dense = densify_route(route, 0.05)
    out: list[tuple[float, ...]] = []
    while len(out) < n:
        i = int(rng.integers(len(dense) - 1))
        f = rng.random()
        x, y = dense[i, :2] * (1 - f) + dense[i + 1, :2] * f
        if off:
            r, a = rng.uniform(0.5, 1.5), rng.uniform(-math.pi, math.pi)
            x, y = x + r * math.cos(a), y + r * math.sin(a)
            gap = np.hypot(dense[:, 0] - x, dense[:, 1] - y).min()
            if gap < 0.5 or world.room_at(x, y) is None or world.clearance(x, y) < 0.4:
                continue
        out.append((float(x), float(y), CAMERA_HEIGHT_M, float(rng.uniform(-math.pi, math.pi))))
    return out


def stage_localise(cache: Path, map_dir: Path, n_on: int, n_off: int, route) -> dict[str, Any]:
    out = cache / "localise.json"
    if out.exists():
        return json.loads(out.read_text())
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    m = load_map(map_dir)
    loc = Localiser(m)
    load_s = time.perf_counter() - t0
    rss_map = _rss_mb()
    world = make_world("office")
    ids = list(m.node_poses())
    xy = np.array([m.pose(i)[:2] for i in ids])
    rooms = _room_of_nodes(m, world)
    rng = np.random.default_rng(7)
    result: dict[str, Any] = {
        "nodes": len(m),
        "load_s": load_s,
        "map_rss_mb": rss_map - rss0,
        "words": int(loc.index.vocabulary.words),
    }
    for kind, n in (("on", n_on), ("off", n_off)):
        rows = []
        for k, pose in enumerate(query_poses(world, route, n, kind == "off", rng)):
            snap = loc.snapshot(
                render_view(world, m.camera, pose, seed=10_000 * (kind == "off") + k)
            )
            t = time.perf_counter()
            ans = loc.localise(snap)
            total = time.perf_counter() - t
            t = time.perf_counter()
            loc.index.scores(snap.descriptors)
            index_s = time.perf_counter() - t
            truth = _truth_node(pose, ids, xy, rooms, world)
            ok = {truth, *m.graph.neighbors(truth)}
            got = ans.node
            rows.append(
                {
                    "correct": got in ok,
                    "rejected": not ans.in_map,
                    "same_room": got is not None and rooms.get(got) == world.room_at(*pose[:2]),
                    "error_m": None if got is None else math.dist(m.pose(got)[:2], pose[:2]),
                    "in_candidates": any(c.node in ok for c in ans.candidates),
                    "total_ms": 1e3 * total,
                    "index_ms": 1e3 * index_s,
                }
            )
        result[kind] = rows
        print(f"localise {kind}: {np.mean([r['correct'] for r in rows]):.3f} top-1", flush=True)
    out.write_text(json.dumps(result, indent=1))
    return result


# -- follower ---------------------------------------------------------------------------

_W: dict[str, Any] = {}


def _init(map_dir: str) -> None:
    _W["map"] = load_map(map_dir)
    _W["world"] = make_world("office")


def true_route_m(m: Any, start: str, goal: str) -> float:
    """Length of the shortest way from ``start`` to ``goal`` over the map's edges, each
    edge as long as the straight line between its nodes' taught positions (ground
    truth: a false loop closure is as long as the real distance it skips)."""
    import networkx as nx

    poses = m.node_poses()

    def length(a: str, b: str, _: dict) -> float:
        return math.dist(poses[a][:2], poses[b][:2])

    return float(nx.shortest_path_length(m.graph, start, goal, weight=length))


def _route_m(m: Any, nodes) -> float:
    total = 0.0
    for a, b in itertools.pairwise(nodes):
        length = m.graph.edges[a, b].get("length")
        total += float(length) if length is not None else math.dist(m.pose(a)[:3], m.pose(b)[:3])
    return total


def _crosses(p, q, a, b) -> bool:
    def orient(u, v, w):
        return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

    return orient(p, q, a) != orient(p, q, b) and orient(a, b, p) != orient(a, b, q)


def door_edges(m: Any, world: World, door: str) -> set[tuple[str, str]]:
    """Map edges whose straight segment between taught positions crosses ``door``'s leaf."""
    leaf = [s for s in world.close_doors(door).segments if s.kind == "door" and s.owner == door]
    out = set()
    for a, b in m.graph.edges:
        pa, pb = m.pose(a), m.pose(b)
        if any(_crosses(pa[:2], pb[:2], s.a, s.b) for s in leaf):
            out.add(edge_key(a, b))
    return out


def follow_jobs(m: Any, world: World, n_long: int, n_door: int, n_off: int, min_m: float, rng):
    """Start/goal pairs whose planned route is over ``min_m`` metres (see the docstring)."""
    nodes = list(m.nodes)
    ring_doors = [
        d.name for d in world.plan.doors if d.name.startswith(("fire_", "open_", "link_"))
    ]
    crossing = {d: door_edges(m, world, d) for d in ring_doors}
    jobs: list[dict[str, Any]] = []
    counts = {"long": 0, "door": 0, "offmap": 0}
    want = {"long": n_long, "door": n_door, "offmap": n_off}
    poses = m.node_poses()
    xy = np.array([poses[n][:2] for n in nodes])
    mapped = {world.room_at(*p[:2]) for p in poses.values()} - {None}
    for _ in range(20_000):
        if counts == want:
            break
        s, g = (str(v) for v in rng.choice(nodes, size=2, replace=False))
        route = plan_route(m.graph, s, g)
        if isinstance(route, NoRoute):
            continue
        planned = true_route_m(m, s, g)
        if planned < min_m:
            continue
        legs = {edge_key(*leg) for leg in route.legs}
        if counts["long"] < want["long"]:
            jobs.append({"kind": "long", "start": s, "goal": g, "planned_m": planned})
            counts["long"] += 1
        elif counts["door"] < want["door"]:
            doors = [d for d in ring_doors if legs & crossing[d]]
            used = {j["doors"][0] for j in jobs if j["kind"] == "door"}
            doors = [d for d in doors if d not in used] or doors
            if not doors:
                continue
            door = doors[int(rng.integers(len(doors)))]
            around = plan_route(m.graph, s, g, blocked=crossing[door])
            if isinstance(around, NoRoute):
                continue
            jobs.append(
                {"kind": "door", "start": s, "goal": g, "doors": [door], "planned_m": planned}
            )
            counts["door"] += 1
        else:
            x, y = poses[s][:2]
            r, a = rng.uniform(0.8, 2.0), rng.uniform(-math.pi, math.pi)
            px, py = x + r * math.cos(a), y + r * math.sin(a)
            if world.room_at(px, py) not in mapped or world.clearance(px, py) < 0.4:
                continue
            if np.hypot(*(xy - (px, py)).T).min() < 0.8:
                continue
            yaw = float(rng.uniform(-math.pi, math.pi))
            jobs.append(
                {"kind": "offmap", "start_pose": [px, py, yaw], "goal": g, "planned_m": planned}
            )
            counts["offmap"] += 1
    for i, j in enumerate(jobs):
        j["id"], j["seed"] = i, i
    return jobs


def _one(job: dict[str, Any]) -> dict[str, Any]:
    m, world = _W["map"], _W["world"]
    t0 = time.perf_counter()
    run = follow_in_sim(
        m,
        world,
        job["goal"],
        start=job.get("start"),
        start_pose=job.get("start_pose"),
        close_doors=tuple(job.get("doors", ())),
        seed=job["seed"],
    )
    r = run.result
    return {
        **job,
        "success": r.success,
        "reached": bool(r.success and run.goal_error_m is not None and run.goal_error_m < REACH_M),
        "goal_error_m": run.goal_error_m,
        "replans": r.replans,
        "relocalisations": r.relocalisations,
        "cycles": r.cycles,
        "taught_m": _route_m(m, r.initial_route) if r.initial_route else None,
        "path_m": run.path_length_m,
        "lateral": run.lateral_error_m,
        "reason": r.reason,
        "seconds": time.perf_counter() - t0,
        "rss_mb": _rss_mb(),
    }


def stage_follow(
    cache: Path, map_dir: Path, jobs: list[dict[str, Any]], workers: int, run: bool = True
):
    """Each job's result, from ``follow.jsonl`` or run now (``run=False``: cached only)."""
    path = cache / "follow.jsonl"
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            done[r["id"]] = r
    todo = [j for j in jobs if j["id"] not in done]
    if todo and run:
        with ProcessPoolExecutor(workers, initializer=_init, initargs=(str(map_dir),)) as ex:
            for r in ex.map(_one, todo):
                done[r["id"]] = r
                with path.open("a") as f:
                    f.write(json.dumps(r) + "\n")
                err = r["goal_error_m"]
                print(
                    f"{r['kind']:6} {r.get('start') or 'pose'}->{r['goal']} "
                    f"{'ok ' if r['reached'] else 'BAD'} planned={r['planned_m']:.0f} m "
                    f"err={err if err is None else round(err, 3)} cycles={r['cycles']} "
                    f"replans={r['replans']} {r.get('doors', '')} {r['reason']} "
                    f"({r['seconds']:.0f} s)",
                    flush=True,
                )
    return [done[j["id"]] for j in jobs if j["id"] in done]


# -- report -----------------------------------------------------------------------------


def map_truth(m: Any, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Ground-truth checks of the map: false loop closures, and planned routes through
    them (a false closure is a shortcut that does not exist)."""
    poses = m.node_poses()
    apart = [
        math.dist(poses[a][:2], poses[b][:2])
        for a, b, d in m.graph.edges(data=True)
        if d["kind"] == "loop_closure"
    ]
    through, longest = 0, 0.0
    for r in runs:
        if r.get("start") is None:
            continue
        route = plan_route(m.graph, r["start"], r["goal"])
        if isinstance(route, NoRoute):
            continue
        legs = [math.dist(poses[a][:2], poses[b][:2]) for a, b in itertools.pairwise(route.nodes)]
        far = [d for d in legs if d > FALSE_M]
        through += bool(far)
        longest = max([longest, *far])
    return {
        "false_closures": sum(d > FALSE_M for d in apart),
        "closures": len(apart),
        "through": through,
        "through_max_m": longest,
        "from_nodes": sum(r.get("start") is not None for r in runs),
    }


def _pct(v) -> str:
    return f"{100 * float(np.mean(v)):.1f}%" if len(v) else "-"


def _loc_rows(rows: list[dict[str, Any]]) -> dict[str, Any]:
    wrong = [r["error_m"] for r in rows if not r["correct"] and r["error_m"] is not None]
    return {
        "n": len(rows),
        "top1": _pct([r["correct"] for r in rows]),
        "room": _pct([r["same_room"] for r in rows]),
        "rejected": _pct([r["rejected"] for r in rows]),
        "cands": _pct([r["in_candidates"] for r in rows]),
        "wrong_m": f"{statistics.median(wrong):.1f}" if wrong else "-",
        "ms": statistics.median(r["total_ms"] for r in rows),
        "p90": float(np.percentile([r["total_ms"] for r in rows], 90)),
        "index_ms": statistics.median(r["index_ms"] for r in rows),
    }


def _follow_row(name: str, runs: list[dict[str, Any]]) -> str:
    if not runs:
        return f"| {name} | 0 | - | - | - | - | - | - | - |"
    reached = sum(r["reached"] for r in runs)
    err = [r["goal_error_m"] for r in runs if r["goal_error_m"] is not None]
    planned = [r["planned_m"] for r in runs]
    cpm = [r["cycles"] / r["taught_m"] for r in runs if r.get("taught_m")]
    return (
        f"| {name} | {len(runs)} | {reached} of {len(runs)} ({100 * reached / len(runs):.0f}%) | "
        f"{statistics.median(planned):.0f} ({min(planned):.0f}-{max(planned):.0f}) | "
        f"{statistics.median(err):.3f} | "
        f"{statistics.median(cpm) if cpm else float('nan'):.1f} | "
        f"{sum(r['replans'] > 0 for r in runs)} | "
        f"{statistics.median(r['seconds'] for r in runs) / 60:.1f} | "
        f"{max(r['rss_mb'] for r in runs):.0f} |"
    )


def _closure_lines(c: dict[str, Any]) -> list[str]:
    b, a = c["before"], c["after"]
    spread = MapBuilderConfig()

    def far(r):
        return "-" if r["false_max_m"] is None else f"{r['false_max_m']:.1f}"

    n_true = len(b["true"])
    return [
        "",
        "Loop-closure verification, measured on this map's keyframes (`close_loops` runs "
        "the builder's search again; false = taught over "
        f"{FALSE_M:g} m apart, true kept = of the closures under {FALSE_M:g} m the check "
        "without the spread test finds). The spread test: a closure's RANSAC inliers must "
        f"cover at least {spread.loop_min_spread} of {spread.loop_spread_bands} column bands "
        f"({360 // spread.loop_spread_bands} degrees of azimuth each) with "
        f"{spread.loop_band_inliers} or more inliers, in both views. Two places that share a "
        "look-alike fixture match on that fixture alone, in one or two bands; a place seen "
        "again matches all round. (Measured and not taken: a sequence-neighbour check "
        "(i +- 1 also closes with j +- 2) keeps most false closures, because look-alike "
        "corridors and rooms look alike along runs of keyframes; a higher inlier count "
        "cuts true closures before false ones.)",
        "",
        "| loop-closure check | closures | false (> 2 m) | false > 4 m | farthest false (m) | "
        "true kept | search s |",
        "|---|---|---|---|---|---|---|",
        f"| inliers only (before) | {b['closures']:,} | {b['false']:,} | {b['false_over_4m']:,} | "
        f"{far(b)} | {n_true:,} of {n_true:,} | {b['seconds']:.0f} |",
        f"| inliers + spread round the view (default) | {a['closures']:,} | {a['false']:,} | "
        f"{a['false_over_4m']:,} | {far(a)} | {c['true_kept']:,} of {n_true:,} "
        f"({100 * c['true_kept'] / max(n_true, 1):.1f}%) | {a['seconds']:.0f} |",
    ]


def report(build, loc, runs, plan_info, truth, closures=None, planned=0) -> str:
    on, off = _loc_rows(loc["on"]), _loc_rows(loc["off"])
    long_runs = [r for r in runs if r["kind"] == "long"]
    door_runs = [r for r in runs if r["kind"] == "door"]
    off_runs = [r for r in runs if r["kind"] == "offmap"]
    all_reached = sum(r["reached"] for r in runs)
    lines = [
        "## A building: the `office` world (`tools/bench_building.py`, issue 12 §4)",
        "",
        f"`--world office`: a generated office floor ({plan_info}). Wall textures repeat "
        "on purpose: each kind of room has one wall colour and a pool of 16 fixture panels "
        "(posters, shelves, whiteboards, cabinets), and every wall lays panels from its "
        "kind's pool in its own random order with its own shading and colour cast, so "
        "rooms look alike without being identical; number plates beside the office and "
        "meeting-room doors are the only "
        "unique marks. The map is built as `topo-nav map build --world office` builds it "
        "(512 x 256 equirectangular frame every 0.1 m, image-only keyframes, loop "
        "closures, place index), in a child process.",
        "",
        "| map build | figure |",
        "|---|---|",
        f"| taught route | {build['route_m']:.0f} m, {build['frames']:,} frames |",
        f"| nodes / edges / loop closures | {build['nodes']:,} / {build['edges']:,} / "
        f"{build['loop_closures']:,} |",
        f"| build time (wall / CPU) | {build['seconds'] / 60:.1f} min / "
        f"{build['cpu_seconds'] / 60:.1f} min |",
        f"| peak memory of the build (resident) | {build['peak_rss_mb']:,.0f} MiB |",
        f"| loop closures between nodes taught over {FALSE_M:g} m apart (false) | "
        f"{truth['false_closures']:,} of {truth['closures']:,} |",
        f"| map on disk | {build['disk_mb']:.0f} MiB |",
        f"| place index | {loc['words']:,} words |",
        f"| map load + index (wall), resident memory it adds | {loc['load_s']:.1f} s, "
        f"{loc['map_rss_mb']:.0f} MiB |",
        *(["", f"Build: {build['note']}."] if build.get("note") else []),
        *(_closure_lines(closures) if closures else []),
        "",
        "Localiser, views at random poses (random heading, pixel noise). Correct = the "
        'node nearest the query in its room, or a graph neighbour of it. "right room" = '
        "the answer's node is in the query's room. \"wrong answers\" = median distance "
        "from the query to a wrong answer's node.",
        "",
        "| queries | n | top-1 | right room | rejected | correct among the 5 candidates | "
        "wrong answers (m) | query ms (median / p90) | index ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in (("on the taught route", on), ("0.5-1.5 m off the route", off)):
        lines.append(
            f"| {name} | {r['n']} | **{r['top1']}** | {r['room']} | {r['rejected']} | "
            f"{r['cands']} | {r['wrong_m']} | {r['ms']:.1f} / {r['p90']:.1f} | "
            f"{r['index_ms']:.1f} |"
        )
    lines += [
        "",
        f"Route following between nodes more than {LONG_M:.0f} m apart along the map (route m: "
        "the shortest way over the map's edges, each as long as the straight line between "
        "its nodes' taught positions). "
        f"A run reaches the goal when the follower reports arrival and is within {REACH_M} m "
        "of the goal node's taught position (ground truth). Aim: >= 90% of building routes "
        "over 100 m reached.",
        "",
        "| runs | n | reached | route m (median, range) | goal error median (m) | "
        "cycles per taught metre | replanned | minutes per run | peak worker MiB |",
        "|---|---|---|---|---|---|---|---|---|",
        _follow_row("doors open", long_runs),
        _follow_row("a door on the route closed", door_runs),
        _follow_row("start away from the map (0.8-2 m off any node)", off_runs),
        _follow_row("all", runs),
        "",
        f"All runs: {all_reached} of {len(runs)} reached"
        + (f" ({100 * all_reached / len(runs):.0f}%)." if runs else "."),
    ]
    if planned > len(runs):
        lines.append(f"Runs done: {len(runs)} of the {planned} drawn (the rest were not run).")
    lines.append(
        f"Planned routes (from a node) that take a loop closure between nodes taught over "
        f"{FALSE_M:g} m apart: {truth['through']} of {truth['from_nodes']}"
        + (f" (the longest such leg: {truth['through_max_m']:.1f} m)." if truth["through"] else ".")
    )
    if truth["through_max_m"] > 4.0:
        lines.append(
            "A false loop closure joins two places that look alike; the planner takes such "
            "an edge as a shortcut, and the follower then homes toward a view that is not "
            "there and is lost, or reports arrival at the look-alike place."
        )
    if door_runs:
        lines.append("Doors closed: " + ", ".join(sorted({r["doors"][0] for r in door_runs})) + ".")
    fails = [r for r in runs if not r["reached"]]
    if fails:
        lines += ["", "Runs that did not reach the goal:"]
        for r in fails:
            err = r["goal_error_m"]
            lines.append(
                f"- {r['kind']} {r.get('start') or [round(v, 2) for v in r['start_pose']]} -> "
                f"{r['goal']} {' '.join(r.get('doors', []))}: {r['reason']} "
                f"(goal error {'n/a' if err is None else f'{err:.2f} m'}, "
                f"{r['replans']} replans, {r['relocalisations']} relocalisations)"
            )
    return "\n".join(lines)


def plan_summary(world: World) -> str:
    plan = world.plan
    x0, y0, x1, y1 = plan.bounds
    kinds = [room_kind(r.name) for r in plan.rooms]
    return (
        f"{x1 - x0:.1f} x {y1 - y0:.1f} m, {kinds.count('office')} offices, "
        f"{kinds.count('meeting')} meeting rooms, one open-plan area, "
        f"{kinds.count('corridor')} corridor sections and links, {len(plan.doors)} doors "
        f"of which {sum(d.name.startswith('fire_') for d in plan.doors)} fire doors"
    )


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    p = bench.parser
    p.add_argument("--cache", default=str(DEFAULT_CACHE), help="results and map (outside the repo)")
    p.add_argument("--map", default=None, help="map directory (default CACHE/map)")
    p.add_argument("--quick", action="store_true", help="a section of the route, few trials")
    p.add_argument("--stages", default="build,closures,localise,follow")
    p.add_argument("--queries", type=int, default=200, help="localiser queries on the route")
    p.add_argument("--off-queries", type=int, default=100, help="... and off it")
    p.add_argument("--long", type=int, default=4, help="runs over 100 m, doors open")
    p.add_argument("--doors", type=int, default=3, help="... with a door on the route closed")
    p.add_argument("--offmap", type=int, default=3, help="... from a start away from the map")
    p.add_argument("--jobs", type=int, default=2, help="worker processes for the runs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--cached-runs", action="store_true", help="report the runs in the cache, run no more"
    )
    args = bench.parse(argv)
    cache = Path(args.cache) / ("quick" if args.quick else "full")
    cache.mkdir(parents=True, exist_ok=True)
    map_dir = Path(args.map) if args.map else cache / "map"
    stages = set(args.stages.split(","))
    min_m = LONG_M
    if args.quick:
        args.queries, args.off_queries = min(args.queries, 10), min(args.off_queries, 5)
        args.long, args.doors, args.offmap = 1, 0, 1
        min_m = 15.0
    world = make_world("office")
    route = quick_route(world, QUICK_ROUTE_M) if args.quick else world.teach_route

    build = stage_build(cache, map_dir, args.quick) if "build" in stages else None
    print("build:", build, flush=True)
    closures = stage_closures(cache, map_dir) if "closures" in stages else None
    loc = None
    if "localise" in stages:
        loc = stage_localise(cache, map_dir, args.queries, args.off_queries, route)
    runs: list[dict[str, Any]] = []
    planned = 0
    if "follow" in stages:
        m = load_map(map_dir)
        jobs = follow_jobs(
            m, world, args.long, args.doors, args.offmap, min_m, np.random.default_rng(args.seed)
        )
        print(f"{len(jobs)} runs", flush=True)
        runs = stage_follow(cache, map_dir, jobs, args.jobs, run=not args.cached_runs)
        planned = len(jobs)
    if build is None or loc is None:
        return 0
    truth = map_truth(load_map(map_dir), runs)
    body = report(build, loc, runs, plan_summary(world), truth, closures, planned)
    bench.publish(body, write=not args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
