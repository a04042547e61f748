"""Route following in the rendered ``apartment``: arrival, closed doors, off-node starts,
a 3D flight with height changes; goal error, lateral error and cycles per metre.

    python tools/bench_follow.py                 # the full benchmark (several minutes)
    python tools/bench_follow.py --pairs 4 --doors 2 --poses 2 --flights 1 --no-write

Writes the ``follow`` section of ``BENCHMARKS.md``. The map is ``--map``
(default ``maps/apartment``), built from the simulated teach run when missing.
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402
from topo_nav.commands._args import follow_config  # noqa: E402
from topo_nav.mapping.store import load_map  # noqa: E402
from topo_nav.navigation.planner import NoRoute, edge_key, plan_route  # noqa: E402
from topo_nav.sim.floorplan import make_world  # noqa: E402
from topo_nav.sim.sweep import (  # noqa: E402
    add_sweep_arguments,
    load_once,
    run_sweep,
    write_trials_csv,
)
from topo_nav.sim.teach_repeat import follow_in_sim, route_map  # noqa: E402
from topo_nav.sim.world_maps import ensure_world_map  # noqa: E402
from topo_nav.vision.direction import best_method_for  # noqa: E402

REACH_M = 0.25  # a run "reaches the goal" when the follower says so and is this close
LOOP_DOORS = (
    "living_kitchen",
    "living_corridor",
    "kitchen_corridor",
    "study_corridor",
    "guest_corridor",
    "study_guest",
)


def _route_length(m: Any, nodes: list[str]) -> float:
    total = 0.0
    for a, b in itertools.pairwise(nodes):
        length = m.graph.edges[a, b].get("length")
        pa, pb = m.pose(a), m.pose(b)
        total += float(length) if length is not None else math.dist(pa[:3], pb[:3])
    return total


def _one(map_dir: str, job: dict[str, Any]) -> dict[str, Any]:
    """One route: a pure function of the map and the job (its seed included)."""
    m = load_once(load_map, map_dir)
    t0 = time.monotonic()
    run = follow_in_sim(
        m,
        "apartment",
        job["goal"],
        start=job.get("start"),
        start_pose=job.get("start_pose"),
        close_doors=tuple(job.get("doors", ())),
        seed=job["seed"],
        config=follow_config(job.get("direction", "auto"), m.camera, planar=True),
    )
    r = run.result
    planned = r.initial_route
    taught = _route_length(m, planned) if planned else float("nan")
    return {
        **job,
        "success": r.success,
        "reached": bool(r.success and run.goal_error_m is not None and run.goal_error_m < REACH_M),
        "goal_error_m": run.goal_error_m,
        "replans": r.replans,
        "relocalisations": r.relocalisations,
        "cycles": r.cycles,
        "lateral": run.lateral_error_m,
        "path_m": run.path_length_m,
        "straight_m": run.straight_line_m,
        "taught_m": taught,
        "reason": r.reason,
        "seconds": time.monotonic() - t0,
    }


def door_edges(m: Any, door: str) -> set[tuple[str, str]]:
    """Map edges whose straight segment between taught positions crosses ``door``."""
    closed = make_world("apartment", closed_doors=(door,))
    leaf = [s for s in closed.segments if s.kind == "door" and s.owner == door]
    out = set()
    for a, b in m.graph.edges:
        pa, pb = m.pose(a), m.pose(b)
        for s in leaf:
            if _crosses(pa[:2], pb[:2], s.a, s.b):
                out.add(edge_key(a, b))
    return out


def _crosses(p, q, a, b) -> bool:
    def orient(u, v, w):
        return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

    return orient(p, q, a) != orient(p, q, b) and orient(a, b, p) != orient(a, b, q)


def door_jobs(m: Any, n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Pairs whose shortest route crosses a loop door that has a way around."""
    nodes = list(m.nodes)
    crossing = {d: door_edges(m, d) for d in LOOP_DOORS}
    jobs: list[dict[str, Any]] = []
    for _ in range(5000):
        if len(jobs) >= n:
            break
        s, g = (str(v) for v in rng.choice(nodes, size=2, replace=False))
        route = plan_route(m.graph, s, g)
        if isinstance(route, NoRoute) or len(route.nodes) < 4:
            continue
        legs = {edge_key(*leg) for leg in route.legs}
        doors = [d for d in LOOP_DOORS if legs & crossing[d]]
        if not doors:
            continue
        door = doors[0]
        if any(j["doors"] == [door] for j in jobs) and rng.random() < 0.5:
            continue  # spread the trials over the doors
        around = plan_route(m.graph, s, g, blocked=crossing[door])
        if isinstance(around, NoRoute):
            continue
        jobs.append({"kind": "door", "start": s, "goal": g, "doors": [door]})
    return jobs


