#!/usr/bin/env bash
# Quick start 1: set up, then
#  1. the daemon's engine with TFOB-PD, DFM-PD and Kalman-PD on the built-in simulated SEA, in
#     lockstep (the paper's 6 N m step, deterministic): the comparison table and plot;
#  2. the same step in real time: `sea daemon --sim` (TFOB-PD at 1 kHz, its simulated SEA in a
#     child process), `sea enable`, `sea run ... --record`, `sea report`, then SIGTERM.
# Ends by itself. `--lockstep-only` skips part 2.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
live=1
args=()
for a in "$@"; do
  if [ "$a" = "--lockstep-only" ]; then live=0; else args+=("$a"); fi
done
.venv/bin/sea demo "${args[@]}"
[ "$live" = 1 ] || exit 0

echo
echo "== the same step in real time: sea daemon --sim, TFOB-PD at 1 kHz, recorded and reported"
tmp=$(mktemp -d "${TMPDIR:-/tmp}/sea-demo-XXXXXX")
# The timing limits are the simulator mode's (`sea daemon --sim` widens the ones a host stall
# trips and says so in its log and in `sea status`: limits.sim_timing); only the recordings move.
cat > "$tmp/live.yaml" <<EOF
recording:
  directory: $tmp/runs
EOF
sock="$tmp/sea.sock"
.venv/bin/sea daemon --sim --config "$tmp/live.yaml" --socket "$sock" > "$tmp/daemon.log" 2>&1 &
daemon=$!
stop_daemon() { kill -TERM "$daemon" 2>/dev/null && wait "$daemon" 2>/dev/null || true; }
trap stop_daemon EXIT
for _ in $(seq 300); do
  [ -S "$sock" ] && break
  kill -0 "$daemon" 2>/dev/null || { cat "$tmp/daemon.log"; exit 1; }
  sleep 0.1
done
.venv/bin/sea enable --socket "$sock"
rc=0
.venv/bin/sea run step6nm --record --socket "$sock" || rc=$?
.venv/bin/sea status --socket "$sock"
stop_daemon
trap - EXIT
run=$(ls -d "$tmp"/runs/*/ 2>/dev/null | head -1)
if [ -n "$run" ]; then
  .venv/bin/sea report "$run" --out "runs/demo/live"
fi
if [ "$rc" -ne 0 ]; then
  echo "the real-time run did not finish cleanly (see the trip above): on a shared machine a stall"
  echo "of the host can trip it; the lockstep comparison above does not depend on the machine."
fi
echo "daemon log: $tmp/daemon.log; recording: ${run:-none}; plots: runs/demo/live/"
