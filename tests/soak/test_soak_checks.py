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
