"""Write the fuzzers' seed corpora (tests/data/fuzz/<target>/seed-*): valid inputs of each surface.

Run from the checkout: `.venv/bin/python tests/data/fuzz/make_seeds.py`. Seeds are inputs the
fuzzers start from (libFuzzer mutates them; hypothesis tests replay them). Inputs that once
broke a target are kept next to them as `crash-*` / `regress-*` files and never deleted.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path.insert(0, str(ROOT / "tests" / "fuzz"))

from fuzz_oracles import frame_bytes  # noqa: E402

from sea_daemon.paths import DEFAULT_CONFIG  # noqa: E402
from sea_daemon.paths import PROFILES as SHIPPED_PROFILES  # noqa: E402
from sea_daemon.service.wire import OPS, encode_request  # noqa: E402


def _write(target: str, name: str, data: bytes) -> None:
    folder = HERE / target
    folder.mkdir(exist_ok=True)
    (folder / f"seed-{name}").write_bytes(data)


def frame_seeds() -> None:
    """Every golden test vector (id + bytes), plus each id with a short and a long payload."""
    vectors = yaml.safe_load((ROOT / "tests/data/protocol/test_vectors.yaml").read_text())["vectors"]
    seen: set[int] = set()
    for v in vectors:
        payload = bytes.fromhex(v["data"])
        fid = int(v["frame_id"])
        _write("frame_decoder", f"{v['message'].lower()}-{v['case']}", frame_bytes(fid, payload))
        if fid not in seen:
            seen.add(fid)
            _write("frame_decoder", f"{fid:03x}-short", frame_bytes(fid, payload[:-1]))
            _write("frame_decoder", f"{fid:03x}-long", frame_bytes(fid, payload + b"\x00"))
    _write("frame_decoder", "unknown-id", frame_bytes(0x7FF, b"\x01\x02"))


CONFIGS = {
    "cpea": DEFAULT_CONFIG.read_text(),
    "empty": "",
    "sections": "loop: {rate_hz: 2000}\ncontrol: {estimator: kalman, omega_q_hz: 10}\n"
    "limits: {torque_max: 5.0, output_position_min: -1, output_position_max: 1}\n"
    "loop_realtime_affinity: 1\n",
    "lists": "loop:\n  realtime:\n    cpu_affinity: [0, 1]\n    mlockall: false\n"
    "bus: {node_ids: {drive: 5}}\n",
    "bad-types": "actuator: {gear_ratio: fast, spring_encoder_bits: 19.5}\ndrive: {mode: velocity}\n",
    "anchors": "base: &b {kp: 1.0}\ncontrol: *b\nsim: {seed: 3, load: free, mech_offset: 0.5}\n",
    "timestamp": "calibration: 2024-01-01\n",
}


def config_seeds() -> None:
    for name, text in CONFIGS.items():
        _write("config_loader", name, text.encode())


PROFILES = {
    "step6nm": (SHIPPED_PROFILES / "step6nm.yaml").read_text(),
    "every-segment": yaml.safe_dump(
        {
            "name": "all",
            "repeat": 2,
            "segments": [
                {"type": "hold", "duration": 0.1, "value": 1.0},
                {"type": "step", "duration": 0.1, "value": -2.0},
                {"type": "ramp", "duration": 0.2, "start": -1.0, "end": 3.0},
                {"type": "sine", "duration": 0.2, "amplitude": 2.0, "frequency": 5.0, "phase": 0.5},
                {"type": "chirp", "duration": 0.3, "amplitude": 1.0, "f0": 0.5, "f1": 40.0, "method": "log"},
                {
                    "type": "multisine",
                    "duration": 0.3,
                    "amplitude": 1.0,
                    "frequencies": [1, 3.5, 7],
                    "seed": 4,
                },
                {
                    "type": "prbs",
                    "duration": 0.3,
                    "amplitude": 1.5,
                    "bit_time": 0.01,
                    "offset": 0.5,
                    "seed": 2,
                },
            ],
        }
    ),
    "inject": yaml.safe_dump(
        {
            "segments": [{"type": "step", "duration": 0.5, "value": 2.0}],
            "inject": {"theta_s": [{"type": "step", "duration": 0.25, "value": 0.0001}]},
            "max_torque": 5.0,
        }
    ),
    "flow": "segments: [{type: sine, duration: 1, amplitude: 1, frequency: 2}]\nrepeat: 3\n",
}


def profile_seeds() -> None:
    for name, text in PROFILES.items():
        _write("profile_loader", name, text.encode())


def api_seeds() -> None:
    """One valid line per op (with every argument), and a few classic bad ones."""
    examples = {
        "set_torque": {"value": 2.5, "hold": 1.0},
        "run_profile": {"profile": yaml.safe_load(PROFILES["flow"]), "record": True, "source": "x.yaml"},
        "wait_profile": {"timeout": 1.0},
        "set_estimator": {"estimator": "tfob"},
        "set_omega_q": {"hz": 5.0},
        "set_gains": {"kp": 1.0, "kd": 0.01},
        "subscribe": {"rate_hz": 100.0, "fields": ["t", "tau_ref"]},
        "record_start": {"name": "run-1"},
    }
    for i, op in enumerate(sorted(OPS)):
        _write("api_request", op, encode_request(i, op, examples.get(op, {})))
    _write("api_request", "no-version", json.dumps({"id": 1, "op": "status"}).encode())
    _write("api_request", "nan", b'{"v": 1, "id": 2, "op": "set_torque", "args": {"value": NaN, "hold": 1}}')
    _write("api_request", "not-json", b"status\n")


YAML_TOKENS = [
    ": ",
    "\n",
    "- ",
    "[",
    "]",
    "{",
    "}",
    ", ",
    "&a ",
    "*a",
    "!!str ",
    "!!int ",
    "!!float ",
    "!!binary ",
    "!!timestamp ",
    "!!python/object:os.system",
    "<<: ",
    "? ",
    "'",
    '"',
    "#",
    "|",
    ">",
    "---",
    "...",
    "%YAML 1.1",
    "%TAG ! tag:x,2000:",
    "2001-02-30",
    "0x1F",
    "0o17",
    "1e400",
    ".nan",
    ".inf",
    "-.inf",
    "~",
    "null",
    "true",
    "no",
    "\t",
    "\ufeff",
]


def _dict_line(token: str) -> str:
    """One libFuzzer dictionary entry: the token's UTF-8 bytes, non-printable ASCII as \\xNN."""
    return (
        '"'
        + "".join(chr(b) if 32 <= b < 127 and b not in b'"\\' else f"\\x{b:02x}" for b in token.encode())
        + '"'
    )


