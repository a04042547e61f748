"""The CLI's error contract: one line and exit 2 for bad input, exit 1 for a bug,
130/143 after the run log is closed, no log for a run its flags reject."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

import topo_nav
from topo_nav import cli
from topo_nav.cli import main, report
from topo_nav.commands import replay as replay_command
from topo_nav.errors import InputError

ROOT = Path(__file__).resolve().parent.parent


def lines(text: str) -> list[str]:
    return [line for line in text.strip().splitlines() if line]


def test_version_and_verbose_after_the_subcommand(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out == f"topo-nav {topo_nav.__version__}\n"
    args = cli.build_parser().parse_args(["sim", "homing", "--trials", "1", "-v"])
    assert args.verbose is True
    args = cli.build_parser().parse_args(["-v", "sim", "homing"])
    assert args.verbose is True  # a subcommand without -v keeps the one given before it
    assert cli.build_parser().parse_args(["sim", "homing"]).verbose is False


@pytest.mark.parametrize(
    ("exc", "code", "start"),
    [
        (InputError("bad flag"), 2, "topo-nav: error: bad flag"),
        (FileNotFoundError(2, "No such file", "x"), 2, "topo-nav: error: [Errno 2]"),
        (MemoryError("Unable to allocate 18.6 GiB"), 2, "topo-nav: error: the input is too large"),
        (RecursionError("maximum recursion depth"), 2, "topo-nav: error: the input is nested"),
        (TypeError("object of type 'int' has no len()"), 1, "topo-nav: internal error: TypeError"),
        (AttributeError("'str' object"), 1, "topo-nav: internal error: AttributeError"),
        (IndexError("index 0 is out of bounds"), 1, "topo-nav: internal error: IndexError"),
        (RuntimeError("Failed to create file"), 1, "topo-nav: internal error: RuntimeError"),
    ],
)
def test_every_error_is_one_line_with_its_exit_code(exc, code, start, capsys) -> None:
    assert report(exc, verbose=False) == code
    (line,) = lines(capsys.readouterr().err)
    assert line.startswith(start)
    if code == 1:
        assert "this is a bug" in line and "--verbose" in line


def test_opencv_errors_input_decoding_is_exit_2_the_rest_internal(capsys) -> None:
    with pytest.raises(cv2.error) as writer:
        cv2.imwrite("x.xyz", np.zeros((4, 4), np.uint8))
    assert report(writer.value, verbose=False) == 2
    (line,) = lines(capsys.readouterr().err)
    assert line.startswith("topo-nav: error: OpenCV: ") and "writer" in line
    with pytest.raises(cv2.error) as resize:
        cv2.resize(np.zeros((1, 1), np.uint8), (0, 0), fx=0.0, fy=0.0)
    assert report(resize.value, verbose=False) == 1
    (line,) = lines(capsys.readouterr().err)
    assert line.startswith("topo-nav: internal error: cv2.error: ")


def test_an_internal_error_is_one_line_and_verbose_prints_the_traceback(
    monkeypatch, tmp_path: Path, capsys
) -> None:
    def broken(args: object) -> int:
        return {}["missing"]  # a bug: KeyError

    monkeypatch.setattr(replay_command, "run", broken)
    log = tmp_path / "x.mcap"
    assert main(["replay", str(log)]) == 1
    (line,) = lines(capsys.readouterr().err)
    assert line.startswith("topo-nav: internal error: KeyError: 'missing' (this is a bug")
    assert main(["replay", str(log), "--verbose"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "broken" in err
    assert lines(err)[-1].startswith("topo-nav: internal error: KeyError")


def test_a_run_rejected_for_its_flags_writes_no_log(monkeypatch, tmp_path: Path, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["sim", "homing", "--trials", "-1"]) == 2
    expected = "topo-nav: error: --trials must be at least 1, got -1"
    assert lines(capsys.readouterr().err) == [expected]
    assert not (tmp_path / "runs").exists()
    (tmp_path / "adir").mkdir()
    started = time.monotonic()
    assert main(["sim", "homing", "--trials", "500", "--log", "adir"]) == 2
    assert time.monotonic() - started < 2.0  # refused before the 500 trials ran
    (line,) = lines(capsys.readouterr().err)
    assert line.startswith("topo-nav: error: --log adir is a directory")
    with pytest.raises(SystemExit) as stop:  # a directory not made yet, named as one
        main(["sim", "homing", "--log", "newdir/"])
    assert stop.value.code == 2
    assert "newdir/ names a directory; give a file name such as newdir/run.mcap" in (
        capsys.readouterr().err
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir"]


def test_sim_homing_says_where_its_log_went(monkeypatch, tmp_path: Path, capsys) -> None:
    """A taken name moves the log (here a crashed run's leftover); the JSON and the text
    say where it went. Two outputs on one path and a negative seed are refused first."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "st.partial.mcap").write_bytes(b"")
    quick = ["sim", "homing", "--world", "paper2d", "--trials", "2", "--log", "st.mcap"]
    assert main([*quick, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["log"] == "st-2.mcap"
    assert main(quick) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "run log: st-3.mcap"
    assert main([*quick[:-1], "same.mcap", "--trials-csv", "same.mcap"]) == 2
    assert "--trials-csv same.mcap: is the run log's path (--log)" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main([*quick, "--seed", "-1"])
    assert stop.value.code == 2
    assert "argument --seed: a seed is a whole number >= 0, got '-1'" in capsys.readouterr().err
    assert not (tmp_path / "same.mcap").exists() and not (tmp_path / "st-4.mcap").exists()


SIM = [sys.executable, "-m", "topo_nav", "sim", "homing", "--trials", "100000", "--iterations", "5"]


def _default_signals() -> None:
    """In the child: SIGINT and SIGTERM as a shell gives them, whatever an earlier
    in-process test left in pytest's own process (an ignored SIGINT is inherited)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_closes_the_log_then_exits_143_or_130(sig, code, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    log = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [*SIM, "--log", str(log)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        preexec_fn=_default_signals,
    )
    partial = tmp_path / "run.partial.mcap"
    try:
        deadline = time.monotonic() + 60
        while not (partial.exists() and partial.stat().st_size > 20_000):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:  # never leave the run behind when the test fails
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == code
    assert "Traceback" not in err.decode() and len(lines(err.decode())) == 1
    assert log.exists() and not partial.exists()
    with open(log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        assert sum(1 for _ in reader.iter_messages()) == summary.statistics.message_count
        (end,) = [m for m in reader.iter_metadata() if m.name == "topo_nav.end"]
    assert end.metadata["status"] == "interrupted"  # stopped by its user, not failed


def test_a_command_that_has_ended_ignores_signals_on_its_way_out(monkeypatch) -> None:
    """As the process's own command (``argv`` None), a command that has ended and said so
    ignores SIGINT and SIGTERM: a Ctrl-C while the interpreter exits (0.25 s after a
    replay --save) cannot turn a completed write into 130. Called from code, the
    caller's handlers stay."""

    def run(args) -> int:
        if args.log.name == "bad.mcap":
            raise ValueError("bad.mcap is not a run log")
        return 0

    monkeypatch.setattr(replay_command, "run", run)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    assert main(["replay", "x.mcap"]) == 0
    assert {s: signal.getsignal(s) for s in before} == before
    ended = {
        ("replay", "x.mcap"): 0,
        ("replay", "bad.mcap"): 2,  # the command's error, said
        ("--version",): SystemExit,  # argparse leaves by SystemExit: the command ended too
        ("replay", "--no-such-flag"): SystemExit,
    }
    for args, code in ended.items():
        monkeypatch.setattr(sys, "argv", ["topo-nav", *args])
        try:
            if code is SystemExit:
                with pytest.raises(SystemExit):
                    main()
            else:
                assert main() == code
            ignored = [signal.getsignal(s) for s in before]
            assert ignored == [signal.SIG_IGN, signal.SIG_IGN], args
        finally:
            for s, handler in before.items():
                signal.signal(s, handler)


def test_a_closed_stdout_ends_the_command_as_1_with_nothing_said() -> None:
    """``topo-nav ... | head`` with the reader gone: exit 1 (``EXIT_INTERNAL``) and not a
    word on stderr, neither an error line nor the interpreter's failed flush at exit."""
    command = [sys.executable, "-m", "topo_nav", "map", "info", str(ROOT / "maps" / "apartment")]
    for args in ([], ["--json"]):
        child = subprocess.Popen(
            [*command, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT
        )
        child.stdout.close()  # before the child writes: its first flush meets EPIPE
        err = child.stderr.read()
        child.stderr.close()
        assert child.wait(timeout=60) == 1, args
        assert err == b"", args


def test_command_done_ignores_signals_only_in_the_clis_own_process() -> None:
    """``command_done`` ignores SIGINT and SIGTERM only within ``owning_process()`` (the
    CLI's own command), and the blocks that put handlers back leave them ignored."""
    from topo_nav.signals import (
        command_done,
        owning_process,
        stop_on_signals,
        terminate_as_interrupt,
    )

    sigs = (signal.SIGINT, signal.SIGTERM)
    before = {s: signal.getsignal(s) for s in sigs}
    try:
        with owning_process(False), terminate_as_interrupt(), stop_on_signals(lambda: None):
            command_done()  # called from code: nothing changes
        assert {s: signal.getsignal(s) for s in sigs} == before
        with owning_process(), owning_process(False):
            command_done()  # the CLI called from code within an owned command
        assert {s: signal.getsignal(s) for s in sigs} == before
        with owning_process(), terminate_as_interrupt(), stop_on_signals(lambda: None):
            command_done()
        assert [signal.getsignal(s) for s in sigs] == [signal.SIG_IGN, signal.SIG_IGN]
        for s, handler in before.items():
            signal.signal(s, handler)
        command_done()  # the ownership ended with its block
        assert {s: signal.getsignal(s) for s in sigs} == before
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def test_the_audit_cases_of_the_cli_get_one_line(tmp_path: Path) -> None:
    """Image too small for ORB, a decompression bomb, -v after the subcommand."""
    row = tmp_path / "row.png"
    cv2.imwrite(str(row), np.zeros((1, 512, 3), np.uint8))
    bomb = tmp_path / "bomb.png"
    cv2.imwrite(str(bomb), np.zeros((8000, 8000), np.uint8))
    env = {**os.environ, "TOPO_NAV_MAX_PIXELS": "1000000"}
    cases = [
        (["homing-vector", str(row), str(row), "--camera", "equirect"], "at least 16x16"),
        (["homing-vector", str(bomb), str(bomb), "--camera", "equirect"], "TOPO_NAV_MAX_PIXELS"),
    ]
    for argv, needle in cases:
        out = subprocess.run(
            [sys.executable, "-m", "topo_nav", *argv, "-v"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            env=env,
            timeout=60,
        )
        assert out.returncode == 2, out.stderr
        assert lines(out.stderr)[-1].startswith("topo-nav: error: image ")
        assert needle in out.stderr


def test_json_output_is_strict_json_without_nan(monkeypatch, capsys) -> None:
    import json

    from topo_nav.commands import sim
    from topo_nav.commands._json import dumps_json

    def strict(text: str) -> object:
        def refuse(name: str) -> None:
            raise AssertionError(f"{name} in --json output")

        return json.loads(text, parse_constant=refuse)

    values = {
        "a": float("nan"),
        "b": [np.float32("inf"), np.int64(3)],
        "c": np.array([1.0, -np.inf]),
    }
    assert strict(dumps_json(values)) == {"a": None, "b": [None, 3], "c": [1.0, None]}
    summary = {"success_rate": 1.0, "median_error": float("nan"), "worst": np.float64("inf")}
    monkeypatch.setattr(sim, "run_landmark_homing", lambda args, observer: summary)
    assert main(["sim", "homing", "--json", "--no-log"]) == 0
    out = strict(capsys.readouterr().out)
    assert out == {"success_rate": 1.0, "median_error": None, "worst": None, "log": None}
