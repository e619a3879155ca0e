"""Profiles: validation with clear errors and sample-exact compilation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sea_daemon.errors import ConfigError
from sea_daemon.profiles import load_profile, profile_from_mapping

PROFILES = Path(__file__).resolve().parents[1] / "config" / "profiles"


@pytest.mark.parametrize("path", sorted(PROFILES.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_profiles_load(path: Path) -> None:
    dut = load_profile(path, max_torque=20.0)
    assert dut.duration > 0
    assert len(dut.compile(1000.0)) == pytest.approx(dut.duration * 1000, abs=len(dut.segments) + 1)


def test_step6nm_is_the_papers_step() -> None:
    ref = load_profile(PROFILES / "step6nm.yaml").compile(1000.0)
    assert ref[999] == 0.0 and ref[1000] == 6.0 and ref[5999] == 6.0 and ref[6000] == 0.0


def test_every_segment_kind_renders() -> None:
    dut = profile_from_mapping(
        {
            "segments": [
                {"type": "hold", "duration": 0.1},
                {"type": "ramp", "duration": 0.1, "end": 2.0},
                {"type": "sine", "duration": 1.0, "amplitude": 3.0, "frequency": 2.0},
                {
                    "type": "chirp",
                    "duration": 1.0,
                    "amplitude": 1.0,
                    "f0": 0.5,
                    "f1": 10.0,
                    "method": "log",
                },
                {"type": "multisine", "duration": 1.0, "amplitude": 2.0, "frequencies": [1, 3, 7]},
                {"type": "prbs", "duration": 1.0, "amplitude": 0.5, "bit_time": 0.01, "seed": 3},
            ],
            "repeat": 2,
        }
    )
    ref = np.array(dut.compile(1000.0))
    assert ref.size == 2 * 4200
    assert ref[199] == pytest.approx(2.0 * 99 / 100)
    sine = ref[200:1200]
    assert sine.max() == pytest.approx(3.0, abs=1e-3) and sine.min() == pytest.approx(-3.0, abs=1e-3)
    assert np.max(np.abs(ref[3200:4200])) == pytest.approx(0.5)
    assert np.max(np.abs(ref[2200:3200])) == pytest.approx(2.0)
    assert all(math.isfinite(v) for v in ref)


def test_errors_are_collected_with_hints() -> None:
    with pytest.raises(ConfigError) as info:
        profile_from_mapping(
            {
                "segmnts": [],
                "segments": [
                    {"type": "stpe", "duration": 1},
                    {"type": "sine", "duration": -1, "amplitude": 1},
                    "nope",
                ],
                "repeat": 0,
            }
        )
    text = str(info.value)
    assert "segmnts: unknown key (did you mean 'segments'?)" in text
    assert "did you mean 'step'" in text
    assert "segments[1].duration: must be > 0" in text
    assert "segments[1].frequency: required" in text
    assert "segments[2]: expected a mapping" in text
    assert "repeat: expected an integer >= 1" in text


def test_peak_above_the_torque_limit_is_refused() -> None:
    with pytest.raises(ConfigError, match="exceeds limits.torque_max"):
        profile_from_mapping({"segments": [{"type": "step", "duration": 1, "value": 30}]}, max_torque=20)
