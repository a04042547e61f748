"""Measure the localiser: top-1 accuracy, rejection of unmapped places, query time vs size.

1. Top-1 accuracy on ``maps/apartment``: views rendered at random poses along the
   taught path (a random point of the densified teach route, a random heading, fresh
   pixel noise). Correct = the node nearest to the query by ground truth, or a graph
   neighbour of it.
2. Rejection: a map taught on ``apartment`` with a route that never enters the
   bedroom; views rendered at random poses inside the bedroom must come back "not in
   the map".
3. Query time for maps of 100, 1,000 and 10,000 nodes. Rendering 10,000 keyframes is
   too slow for this machine, so the larger maps are grown from the apartment map's
   real nodes: each copy keeps a node's keypoints and bearings and flips 10% of its
   descriptor bits at random (a new index is trained on every map). Queries are real
   rendered views; the time covers index scoring and the geometric verification of
   the top candidates (constant in the map size), reported apart.

Usage: ``python tools/bench_localise.py [--queries 200] [--reject 100] [--sizes 100,1000,10000]``.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402
from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.mapping.builder import MapBuilderConfig, build_map  # noqa: E402
from topo_nav.mapping.localise import Localiser, LocaliserConfig, ensure_index  # noqa: E402
from topo_nav.mapping.store import load_map  # noqa: E402
from topo_nav.mapping.topomap import TopoMap  # noqa: E402
from topo_nav.sim.floorplan import densify_route, make_world  # noqa: E402
from topo_nav.sim.source import CAMERA_HEIGHT_M, SimSource, render_view  # noqa: E402


def random_path_poses(world, n: int, rng: np.random.Generator, route=None) -> list[tuple]:
    """``n`` poses at random points of the densified route, random headings."""
    r = densify_route(route if route is not None else world.teach_route, 0.05)
    out = []
    for _ in range(n):
        i = int(rng.integers(len(r) - 1))
        f = rng.random()
        x, y = (r[i, :2] * (1 - f) + r[i + 1, :2] * f).tolist()
        out.append((x, y, CAMERA_HEIGHT_M, float(rng.uniform(-np.pi, np.pi))))
    return out


def accuracy(m: TopoMap, world, n: int, rng: np.random.Generator) -> dict:
    loc = Localiser(m)
    ids = list(m.node_poses())
    xy = np.array([m.pose(i)[:2] for i in ids])
    good, rejected, times, ranks = 0, 0, [], []
    for k, pose in enumerate(random_path_poses(world, n, rng)):
        snap = loc.snapshot(render_view(world, m.camera, pose, seed=1000 + k))
        t = time.perf_counter()
        ans = loc.localise(snap)
        times.append(time.perf_counter() - t)
        nearest = ids[int(np.argmin(np.hypot(*(xy - pose[:2]).T)))]
        ok = {nearest, *m.graph.neighbors(nearest)}
        good += ans.node in ok
        rejected += not ans.in_map
        ranks.append(next((r for r, c in enumerate(ans.candidates) if c.node in ok), None))
    in_top = sum(r is not None for r in ranks)
    return {
        "n": n,
        "top1": good / n,
        "rejected": rejected / n,
        "candidate_recall": in_top / n,
        "median_ms": 1e3 * statistics.median(times),
        "detector": m.vision.features.detector,
        "words": int(loc.index.vocabulary.words),
    }


def rejection(n: int, rng: np.random.Generator, step: float) -> dict:
    """Teach apartment without the bedroom, then query views from inside the bedroom."""
    world = make_world("apartment")
    full = list(world.teach_route)
    route = [w for w in full if not (w[0] == 10.25 and w[1] > 4.0)]  # the bedroom spur
    camera = load_map(ROOT / "maps" / "apartment").camera
    t = time.perf_counter()
    source = SimSource(world, camera, step=step, route=route)
    m = build_map(source, camera, MapBuilderConfig())
    build_s = time.perf_counter() - t
    loc = Localiser(m)
    bedroom = world.plan.room("bedroom").bounds
    x0, y0, x1, y1 = bedroom
    rejected, inliers, matches = 0, [], []
    for k in range(n):
        # Inside the bedroom, at least 1 m from the wall with the door (y = 4.5).
        x, y = rng.uniform(x0 + 0.4, x1 - 0.4), rng.uniform(y0 + 1.0, y1 - 0.4)
        pose = (x, y, CAMERA_HEIGHT_M, float(rng.uniform(-np.pi, np.pi)))
        ans = loc.localise(loc.snapshot(render_view(world, camera, pose, seed=5000 + k)))
        rejected += not ans.in_map
        inliers.append(max((c.inliers for c in ans.candidates), default=0))
        matches.append(max(ans.matches.values(), default=0))
    return {
        "n": n,
        "rejected": rejected / n,
        "nodes": len(m),
        "build_s": build_s,
        "max_inliers": max(inliers),
        "max_matches": max(matches),
        "median_matches": statistics.median(matches),
        "threshold": loc.config.min_inliers,
    }


def grown_map(base: TopoMap, size: int, rng: np.random.Generator) -> TopoMap:
    """``size`` nodes: the base map's nodes, then perturbed copies of them."""
    m = TopoMap(camera=base.camera, vision=base.vision, localiser=base.localiser)
    nodes = base.nodes
    for i in range(size):
        s = base.snapshot(nodes[i % len(nodes)])
        desc = s.descriptors
        if i >= len(nodes):
            flips = np.packbits(rng.random((desc.shape[0], desc.shape[1] * 8)) < 0.10, axis=1)
            desc = desc ^ flips
        m.add_node(str(i), Snapshot(s.keypoints_px, s.bearings, desc, None, s.pose))
    return m


