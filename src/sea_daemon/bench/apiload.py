"""A client process for the API figures: round trips, busy load and telemetry, on command.

Run as ``python -m sea_daemon.bench.apiload``; it reads one command per line on stdin and
answers one JSON line on stdout, so the benchmark can start it once (imports cost about a
second) and drive several daemons with it. It runs in its own process on purpose: the load it
puts on the daemon is then only the daemon's API thread serving it, which is what the GIL
measurement is about. Commands (socket path first):

    rtt PATH N OP        N round trips of OP (status | ping | set_torque) -> latency percentiles
    busy PATH SECONDS OP  OP back to back for SECONDS -> calls made
    telemetry PATH SECONDS RATE  subscribe at RATE Hz for SECONDS -> records, dropped
    quit
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any

from sea_daemon.client import Client


def _op(client: Client, op: str) -> None:
    if op == "ping":  # the lightest request the server answers without the loop
        client.call("unsubscribe")
    elif op == "set_torque":  # served inside the next control cycle
        client.call("set_torque", value=0.5, hold=5.0)
    else:
        client.call(op)


def _percentiles(values: list[float]) -> dict[str, float]:
    s = sorted(values)
    n = len(s)
    if n == 0:
        return {"p50_us": math.nan, "p99_us": math.nan, "max_us": math.nan, "count": 0}

    def q(p: float) -> float:
        return s[min(n - 1, max(0, math.ceil(p * n) - 1))] * 1e6

    return {"p50_us": q(0.5), "p99_us": q(0.99), "max_us": s[-1] * 1e6, "count": n}


def rtt(path: str, n: int, op: str) -> dict[str, Any]:
    """`n` sequential round trips of `op`; the first few (connection warm-up) are dropped."""
    times: list[float] = []
    clock = time.perf_counter
    with Client(path) as c:
        for _ in range(5):
            _op(c, op)
        for _ in range(n):
            t0 = clock()
            _op(c, op)
            times.append(clock() - t0)
    return _percentiles(times)


def busy(path: str, seconds: float, op: str) -> dict[str, Any]:
    """Call `op` back to back for `seconds`."""
    calls = 0
    with Client(path) as c:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            _op(c, op)
            calls += 1
    return {"calls": calls, "calls_per_s": calls / seconds}


def telemetry(path: str, seconds: float, rate_hz: float) -> dict[str, Any]:
    """Subscribe to every field at `rate_hz` for `seconds`; count records and drops."""
    records = 0
    dropped = 0
    batches = 0
    with Client(path) as c:
        end = time.monotonic() + seconds
        for batch in c.telemetry(rate_hz):
            batches += 1
            records += len(batch["telemetry"])
            dropped = int(batch.get("dropped", 0))
            if time.monotonic() >= end:
                break
    return {"records": records, "records_per_s": records / seconds, "dropped": dropped, "batches": batches}


def main() -> None:
    """Serve commands from stdin until `quit` or end of input."""
    for line in sys.stdin:
        parts = line.split()
        if not parts:
            continue
        cmd = parts[0]
        try:
            if cmd == "quit":
                break
            if cmd == "rtt":
                result = rtt(parts[1], int(parts[2]), parts[3])
            elif cmd == "busy":
                result = busy(parts[1], float(parts[2]), parts[3])
            elif cmd == "telemetry":
                result = telemetry(parts[1], float(parts[2]), float(parts[3]))
            else:
                result = {"error": f"unknown command {cmd!r}"}
        except Exception as exc:  # reported to the benchmark, which fails loudly
            result = {"error": f"{type(exc).__name__}: {exc}"}
        sys.stdout.write(json.dumps(result) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
