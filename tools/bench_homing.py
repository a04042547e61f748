"""Benchmark the bearing-only homing core; writes the ``homing`` section of BENCHMARKS.md.

Run by hand: ``.venv/bin/python tools/bench_homing.py`` (about 3 minutes on 2 cores).

What it measures (issue 2 §5):

1. The paper's claim (``paper2d`` with 3 features, ``paper3d`` with 4; 100 trials of 50
   iterations; success = within scale/100 of home, i.e. 1 unit at scale 100), for the
   holonomic robot, the 2D unicycle, both weightings, both pair sets, at scales 1, 100
   and 10,000 with ``max_step = scale / 20`` and otherwise default settings.
2. 1 degree of bearing noise with 20 features: the median final error.
3. Wrong correspondences (10% and 30% of the rows): success with the paper's 3 / 4
   features and with 20, with the paper's law and with Huber pair weights
   (``robust_scale=2``).
4. The final error against the Cramér–Rao bound for the same bearings and noise.
   Unknowns: the position ``p`` (d values) and the heading ``psi`` (yaw). Measurement i
   is the unit bearing ``b_i = R(psi)^T (l_i - p) / r_i`` of a known landmark ``l_i`` at
   range ``r_i``, with isotropic Gaussian noise of ``sigma`` radians on each of its
   ``d - 1`` tangent directions. In world-frame tangent coordinates its Jacobian is
   ``G_i = [ -(I - b_i b_i^T) / r_i ,  -(z x b_i) ]`` (``d x (d + 1)``; in 2D
   ``z x b = (-b_y, b_x)``), so the Fisher information is
   ``F = (1 / sigma^2) sum_i G_i^T G_i`` and the bound on the RMS position error is
   ``sqrt(trace([F^-1]_pp))``. We evaluate it at home for random sets of N landmarks,
   with the noise of one view (the homing run compares two noisy views and averages
   over many cycles with fresh features, so the bound is a reference, not a floor).
5. ALV (average landmark vector, with a compass: the true current-from-home rotation)
   beside our compass-free law, on the same features each cycle.
6. The time of one ``homing_vector`` call for N = 3, 10, 100, 1000 (ring and all pairs).
7. Issue 12 §5, the step rules tried for the 3-D claim (:class:`Variant`): chosen on
   the tuning seeds ``TUNING_SEEDS``, reported on ``UNSEEN_SEEDS`` (looked at only for
   this table), 100 trials per seed, 4 of 800 features, 50 iterations; and the 2-D rows
   with the paper's law and the gradient rule.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.kit import Benchmark
from topo_nav.core.homing import (
    ALVController,
    HomingConfig,
    HomingController,
    HomingStep,
    angle_errors,
    gradient_vector,
    homing_vector,
    rotation_from_bearings,
)
from topo_nav.sim.homing_sweep import sweep_trials, trial_rows
from topo_nav.sim.kinematics import KinematicsConfig
from topo_nav.sim.landmarks import (
    LandmarkWorld,
    body_bearings,
    make_world,
    pick_features,
    sample_pose,
)
from topo_nav.sim.sweep import Sweep, write_trials_csv
from topo_nav.sim.trials import (
    LandmarkTrialConfig,
    summarise_trials,
)

TRIALS = 100
SEED = 0
OTHER_SEEDS = (1, 2, 3, 4, 5)
#: Where the trials run (main() sets it from --workers / --scheduler) and the per-trial
#: rows of every run so far (``--trials-csv``).
SWEEP = Sweep(progress=False)
TRIAL_ROWS: list[dict] = []
TUNING_SEEDS = (0, 1, 2, 3, 4)
UNSEEN_SEEDS = tuple(range(100, 110))


def run(
    world_name: str,
    scale: float = 100.0,
    features: int | None = None,
    pairs: str = "ring",
    weighting: str = "linear",
    kinematics: str = "holonomic",
    noise_deg: float = 0.0,
    outliers: float = 0.0,
    robust: float | None = None,
    controller=None,
    seed: int = SEED,
    iterations: int = 50,
    step_rule: str = "auto",
) -> dict:
    dim = 2 if world_name == "paper2d" else 3
    features = features or (3 if dim == 2 else 4)
    world = make_world(world_name, np.random.default_rng(seed), scale)
    if controller is None:
        controller = HomingController(
            HomingConfig(
                pairs=pairs,
                weighting=weighting,
                max_step=scale / 20,
                robust_scale=robust,
                step_rule=step_rule,
            )
        )
    config = LandmarkTrialConfig(
        features=features,
        iterations=iterations,
        success_radius=scale / 100,
        noise_rad=math.radians(noise_deg),
        outliers=outliers,
        kinematics=KinematicsConfig(kinematics),
    )
    outcomes = sweep_trials("landmark", (world, controller, config), TRIALS, seed, SWEEP)
    results = [o.result for o in outcomes]
    inputs = {
        "world": world_name, "scale": scale, "features": features, "pairs": pairs,
        "weighting": weighting, "kinematics": kinematics, "noise_deg": noise_deg,
        "outliers": outliers, "robust": robust, "iterations": iterations,
        "controller": type(controller).__name__,
    }  # fmt: skip
    TRIAL_ROWS.extend(trial_rows(outcomes, seed, scale / 100, inputs))
    return summarise_trials(
        results,
        world=world_name,
        dim=dim,
        features=features,
        features_counted="landmarks_per_cycle",
        iterations=config.iterations,
        success_radius=scale / 100,
        seed=seed,
    )


def pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def claim_table() -> tuple[str, list[float]]:
    rows = [
        "| world | robot | pairs | weighting | scale | success | final error median / max "
        "(units of scale/100) | iterations to success median / max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rates = []
    for world, kin in (("paper2d", "holonomic"), ("paper2d", "unicycle"), ("paper3d", "holonomic")):
        for pairs in ("ring", "all"):
            for weighting in ("linear", "cosine"):
                for scale in (1.0, 100.0, 10000.0):
                    s = run(world, scale, pairs=pairs, weighting=weighting, kinematics=kin)
                    rates.append(s["success_rate"])
                    unit = scale / 100
                    fe, it = s["final_error"], s["iterations_to_success"]
                    rows.append(
                        f"| {world} | {kin} | {pairs} | {weighting} | {scale:g} | "
                        f"{pct(s['success_rate'])} | {fe['median'] / unit:.3f} / "
                        f"{fe['max'] / unit:.2f} | {it['median']} / {it['max']} |"
                    )
                    print(rows[-1], flush=True)
    return "\n".join(rows), rates


def seeds_table() -> str:
    rows = ["| world | robot | " + " | ".join(f"seed {s}" for s in OTHER_SEEDS) + " |"]
    rows.append("|---|---|" + "---|" * len(OTHER_SEEDS))
    for world, kin, rule, its in (
        ("paper2d", "holonomic", "auto", 50),
        ("paper2d", "unicycle", "auto", 50),
        ("paper3d", "holonomic", "auto", 50),
        ("paper3d", "holonomic", "bisector", 50),
        ("paper3d", "holonomic", "bisector", 80),
    ):
        cells = [
            pct(run(world, kinematics=kin, seed=s, step_rule=rule, iterations=its)["success_rate"])
            for s in OTHER_SEEDS
        ]
        name = world + ("" if rule == "auto" else f", {rule} rule, {its} iterations")
        rows.append(f"| {name} | {kin} | " + " | ".join(cells) + " |")
        print(rows[-1], flush=True)
    return "\n".join(rows)


class Variant:
    """A step rule tried for the 3-D claim, beside the library's two
    (:class:`HomingController` with ``step_rule="bisector"`` / ``"gradient"``).

    Direction: ``"bisector"`` (ring pairs, linear), ``"bisector-all-cosine"`` or
    ``"gradient"`` (:func:`gradient_vector`). Length: ``max_step * min(1, proxy / full)``
    with proxy ``"bisector"`` (``|V| / K``, the library's), ``"rms"`` (the RMS
    separation-angle error) or ``"gradient"`` (``|g| / N``). Stateful options (reset
    each trial by :meth:`for_world`): ``momentum`` (EMA of unit directions, robot
    frame), ``cut`` (Rprop-like: halve the step on a direction reversal, regrow x1.2),
    ``grow`` (while successive directions agree in the home frame, through the
    estimated rotation, multiply the step by 1.5 up to ``grow``; reset on a
    disagreement).
    """

    def __init__(
        self,
        direction: str = "bisector",
        length: str = "bisector",
        full: float = 0.15,
        momentum: float = 0.0,
        cut: bool = False,
        grow: float = 0.0,
        max_step: float | None = None,
    ) -> None:
        self.direction, self.length, self.full = direction, length, full
        self.momentum, self.cut, self.grow, self.max_step = momentum, cut, grow, max_step
        self.mean = self.previous = None
        self.gain = 1.0

    def for_world(self, size: float) -> Variant:
        return Variant(
            self.direction, self.length, self.full, self.momentum, self.cut, self.grow,
            self.max_step or size / 20,
        )  # fmt: skip

    def step(self, current, home) -> HomingStep:
        pairs, weighting = (
            ("all", "cosine") if self.direction.endswith("cosine") else ("ring", "linear")
        )
        err = angle_errors(current, home, pairs)
        rms = float(np.sqrt(np.mean(err * err)))
        v = homing_vector(current, home, pairs, weighting)
        g = gradient_vector(current, home) if self.direction == "gradient" else v
        if rms < 1e-3 or not np.any(g):
            return HomingStep(g, np.zeros_like(g), err, rms, rms < 1e-3)
        proxy = {
            "bisector": np.linalg.norm(v) / err.size,
            "rms": rms,
            "gradient": np.linalg.norm(g) / len(current),
        }[self.length]
        frac = min(1.0, proxy / self.full)
        u = g / np.linalg.norm(g)
        if self.momentum:
            self.mean = (
                u if self.mean is None else self.momentum * self.mean + (1 - self.momentum) * u
            )
            u = self.mean / np.linalg.norm(self.mean)
        if self.cut or self.grow:
            seen = u @ rotation_from_bearings(current, home) if self.grow else u  # home frame
            agree = self.previous is not None and seen @ self.previous > 0
            if self.cut:
                self.gain = (
                    min(1.0, self.gain * 1.2) if agree or self.previous is None else self.gain / 2
                )
            else:
                self.gain = min(self.grow, self.gain * 1.5) if agree else 1.0
            self.previous = seen
            frac *= self.gain
        return HomingStep(g, u * (self.max_step * min(1.0, frac)), err, rms, False)


def direction_quality(samples: int = 400, draws: int = 20) -> str:
    """Per-cycle quality of the step's direction in ``paper3d`` (4 features) by distance to
    home: mean cosine with the true home direction, the share pointing away, the median
    step; for the paper's law and the gradient rule, on the same views."""
    rng = np.random.default_rng(SEED)
    world = make_world("paper3d", np.random.default_rng(SEED))
    bins = (0.0, 5.0, 15.0, 40.0, 80.0, 140.0)
    rules = {
        r: HomingController(HomingConfig(step_rule=r, max_step=5.0))
        for r in ("bisector", "gradient")
    }
    got = {(r, b): [] for r in rules for b in range(len(bins) - 1)}
    every = np.arange(world.landmarks.shape[0])
    for _ in range(samples):
        home = sample_pose(world, rng)
        start = sample_pose(world, rng, avoid_yaw=home.yaw)
        x = home.position + rng.uniform(0, 1) * (start.position - home.position)
        pose = replace(start, position=x)
        dist = float(np.linalg.norm(home.position - x))
        b = int(np.searchsorted(bins, dist)) - 1
        truth = pose.world_from_body().T @ (home.position - x) / dist
        home_view = body_bearings(world, home, every)
        for _ in range(draws):
            ids = pick_features(every.size, 4, rng)
            current = body_bearings(world, pose, ids)
            for r, ctl in rules.items():
                step = ctl.step(current, home_view[ids]).step
                n = float(np.linalg.norm(step))
                if n > 0:
                    got[r, b].append((step @ truth / n, n))
    rows = [
        "| distance to home | rule | mean cosine with home | pointing away | median step |",
        "|---|---|---|---|---|",
    ]
    for b in range(len(bins) - 1):
        for r in rules:
            a = np.array(got[r, b]).reshape(-1, 2)
            if not a.size:
                continue
            rows.append(
                f"| {bins[b]:g}-{bins[b + 1]:g} | {r} | {a[:, 0].mean():.2f} | "
                f"{pct(float(np.mean(a[:, 0] < 0)))} | {np.median(a[:, 1]):.1f} |"
            )
    print("\n".join(rows), flush=True)
    return "\n".join(rows)


