"""Scripted torque experiments: a YAML profile of segments, compiled to one sample per cycle.

Segments: hold, step, ramp, sine, chirp (linear or log), multisine, prbs; each with a duration
[s] and amplitudes/offsets [N m, output side]; the whole list may repeat. A profile is compiled
once, before it starts, into the reference of every control cycle at the loop's rate, so it runs
inside the daemon sample-exact (never streamed point by point). Pure: no I/O but `load_profile`.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import signal

from sea_daemon.config import load_yaml
from sea_daemon.errors import ConfigError

MAX_DURATION_S = 3600.0

#: segment type -> {key: (required, kind)}; kinds: "num", "pos" (> 0), "list", "str", "int"
SEGMENT_KEYS: dict[str, dict[str, tuple[bool, str]]] = {
    "hold": {"duration": (True, "pos"), "value": (False, "num")},
    "step": {"duration": (True, "pos"), "value": (True, "num")},
    "ramp": {"duration": (True, "pos"), "start": (False, "num"), "end": (True, "num")},
    "sine": {
        "duration": (True, "pos"),
        "amplitude": (True, "num"),
        "frequency": (True, "pos"),
        "offset": (False, "num"),
        "phase": (False, "num"),
    },
    "chirp": {
        "duration": (True, "pos"),
        "amplitude": (True, "num"),
        "f0": (True, "pos"),
        "f1": (True, "pos"),
        "method": (False, "str"),
        "offset": (False, "num"),
    },
    "multisine": {
        "duration": (True, "pos"),
        "amplitude": (True, "num"),
        "frequencies": (True, "list"),
        "offset": (False, "num"),
        "seed": (False, "int"),
    },
    "prbs": {
        "duration": (True, "pos"),
        "amplitude": (True, "num"),
        "bit_time": (True, "pos"),
        "offset": (False, "num"),
        "seed": (False, "int"),
    },
}
PROFILE_KEYS = {"name", "description", "segments", "repeat", "max_torque"}


@dataclass(frozen=True, slots=True)
class Segment:
    """One validated segment: its type and parameters."""

    kind: str
    params: Mapping[str, Any]

    @property
    def duration(self) -> float:
        """Length of the segment [s]."""
        return float(self.params["duration"])


@dataclass(frozen=True, slots=True)
class Profile:
    """A validated torque profile."""

    name: str
    description: str
    segments: tuple[Segment, ...]
    repeat: int = 1

    @property
    def duration(self) -> float:
        """Total length [s] including repeats."""
        return self.repeat * sum(s.duration for s in self.segments)

    def compile(self, rate_hz: float) -> list[float]:
        """The reference [N m] of every cycle at `rate_hz`, as a plain list for the hot path."""
        dt = 1.0 / rate_hz
        once = np.concatenate([_render(s, dt) for s in self.segments])
        return [float(v) for v in np.tile(once, self.repeat)]

    def peak(self, rate_hz: float = 1000.0) -> float:
        """Largest |reference| [N m]."""
        values = self.compile(rate_hz)
        return max((abs(v) for v in values), default=0.0)


def _render(seg: Segment, dt: float) -> npt.NDArray[np.float64]:
    """The samples of one segment at period `dt`."""
    return np.asarray(_render_raw(seg, dt), dtype=np.float64)


def _render_raw(seg: Segment, dt: float) -> Any:
    p = seg.params
    n = max(1, int(round(seg.duration / dt)))
    t = np.arange(n) * dt
    offset = float(p.get("offset", 0.0))
    kind = seg.kind
    if kind == "hold":
        return np.full(n, float(p.get("value", 0.0)))
    if kind == "step":
        return np.full(n, float(p["value"]))
    if kind == "ramp":
        start = float(p.get("start", 0.0))
        return start + (float(p["end"]) - start) * t / seg.duration
    if kind == "sine":
        w = 2.0 * math.pi * float(p["frequency"])
        return offset + float(p["amplitude"]) * np.sin(w * t + float(p.get("phase", 0.0)))
    if kind == "chirp":
        method = "logarithmic" if p.get("method", "linear") == "log" else "linear"
        wave = signal.chirp(t, float(p["f0"]), seg.duration, float(p["f1"]), method=method, phi=-90)
        return offset + float(p["amplitude"]) * wave
    if kind == "multisine":
        freqs = [float(f) for f in p["frequencies"]]
        rng = np.random.default_rng(int(p.get("seed", 0)))
        phases = rng.uniform(0, 2 * math.pi, len(freqs))
        wave = sum(np.sin(2 * math.pi * f * t + ph) for f, ph in zip(freqs, phases, strict=True))
        peak = float(np.max(np.abs(wave))) or 1.0
        return offset + float(p["amplitude"]) * np.asarray(wave) / peak
    if kind == "prbs":
        rng = np.random.default_rng(int(p.get("seed", 0)))
        bit = max(1, int(round(float(p["bit_time"]) / dt)))
        bits = rng.integers(0, 2, size=n // bit + 1) * 2 - 1
        return offset + float(p["amplitude"]) * np.repeat(bits, bit)[:n].astype(float)
    raise AssertionError(kind)  # validated before


def _check_value(kind: str, value: Any, where: str, problems: list[str]) -> None:
    if kind in ("num", "pos"):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            problems.append(f"{where}: expected a finite number, got {value!r}")
        elif kind == "pos" and value <= 0:
            problems.append(f"{where}: must be > 0, got {value!r}")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            problems.append(f"{where}: expected an integer, got {value!r}")
    elif kind == "str":
        if value not in ("linear", "log"):
            problems.append(f"{where}: expected 'linear' or 'log', got {value!r}")
    elif kind == "list":
        ok = (
            isinstance(value, list)
            and value
            and all(isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in value)
        )
        if not ok:
            problems.append(f"{where}: expected a non-empty list of positive frequencies [Hz]")


def profile_from_mapping(data: Any, source: str = "<profile>", max_torque: float | None = None) -> Profile:
    """Validate a parsed profile, collecting every problem into one ConfigError."""
    problems: list[str] = []
    if not isinstance(data, Mapping):
        raise ConfigError([f"a profile is a mapping, got {type(data).__name__}"], source)
    for key in data:
        if key not in PROFILE_KEYS:
            hint = difflib.get_close_matches(str(key), sorted(PROFILE_KEYS), n=1)
            problems.append(f"{key}: unknown key" + (f" (did you mean {hint[0]!r}?)" if hint else ""))
    raw_segments = data.get("segments")
    segments: list[Segment] = []
    if not isinstance(raw_segments, list) or not raw_segments:
        problems.append("segments: expected a non-empty list")
        raw_segments = []
    for i, raw in enumerate(raw_segments):
        where = f"segments[{i}]"
        if not isinstance(raw, Mapping):
            problems.append(f"{where}: expected a mapping")
            continue
        kind = raw.get("type")
        if kind not in SEGMENT_KEYS:
            hint = difflib.get_close_matches(str(kind), sorted(SEGMENT_KEYS), n=1)
            did = f" (did you mean {hint[0]!r}?)" if hint else ""
            problems.append(f"{where}.type: {kind!r} is not one of {sorted(SEGMENT_KEYS)}{did}")
            continue
        allowed = SEGMENT_KEYS[kind]
        for key, value in raw.items():
            if key == "type":
                continue
            if key not in allowed:
                hint = difflib.get_close_matches(str(key), sorted(allowed), n=1)
                did = f" (did you mean {hint[0]!r}?)" if hint else ""
                problems.append(f"{where}.{key}: unknown key for a {kind} segment{did}")
                continue
            _check_value(allowed[key][1], value, f"{where}.{key}", problems)
        for key, (required, _) in allowed.items():
            if required and key not in raw:
                problems.append(f"{where}.{key}: required for a {kind} segment")
        segments.append(Segment(kind, {k: v for k, v in raw.items() if k != "type"}))
    repeat = data.get("repeat", 1)
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
        problems.append(f"repeat: expected an integer >= 1, got {repeat!r}")
        repeat = 1
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        problems.append(f"name: expected a string, got {name!r}")
        name = "profile"
    description = data.get("description", "")
    if not isinstance(description, str):
        problems.append("description: expected a string")
        description = ""
    if problems:
        raise ConfigError(problems, source)
    profile = Profile(name, description, tuple(segments), repeat)
    if profile.duration > MAX_DURATION_S:
        raise ConfigError([f"total duration {profile.duration:.0f} s exceeds {MAX_DURATION_S} s"], source)
    if max_torque is not None:
        peak = profile.peak()
        if peak > max_torque:
            raise ConfigError(
                [f"peak reference {peak:.3f} N m exceeds limits.torque_max {max_torque} N m"],
                source,
            )
    return profile


def load_profile(path: str | Path, max_torque: float | None = None) -> Profile:
    """Read and validate a profile file (yaml.safe_load only)."""
    return profile_from_mapping(load_yaml(path), str(path), max_torque)
