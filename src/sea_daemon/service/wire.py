"""The API's wire format, shared by server and client: versioned JSON lines and one schema.

A request is one line `{"v": 1, "id": N, "op": NAME, "args": {...}}`; the answer is
`{"v": 1, "id": N, "ok": true, "result": ...}` or `{"v": 1, "id": N, "ok": false,
"error": {"code": ..., "message": ...}}`. Telemetry arrives unasked as
`{"v": 1, "telemetry": [[...], ...], "dropped": N}` after a `subscribe`. `parse_request`
checks a line against `OPS` and raises `ApiError` with a clear message; it never raises
anything else, whatever the bytes. Answers may come out of request order (a `wait_profile`
is answered when the profile ends): match them by `id`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sea_daemon import bounds
from sea_daemon.errors import ApiError

VERSION = 1
MAX_LINE_BYTES = 65_536


@dataclass(frozen=True, slots=True)
class Arg:
    """One request argument: its kind, whether it is required, and its inclusive range."""

    kind: str  # "num", "str", "bool", "map", "list"
    required: bool = True
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    doc: str = ""


#: op -> its arguments. Ranges here are absolute; the daemon narrows some to its config.
OPS: dict[str, dict[str, Arg]] = {
    "ping": {},
    "auth": {"token": Arg("str", doc="the configured api.token (TCP connections only)")},
    "status": {},
    "enable": {},
    "disable": {},
    "estop": {},
    "clear": {},
    "set_torque": {
        "value": Arg("num", doc="output torque reference [N m]"),
        "hold": Arg("num", lo=0.0, doc="how long to hold it [s]; then zero"),
    },
    "run_profile": {
        "profile": Arg("map", doc="the profile as a mapping (the YAML file's content)"),
        "record": Arg("bool", required=False, doc="record the run"),
        "source": Arg("str", required=False, doc="file name, for the record"),
    },
    "stop_profile": {},
    "wait_profile": {
        "timeout": Arg("num", lo=0.0, hi=3600.0, required=False, doc="answer after this long at most [s]")
    },
    "set_estimator": {"estimator": Arg("str", choices=bounds.ESTIMATOR_CHOICES)},
    # the upper bound is checked by the server against the config schema's (the same
    # sea_daemon.bounds), whose message names the setting and its unit
    "set_omega_q": {"hz": Arg("num", lo=bounds.OMEGA_Q_HZ[0], doc="Q-filter bandwidth [Hz]")},
    "set_gains": {
        "kp": Arg("num", required=False, lo=bounds.KP[0], hi=bounds.KP[1]),
        "kd": Arg("num", required=False, lo=bounds.KD[0], hi=bounds.KD[1]),
    },
    "subscribe": {
        "rate_hz": Arg("num", lo=0.1, doc="telemetry rate [Hz], decimated from the loop"),
        "fields": Arg("list", required=False, doc="subset of telemetry fields"),
    },
    "unsubscribe": {},
    "record_start": {"name": Arg("str", required=False, doc="run name (a plain file name)")},
    "record_stop": {},
}


def parse_request(line: bytes | str) -> tuple[int | None, str, dict[str, Any]]:
    """Parse and validate one request line into (id, op, args); raise ApiError if it is bad."""
    if isinstance(line, bytes):
        if len(line) > MAX_LINE_BYTES:
            raise ApiError("too_large", f"request over {MAX_LINE_BYTES} bytes")
        try:
            line = line.decode("utf-8")
        except UnicodeDecodeError:
            raise ApiError("bad_encoding", "request is not UTF-8") from None
    try:
        msg = json.loads(line)
    except (ValueError, RecursionError):
        raise ApiError("bad_json", "request is not valid JSON") from None
    if not isinstance(msg, dict):
        raise ApiError("bad_request", "request must be a JSON object")
    rid = msg.get("id")
    if rid is not None and (isinstance(rid, bool) or not isinstance(rid, int)):
        raise ApiError("bad_request", "id must be an integer")
    if msg.get("v") != VERSION:
        raise ApiError("bad_version", f"protocol version {msg.get('v')!r}, server speaks {VERSION}")
    op = msg.get("op")
    if not isinstance(op, str) or op not in OPS:
        raise ApiError("unknown_op", f"unknown op {op!r}; known: {', '.join(sorted(OPS))}")
    raw_args = msg.get("args", {})
    if not isinstance(raw_args, dict):
        raise ApiError("bad_args", "args must be an object")
    return rid, op, check_args(op, raw_args)


def check_args(op: str, args: Mapping[str, Any]) -> dict[str, Any]:
    """Check `args` against the schema of `op`, collecting every problem into one ApiError."""
    schema = OPS[op]
    problems = [f"unknown argument {k!r}" for k in args if k not in schema]
    out: dict[str, Any] = {}
    for name, spec in schema.items():
        if name not in args:
            if spec.required:
                problems.append(f"missing argument {name!r}")
            continue
        value = args[name]
        why = _check(spec, value)
        if why:
            problems.append(f"{name}: {why}")
        else:
            out[name] = float(value) if spec.kind == "num" else value
    if problems:
        raise ApiError("bad_args", f"{op}: " + "; ".join(problems))
    return out


def _check(spec: Arg, value: Any) -> str:
    if spec.kind == "num":
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"expected a number, got {type(value).__name__}"
        try:
            number = float(value)
        except OverflowError:  # a JSON integer beyond the float range (found by fuzzing)
            return "expected a finite number"
        if not math.isfinite(number):
            return "expected a finite number"
        if spec.lo is not None and number < spec.lo:
            return f"{number} is below {spec.lo}"
        if spec.hi is not None and number > spec.hi:
            return f"{number} is above {spec.hi}"
        return ""
    if spec.kind == "str":
        if not isinstance(value, str):
            return f"expected a string, got {type(value).__name__}"
        if spec.choices and value not in spec.choices:
            return f"{value!r} is not one of {', '.join(spec.choices)}"
        return ""
    if spec.kind == "bool":
        return "" if isinstance(value, bool) else "expected true or false"
    if spec.kind == "map":
        return "" if isinstance(value, dict) else "expected an object"
    if spec.kind == "list":
        return "" if isinstance(value, list) else "expected a list"
    return "unknown argument kind"  # pragma: no cover


def encode_request(rid: int, op: str, args: Mapping[str, Any] | None = None) -> bytes:
    """One request line."""
    return (json.dumps({"v": VERSION, "id": rid, "op": op, "args": dict(args or {})}) + "\n").encode()


def encode_reply(rid: int | None, result: Any) -> bytes:
    """A success line."""
    return (
        json.dumps({"v": VERSION, "id": rid, "ok": True, "result": result}, default=_json_default) + "\n"
    ).encode()


def encode_error(rid: int | None, code: str, message: str) -> bytes:
    """An error line."""
    err = {"code": code, "message": message}
    return (json.dumps({"v": VERSION, "id": rid, "ok": False, "error": err}) + "\n").encode()


def encode_telemetry(records: list[Any], dropped: int) -> bytes:
    """A telemetry push line."""
    body = {"v": VERSION, "telemetry": records, "dropped": dropped}
    return (json.dumps(body, default=_json_default) + "\n").encode()


def encode_records(records: list[Any]) -> bytes:
    """Telemetry records as JSON, encoded once and shared by every subscriber of the same kind."""
    return json.dumps(records, default=_json_default).encode()


def telemetry_line(records_json: bytes, dropped: int) -> bytes:
    """A telemetry push line around records already encoded (same as `encode_telemetry`)."""
    return b'{"v": %d, "telemetry": %s, "dropped": %d}\n' % (VERSION, records_json, dropped)


def _json_default(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return value.item()
    return str(value)
