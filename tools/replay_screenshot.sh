#!/usr/bin/env bash
# Render a run's replay to a PNG without a display.
#
#   tools/replay_screenshot.sh RUN.mcap|RUN.rrd OUT.png [WIDTHxHEIGHT] [-- replay args...]
#
# An .mcap is first replayed to a temporary .rrd with `topo-nav replay --save`
# (extra arguments after `--`, e.g. `-- --seek lost`, go to that command). The viewer
# runs headless on Mesa's software Vulkan (lavapipe): install it once with
#   apt-get update && apt-get install -y mesa-vulkan-drivers
# It listens on 127.0.0.1 only, on a free port.
set -euo pipefail

if [[ $# -lt 2 ]]; then
    sed -n '2,10p' "$0" >&2
    exit 2
fi
input=$1
out=$2
shift 2
size=1600x900
if [[ $# -gt 0 && $1 != "--" ]]; then
    size=$1
    shift
fi
[[ $# -gt 0 && $1 == "--" ]] && shift

root=$(cd "$(dirname "$0")/.." && pwd)
bin=$root/.venv/bin
[[ -x $bin/rerun ]] || bin=$(dirname "$(command -v rerun)")
if ! ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1; then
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

port=$("$bin/python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
mkdir -p "$(dirname "$out")"
VK_ICD_FILENAMES=$(ls /usr/share/vulkan/icd.d/lvp_icd.*.json | head -1) WGPU_BACKEND=vulkan \
    timeout 180 "$bin/rerun" "$rrd" --headless --screenshot-to "$out" --window-size "$size" \
    --bind 127.0.0.1 --port "$port" >"$tmp/rerun.log" 2>&1 || {
    echo "replay_screenshot: rerun failed:" >&2
    tail -20 "$tmp/rerun.log" >&2
    exit 1
}
echo "$out"
