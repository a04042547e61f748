#!/usr/bin/env bash
# Render a run's replay to a PNG without a display.
#
#   tools/replay_screenshot.sh RUN.mcap|RUN.rrd OUT.png [WIDTHxHEIGHT] [--at cycle=N|time=S]
#                              [-- replay args...]
#
# --at puts the time cursor there (default: the end of the run).
# An .mcap is first replayed to a temporary .rrd with `topo-nav replay --save`
# (arguments after `--`, e.g. `-- --seek lost`, go to that command). A headless rerun
# viewer on Mesa's software Vulkan (lavapipe) then opens the .rrd; the script waits
# until it has loaded everything and its start-up notifications have faded, and
# saves a screenshot. The viewer listens on 127.0.0.1 only, on a free port.
# Install the renderer once with:
#   apt-get update && apt-get install -y mesa-vulkan-drivers
set -euo pipefail

if [[ $# -lt 2 ]]; then
    sed -n '2,15p' "$0" >&2
    exit 2
fi
input=$1
out=$2
shift 2
size=1600x900
if [[ $# -gt 0 && $1 != "--" && $1 != "--at" ]]; then
    size=$1
    shift
fi
at=""
if [[ $# -gt 1 && $1 == "--at" ]]; then
    at=$2
    shift 2
fi
[[ $# -gt 0 && $1 == "--" ]] && shift

root=$(cd "$(dirname "$0")/.." && pwd)
bin=$root/.venv/bin
[[ -x $bin/rerun ]] || bin=$(dirname "$(command -v rerun)")
icd=$(ls /usr/share/vulkan/icd.d/lvp_icd.*.json 2>/dev/null | head -1 || true)
if [[ -z $icd ]]; then
    echo "replay_screenshot: Mesa's software Vulkan is missing:" \
        "apt-get update && apt-get install -y mesa-vulkan-drivers" >&2
    exit 2
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
case $input in
    *.rrd) rrd=$input ;;
    *)
        rrd=$tmp/replay.rrd
        "$bin/topo-nav" replay "$input" --save "$rrd" "$@"
        ;;
esac
mkdir -p "$(dirname "$out")"

VK_ICD_FILENAMES=$icd WGPU_BACKEND=vulkan "$bin/python" - "$bin/rerun" "$(realpath "$rrd")" \
    "$(realpath -m "$out")" "$size" "$tmp/rerun.log" "$at" <<'EOF'
import socket
import subprocess
import sys
import time

from rerun.experimental import ViewerClient

import importlib.util
from pathlib import Path

rerun, rrd, out, size, log, at = sys.argv[1:7]
# The viewer binary itself, not the bin/rerun wrapper, so that stopping it works.
spec = importlib.util.find_spec("rerun_cli")
if spec is not None and spec.origin and (Path(spec.origin).parent / "rerun").exists():
    rerun = str(Path(spec.origin).parent / "rerun")
with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
cmd = [rerun, "--headless", "--bind", "127.0.0.1", "--port", str(port)]
cmd += ["--window-size", size, "--hide-welcome-screen"]
viewer = subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT)
try:
    client = None
    deadline = time.monotonic() + 60
    while client is None:
        try:
            client = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
            client.get_state()
        except Exception:
            client = None
            if viewer.poll() is not None or time.monotonic() > deadline:
                sys.exit("replay_screenshot: the viewer did not start:\n" + open(log).read()[-2000:])
            time.sleep(0.2)
    started = time.monotonic()
    client.open(rrd)
    while True:
        state = client.get_state()
        if not state.loading and state.recordings and state.recordings[0].timelines:
            break
        if time.monotonic() > deadline:
            sys.exit("replay_screenshot: the recording did not load")
        time.sleep(0.2)
    if at:
        timeline, _, value = at.partition("=")
        if timeline == "time":
            client.set_time("time", duration=float(value), play_state="paused")
        else:
            client.set_time(timeline, sequence=int(value), play_state="paused")
    # Start-up notifications (software rasterizer, adapter) fade after ~10 s.
    time.sleep(max(2.0, 11.0 - (time.monotonic() - started)))
    client.save_screenshot(out)
finally:
    viewer.terminate()
    try:
        viewer.wait(timeout=20)
    except subprocess.TimeoutExpired:
        viewer.kill()
        viewer.wait()
print(out)
EOF
