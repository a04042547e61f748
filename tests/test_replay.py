"""Replay: run logs into rerun recordings (.rrd) that rerun verifies; bad files; --seek."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rrd_read import rrd_rows

from topo_nav.cli import main
from topo_nav.runlog import RunLog
from topo_nav.runlog._synthetic import synthetic_records
from topo_nav.runlog.rundata import load_run, parse_seek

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
    # An MCAP file with none of a run log's topics (a bag's): its recording would be empty.
    from mcap.writer import Writer

    bag = tmp_path / "bag.mcap"
    with open(bag, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("Note", "jsonschema", b'{"type": "object"}')
        channel = w.register_channel("/notes", "json", schema)
        w.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    assert main(["replay", str(bag), "--save", str(tmp_path / "bag.rrd")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"topo-nav: error: {bag}: holds no topo_nav run (none of a run log's topics); "
        f"rerun opens other MCAP files itself: rerun {bag}"
    ]
    assert not (tmp_path / "bag.rrd").exists()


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


def test_magic_then_garbage_is_an_error_not_an_empty_replay(tmp_path: Path, capsys) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + np.random.default_rng(0).bytes(100_000))
    out = tmp_path / "x.rrd"
    assert main(["replay", str(junk), "--save", str(out)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"topo-nav: error: {junk}: not a readable MCAP file")
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap"]


def test_seek_past_the_end_and_bad_ports_are_refused(tmp_path: Path, capsys) -> None:
    log = write_log(tmp_path / "run.mcap", cycles=10, trials=1)
    run = load_run(log)
    for spec, message in [
        ("10", r"past the end of the log \(cycles 0 to 9\)"),
        ("999999", "past the end"),
        ("1e6s", "past the end"),
        ("nans", "finite number of seconds"),
        ("inf", "whole number"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_seek(spec, run)
    assert main(["replay", str(log), "--save", str(tmp_path / "x.rrd"), "--seek", "999999"]) == 2
    assert "past the end" in capsys.readouterr().err
    for port in ("70000", "-1", "http"):
        with pytest.raises(SystemExit) as stop:
            main(["replay", str(log), "--serve", "--port", port])
        assert stop.value.code == 2
        assert "argument --port" in capsys.readouterr().err


def test_an_unwritable_destination_is_checked_before_the_replay(tmp_path: Path, capsys) -> None:
    log = write_log(tmp_path / "run.mcap", cycles=3, trials=1)
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["replay", str(log), "--save", str(afile / "x.rrd")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == f"topo-nav: error: --save {afile / 'x.rrd'}: {afile} is not a directory"
    (tmp_path / "d.rrd").mkdir()
    assert main(["replay", str(log), "--save", str(tmp_path / "d.rrd")]) == 2
    assert "is a directory" in capsys.readouterr().err


#: ``sitecustomize`` of the child: one SIGINT, raised inside code run from a string (as
#: dataclasses and attrs build their methods) at the audit event ``SIGINT_AT`` names.
SIGINT_HOOK = """
import os, signal, sys

def _at(event, args):
    name = os.environ.get("SIGINT_AT")
    if name == "parser":  # building the parser: the first command module's code runs
        hit = event == "exec" and args[0].co_filename.endswith("commands/demo.py")
    elif name == "writing":  # the temporary made, the log read into it: the old stands
        if event == "open" and str(args[0]).endswith(".tmp"):
            sys.modules["_tmp_made"] = sys
        hit = "_tmp_made" in sys.modules and event == "open" and str(args[0]).endswith("run.mcap")
    elif name == "rename":  # the complete recording is renamed into place
        hit = event == "os.rename" and str(args[1]).endswith("out.rrd")
    else:  # the temporary's removal, after the rename's held block
        hit = event == "os.remove" and str(args[0]).endswith(".tmp")
    if hit and not sys.modules.get("_fired"):
        sys.modules["_fired"] = sys
        exec("signal.raise_signal(signal.SIGINT)", {"signal": signal})

sys.addaudithook(_at)
"""


def _shell_signals() -> None:
    """In the child: SIGINT as a shell gives it, whatever pytest's process has."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def test_python_m_exits_130_or_0_on_a_sigint_at_any_point_of_a_save(tmp_path: Path) -> None:
    """``python -m topo_nav replay --save`` and one SIGINT: 130 with the old recording
    until the rename, 0 with the new one from the rename on, never -2 (killed by SIGINT).
    The signal is raised inside an ``exec``'d string, where CPython notes an unhandled
    ``KeyboardInterrupt`` even when the CLI catches it; and while the parser is built
    (before ``main`` caught signals, a traceback and -2)."""
    log = write_log(tmp_path / "run.mcap", cycles=3, trials=1)
    assert main(["replay", str(log), "--save", str(tmp_path / "old.rrd")]) == 0
    old = (tmp_path / "old.rrd").read_bytes()
    (tmp_path / "sitecustomize.py").write_text(SIGINT_HOOK)
    python_path = os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])
    procs = {}
    for at in ("parser", "writing", "rename", "removal"):  # at once: the time of one
        out = tmp_path / at / "out.rrd"
        out.parent.mkdir()
        out.write_bytes(old)
        procs[at] = subprocess.Popen(
            [sys.executable, "-m", "topo_nav", "replay", str(log), "--save", str(out), "--force"],
            cwd=Path(__file__).resolve().parent.parent,
            env={**os.environ, "PYTHONPATH": python_path, "SIGINT_AT": at},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=_shell_signals,
        )
    got = {}
    for at, proc in procs.items():
        _, err = proc.communicate(timeout=120)
        kept = (tmp_path / at / "out.rrd").read_bytes() == old
        got[at] = (proc.returncode, "old" if kept else "new", err.strip().splitlines()[-1:])
        assert [p.name for p in (tmp_path / at).iterdir()] == ["out.rrd"], at  # no .tmp
    late = f"topo-nav: {tmp_path / 'rename' / 'out.rrd'} was written whole before the signal"
    assert got == {
        "parser": (130, "old", ["topo-nav: interrupted"]),
        "writing": (130, "old", ["topo-nav: interrupted"]),
        "rename": (0, "new", [late]),  # held: noted, and said
        "removal": (0, "new", []),  # after the held block: ignored, the write is done
    }


