"""Bad input and hard stops: the audit's totals, log loss on kills, map saves killed, races.

Four measurements, each run as real subprocesses (or a forked child) in a temporary
directory; nothing in the repository is written except BENCHMARKS.md:

- ``audit``: ``tools/audit_bad_input.py --json`` (every case and its verdict), or a
  saved copy of its output with ``--audit-json PATH``;
- ``sigkill``: ``topo-nav sim homing --log`` SIGKILLed after a few seconds of logging;
  the partial log is read back with :func:`topo_nav.runlog.read_run_log`. The loss is
  the time between the file's last write (the writer's last flush, its mtime) and the
  kill, in wall seconds, and in run time (that gap times the run's rate of run time per
  wall second, which the recovered part gives). A simulated run runs much faster than
  real time, so its run-time loss is large in seconds of simulation;
- ``sigterm``: the same run stopped with SIGTERM: exit 143 and a complete log (footer,
  every message in the summary's count, the run's end metadata);
- ``map save``: a map saved over another, the saving child SIGKILLed after each step of
  ``topo_nav.mapping._mapdir.SAVE_STEPS`` (the mechanism of ``tests/test_map_safety.py``);
  the directory must load as the old map or the new one;
- ``concurrent``: 8 runs of ``sim homing --trials 30 --json`` started at once in one
  directory with the default log names: every result printed, 8 distinct readable logs.

    python tools/bench_bad_input.py [--kills 5] [--audit-json PATH] [--no-write]
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(Path(__file__).resolve().parent)]

from tools.kit import Benchmark, table  # noqa: E402

HOMING = ["sim", "homing", "--trials", "100000", "--iterations", "5"]


def _spawn(argv: list[str], cwd: Path, out: int | None = subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "topo_nav", *argv],
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=out,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(path_glob: str, work: Path, proc: subprocess.Popen, limit: float = 120) -> None:
    """Wait until the run's partial log exists and has grown past its first write."""
    started = time.monotonic()
    first = None
    while proc.poll() is None:
        if time.monotonic() - started > limit:
            raise RuntimeError(f"no data in {path_glob} after {limit} s")
        files = list(work.glob(path_glob))
        size = files[0].stat().st_size if files else None
        if first is None:
            first = size
        elif size is not None and size > first:
            return
        time.sleep(0.02)


def read_back(path: Path) -> tuple[int, int | None, object]:
    """``(messages, last log_time_ns, reader)`` of a run log read with the project's reader."""
    from topo_nav.runlog import read_run_log

    reader = read_run_log(path)
    n, last = 0, None
    for _, log_time, _ in reader:
        n, last = n + 1, log_time
    return n, last, reader


def sigkill_loss(work: Path, delay: float) -> dict[str, float]:
    """One ``sim homing --log`` SIGKILLed ``delay`` s after its log appeared."""
    work.mkdir()
    proc = _spawn([*HOMING, "--log", "run.mcap"], work)
    _wait_for("run.partial*.mcap", work, proc)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    killed_ns = time.time_ns()
    proc.communicate(timeout=30)
    (partial,) = work.glob("run.partial*.mcap")
    mtime_ns = partial.stat().st_mtime_ns
    n, last, reader = read_back(partial)
    start_ns = int(reader.metadata["topo_nav.run"]["start_time_ns"])
    if last is None:
        raise RuntimeError(f"nothing recovered from {partial} after {delay} s")
    wall_gap = (killed_ns - mtime_ns) / 1e9
    rate = (last - start_ns) / max(mtime_ns - start_ns, 1)  # run s per wall s
    return {
        "messages": n,
        "wall_lost_s": wall_gap,
        "run_lost_s": wall_gap * rate,
        "run_rate": rate,
        "exit": proc.returncode,
    }


def sigterm_complete(work: Path, delay: float) -> dict[str, object]:
    """One ``sim homing --log`` stopped with SIGTERM: its exit and whether its log is whole."""
    from audit_bad_input import readable_log

    work.mkdir()
    proc = _spawn([*HOMING, "--log", "run.mcap"], work)
    _wait_for("run.partial*.mcap", work, proc)
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    log = work / "run.mcap"
    whole = log.exists() and not list(work.glob("*.partial*")) and not readable_log(log)
    n, _, reader = read_back(log) if log.exists() else (0, None, None)
    complete = bool(reader is not None and reader.run_info["complete"])
    return {"exit": proc.returncode, "whole": whole and complete, "messages": n,
            "traceback": "Traceback" in err}  # fmt: skip


def map_kills(work: Path) -> dict[str, object]:
    """Save a map over another, SIGKILLed after each save step; what loads afterwards."""
    import os as _os
    import signal as _signal

    from test_map_safety import NEW, OLD, SWITCH, killed_save

    from topo_nav.mapping import _mapdir
    from topo_nav.mapping.store import load_map, save_map

    rows = []
    for k, step in enumerate(_mapdir.SAVE_STEPS):
        target = work / f"m{k}"
        save_map(OLD, target)
        status = killed_save(NEW, target, step, keyframes=True, overwrite=True)
        killed = _os.WIFSIGNALED(status) and _os.WTERMSIG(status) == _signal.SIGKILL
        try:
            back = load_map(target)
            got = "new" if back.nodes == NEW.nodes else "old" if back.nodes == OLD.nodes else "?"
        except Exception as exc:  # a lost map is the defect this measures
            got = f"lost ({type(exc).__name__})"
        want = "old" if k < SWITCH else "new"
        rows.append({"step": step, "killed": killed, "loaded": got, "ok": killed and got == want})
    return {"steps": rows, "survived": sum(r["ok"] for r in rows)}


