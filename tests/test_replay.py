"""Replay: run logs into rerun recordings (.rrd) that rerun verifies; bad files; --seek."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.runlog import RunLog
from topo_nav.runlog._rundata import load_run, parse_seek
from topo_nav.runlog._synthetic import synthetic_records

RERUN = Path(sys.executable).parent / "rerun"
needs_rerun = pytest.mark.skipif(not RERUN.exists(), reason="the rerun binary is not installed")


def write_log(path: Path, cycles: int = 30, trials: int = 2) -> Path:
    with RunLog(path, command="follow", argv=["topo-nav", "follow"], config={}, seed=3) as log:
        for r in synthetic_records(cycles, np.random.default_rng(0), trials=trials):
            log(r)
    return path


def rrd_entities(rrd: Path) -> dict[str, set[str]]:
    """``rerun rrd print``: entity path -> the data columns it holds."""
    out = subprocess.run(
        [str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True, check=True
    ).stdout
    found: dict[str, set[str]] = defaultdict(set)
    for entity, columns in re.findall(r" - (/\S*) - data columns: \[([^\]]*)\]", out):
        found[entity].update(columns.split())
    return found


@needs_rerun
def test_replay_save_writes_an_rrd_that_rerun_verifies(tmp_path: Path) -> None:
    log = write_log(tmp_path / "run.mcap")
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(log), "--save", str(out)]) == 0
    subprocess.run([str(RERUN), "rrd", "verify", str(out)], check=True, capture_output=True)
    entities = rrd_entities(out)
    assert "Transform3D:translation" in entities["/world/robot"]
    assert "Scalars:scalars" in entities["/plots/rms_error_deg"]
    assert "EncodedImage:blob" in entities["/camera/image"]
    assert "Points2D:positions" in entities["/camera/image/matches"]
    assert "TextLog:text" in entities["/events"]
    assert "LineStrips3D:strips" in entities["/world/map/loop_closures"]
    assert "Points3D:positions" in entities["/world/map/nodes"]
    assert "Points3D:positions" in entities["/world/landmarks"]
    seek = tmp_path / "seek.rrd"
    assert main(["replay", str(log), "--save", str(seek), "--seek", "arrival#2"]) == 0
    subprocess.run([str(RERUN), "rrd", "verify", str(seek)], check=True, capture_output=True)


@needs_rerun
def test_a_killed_writer_replays_with_a_one_line_warning(tmp_path: Path, capsys) -> None:
    path = tmp_path / "crash.mcap"
    code = (
        "import os, signal, sys, numpy as np\n"
        "from topo_nav.runlog import RunLog\n"
        "from topo_nav.runlog._synthetic import synthetic_records\n"
        "log = RunLog(sys.argv[1], command='x', argv=[], config={}, seed=0)\n"
        "for i, r in enumerate(synthetic_records(400, np.random.default_rng(0))):\n"
        "    log(r)\n"
        "    if i == 300:\n"
        "        log.flush()\n"
        "        os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(path)], check=False)
    assert proc.returncode == -9
    partial = tmp_path / "crash.partial.mcap"
    out = tmp_path / "crash.rrd"
    assert main(["replay", str(partial), "--save", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.match(r"topo-nav: warning: .*truncated.*", err[0])
    run = load_run(partial)
    assert run.truncated and run.cycles >= 290
    subprocess.run([str(RERUN), "rrd", "verify", str(out)], check=True, capture_output=True)


def test_a_file_that_is_not_mcap_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log\n")
    assert main(["replay", str(bad), "--save", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"topo-nav: error: {bad}: not an MCAP file (bad magic bytes)"]
    assert main(["replay", str(tmp_path / "none.mcap"), "--save", "x.rrd"]) == 2
    assert "no such file" in capsys.readouterr().err


@needs_rerun
def test_rerun_converts_the_standard_channels_itself(tmp_path: Path) -> None:
    log = write_log(tmp_path / "run.mcap", cycles=5, trials=1)
    out = tmp_path / "converted.rrd"
    subprocess.run(
        [str(RERUN), "mcap", "convert", str(log), "-o", str(out)], check=True, capture_output=True
    )
    entities = rrd_entities(out)
    assert "EncodedImage:blob" in entities["/camera/image/compressed"]
    assert "InstancePoses3D:translations" in entities["/ground_truth/pose"]
    assert "Transform3D:translation" in entities["/tf"]
    assert "TextLog:text" in entities["/rosout"]
    assert any("HomingState" in c for c in entities["/homing/state"])


def test_seek_takes_a_cycle_a_time_or_an_event(tmp_path: Path) -> None:
    run = load_run(write_log(tmp_path / "run.mcap", cycles=10, trials=2))
    assert parse_seek("12", run) == ("cycle", 12)
    assert parse_seek("1.5s", run) == ("time", 1.5)
    assert parse_seek("arrival", run) == ("cycle", 9)
    assert parse_seek("arrival#2", run) == ("cycle", 19)
    with pytest.raises(ValueError, match=r"no such cycle.*events here: .*arrival"):
        parse_seek("relocalised", run)
    with pytest.raises(ValueError, match="whole number"):
        parse_seek("-3", run)


def test_load_run_gathers_world_trials_and_layout_facts(tmp_path: Path) -> None:
    run = load_run(write_log(tmp_path / "run.mcap", cycles=10, trials=3))
    assert run.cycles == 30 and len(run.trajectories) == 3
    assert run.has_images and run.has_map and run.has_homing and run.has_keyframes
    assert run.dim == 2 and run.scale == pytest.approx(4.0, abs=0.1)
    assert run.info["command"] == "follow" and not run.truncated
