"""Speed of the feature kinds on panoramas: extraction, matching and the whole follow cycle.

Rendered ``apartment`` panoramas at 1024 x 512 and 2048 x 1024, one core and two. Each
row is one vision setting; every repeat times every setting in turn (so a slow spell of
the shared machine falls on all of them), and ``x ORB`` is the median over repeats of
the ratio to ORB's time in the same repeat. The cycle is what the route follower does
with a frame: the view (``snapshot_from_image``), its match to the target node's
snapshot with outlier rejection (``match_snapshots``) and the direction home
(``estimate_home_direction``, the camera's ``best_method_for``). Each thread count runs
in its own process, with ``OMP_NUM_THREADS``, OpenCV's and onnxruntime's threads set.
The int8 match (``FeatureConfig.match_precision``) is a row too, and a check after the
table counts the float32 matches it keeps on the rendered pairs and on the real TUM pairs
of ``bench_real_pairs.py`` (with their AAE there). With ``--tilt T`` each camera of the
pair is pitched and rolled by up to T degrees (drawn as ``bench_tilt.py`` draws them) and
the times go to a section of their own, ``features-tilt``: what the follow cycle costs
where the panorama's direction levels the views (``core.unlevel``). With ``--draws N`` the
default's one-core cycle at 1024 x 512 is timed on N rendered pairs (seeds ``--seed`` on),
with the match's level check (``VisionConfig.level_check``) timed apart: one pair's
cycle depends on how its matches fall, and the check's general model is tried only where
the planar one keeps under half of them (section ``features-draws``, or
``features-draws-tilt`` with ``--tilt``); ``--cores C`` times it with
``FeatureConfig.threads`` C (section ``features-draws-cores2`` for two).

    .venv/bin/python tools/bench_features.py            # writes BENCHMARKS.md
    .venv/bin/python tools/bench_features.py --repeat 3 --no-write
    .venv/bin/python tools/bench_features.py --tilt 2   # writes the section features-tilt
    .venv/bin/python tools/bench_features.py --draws 5  # writes the section features-draws
    .venv/bin/python tools/bench_features.py --draws 5 --cores 2  # features-draws-cores2
"""

from __future__ import annotations

import os
import sys

if "--worker" in sys.argv:  # the thread count must be set before numpy loads its BLAS
    _threads = sys.argv[sys.argv.index("--threads") + 1]
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = _threads

import argparse
import dataclasses
import json
import subprocess
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.vision.camera import Equirectangular  # noqa: E402
from topo_nav.vision.features import FeatureConfig, match_features  # noqa: E402
from topo_nav.vision.matching import (  # noqa: E402
    VisionConfig,
    match_snapshots,
    snapshot_from_image,
    vision_config_for,
    with_threads,
)
from topo_nav.vision.tiles import TileConfig  # noqa: E402

SIZES = ((1024, 512), (2048, 1024))
STAGES = ("extract", "network", "match", "direction", "cycle")
FAST_TILES = TileConfig(count=6, fov_deg=90.0, scale=0.5)
DEFAULT = "XFeat 5000 per MP of a tile, 6 x 90 deg, full size (default)"
#: A 1-minute load average at the start from which other work is said to share the machine.
BUSY_LOAD = 1.0
INT8 = "XFeat 5000 per MP of a tile, 6 x 90 deg, full size, int8 match"
#: Rows of the tilted pair only: the default's features with the faster directions.
NO_LEVELLING = "XFeat default, direction without levelling (`relevel_rounds=0`)"
UPRIGHT = "XFeat default, upright direction (`planar-2pt`)"