def dictionaries() -> None:
    """libFuzzer token dictionaries (tests/data/fuzz/dicts/<target>.dict)."""
    from sea_daemon.config import schema_rows
    from sea_daemon.profiles import PROFILE_KEYS, SEGMENT_KEYS

    folder = HERE / "dicts"
    folder.mkdir(exist_ok=True)
    config_words = sorted({part for row in schema_rows() for part in row[0].split(".")})
    config_words += ["tfob", "dfm", "kalman", "tustin", "zoh", "torque", "current", "disable", "damping"]
    profile_words = sorted(PROFILE_KEYS | set(SEGMENT_KEYS) | {k for v in SEGMENT_KEYS.values() for k in v})
    profile_words += ["type", "linear", "log", "theta_s", "theta_m"]
    api_words = ['"v"', '"id"', '"op"', '"args"', "NaN", "Infinity", "-Infinity", "1e400", "true", "null"]
    api_words += [f'"{op}"' for op in OPS] + [f'"{a}"' for spec in OPS.values() for a in spec]
    sets = {
        "config_loader": YAML_TOKENS + config_words,
        "profile_loader": YAML_TOKENS + profile_words,
        "api_request": ["{", "}", "[", "]", ":", ",", '"', "\\u0000", *api_words],
    }
    for target, tokens in sets.items():
        lines = [_dict_line(t) for t in dict.fromkeys(tokens)]
        (folder / f"{target}.dict").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    dictionaries()
    frame_seeds()
    config_seeds()
    profile_seeds()
    api_seeds()
    for target in sorted(p for p in HERE.iterdir() if p.is_dir() and p.name != "dicts"):
        print(f"{target.name}: {len(list(target.iterdir()))} files")