def rules_table() -> tuple[str, dict]:
    """Issue 12 §5: each rule on the tuning and the unseen seeds."""
    lib = lambda rule: HomingController(HomingConfig(step_rule=rule))  # noqa: E731
    rules = [
        ("bisector: the paper's law, adaptive length (the default before)", lib("bisector"), 50),
        ("bisector, 80 iterations", lib("bisector"), 80),
        ("bisector, all pairs, cosine weights", Variant("bisector-all-cosine"), 50),
        ("bisector, length from the RMS angle error", Variant(length="rms"), 50),
        ("bisector + momentum 0.5 (stateful)", Variant(momentum=0.5), 50),
        ("bisector + momentum 0.8 (stateful)", Variant(momentum=0.8), 50),
        ("bisector + Rprop-like cut on reversals (stateful)", Variant(cut=True), 50),
        ("gradient, bisector's length, full 0.15", HomingController(
            HomingConfig(step_rule="gradient", full_step_error_rad=0.15)), 50),
        ("gradient, length from norm(g) / N, full 0.05", Variant("gradient", "gradient", 0.05), 50),
        ("gradient, length from norm(g) / N, full 0.08", Variant("gradient", "gradient", 0.08), 50),
        ("gradient, length from the RMS angle error, 0.12", Variant("gradient", "rms", 0.12), 50),
        ("gradient + step growth on agreement, x2 (stateful)", Variant("gradient", grow=2.0), 50),
        ("**gradient, bisector's length, full 0.10 (the 3-D default)**", lib("gradient"), 50),
    ]  # fmt: skip
    rows = [
        "| rule | iterations | tuning seeds 0-4: success (min seed) | median iterations "
        "| unseen seeds 100-109: success (min seed) | median iterations |",
        "|---|---|---|---|---|---|",
    ]
    winner = {}
    for name, ctl, its in rules:
        cells = []
        for seeds in (TUNING_SEEDS, UNSEEN_SEEDS):
            ss = [run("paper3d", controller=ctl, seed=s, iterations=its) for s in seeds]
            rates = [x["success_rate"] for x in ss]
            med = [x["iterations_to_success"]["median"] for x in ss]
            cells.append(f"{100 * np.mean(rates):.1f}% ({pct(min(rates))}) | {np.median(med):g}")
            if name.startswith("**"):
                winner[seeds[0]] = (float(np.mean(rates)), float(min(rates)), float(np.median(med)))
        rows.append(f"| {name} | {its} | {cells[0]} | {cells[1]} |")
        print(rows[-1], flush=True)
    rows += ["", "The same rules in 2-D (3 features):", ""]
    rows += [rows[0].replace("| rule |", "| world, robot, rule |"), rows[1]]
    for kin in ("holonomic", "unicycle"):
        for rule in ("bisector", "gradient"):
            cells = []
            for seeds in (TUNING_SEEDS, UNSEEN_SEEDS):
                ss = [run("paper2d", kinematics=kin, seed=s, step_rule=rule) for s in seeds]
                rates = [x["success_rate"] for x in ss]
                med = [x["iterations_to_success"]["median"] for x in ss]
                cells.append(
                    f"{100 * np.mean(rates):.1f}% ({pct(min(rates))}) | {np.median(med):g}"
                )
            default = " (the 2-D default)" if rule == "bisector" else ""
            rows.append(f"| paper2d, {kin}, {rule}{default} | 50 | {cells[0]} | {cells[1]} |")
            print(rows[-1], flush=True)
    return "\n".join(rows), winner


