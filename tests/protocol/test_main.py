"""`python -m sea_daemon.protocol` runs and prints one cycle's frames and the bus load."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from sea_daemon.protocol.busload import bus_load
from sea_daemon.protocol.codec import Codec

CYCLE = ["DRIVE_CMD", "SYNC", "MOTOR_FB", "SPRING_FB", "TORQUE_FB"]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    """Run the module in a fresh interpreter, wide terminal, no colour."""
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1", "TERM": "dumb"}
    return subprocess.run(
        [sys.executable, "-m", "sea_daemon.protocol", *args],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )


def test_table_output_lists_the_cycle_and_the_load(codec: Codec) -> None:
    """Each cycle frame appears with its id, and the 1 kHz load is the computed one."""
    done = run()
    assert done.returncode == 0, done.stderr
    for name in CYCLE:
        assert name in done.stdout
        assert f"0x{codec.frame_id_of(name):03X}" in done.stdout
    assert f"{100 * bus_load(codec.layouts, 1000.0).load:.2f} %" in done.stdout


def test_json_frames_decode_to_their_values(codec: Codec) -> None:
    """--json: five frames in sending order whose bytes decode to the values shown."""
    done = run("--json", "--rate", "2000")
    assert done.returncode == 0, done.stderr
    dump = json.loads(done.stdout)
    assert [f["name"] for f in dump["frames"]] == CYCLE
    for f in dump["frames"]:
        decoded = codec.decode(f["id"], bytes.fromhex(f["data"]))
        assert decoded._asdict() == f["values"]
        assert f["dlc"] == len(bytes.fromhex(f["data"]))
    load = bus_load(codec.layouts, 2000.0)
    assert dump["bus_load"]["load"] == load.load
    assert dump["bus_load"]["fits"] is False


def test_bad_rate_is_a_usage_error() -> None:
    """A non-positive rate exits 2 with a message."""
    done = run("--rate", "0")
    assert done.returncode == 2
    assert "--rate" in done.stderr
