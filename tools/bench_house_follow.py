"""Routes followed in the ``house`` stand-in with the panorama defaults, on maps whose loop
closures are checked against the teach run's odometry, by their direction alone, or not.

    python tools/bench_house_follow.py                       # 1024 x 512, 8 routes
    python tools/bench_house_follow.py --size 2048x1024 --routes 4 --no-write

Each map is taught as ``topo-nav map build --world house --camera equirect:WxH --step
0.3`` teaches (the real-image defaults: XFeat on tiles at the image's own resolution),
once with ``MapBuilderConfig.loop_turn_deg`` at its default and once at 180 (the check
off); the unchecked map's closures are also searched again with the check on and no
odometry (``close_loops``, as a merge searches them). Its loop closures are scored on
the ground truth: one is false when under 10% of its inliers lie within 1 degree of the
two views' true epipolar geometry. Routes start within 0.3 m of a node, at any heading,
and end at a node in another room; a route arrives when the follower says so within
0.25 m of the goal. Writes the ``house_follow`` section of ``BENCHMARKS.md``. Rendered: a
check of the follower on plain walls, not a choice of a default.
"""

from __future__ import annotations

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

from _house_views import true_essential  # noqa: E402

from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.core.epipolar import angular_residuals  # noqa: E402
from topo_nav.mapping.builder import MapBuilderConfig, build_map  # noqa: E402
from topo_nav.mapping.merge import close_loops  # noqa: E402
from topo_nav.mapping.store import load_map, save_map  # noqa: E402
from topo_nav.sim.floorplan import make_world  # noqa: E402
from topo_nav.sim.source import SimSource  # noqa: E402
from topo_nav.sim.teach_repeat import follow_in_sim  # noqa: E402
from topo_nav.vision.camera import Equirectangular  # noqa: E402
from topo_nav.vision.matching import match_snapshots  # noqa: E402

REACH_M = 0.25  # as bench_follow: the follower says arrived, this close to the goal
STEP_M = 0.3  # teach frames this far apart (the CLI's --step)
START_OFF_M = 0.3  # a route starts this far from a node at most
FALSE_SHARE = 0.1  # a closure with fewer of its inliers on the true geometry is false
CHECKS = {"checked": MapBuilderConfig().loop_turn_deg, "unchecked": 180.0}  # the default, off
#: The unchecked map's closures searched again with the check on but no odometry, as a
#: merge or ``--extend`` searches them (``close_loops``): the direction alone is judged.
AGAIN = "searched again"


def _build(size: tuple[int, int], turn_deg: float, out: str) -> tuple[str, float]:
    """Teach the house into ``out``; returns the path and the build's wall time."""
    world, camera = make_world("house"), Equirectangular(*size)
    t0 = time.perf_counter()
    source = SimSource(world, camera, step=STEP_M)
    m = build_map(source, camera, MapBuilderConfig(loop_turn_deg=turn_deg))
    save_map(m, out)
    return out, time.perf_counter() - t0


def _search_again(unchecked: str, out: str) -> tuple[str, float]:
    """The unchecked map with its closures searched again (:data:`AGAIN`); the path and
    the search's wall time."""
    t0 = time.perf_counter()
    m = load_map(unchecked)
    close_loops(m)
    save_map(m, out)
    return out, time.perf_counter() - t0


def _closures(path: str) -> dict[str, int]:
    """The map's loop closures: all, over 2 m apart, and false (module docstring)."""
    m = load_map(path)
    rows = {"closures": 0, "over_2m": 0, "false": 0}
    for a, b, d in m.graph.edges(data=True):
        if d["kind"] != "loop_closure":
            continue
        pa, pb = m.pose(a), m.pose(b)
        vm = match_snapshots(m.snapshot(a), m.snapshot(b), np.random.default_rng(0), m.vision)
        rows["closures"] += 1
        rows["over_2m"] += math.dist(pa[:2], pb[:2]) > 2.0
        if math.dist(pa[:3], pb[:3]) > 1e-6 and vm.inliers:
            r = angular_residuals(true_essential(pa, pb), vm.current_bearings, vm.home_bearings)
            rows["false"] += float(np.mean(np.degrees(r) < 1.0)) < FALSE_SHARE
    return rows


def routes(path: str, count: int, seed: int) -> list[tuple[tuple[float, ...], str]]:
    """``count`` seeded routes: a start within ``START_OFF_M`` of a node, at any heading,
    and a goal node in another room."""
    m, world = load_map(path), make_world("house")
    rng = np.random.default_rng(seed)
    nodes = sorted(m.graph.nodes, key=int)
    room = {n: world.room_at(*m.pose(n)[:2]) for n in nodes}
    out = []
    for _ in range(count):
        start = str(rng.choice(nodes))
        x, y, z, _ = m.pose(start)
        r, a = START_OFF_M * math.sqrt(rng.uniform()), rng.uniform(-math.pi, math.pi)
        pose = (x + r * math.cos(a), y + r * math.sin(a), z, float(rng.uniform(-math.pi, math.pi)))
        goal = str(rng.choice([n for n in nodes if room[n] != room[start]]))
        out.append((pose, goal))
    return out