def crb_position(world: LandmarkWorld, position, ids, sigma: float) -> float:
    """``sqrt(trace([F^-1]_pp))`` for bearings of landmarks ``ids`` seen from ``position``
    with unknown heading (see the module docstring)."""
    rel = world.landmarks[ids] - position
    r = np.linalg.norm(rel, axis=1)
    b = rel / r[:, None]
    d = world.dim
    fisher = np.zeros((d + 1, d + 1))
    for bi, ri in zip(b, r, strict=True):
        proj = (np.eye(d) - np.outer(bi, bi)) / ri
        if d == 2:
            rot = np.array([-bi[1], bi[0]])
        else:
            rot = np.cross([0.0, 0.0, 1.0], bi)
        g = np.column_stack([-proj, -rot])
        fisher += g.T @ g
    cov = np.linalg.inv(fisher / sigma**2)
    return float(math.sqrt(np.trace(cov[:d, :d])))


def crb_median(world_name: str, features: int, noise_deg: float, samples: int = 2000) -> float:
    rng = np.random.default_rng(SEED)
    world = make_world(world_name, np.random.default_rng(SEED))
    values = [
        crb_position(
            world,
            sample_pose(world, rng).position,
            pick_features(world.landmarks.shape[0], features, rng),
            math.radians(noise_deg),
        )
        for _ in range(samples)
    ]
    return float(np.median(values))


