#!/usr/bin/env python3
"""Reproduce the paper's experiments on the simulated SEA (thin wrapper over sea_daemon.reproduce).

.venv/bin/python tools/reproduce_paper.py [--quick] [--config PATH] [--out docs/reproduce] [--json PATH]
"""

from __future__ import annotations

import sys

from sea_daemon.reproduce import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