def scaling(base: TopoMap, world, sizes: list[int], queries: int, rng) -> list[dict]:
    poses = random_path_poses(world, queries, rng)
    loc0 = Localiser(base)
    snaps = [
        loc0.snapshot(render_view(world, base.camera, p, seed=9000 + k))
        for k, p in enumerate(poses)
    ]
    rows = []
    for size in sizes:
        m = grown_map(base, size, rng)
        t = time.perf_counter()
        index = m.index = ensure_index(m, LocaliserConfig())
        build_s = time.perf_counter() - t
        loc = Localiser(m, LocaliserConfig())
        t_index, t_total, cpu_total = [], [], []
        for s in snaps:
            t = time.perf_counter()
            index.scores(s.descriptors)
            t_index.append(time.perf_counter() - t)
            t, c = time.perf_counter(), time.process_time()
            loc.localise(s)
            t_total.append(time.perf_counter() - t)
            cpu_total.append(time.process_time() - c)
        rows.append(
            {
                "nodes": size,
                "words": index.vocabulary.words,
                "index_ms": 1e3 * statistics.median(t_index),
                "total_ms": 1e3 * statistics.median(t_total),
                "cpu_ms": 1e3 * statistics.median(cpu_total),
                "build_s": build_s,
                "postings": int(index.inverted.place.size),
            }
        )
        print(f"  {size} nodes: {rows[-1]}", file=sys.stderr)
    return rows


def accuracy_section(acc: dict, rej: dict, nodes: int) -> str:
    rows = [
        "| measure | result | aim |",
        "|---|---|---|",
        f"| top-1 accuracy, {acc['n']} views at random poses on the taught path of "
        f"`apartment` ({nodes} nodes) | **{100 * acc['top1']:.1f}%** | >= 95% |",
        f'| ... views wrongly rejected ("not in the map") | {100 * acc["rejected"]:.1f}% | |',
        f"| ... a correct node among the 5 candidates | {100 * acc['candidate_recall']:.1f}% | |",
        f"| rejection, {rej['n']} views inside the bedroom, map taught without it "
        f"({rej['nodes']} nodes) | **{100 * rej['rejected']:.1f}%** | >= 90% |",
        "| ... ratio-tested matches of their best candidate: median, max | "
        f"{rej['median_matches']:g}, {rej['max_matches']} | |",
        f"| ... most inliers any of their candidates had | {rej['max_inliers']} | |",
        "| median query time on `apartment` (index and verification) | "
        f"{acc['median_ms']:.1f} ms | |",
    ]
    table = "\n".join(rows)
    return f"""## Localiser: accuracy and rejection (`tools/bench_localise.py`)

Place index: hierarchical k-majority vocabulary of binary words over the map's own
features ({acc["detector"]}; a float descriptor is one bit per dimension, set above its
median), branching 10, {acc["words"]:,} words here (10^4 up to a million descriptors, 10^5
above), tf-idf weights, inverted index, L1 score. The 5 best-scoring nodes are verified by
ratio-tested matching of their 300 strongest features and RANSAC on the epipolar
constraint (planar model, the map's setting); a node verifies with at least
{rej["threshold"]} inliers, and verified nodes rank by the RMS separation-angle error of
their inliers.

{table}

Correct = the node nearest to the query by ground truth, or a graph neighbour of it.
Bedroom views are drawn at least 1 m from the wall holding its door.
"""


