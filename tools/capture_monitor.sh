#!/usr/bin/env bash
# Capture a screen of `sea monitor` for docs/dashboard.md: the simulated daemon runs the 6 N m step
# profile while the dashboard runs in a detached tmux pane; the pane is saved as plain text.
#   tools/capture_monitor.sh [OUT.txt] [SECONDS_INTO_THE_PROFILE]   (needs tmux)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-/tmp/sea-monitor-screen.txt}
at=${2:-6}
py=${PYTHON:-.venv/bin/python}
command -v tmux >/dev/null || { echo "tmux is not installed (apt-get install -y tmux)" >&2; exit 69; }
tmp=$(mktemp -d /tmp/sea-capture-XXXXXX)
server="sea-capture-$$"
cleanup() {
    sockfile=$(tmux -L "$server" display-message -p '#{socket_path}' 2>/dev/null || true)
    tmux -L "$server" kill-server 2>/dev/null || true
    [[ -n $sockfile ]] && rm -f "$sockfile"
    [[ -n ${daemon:-} ]] && kill "$daemon" 2>/dev/null && wait "$daemon" 2>/dev/null
    rm -rf "$tmp"
}
trap cleanup EXIT
# the shipped config, DFM and the lenient timing limits the tests use on a shared machine
"$py" - "$tmp" <<'EOF'
import sys, yaml
from sea_daemon.paths import DEFAULT_CONFIG
tmp = sys.argv[1]
cfg = yaml.safe_load(open(DEFAULT_CONFIG))
cfg["loop"]["rate_hz"] = 500
cfg["loop"]["realtime"].update({"sched_fifo_priority": 0, "mlockall": False})
cfg["control"]["estimator"] = "dfm"
cfg["limits"].update({"sample_age_max": 0.2, "stuck_counter_cycles": 100, "overrun_consecutive_max": 1000})
cfg["drive"]["watchdog_ms"] = 255
cfg["recording"] = {"directory": f"{tmp}/runs"}
yaml.safe_dump(cfg, open(f"{tmp}/cfg.yaml", "w"))
EOF
sock="$tmp/sea.sock"
"$py" -m sea_daemon.cli daemon --sim --config "$tmp/cfg.yaml" --socket "$sock" >"$tmp/daemon.log" 2>&1 &
daemon=$!
TERM=xterm-256color tmux -L "$server" -f /dev/null new-session -d -s cap -x 130 -y 46 \
    "$py -m sea_daemon.cli monitor --socket $sock"
for _ in $(seq 150); do
    tmux -L "$server" capture-pane -p -t cap | grep -q "lifecycle INACTIVE" && break
    sleep 0.2
done
# enable with the dashboard's own key; a loop stall on a loaded machine may trip the drive's
# watchdog while enabling: then clear and press it again
"$py" - "$sock" "$server" <<'EOF'
import subprocess, sys, time
from sea_daemon.client import Client
sock, server = sys.argv[1:]
with Client(sock) as c:
    for _ in range(5):
        subprocess.run(["tmux", "-L", server, "send-keys", "-t", "cap", "n"], check=True)
        deadline = time.monotonic() + 10
        while (st := c.status())["lifecycle"] != "active" and not st["trip"] and time.monotonic() < deadline:
            time.sleep(0.1)
        if st["lifecycle"] == "active":
            break
        time.sleep(0.5)
        c.call("clear")
        time.sleep(0.5)
EOF
"$py" -m sea_daemon.cli run step6nm --record --socket "$sock" >/dev/null 2>&1 &
sleep "$at"
tmux -L "$server" capture-pane -p -t cap | sed -e 's/[[:space:]]*$//' >"$out"
echo "captured $(wc -l <"$out") lines to $out"