def reference_vector(current, home, pairs="ring"):
    """Baseline for the timing: the same law with a pair array and ``np.bincount``."""
    from topo_nav.core.bearings import check_pair_bearings, pair_indices, separation_angles

    c, h = check_pair_bearings(current, home)
    p = pair_indices(c.shape[0], pairs)
    e = separation_angles(c, p) - separation_angles(h, p)
    n = c.shape[0]
    return -((np.bincount(p[:, 0], e, n) + np.bincount(p[:, 1], e, n)) @ c)


def cpu_median_us(f, calls: int) -> float:
    """Median CPU time of one call of ``f`` over batches (CPU time: the machine is
    shared with other jobs)."""
    batch = 100 if calls > 30 else 1
    times = []
    for _ in range(max(calls // batch, 7)):
        t0 = time.process_time_ns()
        for _ in range(batch):
            f()
        times.append((time.process_time_ns() - t0) / batch)
    return float(np.median(times)) / 1e3


def time_homing_vector() -> str:
    rng = np.random.default_rng(SEED)
    rows = [
        "| N | ring (us) | ring, pair-array reference (us) | ratio | all pairs (us) |",
        "|---|---|---|---|---|",
    ]
    for n in (3, 10, 100, 1000):
        current, home = rng.normal(size=(2, n, 2))
        ring = cpu_median_us(lambda c=current, h=home: homing_vector(c, h), 3000)
        ref = cpu_median_us(lambda c=current, h=home: reference_vector(c, h), 3000)
        calls = 3000 if n <= 100 else 15
        every = cpu_median_us(lambda c=current, h=home: homing_vector(c, h, "all"), calls)
        np.testing.assert_allclose(homing_vector(current, home), reference_vector(current, home))
        rows.append(f"| {n} | {ring:.1f} | {ref:.1f} | {ref / ring:.2f} | {every:.1f} |")
        print(rows[-1], flush=True)
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    bench = Benchmark(__doc__, __file__)
    p = bench.parser
    p.add_argument("--workers", type=int, default=1, help="processes of a local Dask cluster")
    p.add_argument("--scheduler", default=None, help="an existing Dask cluster, tcp://HOST:PORT")
    p.add_argument(
        "--trials-csv",
        default=str(Path(__file__).resolve().parent.parent / "benchmarks" / "homing_trials.csv"),
        help="one row per trial of every table row",
    )
    args = bench.parse(argv)
    global SWEEP
    with Sweep(args.workers, args.scheduler, progress=False) as SWEEP:
        _main(args, bench)


def _main(args, bench: Benchmark) -> None:
    t_start = time.monotonic()
    claim, rates = claim_table()
    seeds = seeds_table()
    rules, winner = rules_table()
    quality = direction_quality()
    tuned, unseen = winner[TUNING_SEEDS[0]], winner[UNSEEN_SEEDS[0]]
    verdict = (
        f"The 3-D default: {100 * tuned[0]:.1f}% on the tuning seeds, {100 * unseen[0]:.1f}% "
        f"on the unseen seeds (worst seed {pct(unseen[1])}), median {unseen[2]:g} iterations."
    )
    print(verdict, flush=True)

    noise_rows = [
        "| world | features | pairs | final error median | p90 | success (r = 1) "
        "| CRB median (one view) | ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for world in ("paper2d", "paper3d"):
        crb = crb_median(world, 20, 1.0)
        for pairs in ("ring", "all"):
            s = run(world, features=20, pairs=pairs, noise_deg=1.0)
            fe = s["final_error"]
            noise_rows.append(
                f"| {world} | 20 | {pairs} | {fe['median']:.3f} | {fe['p90']:.3f} | "
                f"{pct(s['success_rate'])} | {crb:.3f} | {fe['median'] / crb:.2f} |"
            )
            print(noise_rows[-1], flush=True)

    out_rows = [
        "| world | features | pair weights | 0% wrong | 10% wrong | 30% wrong |",
        "|---|---|---|---|---|---|",
    ]
    for world, few in (("paper2d", 3), ("paper3d", 4)):
        for features in (few, 20):
            for robust in (None, 2.0):
                cells = []
                for frac in (0.0, 0.1, 0.3):
                    s = run(world, features=features, outliers=frac, robust=robust)
                    cells.append(f"{pct(s['success_rate'])} ({s['final_error']['median']:.2f})")
                name = "paper (linear)" if robust is None else "Huber, c = 2"
                out_rows.append(f"| {world} | {features} | {name} | {' | '.join(cells)} |")
                print(out_rows[-1], flush=True)

    alv_rows = [
        "| world | features | law | success | final error median | iterations median |",
        "|---|---|---|---|---|---|",
    ]
    for world, few in (("paper2d", 3), ("paper3d", 4)):
        for features in (few, 20):
            for name in ("ours (no compass)", "ALV (compass)"):
                ctl = ALVController(max_step=5.0) if name.startswith("ALV") else None
                s = run(world, features=features, controller=ctl)
                alv_rows.append(
                    f"| {world} | {features} | {name} | {pct(s['success_rate'])} | "
                    f"{s['final_error']['median']:.2g} | {s['iterations_to_success']['median']} |"
                )
                print(alv_rows[-1], flush=True)

    timing = time_homing_vector()
    elapsed = time.monotonic() - t_start
    csv_path = write_trials_csv(args.trials_csv, TRIAL_ROWS).resolve()
    root = Path(__file__).resolve().parent.parent
    csv_shown = csv_path.relative_to(root) if csv_path.is_relative_to(root) else csv_path
    body = f"""## Homing core (issue 2)

Landmark simulation: {TRIALS} trials per row, 50 iterations, seed {SEED}, max step =
scale/20, success = within scale/100 of home after the last iteration (1 unit at scale
100: the paper's claim), features picked afresh every cycle, random start heading,
bearings in the robot's frame only. Default settings (adaptive step) in every row:
in 3D that is the gradient step rule (issue 12 §5, below), in 2D the paper's law.

### The paper's claim: 3 features in 2D, 4 in 3D

{claim}

{sum(r == 1.0 for r in rates)} of {len(rates)} rows at 100%; all rows
{pct(min(rates))} to {pct(max(rates))}.

The same (ring, linear, scale 100) with other seeds of the same 100-trial experiment:

{seeds}

With 3 features ring and all pairs are the same set. Results are identical across
scales (both rules are exactly scale invariant). The simulator keeps the robot inside
the room (walls are solid), which removed the trials that left the room and never came
back.

### 3-D step rule (issue 12 §5): 4 of 800 features, within 1 unit in 50 iterations

The paper reports 100+ random 3-D trials, all within 1 unit in 50 iterations. With the
paper's law the project reached 96-98% on most seeds. Rules were chosen on the tuning
seeds {", ".join(map(str, TUNING_SEEDS))} only; the unseen seeds
{UNSEEN_SEEDS[0]}-{UNSEEN_SEEDS[-1]} were run once the rule was fixed. Each cell: mean
success over the seeds' 100-trial runs (the worst seed), and the median over seeds of
the median iterations to success. Every iteration is one view and one step; bearings
only (no distances, no compass).

{rules}

{verdict}

Why the paper's law fails in 3D: every failure (seeds 0-4) is a long trial (start
75-110 units away) toward a home near a corner. Far from home the per-cycle direction
from 4 random features is scattered; near home (2-15 units) the adaptive step shrinks
to 0.1-1 units, so the last units take more than the iterations left. The direction's
quality per cycle, same views for both rules (400 random start/home pairs, 20 feature
draws each, max step 5):

{quality}

The gradient rule is Tron & Daniilidis' law (the negative gradient of
`sum_i |l_i - x| (1 - b_i . b*_i)`, which is `sum_i (b_i - b*_i)`: no distances) with
the compass it needs replaced by the rotation that best aligns the two sets of
bearings (orthogonal Procrustes, exact at home); the step's length stays the paper's
adaptive one on `|V| / K`. Its direction is better at every distance, most of all far
from home, and it can take larger steps near home (full step at 0.10 rad instead of
0.15). What did not work: momentum (0.5 helps a little, 0.8 is worse: stale directions
overshoot near home), an Rprop-like cut on reversals (steps collapse: a quarter of
the far cycles point away), a length from the RMS angle error (as good noiseless, but
it never shrinks below the noise: with 1 degree of noise and 20 features the median
final error rose from 0.58 to 0.78-0.89 in prototype runs), a length from the gradient's
own norm (the rotation fit absorbs part of the parallax, so steps are too short near a
corner), and step growth while directions agree (as good in 3D, but a unicycle keeps
commanding the same direction while it turns: 2-D unicycle success fell to 82-95% on
the tuning seeds in prototype runs). In 2D the gradient rule is level with the
paper's law on the holonomic robot and 1-2 points below it on the unicycle (table
above), so 2D keeps the paper's law by default (`HomingConfig(step_rule=...)`:
`"auto"` = gradient in 3D, bisector in 2D).

### 1 degree of bearing noise, 20 features; against the Cramér–Rao bound

{chr(10).join(noise_rows)}

CRB: single-view bound on the position from the same number of bearings with 1 degree
of noise and unknown heading (formula in the tool's docstring), median over random
homes and feature sets.

### Wrong correspondences (a fraction of current rows replaced by other landmarks)

{chr(10).join(out_rows)}

Cells: success rate (median final error). What we do about outliers: with many
features, Huber weights on the pairs (`HomingConfig(robust_scale=2.0)`, CLI `--robust 2`):
a pair whose angle error is above 2x the median pair error has its pull capped. More
features alone do not outvote wrong rows: with the linear law a wrong row brings an
error of up to pi to its two pairs and dominates V. With the paper's 3-4 features
neither helps (the median of 3-4 errors is no reference). Not the default: it changes
the paper's law, and with images RANSAC on the epipolar constraint rejects wrong
matches before the controller (`topo_nav.core.epipolar`, `tools/bench_outliers.py`).

### ALV (with a compass) beside ours (no compass)

{chr(10).join(alv_rows)}

Same features each cycle for both; ALV is given the true current-from-home rotation.
Our final error stops near 0.02 units because the controller stops at the arrival
test (RMS angle error below 1e-3 rad); ALV has no stop and converges exactly.

### Time of one `homing_vector` call (2D bearings, CPU time, median of batches)

{timing}

Whole benchmark: {elapsed:.0f} s ({SWEEP.describe()}). One row per trial of every
table row above (its inputs, seed, start, home, result): `{csv_shown}`.
"""
    bench.publish(body)
    print(f"done in {elapsed:.0f} s")


if __name__ == "__main__":
    main()
