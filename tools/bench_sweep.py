"""The same ``topo-nav sim homing`` sweep serially and on a local Dask cluster: identical
summaries and per-trial tables, and the wall and CPU time of each, measured in one run.

    python tools/bench_sweep.py                  # paper3d, 200 trials; room --vision, 12
    python tools/bench_sweep.py --no-write       # print only

Writes the ``sweep`` section of ``BENCHMARKS.md`` and the per-trial tables
``benchmarks/sweep_<world>.csv`` (the serial run's; the cluster's is checked to be the
same file byte for byte).
"""

from __future__ import annotations

import json
import os
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.kit import Benchmark  # noqa: E402

#: (name, flags) of each sweep; every one runs with each ``--workers`` value.
SWEEPS = (
    ("paper3d", ["--world", "paper3d", "--trials", "200"]),
    ("room-vision", ["--world", "room", "--vision", "--trials", "12"]),
)


def _children_cpu() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def run_once(flags: list[str], workers: int, csv_path: Path) -> dict[str, Any]:
    """One ``sim homing`` process: its JSON summary, wall time and CPU time (the
    process and every worker it started)."""
    argv = [sys.executable, "-m", "topo_nav", "sim", "homing", *flags, "--json", "--no-log"]
    argv += ["--workers", str(workers), "--trials-csv", str(csv_path)]
    cpu0, t0 = _children_cpu(), time.monotonic()
    out = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, check=False)
    wall, cpu = time.monotonic() - t0, _children_cpu() - cpu0
    if out.returncode != 0:
        raise SystemExit(f"{shlex.join(argv)} failed:\n{out.stderr}")
    return {"summary": json.loads(out.stdout), "wall_s": wall, "cpu_s": cpu, "argv": argv}


def _row(name: str, workers: int, r: dict[str, Any], same: str) -> str:
    s = r["summary"]
    fe, its = s["final_error"], s["iterations_to_success"]
    return (
        f"| {name} | {workers} | {s['trials']} | {100 * s['success_rate']:.1f}% | "
        f"{fe['median']:.6g} | {fe['p90']:.6g} | {fe['max']:.6g} | {its['median']} | "
        f"{r['wall_s']:.1f} | {r['cpu_s']:.1f} | {same} |"
    )


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    p = bench.parser
    p.add_argument("--workers", type=int, default=2, help="workers of the local cluster")
    args = bench.parse(argv)
    load = os.getloadavg()[0]
    rows, tables, identical = [], [], True
    with tempfile.TemporaryDirectory() as tmp:
        for name, flags in SWEEPS:
            serial_csv = Path(tmp) / f"{name}-1.csv"
            dask_csv = Path(tmp) / f"{name}-{args.workers}.csv"
            serial = run_once(flags, 1, serial_csv)
            dask = run_once(flags, args.workers, dask_csv)
            same = serial["summary"] == dask["summary"]
            same_csv = serial_csv.read_bytes() == dask_csv.read_bytes()
            identical &= same and same_csv
            verdict = "yes (summary and CSV)" if same and same_csv else "NO"
            rows += [_row(name, 1, serial, "-"), _row(name, args.workers, dask, verdict)]
            print(rows[-2], rows[-1], sep="\n", flush=True)
            if not args.no_write:
                out = ROOT / "benchmarks" / f"sweep_{name}.csv"
                out.parent.mkdir(exist_ok=True)
                out.write_bytes(serial_csv.read_bytes())
                tables.append(f"`{out.relative_to(ROOT)}`")
            flags_shown = " ".join(flags)
            print(f"{name}: topo-nav sim homing {flags_shown} --workers 1 / {args.workers}")
    body = "\n".join(
        [
            "## Sweeps on a local Dask cluster (issue 12 §6, `tools/bench_sweep.py`)",
            "",
            "Each sweep is `topo-nav sim homing ... --json --no-log --trials-csv FILE` run "
            f"twice in one go: `--workers 1` (serial, no Dask import) and `--workers "
            f"{args.workers}` (a `distributed.LocalCluster` of {args.workers} single-threaded "
            "worker processes, one task per trial, landmark trials sent in batches). "
            "Sweeps: "
            + "; ".join(f"`{n}`: `{' '.join(f)}`" for n, f in SWEEPS)
            + ". Wall time is the whole command (Python start-up, and for Dask the "
            "cluster's start and stop, a few seconds); CPU time adds the workers'. "
            f"Load average when the run started: {load:.1f} on this 2-core machine shared "
            "with other jobs, so wall times say little about the speed-up; the point is "
            "the identical results.",
            "",
            "| sweep | workers | trials | success | final error median | p90 | max | "
            "iterations to success median | wall (s) | CPU (s) | identical to serial |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
            "Per-trial tables (one row per trial: seed, inputs, start and home poses, start "
            "distance, final error, success, iterations to success, matches and inliers): "
            + (", ".join(tables) if tables else "not written (--no-write)")
            + ". `tools/bench_homing.py`, `tools/bench_follow.py` and "
            "`tools/bench_conditions.py` take `--workers N` / `--scheduler tcp://HOST:PORT` "
            "and write `benchmarks/homing_trials.csv`, `benchmarks/follow_trials.csv` and "
            "`benchmarks/conditions_trials.csv` beside their sections when they run.",
        ]
    )
    print(body)
    if not identical:
        print("the cluster's results differ from the serial run's", file=sys.stderr)
    bench.publish(body)
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