def scaling_section(rows: list[dict], queries: int, base_nodes: int) -> str:
    r0 = rows[0]
    table = "\n".join(
        f"| {r['nodes']:,} | {r['words']:,} | {r['index_ms']:.2f} | "
        f"{r['index_ms'] / r0['index_ms']:.1f}x | {r['total_ms']:.1f} | "
        f"{r['total_ms'] / r0['total_ms']:.2f}x | {r['cpu_ms']:.1f} | "
        f"{r['postings']:,} | {r['build_s']:.0f} |"
        for r in rows
    )
    last = rows[-1]
    return f"""## Localiser: query time against map size (`tools/bench_localise.py`)

Median of {queries} rendered queries per map. Maps above {base_nodes} nodes are grown from
the real `apartment` nodes by copies with 10% of their descriptor bits flipped
(rendering 10,000 keyframes is too slow here); each map trains its own vocabulary.
"index" is scoring every node (wall time); "total" adds the geometric verification of
the 5 best, whose cost does not depend on the map's size (wall time, and the
process's CPU time, which leaves out time spent waiting for a core while other jobs
ran). The copies make a pessimistic map for the index: each query word is held by
about {last["nodes"] // base_nodes} near-identical nodes, as after that many passes over
one route.

| nodes | words | index ms | vs 100 | total ms | vs 100 | total CPU ms | postings | index build s |
|---|---|---|---|---|---|---|---|---|
{table}

Node count grows {last["nodes"] / r0["nodes"]:.0f}x; index time grows
{last["index_ms"] / r0["index_ms"]:.1f}x and total query time
{last["total_ms"] / r0["total_ms"]:.2f}x. Taken on the shared 2-core machine while
other jobs ran (load average {os.getloadavg()[0]:.1f} at the end): upper bounds.
"""


def main() -> int:
    bench = Benchmark(__doc__, __file__)
    p = bench.parser
    p.add_argument("--part", choices=("all", "accuracy", "scaling"), default="all")
    p.add_argument("--queries", type=int, default=200)
    p.add_argument("--reject", type=int, default=100)
    p.add_argument("--timing-queries", type=int, default=30)
    p.add_argument("--sizes", default="100,1000,10000")
    p.add_argument("--step", type=float, default=0.1, help="teach-run frame spacing (m)")
    p.add_argument("--seed", type=int, default=0)
    args = bench.parse()
    rng = np.random.default_rng(args.seed)
    base = load_map(ROOT / "maps" / "apartment")
    world = make_world("apartment")
    if args.part in ("all", "accuracy"):
        acc = accuracy(base, world, args.queries, rng)
        print(f"accuracy: {acc}", file=sys.stderr)
        rej = rejection(args.reject, rng, args.step)
        print(f"rejection: {rej}", file=sys.stderr)
        body = accuracy_section(acc, rej, len(base))
        bench.publish(body)
    if args.part in ("all", "scaling"):
        sizes = [int(s) for s in args.sizes.split(",")]
        rows = scaling(base, world, sizes, args.timing_queries, rng)
        body = scaling_section(rows, args.timing_queries, len(base))
        bench.publish(body, part="scaling")
    return 0


if __name__ == "__main__":
    sys.exit(main())