def concurrent(work: Path, runs: int = 8) -> dict[str, object]:
    """``runs`` short runs at once in one directory, default log names."""
    from audit_bad_input import readable_log

    work.mkdir()
    procs = [_spawn(["sim", "homing", "--trials", "30", "--json"], work, subprocess.PIPE)
             for _ in range(runs)]  # fmt: skip
    results = 0
    for p in procs:
        out, _ = p.communicate(timeout=300)
        try:
            results += p.returncode == 0 and isinstance(json.loads(out), dict)
        except ValueError:
            pass
    logs = sorted((work / "runs").glob("*.mcap"))
    readable = sum(not readable_log(lg) and "partial" not in lg.name for lg in logs)
    return {"runs": runs, "results": results, "logs": len(logs),
            "distinct": len({lg.name for lg in logs}), "readable": readable}  # fmt: skip


def audit(saved: Path | None) -> dict[str, object]:
    if saved is not None:
        return json.loads(saved.read_text())
    run = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "audit_bad_input.py"), "--json"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    if run.returncode != 0:  # the audit's own failure, with what it said
        raise SystemExit(f"the audit failed (exit {run.returncode}):\n{run.stderr[-4000:]}")
    return json.loads(run.stdout)


def section(a: dict, kills: list[dict], terms: list[dict], maps: dict, race: dict) -> str:
    totals = a["summary"]["totals"]
    bad = [r for r in a["rows"] if r["verdict"].startswith("defect")]
    clean = totals.get("ok", 0) + totals.get("ok (poor msg)", 0)
    med = lambda key: statistics.median(k[key] for k in kills)  # noqa: E731
    lines = [
        "## Bad input",
        "",
        f"Inputs tried: {a['summary']['cases']} cases of `tools/audit_bad_input.py` (bad "
        "flags, files, images, calibrations, poses, maps, logs, signals, races), each a "
        "real `topo-nav` subprocess under a 4 GB address-space limit.",
        "",
        table(("verdict", "cases"), sorted(totals.items())),
        "",
        f"Handled cleanly (exit 2 with one line, or a sensible result): {clean} of "
        f"{a['summary']['cases']}; defect rows: {len(bad)}"
        + ("." if not bad else ": " + ", ".join(f"`{r['id']}`" for r in bad) + "."),
        "",
        f"Log loss on SIGKILL (`sim homing --log`, killed 2-{1 + len(kills)} s into "
        f"logging, {len(kills)} kills): the partial log reads back with the project's "
        f"reader every time, median {med('messages'):.0f} messages; median "
        f"{med('wall_lost_s'):.2f} s of wall time lost (the kill minus the log's last "
        f"write), which is {med('run_lost_s'):.0f} s of simulated run time at that run's "
        f"{med('run_rate'):.0f} run-seconds per wall second.",
        "",
        f"SIGTERM (same run, {len(terms)} stops): exit "
        f"{', '.join(sorted({str(t['exit']) for t in terms}))}; complete readable log "
        f"in {sum(t['whole'] for t in terms)} of {len(terms)} (median "
        f"{statistics.median(t['messages'] for t in terms):.0f} messages), tracebacks: "
        f"{sum(t['traceback'] for t in terms)}.",
        "",
        f"Map survival: a save over an existing map SIGKILLed after each of its "
        f"{len(maps['steps'])} steps left a loadable map, the old one before the switch "
        f"and the new one after, in {maps['survived']} of {len(maps['steps'])}.",
        "",
        f"Concurrent runs: {race['runs']} `sim homing --trials 30 --json` at once in one "
        f"directory with default log names: {race['results']} of {race['runs']} results "
        f"printed, {race['logs']} logs ({race['distinct']} distinct names), "
        f"{race['readable']} readable by the mcap reader.",
    ]
    return "\n".join(lines)


def main() -> int:
    bench = Benchmark(__doc__, __file__)
    parser = bench.parser
    parser.add_argument("--kills", type=int, default=5, help="SIGKILL and SIGTERM runs")
    parser.add_argument("--audit-json", type=Path, help="saved audit --json output")
    args = bench.parse()
    a = audit(args.audit_json)
    with tempfile.TemporaryDirectory(prefix="topo-nav-bench-bad-") as tmp:
        work = Path(tmp)
        kills = [sigkill_loss(work / f"kill{i}", 2.0 + i) for i in range(args.kills)]
        terms = [sigterm_complete(work / f"term{i}", 2.0 + i) for i in range(args.kills)]
        maps = map_kills(work)
        race = concurrent(work / "race")
    bench.publish(section(a, kills, terms, maps, race))
    return 0


if __name__ == "__main__":
    sys.exit(main())
