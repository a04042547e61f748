"""``topo-nav replay RUN.mcap``: show a run log in the rerun viewer.

By default it spawns the viewer (listening on 127.0.0.1 only); ``--save OUT.rrd``
writes a recording with its blueprint instead (headless machines, CI); ``--serve``
serves the replay to a browser on 127.0.0.1. A truncated log (a crashed run) replays
what it holds, with a one-line warning on stderr.
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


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
    p.add_argument(
        "--seek",
        metavar="WHERE",
        help="open at a cycle (120), a run time (12.5s) or an event (lost, arrival#2)",
    )
    p.add_argument("--port", type=int, default=0, help="gRPC port for --serve (default: free)")
    p.add_argument(
        "--web-port", type=int, default=0, help="web viewer port for --serve (default: free)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..runlog import check_mcap
    from ..runlog.replay import save_rrd

    check_mcap(args.log)
    if args.save is None and not args.serve and not _has_display():
        raise OSError("no display to open the viewer on: use --save OUT.rrd or --serve")
    if args.save is not None:
        if args.save.suffix != ".rrd":
            raise ValueError(f"--save wants a .rrd path, got {args.save}")
        run_data = save_rrd(args.log, args.save, seek=args.seek)
        _warn(run_data)
        return 0
    with tempfile.TemporaryDirectory(prefix="topo-nav-replay-") as tmp:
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
        else:
            cmd = [rerun, str(rrd), "--bind", "127.0.0.1", "--port", str(free_port())]
        proc = subprocess.Popen(cmd)
        signal.signal(signal.SIGTERM, _interrupt)  # stop the viewer with us
        try:
            if args.seek and not args.serve:
                _seek_viewer(int(cmd[-1]), run_data, args.seek)
            return proc.wait()
        except KeyboardInterrupt:
            proc.terminate()
            proc.wait(timeout=10)
            return 0


def _seek_viewer(port: int, run_data: object, seek: str) -> None:
    """Put the spawned viewer's time cursor at ``--seek`` (best effort, 20 s at most)."""
    from ..runlog._rundata import parse_seek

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


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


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