def pose_jobs(m: Any, n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Random poses in mapped rooms, 0.3 to 0.8 m from the nearest node, random heading."""
    world = make_world("apartment")
    poses = m.node_poses()
    nodes = list(poses)
    jobs: list[dict[str, Any]] = []
    while len(jobs) < n:
        base = str(rng.choice(nodes))
        x, y, _, _ = poses[base]
        r, a = rng.uniform(0.3, 0.8), rng.uniform(-math.pi, math.pi)
        px, py = x + r * math.cos(a), y + r * math.sin(a)
        room = world.room_at(px, py)
        if room is None or room != world.room_at(x, y) or world.clearance(px, py) < 0.35:
            continue
        nearest = min(nodes, key=lambda k: math.dist(poses[k][:2], (px, py)))
        if math.dist(poses[nearest][:2], (px, py)) < 0.3:
            continue
        goal = str(rng.choice([k for k in nodes if k != nearest]))
        yaw = float(rng.uniform(-math.pi, math.pi))
        jobs.append({"kind": "pose", "start_pose": [px, py, yaw], "goal": goal, "room": room})
    return jobs


def flight_runs(n: int, image: tuple[int, int]) -> list[dict[str, Any]]:
    """A flight through living room and kitchen into the corridor, height 0.6 to 1.8 m."""
    from topo_nav.sim.floorplan import densify_route
    from topo_nav.vision.camera import Equirectangular

    world = make_world("apartment")
    xy_yaw = densify_route(world.teach_route[:6], 0.1)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy_yaw[:, :2], axis=0).T))])
    z = 1.2 + 0.6 * np.sin(s / 1.5)
    poses = np.column_stack([xy_yaw[:, :2], z, xy_yaw[:, 2]])
    m = route_map(world, Equirectangular(*image), poses, spacing=0.6)
    goal = str(len(m) - 1)
    taught = _route_length(m, [str(i) for i in range(len(m))])
    out = []
    for seed in range(n):
        t0 = time.monotonic()
        run = follow_in_sim(m, world, goal, start="0", dim=3, seed=seed)
        out.append(
            {
                "kind": "flight",
                "success": run.result.success,
                "reached": bool(run.result.success and run.goal_error_m < REACH_M),
                "goal_error_m": run.goal_error_m,
                "lateral": run.lateral_error_m,
                "cycles": run.result.cycles,
                "path_m": run.path_length_m,
                "straight_m": run.straight_line_m,
                "taught_m": taught,
                "replans": run.result.replans,
                "relocalisations": run.result.relocalisations,
                "z_range": [float(z.min()), float(z.max())],
                "nodes": len(m),
                "reason": run.result.reason,
                "seconds": time.monotonic() - t0,
            }
        )
    return out


def _row(name: str, runs: list[dict[str, Any]], extra: str = "") -> str:
    if not runs:
        return f"| {name} | 0 | - | - | - | - | - | - | - | - |"
    reached = np.mean([r["reached"] for r in runs])
    err = np.array([r["goal_error_m"] for r in runs if r["goal_error_m"] is not None])
    lat_med = np.median([r["lateral"]["median"] for r in runs if r["lateral"]])
    lat_max = np.max([r["lateral"]["max"] for r in runs if r["lateral"]])
    taught = np.array([r["taught_m"] for r in runs], dtype=float)
    cpm = np.array([r["cycles"] for r in runs]) / np.where(taught > 0, taught, np.nan)
    straight = np.array([r["straight_m"] for r in runs])
    ratio = np.array([r["path_m"] for r in runs]) / np.maximum(straight, 1e-9)
    replans = np.mean([r["replans"] > 0 for r in runs])
    return (
        f"| {name} | {len(runs)} | {100 * reached:.0f}% | {np.median(err):.3f} | "
        f"{np.percentile(err, 90):.3f} | {lat_med:.3f} / {lat_max:.2f} | "
        f"{np.nanmedian(cpm):.1f} | {np.median(straight):.2f} | {np.median(ratio):.2f} | "
        f"{100 * replans:.0f}%{extra} |"
    )


def _shown(path: str) -> str:
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    p = bench.parser
    p.add_argument("--map", default=str(ROOT / "maps" / "apartment"))
    p.add_argument("--pairs", type=int, default=20)
    p.add_argument("--doors", type=int, default=10)
    p.add_argument("--poses", type=int, default=10)
    p.add_argument("--flights", type=int, default=3)
    p.add_argument(
        "--bisector",
        type=int,
        default=10,
        help="pairs rerun with the paper's bisector law instead of the default direction",
    )
    add_sweep_arguments(p, str(ROOT / "benchmarks" / "follow_trials.csv"))
    p.add_argument("--seed", type=int, default=0)
    args = bench.parse(argv)

    m, built = ensure_world_map(args.map, "apartment", show_progress=True)
    rng = np.random.default_rng(args.seed)
    nodes = list(m.nodes)
    jobs: list[dict[str, Any]] = []
    for _ in range(args.pairs):
        s, g = (str(v) for v in rng.choice(nodes, size=2, replace=False))
        jobs.append({"kind": "pair", "start": s, "goal": g})
    jobs += [{**j, "kind": "bis", "direction": "bisector"} for j in jobs[: args.bisector]]
    jobs += door_jobs(m, args.doors, rng)
    jobs += pose_jobs(m, args.poses, rng)
    for i, job in enumerate(jobs):
        job["seed"] = args.seed * 1000 + i

    def show(_: int, r: dict[str, Any]) -> dict[str, Any]:
        err = r["goal_error_m"]
        print(
            f"{r['kind']:5} {r.get('start') or 'pose'}->{r['goal']} "
            f"{'ok ' if r['reached'] else 'BAD'} err={err if err is None else round(err, 3)} "
            f"cycles={r['cycles']} replans={r['replans']} reloc={r['relocalisations']} "
            f"{r.get('doors', '')} {r['reason']} ({r['seconds']:.0f} s)",
            flush=True,
        )
        return r

    t0 = time.monotonic()
    results = run_sweep(
        _one, jobs, workers=args.workers, scheduler=args.scheduler, progress=False,
        common=args.map, label="routes", keep=show,
    )  # fmt: skip
    cam = m.camera
    flights = flight_runs(args.flights, (cam.width, cam.height)) if args.flights else []
    for r in flights:
        print(f"flight err={r['goal_error_m']:.3f} cycles={r['cycles']} {r['reason']}")
    elapsed = time.monotonic() - t0

    by = {k: [r for r in results if r["kind"] == k] for k in ("pair", "bis", "door", "pose")}
    same = {(r["start"], r["goal"]) for r in by["bis"]}
    auto_same = [r for r in by["pair"] if (r["start"], r["goal"]) in same]
    doors = by["door"]
    noticed = sum(r["replans"] > 0 for r in doors)
    arrived_after_replan = sum(r["replans"] > 0 and r["reached"] for r in doors)
    header = (
        "| runs | n | reach goal | goal error median (m) | p90 (m) | "
        "lateral error median / max (m) | cycles per taught metre | "
        "straight line median (m) | path / straight line | runs that replanned |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [
        "## Route following (`tools/bench_follow.py`)",
        "",
        f"Map `{_shown(args.map)}`"
        f" ({len(m)} nodes, {m.graph.number_of_edges()} edges, "
        f"{len(m.loop_closures())} loop closures{', built for this run' if built else ''}); "
        f"camera {cam.width} x {cam.height} equirectangular; unicycle ground robot, "
        f"max step 0.15 m per cycle; the direction of each leg is the default for this camera "
        f"(`best_method_for` of a ground robot: `{best_method_for(cam, planar=True)}`) "
        f"with the step "
        f"length of the homing law on all pairs of up to 120 verified matches; one row repeats 10 "
        f"pairs with the paper's bisector law as the direction. A run reaches the goal "
        f"when the follower reports arrival from the "
        f"images and the ground-truth distance to the goal node's taught position is "
        f"under {REACH_M} m. Lateral error: distance of the driven path (ground truth) "
        f"from the straight segments between the taught positions of every leg tried "
        f"and of the final route (median of the run medians / worst point of any run). "
        f"Cycles per taught metre: cycles over the taught length of the "
        f"planned route; the straight-line start-goal distance is the baseline for the "
        f"driven path length.",
        "",
        header,
        _row("random node pairs", by["pair"]),
        _row(
            f"the first {len(auto_same)} of them (default: "
            f"{best_method_for(cam, planar=True)} direction)",
            auto_same,
        ),
        _row(f"the same {len(by['bis'])} with the paper's bisector law", by["bis"]),
        _row("door on the shortest route closed", doors),
        _row("random poses in mapped rooms (localise first)", by["pose"]),
        _row("3D flight, height 0.6-1.8 m (taught route map)", flights),
        "",
        f"Closed doors: {noticed}/{len(doors)} runs noticed (leg failed, replanned), "
        f"{arrived_after_replan}/{len(doors)} replanned and arrived. Doors closed: "
        + ", ".join(sorted({r["doors"][0] for r in doors}))
        + ".",
    ]
    fails = [r for r in results + flights if not r["reached"]]
    if fails:
        lines.append("")
        lines.append("Runs that did not reach the goal:")
        for r in fails:
            err = r["goal_error_m"]
            lines.append(
                f"- {r['kind']} {r.get('start') or r.get('start_pose')} -> {r.get('goal')}"
                f" {r.get('doors', '')}: {r['reason']}"
                f" (goal error {'n/a' if err is None else f'{err:.2f} m'})"
            )
    lines.append("")
    where = args.scheduler or f"{args.workers} worker(s)"
    lines.append(f"Wall time {elapsed / 60:.1f} min with {where}.")
    if not args.no_write:
        csv = write_trials_csv(args.trials_csv, results + flights)
        lines.append(f"One row per run (seed, start, goal, result): `{_shown(str(csv))}`.")
    bench.publish(lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
