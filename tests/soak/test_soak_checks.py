"""The soak's pass/fail checks (tools/soak.py) on synthetic data: gaps, trips, memory growth.

The soak itself runs for a minute of real time, so CI runs it as its own step
(`python tools/soak.py --seconds 60`); these tests pin down what its checks catch.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

from sea_daemon.service.telemetry import FIELDS

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("soak_tool", ROOT / "tools" / "soak.py")
assert _spec is not None and _spec.loader is not None
soak = importlib.util.module_from_spec(_spec)
sys.modules["soak_tool"] = soak
_spec.loader.exec_module(soak)


def _csv(path: Path, cycles: list[int], trip_at: int | None = None) -> Path:
    rows = [",".join(FIELDS)]
    for c in cycles:
        values = {name: "0.0" for name in FIELDS}
        values["cycle"] = str(c)
        values["profile_cycle"] = str(c % 100)
        values["trip"] = "30" if trip_at is not None and c >= trip_at else "0"
        rows.append(",".join(values[name] for name in FIELDS))
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_contiguous_recording_passes(tmp_path: Path) -> None:
    r = soak.recording_check(_csv(tmp_path / "t.csv", list(range(1000, 1500))))
    assert r["rows"] == 500 and r["gaps"] == 0 and r["missing_cycles"] == 0 and r["trip_rows"] == 0
    assert r["profile_starts"] == 5


def test_lost_records_show_as_gaps_in_the_cycle_column(tmp_path: Path) -> None:
    cycles = [*range(0, 100), *range(103, 200), *range(250, 300)]
    r = soak.recording_check(_csv(tmp_path / "t.csv", cycles))
    assert r["gaps"] == 2 and r["missing_cycles"] == 3 + 50


def test_a_trip_in_the_recording_is_seen(tmp_path: Path) -> None:
    assert soak.recording_check(_csv(tmp_path / "t.csv", list(range(300)), trip_at=250))["trip_rows"] == 50


def test_memory_growth_ignores_the_warm_up_and_catches_a_leak() -> None:
    warm = [(t * 0.5, 50_000_000 + int(t * 0.5 * 1e6)) for t in range(40)]  # ring filling: +1 MB/s
    flat = [(20 + t * 0.5, 70_000_000 + (t % 3) * 100_000) for t in range(120)]
    g = soak.memory_growth(warm + flat, warmup_s=20.0)
    assert abs(g["growth_mb"]) < 0.5 and abs(g["slope_mb_per_min"]) < 0.5
    leak = [(20 + t * 0.5, 70_000_000 + t * 200_000) for t in range(120)]  # 24 MB/min
    g = soak.memory_growth(warm + leak, warmup_s=20.0)
    assert g["growth_mb"] > 10 and g["slope_mb_per_min"] == pytest.approx(24.0, rel=0.05)


def test_too_few_samples_after_the_warm_up_cannot_pass() -> None:
    g = soak.memory_growth([(float(t), 1_000_000) for t in range(12)], warmup_s=10.0)
    assert g["growth_mb"] != g["growth_mb"]  # nan: the soak's check `growth < limit` fails


def test_rss_of_this_process_is_measured() -> None:
    assert soak.rss_bytes(os.getpid()) > 10_000_000


def test_the_stall_probe_sees_a_stopped_machine_and_matches_it_to_a_trip() -> None:
    """SIGSTOP/SIGCONT of the probe stands in for the VM freezing: its gap is reported, and a
    trip noticed right after is matched to it."""
    import signal
    import subprocess
    import time

    probe = subprocess.Popen(
        [sys.executable, "-c", soak.STALL_PROBE, "30", str(soak.STALL_THRESHOLD_S), "-1"],
        stdout=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.0)  # interpreter start-up, then sleeping 1 ms at a time
    probe.send_signal(signal.SIGSTOP)
    time.sleep(0.3)
    probe.send_signal(signal.SIGCONT)
    time.sleep(0.2)
    trip_at = time.monotonic()
    report = soak.host_stalls([probe], [trip_at, trip_at + 100.0])
    assert report["measured"]
    assert report["max_ms"] >= 250.0 and report["over_100ms"] >= 1
    assert report["before_trips_ms"][0] >= 250.0  # the trip right after the stall
    assert report["before_trips_ms"][1] == 0.0  # a trip with no stall before it
    assert report["stalled_before_trips_ms"][0] >= report["before_trips_ms"][0]


def test_there_is_a_pinned_probe_per_cpu() -> None:
    import os
    import time

    probes = soak.start_probes(30.0)
    try:
        assert len(probes) == len(os.sched_getaffinity(0))
        time.sleep(1.5)  # interpreter start-up: a probe stopped before its loop reports nothing
    finally:
        report = soak.host_stalls(probes, [])
    assert report["measured"] and sorted(report["cpus"]) == sorted(os.sched_getaffinity(0))


def _failed_run(
    trips: list[str], stalls: list[float], total: list[float] | None = None, **checks: bool
) -> dict[str, object]:
    ok = {"no_trip": not trips, "no_record_lost": True, "memory_flat": not trips, "clean_exit": True}
    ok.update(checks)
    hs = {"measured": True, "before_trips_ms": stalls, "stalled_before_trips_ms": total or stalls}
    return {"trips": trips, "checks": ok, "host_stalls": hs}


def test_a_retry_needs_every_trip_to_follow_a_host_stall() -> None:
    assert soak.host_caused(_failed_run(["SAMPLE_STALE during x"], [374.0]))
    assert not soak.host_caused(_failed_run(["SAMPLE_STALE during x"], [53.0]))  # a normal hiccup
    assert not soak.host_caused(_failed_run(["A", "B"], [300.0, 0.0]))  # one trip on its own
    assert not soak.host_caused(_failed_run([], []))  # nothing tripped: nothing to excuse
    # nine stalls of 20-40 ms in the window before it: the machine was gone for 250 ms
    assert soak.host_caused(_failed_run(["SPRING_DEFLECTION_LIMIT during x"], [38.0], [250.0]))


def test_lost_records_or_a_bad_exit_are_never_retried() -> None:
    assert not soak.host_caused(_failed_run(["A"], [400.0], no_record_lost=False))
    assert not soak.host_caused(_failed_run(["A"], [400.0], clean_exit=False))