def test_stale_replay_dirs_of_killed_runs_are_removed(tmp_path: Path) -> None:
    from topo_nav.commands.replay import TMP_PREFIX, remove_stale_replay_dirs

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], text=True,
                          capture_output=True, check=True).stdout.strip()  # fmt: skip
    stale, live, other = tmp_path / f"{TMP_PREFIX}a", tmp_path / f"{TMP_PREFIX}b", tmp_path / "c"
    for d, pid in ((stale, dead), (live, str(os.getpid())), (other, dead)):
        d.mkdir()
        (d / "pid").write_text(pid)
    assert remove_stale_replay_dirs(tmp_path) == [stale]
    assert not stale.exists() and live.exists() and other.exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG")
def test_a_wrapped_command_runs_as_itself_and_dies_with_its_parent() -> None:
    from topo_nav.commands.replay import die_with_parent

    echo = subprocess.run(die_with_parent(["/bin/sh", "-c", 'echo "$@"', "sh", "a b", "c"]),
                          capture_output=True, text=True, check=True)  # fmt: skip
    assert echo.stdout == "a b c\n"
    parent = subprocess.Popen(
        [sys.executable, "-c", "import subprocess, sys, time\n"
         "from topo_nav.commands.replay import die_with_parent\n"
         "p = subprocess.Popen(die_with_parent(['/bin/sleep', '60']))\n"
         "print(p.pid, flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parent.parent,
    )  # fmt: skip
    assert parent.stdout is not None
    child = int(parent.stdout.readline())
    try:
        deadline = time.monotonic() + 30
        while not os.readlink(f"/proc/{child}/exe").endswith("sleep"):
            assert time.monotonic() < deadline  # the wrapper has become the command
            time.sleep(0.02)
        parent.kill()
        parent.wait(timeout=30)
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not _alive(child)  # killed with its parent
    finally:
        _reap(parent, [child])


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs: neither gone nor a zombie waiting for a reaper."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def _drain(stream) -> threading.Thread:
    """Read a child's pipe to its end in a thread, so that neither the child nor the
    viewer (which shares the pipe) ever blocks writing to a full one."""
    thread = threading.Thread(target=lambda: [None for _ in stream], daemon=True)
    thread.start()
    return thread


def _reap(proc: subprocess.Popen, children: list[int]) -> None:
    """Kill ``proc``'s process group (it leads its own session), the children seen of
    it, and wait for it: nothing the test started outlives it, pass or fail."""
    for kill in (lambda: os.killpg(proc.pid, signal.SIGKILL), lambda: proc.kill()):
        try:
            kill()
        except (ProcessLookupError, PermissionError):
            pass
    for pid in children:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    proc.wait(timeout=30)


def _readline(stream, timeout: float) -> str:
    """The next line of a child's pipe, or "" if none comes within ``timeout`` s."""
    import selectors

    with selectors.DefaultSelector() as sel:
        sel.register(stream, selectors.EVENT_READ)
        return stream.readline() if sel.select(timeout) else ""


#: Room for a loaded 2-core machine (the viewer is a separate ~100 MB binary).
START_S, STOP_S = 120.0, 60.0


@needs_rerun
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_stopped_serve_takes_its_viewer_and_temp_dir_along(sig, tmp_path: Path) -> None:
    log = write_log(tmp_path / "run.mcap", cycles=3, trials=1)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-m", "topo_nav", "replay", str(log), "--serve"],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "TMPDIR": str(tmp)},
        cwd=Path(__file__).resolve().parent.parent,
        start_new_session=True,  # its own process group, which _reap kills
    )
    viewers: list[int] = []
    try:
        assert proc.stderr is not None
        assert "serving" in _readline(proc.stderr, START_S)
        _drain(proc.stderr)
        deadline = time.monotonic() + START_S
        while not (viewers := _children(proc.pid)):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        assert len(list(tmp.iterdir())) == 1
        proc.send_signal(sig)
        proc.wait(timeout=STOP_S)
        assert proc.returncode == (143 if sig == signal.SIGTERM else -9)
        deadline = time.monotonic() + STOP_S
        while _alive(viewers[0]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(viewers[0])  # the viewer died with us
        if sig == signal.SIGTERM:
            assert list(tmp.iterdir()) == []
    finally:
        _reap(proc, viewers)


def test_replay_marks_start_and_goal_and_tells_the_path_from_the_edges(
    tmp_path: Path, capsys
) -> None:
    import json

    from topo_nav.records import EventRecord

    records = list(synthetic_records(12, np.random.default_rng(0)))
    records.insert(2, EventRecord(0.0, "run_start", "goal 2", data={"goal": "2", "start": "0"}))
    log = tmp_path / "run.mcap"
    with RunLog(log, command="follow", argv=["topo-nav"], config={}, seed=3) as w:
        for r in records:
            w(r)
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(log), "--save", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["output"] == str(out) and summary["cycles"] == 12
    assert summary["topics"]["/homing/state"] == 12 and summary["topics"]["/clock"] == 13
    assert summary["messages"] == sum(summary["topics"].values()) and summary["complete"]
    assert summary["duration_s"] == pytest.approx(1.4)  # cycles to 1.1 s, the last event at 1.4
    rows = rrd_rows(out)
    assert rows["/world/start"]["Points3D:positions"] == [[[1.0, 1.0, 0.0]]]  # the first pose
    assert rows["/world/goal"]["Points3D:positions"] == [[[3.0, 2.0, 0.0]]]  # node 2
    assert rows["/world/start"]["Points3D:labels"] == [["start"]]
    path_radius = rows["/world/trajectory"]["LineStrips3D:radii"][0][0]
    edge_radius = rows["/world/map/loop_closures"]["LineStrips3D:radii"][0][0]
    assert path_radius >= 2.5 * edge_radius
    assert (
        rows["/world/trajectory"]["LineStrips3D:colors"]
        != rows["/world/map/loop_closures"]["LineStrips3D:colors"]
    )
    names = {e: rows[e]["SeriesLines:names"][0][0] for e in rows if e.startswith("/plots/")}
    assert names["/plots/distance_to_goal"] == "distance to goal (m, ground truth)"
    assert names["/plots/rms_error_deg"] == "RMS error (deg)"


def test_world_render_json_names_the_output_size_camera_and_pose(tmp_path: Path, capsys) -> None:
    import json

    import cv2

    out = tmp_path / "view.png"
    argv = ["world", "render", "room", "--at", "2,2,1.2,0.5", "--image-size", "64x32"]
    assert main([*argv, "--out", str(out), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["output"] == str(out) and got["size_px"] == [64, 32]
    assert got["camera"] == "equirect" and got["world"] == "room"
    assert got["pose"] == {"x_m": 2.0, "y_m": 2.0, "z_m": 1.2, "yaw_rad": 0.5}
    assert cv2.imread(str(out)).shape == (32, 64, 3)


@needs_rerun
def test_each_trial_of_a_sweep_marks_its_own_start_and_home(tmp_path: Path) -> None:
    """A sweep's replay marks every trial's start and home on the timeline, where the
    first trial's stood for all of them."""
    log = write_log(tmp_path / "run.mcap", cycles=30, trials=3)
    out = tmp_path / "replay.rrd"
    assert main(["replay", str(log), "--save", str(out)]) == 0
    rows = rrd_rows(out)
    assert len(rows["/world/start"]["Points3D:positions"]) == 3  # one a trial


@pytest.mark.parametrize("when", ["writing", "replaced"])
def test_a_signal_at_the_end_of_save_reports_what_became_of_the_file(
    when: str, tmp_path: Path, capsys, monkeypatch
) -> None:
    """SIGINT while the recording is written: the old .rrd stays and the command says
    interrupted (130). SIGINT just after the replace: the new .rrd is in place, so the
    command ends as the completed write it is (0, its JSON) and says the signal came late."""
    import json

    import topo_nav.runlog.rrd_file as replay

    log = write_log(tmp_path / "run.mcap", cycles=5, trials=1)
    out = tmp_path / "out.rrd"
    assert main(["replay", str(log), "--save", str(out)]) == 0
    old = out.read_bytes()
    capsys.readouterr()

    def interrupt() -> None:
        os.kill(os.getpid(), signal.SIGINT)

    if when == "writing":
        log_run = replay.log_run
        monkeypatch.setattr(replay, "log_run", lambda *a: (interrupt(), log_run(*a)))
    else:
        real_replace = os.replace
        monkeypatch.setattr(os, "replace", lambda a, b: (real_replace(a, b), interrupt()))
    code = main(["replay", str(log), "--save", str(out), "--force", "--json"])
    got = capsys.readouterr()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.rrd", "run.mcap"]  # no .tmp
    if when == "writing":
        assert (code, got.out, got.err) == (130, "", "topo-nav: interrupted\n")
        assert out.read_bytes() == old
    else:
        assert code == 0 and out.read_bytes() != old
        assert json.loads(got.out)["output"] == str(out)
        assert got.err == f"topo-nav: {out} was written whole before the signal\n"
