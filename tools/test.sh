#!/usr/bin/env bash
# Quick start 2: set up, then run the test suite (SocketCAN tests skip, with the reason, unless
# a kernel with vcan is there: .ci/run runs them inside a QEMU guest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
exec .venv/bin/python -m pytest "$@"
