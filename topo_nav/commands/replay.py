"""``topo-nav replay RUN.mcap``: show a run log in the rerun viewer.

By default it spawns the viewer (listening on 127.0.0.1 only); ``--save OUT.rrd``
writes a recording with its blueprint instead (headless machines, CI); ``--serve``
serves the replay to a browser on 127.0.0.1. A truncated log (a crashed run) replays
what it holds, with a one-line warning on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay",
        help="show a run log (MCAP) in the rerun viewer",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("log", type=Path, metavar="RUN.mcap", help="the run log")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--save", type=Path, metavar="OUT.rrd", help="write an .rrd and exit")
    out.add_argument("--serve", action="store_true", help="serve to a web browser (loopback)")
    p.add_argument("--force", action="store_true", help="replace the .rrd recording at --save")
    p.add_argument(
        "--seek",
        metavar="WHERE",
        help="open at a cycle (120), a run time (12.5s) or an event (lost, arrival#2)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object: topics and message counts, duration, output file",
    )
    p.add_argument("--port", type=port, default=0, help="gRPC port for --serve (default: free)")
    p.add_argument(
        "--web-port", type=port, default=0, help="web viewer port for --serve (default: free)"
    )
    p.set_defaults(func=run)


def port(text: str) -> int:
    """A TCP port from the command line: 0 (pick a free one) to 65535."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0 to 65535, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    from ..files.atomic import check_output
    from ..runlog import check_mcap
    from ..runlog.replay import RRD
    from ..runlog.rrd_file import save_rrd

    if args.save is not None:  # before reading: the input itself is never the output
        check_output(args.save, "--save", RRD, force=args.force, inputs=[args.log])
    check_mcap(args.log)
    if args.save is None and not args.serve and not _has_display():
        raise OSError("no display to open the viewer on: use --save OUT.rrd or --serve")
    if args.save is not None:
        if args.save.suffix != ".rrd":
            raise ValueError(f"--save wants a .rrd path, got {args.save}")
        return _save(args)
    remove_stale_replay_dirs()
    with tempfile.TemporaryDirectory(prefix=TMP_PREFIX) as tmp:
        (Path(tmp) / "pid").write_text(f"{os.getpid()}\n")
        rrd = Path(tmp) / f"{args.log.stem}.rrd"
        run_data = save_rrd(args.log, rrd, seek=args.seek)
        _warn(run_data)
        rerun = rerun_binary()
        if args.serve:
            grpc = args.port or free_port()
            web = args.web_port or free_port()
            cmd = [rerun, str(rrd), "--serve-web", "--bind", "127.0.0.1"]
            cmd += ["--port", str(grpc), "--web-viewer-port", str(web)]
            url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"
            print(f"topo-nav: serving {args.log} on {url} (Ctrl-C to stop)", file=sys.stderr)
            if args.json:
                print(_json_report(args, run_data, output=None, url=url), flush=True)
        else:
            cmd = [rerun, str(rrd), "--bind", "127.0.0.1", "--port", str(free_port())]
            if args.json:
                print(_json_report(args, run_data, output=None), flush=True)
        proc = subprocess.Popen(die_with_parent(cmd))
        try:
            if args.seek and not args.serve:
                _seek_viewer(int(cmd[-1]), run_data, args.seek)
            return proc.wait()
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (topo_nav.errors.Terminated)
            _stop(proc)
            raise
        finally:
            if proc.poll() is None:
                _stop(proc)


TMP_PREFIX = "topo-nav-replay-"


def _save(args: argparse.Namespace) -> int:
    """``--save OUT.rrd``: write the recording beside OUT.rrd, rename it onto OUT.rrd, report.

    A signal while the recording is written stops the command and leaves the old file
    as it was (the CLI says interrupted, 130). Once the recording is complete, the
    rename and the report run with the signals held: one that comes then is only noted,
    and the command ends as the completed write it is (0), saying so. As the process's
    own command, the signals stay ignored from the rename on (``command_done``), so one
    in the few instructions left before the CLI's exit cannot make it 130 either.
    """
    from ..runlog.rrd_file import save_rrd
    from ..signals import command_done

    def placed(run_data: Any, caught: bool) -> None:
        command_done()  # the file is in place: nothing left that a signal may stop
        _warn(run_data)
        if args.json:
            print(_json_report(args, run_data, output=str(args.save)), flush=True)
        if caught:
            print(f"topo-nav: {args.save} was written whole before the signal", file=sys.stderr)

    save_rrd(args.log, args.save, seek=args.seek, placed=placed)
    return 0


