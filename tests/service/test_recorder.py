"""The recorder: numpy-loadable telemetry, bounded buffer with counted loss, a full disk, CAN logs."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import IO, Any

import can
import numpy as np
import pytest

from sea_daemon.config import load_config
from sea_daemon.errors import ApiError
from sea_daemon.service.recorder import CanRing, Recorder, run_directory
from sea_daemon.service.telemetry import FIELDS, TelemetryRing

CFG = load_config(overrides={"recording.buffer_cycles": 1000})


def _record(k: int) -> tuple[Any, ...]:
    """A telemetry record for cycle `k` (nan torque sensor on odd cycles, as when it is absent)."""
    values: list[Any] = [0.001 * k, k] + [0.5 * k] * (len(FIELDS) - 2)
    values[FIELDS.index("tau_sensor")] = float("nan") if k % 2 else 0.25 * k
    values[FIELDS.index("profile_cycle")] = k
    return tuple(values)


def _push(ring: TelemetryRing, start: int, n: int) -> None:
    for k in range(start, start + n):
        ring.push(_record(k))


def test_telemetry_loads_in_one_numpy_line(tmp_path: Path) -> None:
    ring = TelemetryRing(4096)
    rec = Recorder(tmp_path / "r1", ring, None, CFG, extra_meta={"calibration_id": "cal-7"})
    rec.start(threads=False)
    _push(ring, 0, 300)
    rec.flush()
    summary = rec.stop({"loop_metrics": {"rmse_tracking": 0.1}})
    data = np.genfromtxt(tmp_path / "r1" / "telemetry.csv", delimiter=",", names=True)
    assert data.dtype.names == FIELDS
    assert data.size == summary["rows"] == 300 and summary["lost"] == 0
    assert np.array_equal(data["cycle"], np.arange(300))
    assert np.isnan(data["tau_sensor"][1]) and data["tau_sensor"][2] == 0.5
    loaded = np.loadtxt(tmp_path / "r1" / "telemetry.csv", delimiter=",", skiprows=1)
    assert loaded.shape == (300, len(FIELDS))
    meta = json.loads((tmp_path / "r1" / "meta.json").read_text())
    assert meta["complete"] and meta["calibration_id"] == "cal-7" and meta["rows"] == 300
    assert meta["loop_metrics"] == {"rmse_tracking": 0.1} and meta["package_version"]
    assert meta["config"]["recording"]["buffer_cycles"] == 1000


class _StalledFile:
    """A telemetry.csv whose writes block until released: a disk that stalls."""

    def __init__(self, path: Path) -> None:
        self.inner: IO[str] = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed by close()
        self.release = threading.Event()
        self.entered = threading.Event()

    def write(self, text: str) -> int:
        if text.count("\n") > 1:  # the header passes; row batches wait for the disk
            self.entered.set()
            self.release.wait(10.0)
        return self.inner.write(text)

    def close(self) -> None:
        self.inner.close()


def test_a_stalled_disk_fills_the_bounded_buffer_then_loss_is_counted(tmp_path: Path) -> None:
    ring = TelemetryRing(2048)
    stalled: list[_StalledFile] = []

    def opener(path: Path) -> Any:
        stalled.append(_StalledFile(path))
        return stalled[0]

    rec = Recorder(tmp_path / "slow", ring, None, CFG, opener=opener)
    rec.start(threads=True)
    _push(ring, 0, 500)
    assert stalled[0].entered.wait(5.0)  # the writer is now stuck in a write of the first rows
    pushed = 500
    for _ in range(10):  # 10 x 400 cycles while the disk is stuck: more than the 1000-row buffer
        _push(ring, pushed, 400)
        pushed += 400
        time.sleep(0.06)  # let the reader drain the ring (it never falls a whole ring behind)
    deadline = time.monotonic() + 5
    while rec.cursor.behind and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.buffered <= 1000  # bounded: never an ever-growing queue
    assert rec.lost_buffer > 0 and rec.cursor.lost == 0
    stalled[0].release.set()
    summary = rec.stop()
    assert summary["rows"] + summary["lost"] == pushed  # every record written or counted lost
    data = np.genfromtxt(tmp_path / "slow" / "telemetry.csv", delimiter=",", names=True)
    assert data.size == summary["rows"] and summary["lost_buffer"] == summary["lost"]
    assert np.all(np.diff(data["cycle"]) > 0)


def test_a_reader_a_whole_ring_behind_counts_ring_loss(tmp_path: Path) -> None:
    ring = TelemetryRing(1024)
    rec = Recorder(tmp_path / "behind", ring, None, CFG, buffer_cycles=5000)
    rec.start(threads=False)
    _push(ring, 0, 5000)  # the loop wrote 5000 cycles before the reader looked
    rec.flush()
    summary = rec.stop()
    assert summary["lost_ring"] == 5000 - 1023 and summary["rows"] == 1023
    assert summary["rows"] + summary["lost"] == 5000


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_stops_the_recording_with_a_clear_error(tmp_path: Path) -> None:
    ring = TelemetryRing(4096)
    rec = Recorder(tmp_path / "full", ring, None, CFG, opener=lambda _p: open("/dev/full", "w"))  # noqa: SIM115
    rec.start(threads=True)
    for k in range(3000):  # the "loop" keeps pushing while the disk refuses: it never notices
        ring.push(_record(k))
        if k % 200 == 0:
            time.sleep(0.01)
    deadline = time.monotonic() + 5
    while not rec.error and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.error.startswith("recording stopped: disk full"), rec.error
    assert ring.count == 3000
    summary = rec.stop()
    assert "disk full" in summary["error"]
    meta = json.loads((tmp_path / "full" / "meta.json").read_text())
    assert "disk full" in meta["error"]


def test_can_traffic_is_replayable_with_python_can_readers(tmp_path: Path) -> None:
    ring = TelemetryRing(256)
    can_ring = CanRing(256)
    rec = Recorder(tmp_path / "can", ring, can_ring, CFG, can_format="log", channel="vcan 0")
    rec.start(threads=False)
    rx = can.Message(timestamp=123.0, arbitration_id=0x182, data=bytes(range(8)), is_extended_id=False)
    for k in range(10):
        can_ring.push(
            [rx] if k % 2 else [], [(0x102, bytes([k, 0, 0, 0, 0, 0, 0, 0])), (0x080, b"\x01")], 5.0 + k
        )
    rec.flush()
    summary = rec.stop()
    assert summary["can_frames"] == 25 and summary["can_lost"] == 0
    frames = list(can.LogReader(str(tmp_path / "can" / "can.log")))
    assert len(frames) == 25
    tx = [f for f in frames if not f.is_rx]
    assert [f.data[0] for f in tx if f.arbitration_id == 0x102] == list(range(10))
    got_rx = [f for f in frames if f.is_rx]
    assert len(got_rx) == 5 and all(f.arbitration_id == 0x182 and f.data == rx.data for f in got_rx)
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] == pytest.approx(
        9.0, abs=1e-5
    )  # one time base
    assert {f.channel for f in frames} == {"vcan_0"}


def test_run_names_cannot_leave_the_recording_directory(tmp_path: Path) -> None:
    for bad in ("../x", "/etc", "a/b", ".hidden", "", "x" * 100):
        with pytest.raises(ApiError, match="run name"):
            run_directory(tmp_path, bad)
    assert run_directory(tmp_path, "ok-1.2_3") == (tmp_path / "ok-1.2_3").resolve()


def test_an_existing_run_is_never_overwritten(tmp_path: Path) -> None:
    ring = TelemetryRing(1024)
    (tmp_path / "taken").mkdir()
    with pytest.raises(ApiError, match="already exists"):
        Recorder(tmp_path / "taken", ring, None, CFG).start()


# -- the writer process (what the daemon uses) ---------------------------------------------------


def test_the_writer_process_records_telemetry_and_can(tmp_path: Path) -> None:
    ring = TelemetryRing(4096)
    can_ring = CanRing(4096)
    rec = Recorder(
        tmp_path / "p", ring, can_ring, CFG, writer="process", channel="vcan0", buffer_cycles=10_000
    )
    rec.start()
    assert rec.writer_pid is not None and rec.writer_pid != os.getpid()
    for k in range(2000):
        ring.push(_record(k))
        can_ring.push([], [(0x102, bytes([k % 256] * 8))], 0.001 * k)
        if k % 100 == 0:
            time.sleep(0.005)
    summary = rec.stop()
    assert summary["rows"] == 2000 and summary["lost"] == 0 and summary["can_frames"] == 2000, summary
    data = np.genfromtxt(tmp_path / "p" / "telemetry.csv", delimiter=",", names=True)
    assert np.array_equal(data["cycle"], np.arange(2000))
    frames = list(can.LogReader(str(tmp_path / "p" / "can.log")))
    assert len(frames) == 2000 and frames[5].data == bytes([5] * 8)


def test_a_stalled_writer_process_costs_counted_records_only(tmp_path: Path) -> None:
    ring = TelemetryRing(4096)
    rec = Recorder(tmp_path / "stall", ring, None, CFG, writer="process")
    rec.start()
    time.sleep(1.0)  # the writer process is up
    assert rec.writer_pid is not None
    os.kill(rec.writer_pid, signal.SIGSTOP)  # the disk (and so the writer) stalls
    try:
        pushed = 0
        for _ in range(60):  # 60 x 500 cycles: far more than the pipe and the 1000-row buffer hold
            _push(ring, pushed, 500)
            pushed += 500
            time.sleep(0.03)
        assert rec.buffered <= 1000 and rec.lost_buffer > 0 and rec.cursor.lost == 0
    finally:
        os.kill(rec.writer_pid, signal.SIGCONT)
    summary = rec.stop()
    assert summary["rows"] + summary["lost"] == pushed and not summary["error"], summary
    data = np.genfromtxt(tmp_path / "stall" / "telemetry.csv", delimiter=",", names=True)
    assert data.size == summary["rows"]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_under_the_writer_process(tmp_path: Path, monkeypatch: Any) -> None:
    import sea_daemon.service.recorder as recorder

    monkeypatch.setattr(recorder, "csv_path", lambda _d: Path("/dev/full"))
    ring = TelemetryRing(4096)
    rec = Recorder(tmp_path / "pfull", ring, None, CFG, writer="process")
    rec.start()
    deadline = time.monotonic() + 10
    k = 0
    while not rec.error and time.monotonic() < deadline:
        _push(ring, k, 200)
        k += 200
        time.sleep(0.01)
    assert rec.error.startswith("recording stopped: disk full"), rec.error
    summary = rec.stop()
    assert "disk full" in summary["error"]
