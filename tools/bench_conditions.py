"""Route following in the rendered ``apartment`` when the repeat differs from the teach
run: each condition of :mod:`topo_nav.sim.conditions` alone, on the same node pairs, with
the map ``maps/apartment`` taught without conditions.

    python tools/bench_conditions.py              # the full benchmark (about 15 min, 2 cores)
    python tools/bench_conditions.py --quick      # 3 routes per condition, prints only

Beside each condition alone, a ``night, learned`` row repeats the night routes on a map
that learned one night run of each route first (``follow --learn``: the views at the
nodes it reached, as new experiences), run with other condition and noise seeds than
the measured ones.

Writes the ``conditions`` section of ``BENCHMARKS.md``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402
from topo_nav.mapping.localise import ensure_index  # noqa: E402
from topo_nav.mapping.store import load_map, save_map  # noqa: E402
from topo_nav.navigation.follow import FollowConfig  # noqa: E402
from topo_nav.sim.conditioned_robot import follow_under, taught_length  # noqa: E402
from topo_nav.sim.conditions import NAMES, Conditions  # noqa: E402
from topo_nav.sim.sweep import (  # noqa: E402
    add_sweep_arguments,
    load_once,
    run_sweep,
    write_trials_csv,
)
from topo_nav.sim.world_maps import ensure_world_map  # noqa: E402
from topo_nav.vision.direction import METHODS, best_method_for  # noqa: E402

REACH_M = 0.25  # as tools/bench_follow.py: arrival reported and this close to the goal
TARGET = 0.9


def _one(map_dir: str, job: dict[str, Any]) -> dict[str, Any]:
    """One route: a pure function of the map and the job (its seed included)."""
    m = load_once(load_map, map_dir)
    t0 = time.monotonic()
    name = job["condition"].split(",")[0]
    names = () if name == "none" else (name,)
    learn = bool(job.get("learn"))
    direction = job.get("direction", "auto")
    config = FollowConfig(
        direction=best_method_for(m.camera, planar=True) if direction == "auto" else direction,
        learn=learn,
        on_no_direction=job.get("on_no_direction", "law"),
        near_home_rad=job.get("near_home_rad"),
    )
    run, robot = follow_under(
        m,
        "apartment",
        job["goal"],
        Conditions(names, seed=job["condition_seed"]),
        start=job["start"],
        seed=job["seed"],
        config=config,
    )
    r = run.result
    taught = taught_length(m, r.initial_route) if r.initial_route else float("nan")
    return {
        **job,
        "reached": bool(r.success and run.goal_error_m is not None and run.goal_error_m < REACH_M),
        "success": r.success,
        "goal_error_m": run.goal_error_m,
        "relocalisations": r.relocalisations,
        "replans": r.replans,
        "cycles": r.cycles,
        "taught_m": taught,
        "collisions": run.collisions,
        "reason": r.reason,
        "boxes": len(robot.view.boxes),
        "people": len(robot.view.people),
        "seconds": time.monotonic() - t0,
        **({"learned": r.learned} if learn else {}),
    }


def _row(name: str, runs: list[dict[str, Any]]) -> str:
    reached = np.mean([r["reached"] for r in runs])
    err = np.array([r["goal_error_m"] for r in runs if r["goal_error_m"] is not None])
    err_ok = np.array([r["goal_error_m"] for r in runs if r["reached"]])
    taught = np.array([r["taught_m"] for r in runs], dtype=float)
    cpm = np.array([r["cycles"] for r in runs]) / np.where(taught > 0, taught, np.nan)
    reloc = np.array([r["relocalisations"] for r in runs])
    mark = "" if reached >= TARGET else " (below target)"
    med_ok = f"{np.median(err_ok):.3f}" if len(err_ok) else "-"
    return (
        f"| {name} | {len(runs)} | {100 * reached:.0f}%{mark} | {med_ok} | "
        f"{np.median(err):.3f} / {err.max():.2f} | {reloc.mean():.1f} ({reloc.max()}) | "
        f"{np.mean([r['replans'] for r in runs]):.1f} | {np.nanmedian(cpm):.1f} | "
        f"{np.median([r['seconds'] for r in runs]):.0f} |"
    )


def _shown(path: str) -> str:
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    p = bench.parser
    p.add_argument("--map", default=str(ROOT / "maps" / "apartment"))
    p.add_argument("--routes", type=int, default=8, help="node pairs per condition")
    p.add_argument("--condition", action="append", choices=NAMES, help="only these (repeatable)")
    add_sweep_arguments(p, str(ROOT / "benchmarks" / "conditions_trials.csv"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--on-no-direction",
        choices=("law", "recover"),
        default=FollowConfig().on_no_direction,
        help="the follower's answer to 'no direction' (FollowConfig.on_no_direction)",
    )
    p.add_argument(
        "--direction",
        choices=("auto", *METHODS),
        default="auto",
        help="the follower's direction estimator (auto: best_method_for the map's camera)",
    )
    p.add_argument(
        "--near-home-rad",
        type=float,
        default=FollowConfig().near_home_rad,
        help="leave out landmarks that disagree near the target (FollowConfig.near_home_rad)",
    )
    p.add_argument("--quick", action="store_true", help="3 routes per condition, print only")
    p.add_argument(
        "--no-learn", action="store_true", help="leave out the night row on a learned map"
    )
    args = bench.parse(argv)
    if args.quick:
        args.routes, args.no_write = 3, True

    m, _ = ensure_world_map(args.map, "apartment", show_progress=True)
    rng = np.random.default_rng(args.seed)
    nodes = list(m.nodes)
    pairs = [
        tuple(str(v) for v in rng.choice(nodes, size=2, replace=False)) for _ in range(args.routes)
    ]
    conditions = ["none", *(args.condition or NAMES)]
    jobs = []
    for c in conditions:
        for i, (s, g) in enumerate(pairs):
            seed = args.seed * 1000 + i
            jobs.append(
                {"condition": c, "start": s, "goal": g, "seed": seed, "condition_seed": seed,
                 "on_no_direction": args.on_no_direction, "direction": args.direction,
                 "near_home_rad": args.near_home_rad}
            )  # fmt: skip

    def show(_: int, r: dict[str, Any]) -> dict[str, Any]:
        err = r["goal_error_m"]
        print(
            f"{r['condition']:15} {r['start']}->{r['goal']} {'ok ' if r['reached'] else 'BAD'} "
            f"err={err if err is None else round(err, 3)} cycles={r['cycles']} "
            f"reloc={r['relocalisations']} replans={r['replans']} {r['reason']} "
            f"({r['seconds']:.0f} s)",
            flush=True,
        )
        return r

    def sweep(map_dir: str, todo: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return run_sweep(
            _one, todo, workers=args.workers, scheduler=args.scheduler, progress=False,
            common=map_dir, label="routes", keep=show,
        )  # fmt: skip

    t0 = time.monotonic()
    results: list[dict[str, Any]] = sweep(args.map, jobs)
    learned_row = "night, learned" if "night" in conditions and not args.no_learn else None
    learned_nodes, learned_counts = 0, {}
    if learned_row:
        # One night run of each route with other seeds learns; the grown map is then
        # measured on the night jobs' own seeds.
        night = [j for j in jobs if j["condition"] == "night"]
        teach = [
            {**j, "condition": "night,learning", "seed": j["seed"] + 500,
             "condition_seed": j["condition_seed"] + 500, "learn": True}
            for j in night
        ]  # fmt: skip
        grown = load_map(args.map)
        for r in sweep(args.map, teach):
            for node, snap in r["learned"].items():
                grown.add_experience(node, snap)
                learned_nodes += 1
        grown.index = ensure_index(grown)
        with tempfile.TemporaryDirectory() as tmp:
            save_map(grown, Path(tmp) / "learned")
            again = [{**j, "condition": learned_row} for j in night]
            results += sweep(str(Path(tmp) / "learned"), again)
        conditions.append(learned_row)
        learned_counts = grown.experience_counts()
    elapsed = time.monotonic() - t0
    by = {c: [r for r in results if r["condition"] == c] for c in conditions}
    cam = m.camera
    lines = [
        "## Route following under changed conditions (`tools/bench_conditions.py`)",
        "",
        f"Map `maps/apartment` ({len(m)} nodes) taught without conditions; camera "
        f"{cam.width} x {cam.height} equirectangular; the repeat renders the apartment "
        f"under one condition of `topo_nav.sim.conditions` at a time (`none` is the plain "
        f"`SimRobot` view), on the same {len(pairs)} random node pairs, each route with its "
        f"own condition seed (furniture layout, people, lamps, camera offset). The follower "
        f"and its settings are those of `tools/bench_follow.py` (direction "
        f"{'from `best_method_for`' if args.direction == 'auto' else f'`{args.direction}`'}; "
        f"where it finds no direction: `{args.on_no_direction}`, "
        f"`FollowConfig.on_no_direction`; a target that does not match from the node "
        f"before it is bridged, `FollowConfig.bridge`; a view the relocaliser finds "
        f"nowhere is placed among the nodes around the leg, `near_min_inliers`). A route "
        f"is reached when the follower reports arrival and the "
        f"ground-truth goal error is under {REACH_M} m; target: at least "
        f"{100 * TARGET:.0f}% under each condition. Goal error of reached routes (median), "
        f"and of all routes (median / worst); relocalisations per route (mean, worst); "
        f"cycles per metre of the planned route's taught length.",
        *(
            [
                "",
                f"`{learned_row}`: the night routes again on a map that first learned one "
                f"night run of each route with other seeds (condition seed and run seed + "
                f"500): {learned_nodes} node views learned, "
                f"{sum(1 for v in learned_counts.values() if v > 1)} of {len(m)} nodes with "
                f"a night experience, at most "
                f"{max(learned_counts.values())} snapshots per node.",
            ]
            if learned_row
            else []
        ),
        "",
        "| condition | routes | reached | goal error, reached (m) | goal error all: median / "
        "max (m) | relocalisations mean (max) | replans mean | cycles per taught metre | "
        "seconds per route |",
        "|---|---|---|---|---|---|---|---|---|",
        *(_row(c, by[c]) for c in conditions),
    ]
    fails = [r for r in results if not r["reached"]]
    if fails:
        lines += ["", "Routes not reached:"]
        for r in fails:
            err = r["goal_error_m"]
            lines.append(
                f"- {r['condition']} {r['start']} -> {r['goal']} (condition seed "
                f"{r['condition_seed']}): {r['reason']}; goal error "
                f"{'n/a' if err is None else f'{err:.2f} m'}, {r['relocalisations']} "
                f"relocalisations, {r['cycles']} cycles"
            )
    where = args.scheduler or f"{args.workers} worker(s)"
    lines += ["", f"Wall time {elapsed / 60:.1f} min with {where}."]
    if not args.no_write:
        csv = write_trials_csv(args.trials_csv, results)
        lines.append(f"One row per route (seeds, start, goal, result): `{_shown(str(csv))}`.")
    bench.publish(lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
