"""`sea` subcommands against a running daemon (simulated SEA in-process): exit codes, --json."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from sea_daemon.cli import build_parser, main
from sea_daemon.config import SHARED_MACHINE_OVERRIDES, load_config
from sea_daemon.service.app import Daemon

SOFT_RT = {**SHARED_MACHINE_OVERRIDES, "control.estimator": "dfm"}


@pytest.fixture(scope="module")
def sock(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    tmp = tmp_path_factory.mktemp("cli")
    cfg = load_config(overrides={**SOFT_RT, "recording.directory": str(tmp / "runs")})
    dut = Daemon(cfg, "virtual", f"sea-cli-test-{os.getpid()}", sim=True, socket_path=str(tmp / "sea.sock"))
    dut.start()
    assert dut.api is not None
    yield dut.api.path
    dut.stop()


def _json(capsys: Any) -> Any:
    return json.loads(capsys.readouterr().out)


def test_status_json(sock: str, capsys: Any) -> None:
    assert main(["status", "--socket", sock, "--json"]) == 0
    st = _json(capsys)
    assert st["lifecycle"] == "inactive" and st["rate_hz"] == 500
    assert main(["status", "--socket", sock]) == 0
    assert "lifecycle inactive" in capsys.readouterr().out


def test_out_of_range_is_exit_65_with_a_json_error(sock: str, capsys: Any) -> None:
    assert main(["torque", "99", "--hold", "1", "--socket", sock, "--json"]) == 65
    err = _json(capsys)["error"]
    assert err["code"] == "out_of_range" and "limits.torque_max" in err["message"] and err["exit_code"] == 65
    assert main(["set", "omega-q", "500", "--socket", sock]) == 65
    assert "omega_q 500.0 Hz outside" in capsys.readouterr().err.replace("\n", " ")


def test_set_and_refusals(sock: str, capsys: Any) -> None:
    assert main(["set", "estimator", "kalman", "--socket", sock, "--json"]) == 0
    assert _json(capsys) == {"result": "ok"}
    assert main(["status", "--socket", sock, "--json"]) == 0
    assert _json(capsys)["estimator"] == "kalman"
    assert main(["set", "estimator", "dfm", "--socket", sock]) == 0
    capsys.readouterr()
    assert main(["clear", "--socket", sock, "--json"]) == 0
    assert _json(capsys)["result"] == "nothing to clear"


def test_run_record_and_report(sock: str, tmp_path: Path, capsys: Any) -> None:
    prof = tmp_path / "short.yaml"
    prof.write_text(
        yaml.safe_dump(
            {
                "name": "short",
                "segments": [
                    {"type": "hold", "duration": 0.2},
                    {"type": "step", "duration": 0.8, "value": 1.0},
                ],
            }
        )
    )
    assert main(["enable", "--socket", sock]) == 0
    capsys.readouterr()
    code = main(["run", str(prof), "--record", "--socket", sock, "--json"])
    out = _json(capsys)
    if "error" in out:
        # refused before it started: only acceptable when a starved machine tripped the loop
        assert main(["status", "--socket", sock, "--json"]) == 0
        trip = _json(capsys).get("trip")
        assert trip, out
        pytest.skip(f"machine too loaded for a real-time run: tripped {trip} before the profile")
    # exit 0 when it finished; 1 when a trip ended it (a starved machine can trip a real-time loop)
    assert (code, out["how"]) in ((0, "finished"), (1, "aborted by a trip")), out
    assert bool(out["trip"]) == (code == 1)
    if code == 0:
        assert out["metrics"]["samples"] == 500
    run_dir = out["recording"]["directory"]
    assert out["last_recording"]["directory"] == run_dir and out["last_recording"]["lost"] == 0
    assert main(["report", run_dir, "--json", "--no-plots"]) == 0
    rep = _json(capsys)
    assert rep["samples"] == out["metrics"]["samples"]
    assert rep["rmse_tracking"] == pytest.approx(out["metrics"]["rmse_tracking"], rel=1e-9)
    loop_sse = out["metrics"]["segments"][1]["steady_state_error"]
    file_sse = rep["segments"][1]["steady_state_error"]
    assert file_sse == loop_sse if loop_sse is None else file_sse == pytest.approx(loop_sse, abs=1e-9)
    if main(["status", "--socket", sock, "--json"]) == 0 and _json(capsys)["trip"]:
        import time

        for _ in range(50):  # let the spring settle, then clear the trip for the next test
            if main(["clear", "--socket", sock]) == 0:
                break
            time.sleep(0.2)
        capsys.readouterr()
    assert main(["record", "start", "manual", "--socket", sock, "--json"]) == 0
    assert _json(capsys)["directory"].endswith("manual")
    assert main(["record", "stop", "--socket", sock, "--json"]) == 0
    manual = _json(capsys)
    assert manual["rows"] > 0 and manual["writer"] == "process"
    assert main(["report", manual["directory"], "--json", "--no-plots"]) == 0  # a run without a profile
    plain = _json(capsys)
    assert plain["profile"] is None and plain["samples"] > 0 and "segments" not in plain
    assert main(["disable", "--socket", sock]) == 0


def test_a_bad_profile_file_is_exit_78_naming_the_key(sock: str, tmp_path: Path, capsys: Any) -> None:
    prof = tmp_path / "bad.yaml"
    prof.write_text("segments:\n  - {type: stpe, duration: 1, value: 2}\n")
    assert main(["run", str(prof), "--socket", sock]) == 78
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "did you mean 'step'" in err


def test_no_daemon_is_exit_69(tmp_path: Path, capsys: Any) -> None:
    assert main(["status", "--socket", str(tmp_path / "none.sock"), "--json"]) == 69
    assert "no daemon" in _json(capsys)["error"]["message"]


def test_help_explains_the_commands(capsys: Any) -> None:
    text = build_parser().format_help()
    for command in ("torque", "run", "record", "report", "status", "estop", "clear", "set"):
        assert command in text
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    assert "latest" in capsys.readouterr().out
