"""Full-rate recording of telemetry and raw CAN traffic, off the loop's thread.

A run is a folder under the recording directory: `telemetry.csv` (one row per control cycle,
header row of field names: `numpy.genfromtxt(path, delimiter=",", names=True)` or
`pandas.read_csv(path)` loads it), `meta.json` (config, calibration id, protocol and package
versions, counts of lost records) and `can.log` (or .blf/.asc) written by python-can's own
writers, replayable with `python -m can.player`. The loop only pushes to bounded rings; this
writer drains them; if it falls behind, the loss is counted, and a full disk stops the
recording with a clear error while the loop runs on.
"""

from __future__ import annotations

import json
import logging
import math
import re
import threading
import time
from pathlib import Path
from typing import Any

import can

import sea_daemon
from sea_daemon.config import Config, to_mapping
from sea_daemon.errors import ApiError
from sea_daemon.service.telemetry import FIELDS, Cursor, TelemetryRing

log = logging.getLogger(__name__)

SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,80}$")


def run_directory(root: str | Path, name: str) -> Path:
    """The folder for run `name` under `root`; refuses names that could escape `root`."""
    if not SAFE_NAME.match(name) or ".." in name:
        raise ApiError("bad_args", f"run name {name!r}: use letters, digits, '_', '-', '.'")
    base = Path(root).resolve()
    path = (base / name).resolve()
    if path.parent != base:
        raise ApiError("bad_args", f"run name {name!r} leaves the recording directory")
    return path


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


class CanRing:
    """Bounded ring of raw frames (rx python-can messages and tx (id, data) pairs)."""

    __slots__ = ("ring",)

    def __init__(self, size: int) -> None:
        self.ring = TelemetryRing(size)

    def push(self, frames_in: list[Any], frames_out: list[tuple[int, bytes]], now: float) -> None:
        """Called by the engine each cycle (cheap: two appends at most)."""
        if frames_in:
            self.ring.push((now, True, frames_in))
        if frames_out:
            self.ring.push((now, False, frames_out))


class Recorder:
    """Writes one run: telemetry rows and CAN frames from their rings, in a thread."""

    def __init__(
        self,
        directory: Path,
        telemetry: TelemetryRing,
        can_ring: CanRing | None,
        cfg: Config,
        extra_meta: dict[str, Any] | None = None,
        can_format: str = "log",
    ) -> None:
        self.directory = directory
        self.cursor: Cursor = telemetry.cursor(from_now=True)
        self.can_cursor = can_ring.ring.cursor(from_now=True) if can_ring else None
        self.cfg = cfg
        self.extra_meta = extra_meta or {}
        self.can_format = can_format
        self.rows = 0
        self.can_frames = 0
        self.error = ""
        self.started_wall = time.time()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._csv: Any = None
        self._can: can.Listener | None = None

    @property
    def lost(self) -> int:
        """Telemetry records lost because the writer fell a whole ring behind."""
        return self.cursor.lost

    def start(self) -> None:
        """Create the run folder and files, then start the writer thread."""
        try:
            self.directory.mkdir(parents=True, exist_ok=False)
            self._csv = open(self.directory / "telemetry.csv", "w", encoding="utf-8")  # noqa: SIM115
            self._csv.write(",".join(FIELDS) + "\n")
            if self.can_cursor is not None and self.can_format != "none":
                self._can = can.Logger(str(self.directory / f"can.{self.can_format}"))
            self._write_meta(final=False)
        except FileExistsError:
            raise ApiError("exists", f"run {self.directory.name} already exists") from None
        except OSError as exc:
            raise ApiError("io_error", f"cannot start recording in {self.directory}: {exc}") from exc
        self._thread = threading.Thread(target=self._run, name="sea-recorder", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.flush()
        self.flush()

    def flush(self) -> None:
        """Write whatever the rings hold now; an I/O error ends the recording, not the loop."""
        if self.error or self._csv is None:
            return
        try:
            rows = self.cursor.read()
            if rows:
                self._csv.write("".join(",".join(map(_fmt, r)) + "\n" for r in rows))
                self.rows += len(rows)
            if self.can_cursor is not None and self._can is not None:
                for now, is_rx, frames in self.can_cursor.read():
                    for f in frames:
                        if is_rx:
                            msg = f
                        else:
                            fid, data = f
                            msg = can.Message(
                                timestamp=now,
                                arbitration_id=fid,
                                data=data,
                                is_extended_id=False,
                                is_rx=False,
                            )
                        self._can.on_message_received(msg)
                        self.can_frames += 1
        except OSError as exc:
            self.error = f"recording stopped: {exc.strerror or exc}"
            log.error("%s (%s)", self.error, self.directory)

    def stop(self) -> dict[str, Any]:
        """Stop the writer, close the files, write the final metadata; returns a summary."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for closer in (self._csv, self._can):
            if closer is None:
                continue
            try:
                if isinstance(closer, can.Listener):
                    closer.stop()
                else:
                    closer.close()
            except OSError as exc:
                self.error = self.error or f"close failed: {exc}"
        try:
            self._write_meta(final=True)
        except OSError as exc:
            self.error = self.error or f"meta.json: {exc}"
        return self.summary()

    def summary(self) -> dict[str, Any]:
        """What was written."""
        return {
            "directory": str(self.directory),
            "rows": self.rows,
            "lost": self.lost,
            "can_frames": self.can_frames,
            "error": self.error,
        }

    def _write_meta(self, final: bool) -> None:
        meta = {
            "package_version": sea_daemon.__version__,
            "protocol_version": "1.0",
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(self.started_wall)),
            "fields": list(FIELDS),
            "complete": final,
            "config": to_mapping(self.cfg),
            **self.extra_meta,
            **(self.summary() if final else {}),
        }
        (self.directory / "meta.json").write_text(json.dumps(meta, indent=2, default=str))