def settings(camera: Equirectangular, threads: int) -> dict[str, VisionConfig]:
    """The rows: ORB (the yardstick), RootSIFT as the default was, XFeat's default (its
    keypoints in proportion to a tile's pixels) and fixed counts a tile at full size or
    on half-size tiles; a fixed count the default equals at this size is left out."""
    default = vision_config_for(camera)
    feats = dataclasses.replace(default.features, threads=threads)
    scale = min(1.0, 1024 / camera.width)
    rootsift = FeatureConfig(
        detector="rootsift", max_features=2000, detect_scale=0.6, threads=threads
    )
    orb = FeatureConfig(max_features=1000, threads=threads)
    rows = {
        "ORB 1000 (yardstick)": VisionConfig(orb, planar=True),
        "RootSIFT 2000, 4 x 100 deg (the default before XFeat)": VisionConfig(
            rootsift, planar=True, tiles=TileConfig(fov_deg=100.0, scale=scale)
        ),
        DEFAULT: dataclasses.replace(default, features=feats),
        INT8: dataclasses.replace(
            default, features=dataclasses.replace(feats, match_precision="int8")
        ),
    }
    for per_tile in (2048, 1024, 512):
        count = FeatureConfig(detector="xfeat", max_features=6 * per_tile, threads=threads)
        if count != feats:
            name = f"XFeat {per_tile} a tile, 6 x 90 deg, full size"
            name += " (the default before)" if per_tile == 2048 else ""
            rows[name] = VisionConfig(count, planar=True, tiles=default.tiles)
    fast = FeatureConfig(detector="xfeat", max_features=6 * 1024, threads=threads)
    rows["XFeat 1024 a tile, 6 x 90 deg, half size (fast)"] = VisionConfig(
        fast, planar=True, tiles=FAST_TILES
    )
    return rows