def _follow(path: str, start: tuple[float, ...], goal: str, seed: int) -> dict[str, Any]:
    run = follow_in_sim(load_map(path), "house", goal, start_pose=start, seed=seed)
    error = run.goal_error_m if run.goal_error_m is not None else math.inf
    return {
        "arrived": bool(run.result.success and error <= REACH_M),
        "goal_error_m": error,
        "cycles": run.result.cycles,
        "replans": run.result.replans,
        "reason": run.result.reason,
    }


def _cell(r: dict[str, Any]) -> str:
    """One route's goal error and cycles, and the follower's reason where it did not arrive."""
    cell = f"{r['goal_error_m']:.2f} m, {r['cycles']}"
    return cell if r["arrived"] else f"{cell} ({r['reason']})"


def _label(name: str) -> str:
    """A map's row label: its check, and how its closures were searched."""
    if name == AGAIN:
        return f"`loop_turn_deg` {CHECKS['checked']:g}, searched again (`close_loops`)"
    return f"`loop_turn_deg` {CHECKS[name]:g} ({name})"


def section(size: str, built: dict, closures: dict, runs: dict, wall_s: float) -> str:
    """The ``house_follow`` section."""
    rows = []
    for name, rs in runs.items():
        arrived = [r for r in rs if r["arrived"]]
        errs = [r["goal_error_m"] for r in arrived]
        c = closures[name]
        rows.append((
            _label(name), c["closures"], c["over_2m"], c["false"],
            f"{len(arrived)} of {len(rs)}",
            f"{statistics.median(errs):.3f}" if errs else "-",
            statistics.median(r["cycles"] for r in rs),
            sum(r["replans"] for r in rs),
            f"{built[name]:.0f}",
        ))  # fmt: skip
    head = (
        "map", "loop closures", "over 2 m apart", "false", "routes arrived",
        "goal error of those (m)", "cycles (median)", "replans", "build or search (s)",
    )  # fmt: skip
    per = [
        (k + 1, *(_cell(r) for r in (runs[n][k] for n in runs)))
        for k in range(len(next(iter(runs.values()))))
    ]
    return "\n".join([
        f"## Routes in the `house` stand-in, {size} panoramas (real-image defaults)\n",
        f"The house taught as `topo-nav map build --world house --camera equirect:{size} "
        f"--step {STEP_M}` teaches it, with the loop closures checked against the teach "
        "run's odometry (`MapBuilderConfig.loop_turn_deg`, the default) and not, and the "
        "unchecked map's closures searched again as a merge or `--extend` searches them: no "
        "odometry, so a closure's direction must only be one a robot could home on from "
        "both ends (`closure_checks.cannot_home`). A closure "
        f"is false when under {FALSE_SHARE:.0%} of its inliers lie within 1 deg of the true "
        f"geometry. Routes start within {START_OFF_M} m of a node at any heading and end at a "
        "node in another room; "
        f"arrived: the follower says so within {REACH_M} m. Rendered: a check of the "
        "follower where walls are plain, not a choice of a default.\n",
        table(head, rows),
        "",
        table(("route", *(f"{n}: goal error, cycles" for n in runs)), per),
        "",
        f"Wall time {wall_s / 60:.1f} min on 2 cores.",
    ])  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    bench.parser.add_argument("--size", default="1024x512", help="panorama size WxH")
    bench.parser.add_argument("--routes", type=int, default=8)
    bench.parser.add_argument("--seed", type=int, default=0)
    bench.parser.add_argument("--jobs", type=int, default=2)
    args = bench.parse(argv)
    size = tuple(int(v) for v in args.size.lower().split("x"))
    if len(size) != 2 or args.routes < 1 or args.jobs < 1:
        bench.parser.error("--size is WxH; --routes and --jobs are at least 1")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.jobs) as pool:
        jobs = {n: pool.submit(_build, size, d, str(Path(tmp) / n)) for n, d in CHECKS.items()}
        paths, built = {}, {}
        for name, job in jobs.items():
            paths[name], built[name] = job.result()
        paths[AGAIN], built[AGAIN] = _search_again(paths["unchecked"], str(Path(tmp) / "again"))
        closures = dict(zip(paths, pool.map(_closures, paths.values()), strict=True))
        drawn = routes(paths["checked"], args.routes, args.seed)
        futures = {
            n: [pool.submit(_follow, p, start, goal, k) for k, (start, goal) in enumerate(drawn)]
            for n, p in paths.items()
        }
        runs = {n: [f.result() for f in fs] for n, fs in futures.items()}
    bench.publish(section(args.size, built, closures, runs, time.perf_counter() - t0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
