#!/usr/bin/env bash
# Quick start 1: set up, then run the daemon's engine with TFOB-PD and DFM-PD on the built-in
# simulated SEA (the paper's 6 N m step) and print the comparison. Ends by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
exec .venv/bin/sea demo "$@"