def _json_report(args: argparse.Namespace, run_data: Any, output: str | None, **extra: Any) -> str:
    """``replay --json``: the log, what it holds, and where the recording went."""
    from ..runlog.rundata import log_contents
    from ._json import dumps_json

    contents = log_contents(args.log)
    # a summary at the end says the writer finished; damage it cannot see says otherwise
    contents["complete"] = contents["complete"] and not run_data.truncated
    out = {
        "log": str(args.log),
        **contents,
        "cycles": run_data.cycles,
        "frames": run_data.frames,
        "events": len(run_data.events),
        "truncated": bool(run_data.truncated),
        "output": output,
        **extra,
    }
    return dumps_json(out)


def _stop(proc: subprocess.Popen) -> None:
    """Stop the viewer: SIGTERM, then SIGKILL after 10 s."""
    with contextlib.suppress(ProcessLookupError):
        proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


#: Run by a bare Python in the viewer's process before it becomes the viewer: ask
#: Linux for SIGKILL when topo-nav dies (even by SIGKILL), give up if it already has.
_DIE_WITH_PARENT = """\
import ctypes, os, signal, sys
ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
if os.getppid() != int(sys.argv[1]):
    sys.exit(1)
os.execv(sys.argv[2], sys.argv[2:])
"""


def die_with_parent(cmd: list[str]) -> list[str]:
    """``cmd`` wrapped so that (on Linux) its process gets SIGKILL when topo-nav dies.

    SIGKILL, not SIGTERM: on a loaded machine the viewer took over a minute to act on
    SIGTERM, and it holds nothing to save (topo-nav stops it with SIGTERM itself when
    it can). Not ``preexec_fn``: that makes Python run its fork hooks in topo-nav, and
    a SIGTERM arriving inside one was printed as "Exception ignored" and lost, leaving
    topo-nav waiting on its viewer for good."""
    if not sys.platform.startswith("linux"):
        return cmd
    return [sys.executable, "-I", "-S", "-c", _DIE_WITH_PARENT, str(os.getpid()), *cmd]


def remove_stale_replay_dirs(root: Path | None = None) -> list[Path]:
    """Remove the temporary directories that killed replays left; returns them.

    A directory is stale when the process named in its ``pid`` file no longer runs.
    """
    import shutil

    root = Path(tempfile.gettempdir()) if root is None else root
    removed = []
    for d in root.glob(f"{TMP_PREFIX}*"):
        try:
            pid = int((d / "pid").read_text())
        except (OSError, ValueError):
            continue
        if pid == os.getpid() or _alive(pid):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _seek_viewer(port: int, run_data: object, seek: str) -> None:
    """Put the spawned viewer's time cursor at ``--seek`` (best effort, 20 s at most)."""
    from ..runlog.rundata import parse_seek

    timeline, value = parse_seek(seek, run_data)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            from rerun.experimental import ViewerClient

            client = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
            state = client.get_state()
            if state.loading or not state.recordings:
                raise RuntimeError("still loading")
            if timeline == "time":
                client.set_time("time", duration=float(value), play_state="paused")
            else:
                client.set_time(timeline, sequence=int(value), play_state="paused")
            return
        except Exception:
            time.sleep(0.3)


def _has_display() -> bool:
    """Whether a native window can open (always true off Linux)."""
    import os

    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def _warn(run_data: object) -> None:
    warning = getattr(run_data, "warning", None)
    if warning:
        print(f"topo-nav: warning: {warning}", file=sys.stderr)


def rerun_binary() -> str:
    """The ``rerun`` viewer executable (the rerun-sdk wheel ships it in ``rerun_cli``).

    The binary itself, not the ``bin/rerun`` Python wrapper, so that stopping the
    process we started stops the viewer.
    """
    import importlib.util
    import shutil

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        binary = Path(spec.origin).parent / "rerun"
        if binary.exists():
            return str(binary)
    here = Path(sys.executable).parent / "rerun"
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if found is None:
        raise OSError("the rerun viewer is not installed (pip install rerun-sdk)")
    return found


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
