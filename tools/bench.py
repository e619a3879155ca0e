#!/usr/bin/env python3
"""The benchmark suite (issue 10): every performance figure beside its same-run baseline.

    .venv/bin/python tools/bench.py [--quick] [--json PATH] [--markdown PATH] [--only PARTS]
    .venv/bin/python tools/bench.py --json docs/bench/results.json --markdown docs/bench/results.md

The same as `sea bench`; the code lives in `sea_daemon.bench` (one module per figure).
"""

from __future__ import annotations

import sys

from sea_daemon.bench.suite import main

if __name__ == "__main__":
    sys.exit(main())