def accuracy(n: int, seed: int) -> tuple[dict[str, tuple[float, float, float]], str]:
    """``(AAE, median, answered)`` of every setting on ``n`` rendered 1024 x 512 pairs,
    the camera's gate, a refusal counted as 90 degrees; and how many of the default's
    matches the int8 match keeps (a sentence)."""
    from bench_real_pairs import render_views, rendered_pairs

    from topo_nav.core.rotations import rotation_from_rpy
    from topo_nav.vision.direction import (
        NoDirection,
        best_method_for,
        estimate_home_direction,
        gate_for,
    )

    cam = Equirectangular(1024, 512)
    world, poses = rendered_pairs(n, seed + 1)
    images = render_views(world, poses, cam, seed)
    out, matched = {}, {}
    for name, vision in settings(cam, 1).items():
        errors = []
        for k, (cur, home) in enumerate(poses):
            a, b = (snapshot_from_image(im, cam, vision, None) for im in images[2 * k : 2 * k + 2])
            rng = np.random.default_rng([seed, k])
            truth = rotation_from_rpy(0.0, 0.0, cur[3]).T @ np.subtract(home[:3], cur[:3])
            if name in (DEFAULT, INT8):
                matched[name, k] = {tuple(p) for p in match_features(a, b, vision.features)}
            try:
                m = match_snapshots(a, b, rng, vision)
                d = estimate_home_direction(m, best_method_for(cam), rng, gate=gate_for(cam))
                if d.at_home:  # 1-3 m apart: never right
                    raise NoDirection("at home")
                cos = d.vector @ truth / np.linalg.norm(truth) / np.linalg.norm(d.vector)
                errors.append(float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
            except NoDirection:
                errors.append(90.0)
        e = np.array(errors)
        out[name] = (float(e.mean()), float(np.median(e)), float(np.mean(e < 90.0)))
    return out, kept_sentence(
        f"the {n} rendered pairs", [(matched[DEFAULT, k], matched[INT8, k]) for k in range(n)]
    )


def kept_sentence(where: str, pairs: list[tuple[set, set]]) -> str:
    """How many float32 matches the int8 match gives too, over ``(float32, int8)`` sets."""
    same = sum(len(f & q) for f, q in pairs)
    total, total8 = sum(len(f) for f, _ in pairs), sum(len(q) for _, q in pairs)
    return (
        f"on {where} {same} of the {total} float32 matches ({same / max(total, 1):.1%}) are "
        f"int8 matches too (int8: {total8} matches)"
    )


def tum_int8(data: Path, seed: int) -> str:
    """XFeat float32 against int8 matching on the real TUM pairs (bench_real_pairs' set:
    every ordered pair under 1 m, XFeat 6500 a megapixel, the five-point solver)."""
    import cv2
    from bench_real_pairs import NO_ANSWER_DEG, SOLVERS, FeatureSpec, angle_deg, near_pairs

    from topo_nav.io.tum import load_tum, true_direction

    seq = load_tum(data)
    frames, cam = seq.frames, seq.camera
    spec = FeatureSpec("xfeat:6500/mp")
    views = [spec.extract(cv2.imread(str(f.image_path), cv2.IMREAD_COLOR), cam) for f in frames]
    pairs, _ = near_pairs(frames, 1.0)
    base = spec.vision(cam).features
    configs = {"float32": base, "int8": dataclasses.replace(base, match_precision="int8")}
    errors, matched = {k: [] for k in configs}, []
    for i, j in pairs:
        (fi, bi), (fj, bj) = views[i], views[j]
        sets = []
        for key, cfg in configs.items():
            m = match_features(fi, fj, cfg)
            rng = np.random.default_rng([seed, i, j])
            a = SOLVERS["five-point"](bi[m[:, 0]], bj[m[:, 1]], rng) if len(m) >= 8 else None
            err = NO_ANSWER_DEG
            if a is not None and a.t is not None:
                truth = true_direction(frames[i], frames[j])
                err = angle_deg(a.t @ cam.body_from_camera, truth)
            errors[key].append(err)
            sets.append({tuple(p) for p in m})
        matched.append((sets[0], sets[1]))
    figures = "; ".join(
        f"{k} AAE {np.mean(e):.2f} deg, median {np.median(e):.2f}" for k, e in errors.items()
    )
    return f"{kept_sentence(f'the {len(pairs)} real TUM pairs', matched)}; {figures}"


class _NetworkClock:
    """XFeat's onnxruntime sessions, one per thread count as ``xfeat._session`` makes
    them, adding up the seconds their runs take (runs on threads at once each add theirs)."""

    def __init__(self, sessions) -> None:
        self.sessions, self.spent, self._lock = sessions, 0.0, threading.Lock()

    def __call__(self, threads: int) -> _TimedRun:
        return _TimedRun(self.sessions(threads), self)

    def add(self, seconds: float) -> None:
        with self._lock:
            self.spent += seconds


class _TimedRun:
    """One session whose ``run`` reports its seconds to a :class:`_NetworkClock`."""

    def __init__(self, session, clock: _NetworkClock) -> None:
        self.session, self.clock = session, clock

    def run(self, *args):
        t0 = time.perf_counter()
        out = self.session.run(*args)
        self.clock.add(time.perf_counter() - t0)
        return out


def worker(threads: int, repeat: int, seed: int, tilt_deg: float = 0.0) -> list[dict]:
    """Time every setting at every size; one dict per (size, setting). ``tilt_deg``: the
    cameras pitched and rolled by up to that (``bench_real_pairs.tilted``)."""
    import cv2
    from bench_real_pairs import render_views, rendered_pairs, tilted

    from topo_nav.vision import xfeat
    from topo_nav.vision.direction import (
        DirectionConfig,
        NoDirection,
        best_method_for,
        estimate_home_direction,
    )

    cv2.setNumThreads(threads)
    world, poses = rendered_pairs(1, seed)
    if tilt_deg > 0:
        poses = tilted(poses, tilt_deg, seed)
    network = _NetworkClock(xfeat._session)
    for n in {1, threads}:  # the models load before timing (a tile's run is on one thread)
        network(n)
    xfeat._session = network  # the network's share of the view
    out = []
    for w, h in SIZES:
        cam = Equirectangular(w, h)
        current, home_image = render_views(world, poses, cam, seed)
        configs = settings(cam, threads)
        method = best_method_for(cam)
        directions = {k: (method, DirectionConfig()) for k in configs}
        if tilt_deg > 0:  # what the faster directions save where the default levels
            for name, direction in (
                (NO_LEVELLING, (method, DirectionConfig(relevel_rounds=0))),
                (UPRIGHT, ("planar-2pt", DirectionConfig())),
            ):
                configs[name], directions[name] = configs[DEFAULT], direction
        homes = {k: snapshot_from_image(home_image, cam, v, None) for k, v in configs.items()}
        times = {k: {stage: [] for stage in STAGES} for k in configs}
        kept = {}
        for r in range(repeat):
            for name, vision in configs.items():
                network.spent = 0.0
                t0 = time.perf_counter()
                view = snapshot_from_image(current, cam, vision, None)
                t1 = time.perf_counter()
                spent = network.spent
                pairs = match_features(view, homes[name], vision.features)
                t2 = time.perf_counter()
                view = snapshot_from_image(current, cam, vision, None)
                rng = np.random.default_rng([seed, r])
                m = match_snapshots(view, homes[name], rng, vision)
                t_dir = time.perf_counter()
                if m.inliers >= 8:
                    solver, config = directions[name]
                    try:  # a refusal costs its time too
                        estimate_home_direction(m, solver, rng, config)
                    except NoDirection:
                        pass
                t3 = time.perf_counter()
                spans = (t1 - t0, spent, t2 - t1, t3 - t_dir, t3 - t2)
                for stage, dt in zip(STAGES, spans, strict=True):
                    times[name][stage].append(dt)
                kept[name] = (len(view), len(pairs), m.inliers)
        base = times[next(iter(configs))]
        for name in configs:
            t = times[name]
            row = {"size": f"{w} x {h}", "threads": threads, "setting": name}
            for stage in STAGES:
                row[stage] = 1000 * float(np.median(t[stage]))
            for stage in ("extract", "match", "cycle"):
                row[f"{stage}_x"] = float(np.median(np.divide(t[stage], base[stage])))
            row["keypoints"], row["matches"], row["inliers"] = kept[name]
            out.append(row)
    return out


def draws_worker(repeat: int, seeds: range, tilt_deg: float = 0.0, cores: int = 1) -> list[dict]:
    """The default's cycle at 1024 x 512 on one pair a seed: one dict a pair, with the
    match timed with and without its level check on the same view; on ``cores`` cores
    (``FeatureConfig.threads``)."""
    import cv2
    from bench_real_pairs import render_views, rendered_pairs, tilted

    from topo_nav.vision.direction import NoDirection, best_method_for, estimate_home_direction

    cv2.setNumThreads(cores)
    cam = Equirectangular(*SIZES[0])
    vision = with_threads(vision_config_for(cam), cores)
    plain = dataclasses.replace(vision, level_check=False)
    method = best_method_for(cam)
    out = []
    for seed in seeds:
        world, poses = rendered_pairs(1, seed)
        if tilt_deg > 0:
            poses = tilted(poses, tilt_deg, seed)
        current, home_image = render_views(world, poses, cam, seed)
        home = snapshot_from_image(home_image, cam, vision, None)
        spans: dict[str, list[float]] = {k: [] for k in ("view", "match", "plain", "dir", "cycle")}
        for r in range(repeat):
            t0 = time.perf_counter()
            view = snapshot_from_image(current, cam, vision, None)
            t1 = time.perf_counter()
            rng = np.random.default_rng([seed, r])
            m = match_snapshots(view, home, rng, vision)
            t2 = time.perf_counter()
            if m.inliers >= 8:
                try:  # a refusal costs its time too
                    estimate_home_direction(m, method, rng)
                except NoDirection:
                    pass
            t3 = time.perf_counter()
            p = match_snapshots(view, home, np.random.default_rng([seed, r]), plain)
            t4 = time.perf_counter()
            for k, dt in zip(spans, (t1 - t0, t2 - t1, t4 - t3, t3 - t2, t3 - t0), strict=True):
                spans[k].append(dt)
        row = {k: 1000 * float(np.median(v)) for k, v in spans.items()}
        row.update(seed=seed, matches=m.matches, planar=p.inliers, kept=m.inliers)
        row.update(tried=2 * p.inliers < p.matches, unlevel=m.unlevel)
        out.append(row)
    return out


def _draw_cells(r: dict) -> tuple:
    """One row of :func:`draws_section`'s table."""
    yes = {True: "yes", False: "no"}
    times = [f"{r[k]:.0f}" for k in ("view", "match", "plain", "dir", "cycle")]
    return (r["seed"], r["matches"], r["planar"], yes[r["tried"]], yes[r["unlevel"]], *times)


def draws_section(
    rows: list[dict], repeat: int, load: list, tilt_deg: float, cores: int = 1
) -> str:
    """The section ``features-draws``: :func:`draws_worker`'s pairs and their median."""
    from topo_nav.vision.direction import best_method_for

    cam = Equirectangular(*SIZES[0])
    where = f"each camera pitched and rolled by up to {tilt_deg:g} deg" if tilt_deg else "level"
    header = (
        "draw (seed)", "matches", "planar model keeps", "level check tried", "flagged unlevel",
        "view (ms)", "match with the check (ms)", "without it (ms)", "direction (ms)",
        "cycle (ms)",
    )  # fmt: skip
    cells = [_draw_cells(r) for r in rows]
    cycle = float(np.median([r["cycle"] for r in rows]))
    check = [r["match"] - r["plain"] for r in rows if r["tried"]]
    paid = (
        f"where it was tried ({len(check)} of {len(rows)}) the check took "
        f"{min(check):.0f}-{max(check):.0f} ms of the match"
        if check
        else "the check was never tried"
    )
    lines = [
        f"## The follow cycle over {len(rows)} draws (panoramas, 1024 x 512, "
        + ("one core" if cores == 1 else f"{cores} cores")
        + (f", cameras tilted by up to {tilt_deg:g} deg)" if tilt_deg else ")"),
        "",
        f"The default's cycle (`vision_config_for`, direction `{best_method_for(cam)}`) on "
        f"{len(rows)} rendered `apartment` pairs 1-3 m apart (`bench_real_pairs.rendered_pairs`, "
        f"one pair a seed), {where}; wall-clock milliseconds, medians of {repeat} repeats"
        + (
            f", with `FeatureConfig.threads` {cores} (the tiles detected and the match's "
            "blocks made side by side; the same features and matches as on one core). "
            if cores > 1
            else ". "
        )
        + "The cycle is the view, its match with outlier rejection and the direction home. "
        "The match is also timed without its level check (`VisionConfig.level_check`) on the "
        "same view: the check tries the general model wherever the planar model keeps under "
        "half of the matches, which XFeat's mutual nearest neighbours (no ratio test) often "
        f"leave. {load_sentence(load, 'at the start and at the end')}",
        "",
        table(header, cells),
        "",
        f"Median cycle over the draws: {cycle:.0f} ms; {paid}.",
    ]
    return "\n".join(lines)


def load_sentence(
    load: list[float],
    where: str = "at the start, between the one- and two-thread runs and at the end",
) -> str:
    """What the 1-minute load averages ``load`` (taken ``where``) say of the machine:
    quiet when none reaches the benchmark's own share (at most 2 threads)."""
    figures = " / ".join(f"{v:.1f}" for v in load)
    if load[0] < BUSY_LOAD and max(load) <= 2.0:
        return (
            "Nothing else ran on the 2-core machine: its 1-minute load average was "
            f"{figures} {where}."
        )
    return (
        f"The 2-core machine was shared with other work while this ran: its 1-minute load "
        f"average was {figures} {where}, so absolute times are inflated, the ratios less so. "
        "Where a two-thread time is many times the one-thread one, that is its two threads "
        "waiting for a core that other work holds."
    )


def threads_sentence(rows: list[dict]) -> str:
    """The default's two-thread cycle against its one-thread cycle, at each size."""
    cycle = {(r["size"], r["threads"]): r["cycle"] for r in rows if r["setting"] == DEFAULT}
    sizes = sorted({size for size, _ in cycle}, key=lambda s: int(s.split(" x ")[0]))
    ratios = ", ".join(
        f"{cycle[size, 2] / cycle[size, 1]:.2f}x the time at {size}"
        for size in sizes
        if (size, 2) in cycle and (size, 1) in cycle
    )
    return (
        f"The default's cycle on two threads, against one: {ratios}; "
        "on two (`FeatureConfig.threads`, `follow --threads 2`) a panorama's tiles are "
        "detected side by side and the match's blocks of rows shared out, each on one core "
        "with BLAS on one thread, so the features and matches are those of one core; "
        "`FeatureConfig.threads` stays 1 by default, for a robot whose other cores have "
        "other work."
    )


def section(rows: list[dict], repeat: int, acc: dict, pairs: int, load: list, int8: str) -> str:
    from topo_nav.vision.direction import best_method_for

    lines = [
        "## Feature kinds: extraction, matching and the follow cycle (panoramas)",
        "",
        "Rendered `apartment` panoramas (one current and one home view, 1-3 m apart), "
        "wall-clock milliseconds, medians of "
        f"{repeat} repeats; `x ORB` is the median ratio to ORB 1000 (untiled, wrapped at the "
        "seam) in the same repeat. The cycle is the follower's work on a frame: view, match "
        f"with outlier rejection, direction (`{best_method_for(Equirectangular(1024, 512))}`, "
        "the panoramas' default). One core and two, each in a "
        "process of its own with BLAS, OpenCV and onnxruntime held to that many threads, "
        "and the settings' `FeatureConfig.threads` set to it. "
        "Of the view (`extract`), `network` is onnxruntime's run of the XFeat model on the "
        "tiles, summed over them (on two threads two tiles run at once, so it can exceed "
        "the view); of the cycle, `direction` is the direction step after the verified "
        "match. "
        "The default's keypoints a tile are `matching.xfeat_per_tile`'s: 5000 per megapixel "
        "of the network's input, at most 2048 (512 a tile at 1024 x 512, 2048 at "
        "2048 x 1024); a fixed count it equals at a size is not timed twice. "
        f"{load_sentence(load)} {threads_sentence(rows)} In brackets on the one-core "
        "1024 x 512 rows: "
        f"AAE (deg) / median / answered on {pairs} rendered pose pairs 1-3 m apart "
        "(`bench_real_pairs.rendered_pairs`, the camera's gate, a refusal = 90 deg); "
        "rendered, so a regression check, not how the setting does on real panoramas.",
        "",
    ]
    for r in rows:
        if r["threads"] == 1 and r["size"] == "1024 x 512":
            r["setting"] += " [{:.1f} / {:.2f} / {:.0%}]".format(*acc[r["setting"]])
    note = (
        'The int8 match (`FeatureConfig.match_precision="int8"`, offered, not the default): '
        f"the same mutual nearest neighbours by the exact integer products of the descriptors "
        f"rounded to 8 bits (onnxruntime `MatMulIntegerToFloat`); {int8}."
    )
    return "\n".join([*lines, times_table(rows), "", note])


def tilt_section(rows: list[dict], repeat: int, load: list, tilt_deg: float, seed: int) -> str:
    """The section ``features-tilt``: the times of :func:`worker` on a tilted pair."""
    from topo_nav.vision.direction import best_method_for

    method = best_method_for(Equirectangular(1024, 512))
    lines = [
        "## The follow cycle on a tilted camera (panoramas)",
        "",
        "The rows of the section `features`, timed alike on its rendered `apartment` pair "
        f"(seed {seed}) with each camera pitched and rolled by up to {tilt_deg:g} deg "
        "(`bench_tilt.py`'s draw): a tripod levelled by eye, a hand-held 360-degree camera. "
        f"There the direction (`{method}`) refines the upright pose and levels the views "
        "by it (`core.unlevel`), which a level pair does not pay for. Wall-clock "
        f"milliseconds, medians of {repeat} repeats; `x ORB` as in `features`. Two rows more, "
        "the default's features with the faster directions: the refinement without levelling "
        "(`DirectionConfig(relevel_rounds=0)`) and the upright `planar-2pt` "
        "(`follow --direction planar-2pt`). One pair: "
        "the direction's time depends on how many levelling rounds it keeps, so other "
        f"draws (`--seed`) are worth a look. {load_sentence(load)}",
        "",
    ]
    return "\n".join([*lines, times_table(rows)])


def times_table(rows: list[dict]) -> str:
    """The rows of :func:`worker` as a markdown table."""
    header = ("size", "threads", "setting", "keypoints", "matches", "inliers", "extract (ms)")
    header += ("x ORB", "network (ms)", "match (ms)", "x ORB", "direction (ms)")
    header += ("cycle (ms)", "x ORB")
    cells = [
        (
            r["size"],
            r["threads"],
            r["setting"],
            r["keypoints"],
            r["matches"],
            r["inliers"],
            f"{r['extract']:.0f}",
            f"{r['extract_x']:.1f}",
            f"{r['network']:.0f}" if r["network"] > 0 else "-",
            f"{r['match']:.0f}",
            f"{r['match_x']:.1f}",
            f"{r['direction']:.0f}",
            f"{r['cycle']:.0f}",
            f"{r['cycle_x']:.1f}",
        )
        for r in rows
    ]
    return table(header, cells)


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--repeat", type=int, default=5, help="repeats of every setting")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pairs", type=int, default=12, help="rendered pairs of the accuracy")
    ap.add_argument("--data", type=Path, default=None, help="TUM sequence of the int8 check")
    ap.add_argument("--tilt", type=float, default=0.0,
                    help="pitch and roll of each camera up to this (deg); own section")  # fmt: skip
    ap.add_argument("--draws", type=int, default=0,
                    help="the default's one-core cycle on N pairs; own section")  # fmt: skip
    ap.add_argument("--cores", type=int, default=1,
                    help="with --draws: FeatureConfig.threads; own section")  # fmt: skip
    ap.add_argument("--threads", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = bench.parse(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {args.repeat}")
    if not 0.0 <= args.tilt <= 30.0:
        ap.error(f"--tilt must be between 0 and 30 degrees, got {args.tilt:g}")
    if args.draws < 0:
        ap.error(f"--draws must be 0 (no draws) or more, got {args.draws}")
    if not 1 <= args.cores <= 64:
        ap.error(f"--cores must be 1 to 64, got {args.cores}")
    if args.cores > 1 and not args.draws:
        ap.error("--cores goes with --draws N (the features section times one core and two)")
    if args.worker and args.draws:
        seeds = range(args.seed, args.seed + args.draws)
        print(json.dumps(draws_worker(args.repeat, seeds, args.tilt, args.threads)))
        return 0
    if args.worker:
        print(json.dumps(worker(args.threads, args.repeat, args.seed, args.tilt)))
        return 0
    if args.draws:
        load = [os.getloadavg()[0]]
        cmd = [sys.executable, __file__, "--worker", "--threads", str(args.cores)]
        cmd += ["--draws", str(args.draws)]
        cmd += ["--repeat", str(args.repeat), "--seed", str(args.seed), "--tilt", str(args.tilt)]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
            return 1
        load.append(os.getloadavg()[0])
        rows = json.loads(done.stdout.strip().splitlines()[-1])
        part = "draws" + ("-tilt" if args.tilt > 0 else "")
        part += f"-cores{args.cores}" if args.cores > 1 else ""
        bench.publish(draws_section(rows, args.repeat, load, args.tilt, args.cores), part=part)
        return 0
    rows, load = [], [os.getloadavg()[0]]
    for threads in (1, 2):
        cmd = [sys.executable, __file__, "--worker", "--threads", str(threads)]
        cmd += ["--repeat", str(args.repeat), "--seed", str(args.seed), "--tilt", str(args.tilt)]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
            return 1
        rows += json.loads(done.stdout.strip().splitlines()[-1])
        load.append(os.getloadavg()[0])
    rows.sort(key=lambda r: (r["size"] != "1024 x 512", r["threads"]))
    if args.tilt > 0:
        bench.publish(tilt_section(rows, args.repeat, load, args.tilt, args.seed), part="tilt")
        return 0
    if args.data is None:
        from bench_real_pairs import DEFAULT_DATA

        args.data = DEFAULT_DATA
    acc, rendered = accuracy(args.pairs, args.seed)
    int8 = f"{rendered}; {tum_int8(args.data, args.seed)}"
    bench.publish(section(rows, args.repeat, acc, args.pairs, load, int8))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
