"""Config loading: every problem collected and reported with file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from sea_daemon.config import config_from_mapping, load_config, schema_rows
from sea_daemon.errors import ConfigError
from sea_daemon.paths import DEFAULT_CONFIG


def test_shipped_config_is_valid_and_is_the_papers_table() -> None:
    dut = load_config(DEFAULT_CONFIG)
    a = dut.actuator
    assert (a.motor_inertia_motor, a.motor_damping_motor, a.gear_ratio) == (6.25e-5, 1.023e-4, 100)
    assert (a.spring_stiffness, a.load_inertia, a.spring_encoder_bits) == (4950, 0.216, 19)
    assert (dut.control.kp, dut.control.kd) == (1.0, 0.014)


def test_every_problem_is_reported_together() -> None:
    bad = {
        "control": {"estimatr": "tfob", "kp": "x", "estimator": "tfbo"},
        "limits": {"torque_max": -1},
        "bus": {"node_ids": {"drive": 1, "host": 1}},
        "loop": {"rate_hz": 1000, "realtime": {"mlockall": "yes"}},
    }
    with pytest.raises(ConfigError) as info:
        config_from_mapping(bad, "rig.yaml")
    text = str(info.value)
    assert "rig.yaml" in text
    assert "control.estimatr: unknown key (did you mean 'estimator'?)" in text
    assert "control.kp: expected a number" in text
    assert "did you mean 'tfob'" in text
    assert "limits.torque_max: -1 N m is below the minimum 0.0 N m" in text
    assert "node ids must be distinct" in text
    assert "loop.realtime.mlockall: expected true/false" in text
    assert len(info.value.problems) == 6


def test_bad_yaml_and_missing_file_are_config_errors(tmp_path: Path) -> None:
    p = tmp_path / "x.yaml"
    p.write_text("control: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


def test_yaml_tags_are_not_executed(tmp_path: Path) -> None:
    p = tmp_path / "evil.yaml"
    p.write_text("control: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(p)


def test_overrides_and_cross_checks() -> None:
    assert load_config(overrides={"control.omega_q_hz": 2.5}).control.omega_q_hz == 2.5
    with pytest.raises(ConfigError, match="shorter than two control periods"):
        load_config(overrides={"drive.watchdog_ms": 1, "loop.rate_hz": 1000})
    # the default 5 ms sample age at 200 Hz would trip on every normal sample (10 ms old at most)
    with pytest.raises(ConfigError, match="limits.sample_age_max: 5 ms is shorter than two control"):
        load_config(overrides={"loop.rate_hz": 200})
    assert load_config(overrides={"loop.rate_hz": 200, "limits.sample_age_max": 0.01}).loop.rate_hz == 200


def test_schema_documents_every_leaf() -> None:
    rows = schema_rows()
    keys = {r[0] for r in rows}
    assert {"actuator.spring_stiffness", "loop.realtime.spin_us", "sim.mech_offset"} <= keys
    assert all(r[4] for r in rows), "every key has a doc line"
