"""Every live setting's range in one place (`sea_daemon.bounds`): the config, the API and the CLI
follow it. The test narrows one bound in a fresh interpreter, before anything reads it, and sees
all three refuse a value the old bound allowed."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import typing

from sea_daemon import bounds
from sea_daemon.config import ControlConfig, schema_rows
from sea_daemon.service import wire

NARROWED = """
import json, sys
import sea_daemon.bounds as b
b.KP = (0.0, 2.0)  # narrowed before config, wire and cli read it
from sea_daemon.cli import main
from sea_daemon.config import load_config
from sea_daemon.errors import ApiError, ConfigError
from sea_daemon.service import wire
out = {}
try:
    load_config(overrides={"control.kp": 3.0})
    out["config"] = "accepted"
except ConfigError as exc:
    out["config"] = str(exc)
try:
    wire.parse_request(json.dumps({"v": 1, "id": 1, "op": "set_gains", "args": {"kp": 3.0}}))
    out["api"] = "accepted"
except ApiError as exc:
    out["api"] = str(exc)
out["cli"] = main(["set", "kp", "3", "--socket", "/nonexistent/sea.sock"])
print(json.dumps(out))
"""


def test_config_and_api_read_the_same_bounds() -> None:
    assert {"control.kp", "control.kd", "control.omega_q_hz"} <= {key for key, *_ in schema_rows()}
    assert wire.OPS["set_gains"]["kp"].lo == bounds.KP[0] and wire.OPS["set_gains"]["kp"].hi == bounds.KP[1]
    assert wire.OPS["set_gains"]["kd"].hi == bounds.KD[1]
    assert wire.OPS["set_omega_q"]["hz"].lo == bounds.OMEGA_Q_HZ[0]  # its top: the server, from the schema
    meta = {f.name: f.metadata for f in dataclasses.fields(ControlConfig)}
    assert (meta["omega_q_hz"]["lo"], meta["omega_q_hz"]["hi"]) == bounds.OMEGA_Q_HZ
    assert (meta["kp"]["lo"], meta["kp"]["hi"]) == bounds.KP
    assert wire.OPS["set_estimator"]["estimator"].choices == bounds.ESTIMATOR_CHOICES
    estimator = typing.get_type_hints(ControlConfig)["estimator"]
    assert typing.get_args(estimator) == bounds.ESTIMATOR_CHOICES  # the schema's Literal agrees


def test_one_bound_changed_changes_config_api_and_cli() -> None:
    proc = subprocess.run([sys.executable, "-c", NARROWED], capture_output=True, text=True, check=True)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "2.0" in out["config"] and "kp" in out["config"], out
    assert "kp" in out["api"] and out["api"] != "accepted", out
    assert out["cli"] == 65, (out, proc.stderr)  # out of range, refused before connecting
