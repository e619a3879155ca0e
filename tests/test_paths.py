"""Shipped files and data directories (sea_daemon.paths): package data found wherever the command
runs, profiles by name or path, recordings and calibrations under the XDG data home."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sea_daemon import paths
from sea_daemon.cli import main
from sea_daemon.config import load_config
from sea_daemon.errors import ConfigError
from sea_daemon.profiles import load_profile


def test_shipped_files_are_in_the_package() -> None:
    """The configs, the four profiles and the unit live under sea_daemon/data and load."""
    assert paths.DATA.parent == Path(paths.__file__).resolve().parent
    for f in (paths.DEFAULT_CONFIG, paths.SIM_CONFIG, paths.SYSTEMD_UNIT):
        assert f.is_file(), f
    assert set(paths.shipped_profiles()) == {"step6nm", "sine3nm", "chirp_frf", "measstep"}
    for p in paths.shipped_profiles().values():
        load_profile(p)
    # the simulator's nominal K_s is off by its documented +10 %
    sim = load_config(paths.SIM_CONFIG)
    assert sim.actuator.spring_stiffness == pytest.approx(1.1 * sim.sim.spring_stiffness)


def test_profiles_by_name_or_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file that exists wins; a bare name (with or without .yaml) is a shipped profile."""
    monkeypatch.chdir(tmp_path)
    assert paths.resolve_profile("step6nm") == paths.PROFILES / "step6nm.yaml"
    assert paths.resolve_profile("step6nm.yaml") == paths.PROFILES / "step6nm.yaml"
    own = tmp_path / "step6nm.yaml"
    own.write_text("name: mine\nsegments: [{type: hold, duration: 1, value: 0}]\n")
    assert paths.resolve_profile("step6nm.yaml") == Path("step6nm.yaml")
    with pytest.raises(ConfigError, match="shipped: chirp_frf, measstep, sine3nm, step6nm"):
        paths.resolve_profile("nope")
    with pytest.raises(ConfigError):
        paths.resolve_profile("some/dir/step6nm")  # a path is never taken for a name


def test_data_directories_follow_xdg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """$XDG_DATA_HOME when absolute, else ~/.local/share; a configured directory made absolute."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert paths.runs_dir() == tmp_path / "xdg" / "sea-daemon" / "runs"
    assert paths.calibration_dir() == tmp_path / "xdg" / "sea-daemon" / "calibration"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")
    assert paths.runs_dir() == tmp_path / "home" / ".local" / "share" / "sea-daemon" / "runs"
    monkeypatch.chdir(tmp_path)
    assert paths.runs_dir("here") == tmp_path / "here"
    assert paths.runs_dir("~/r") == tmp_path / "home" / "r"


def test_sea_config_paths_lists_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`sea config --paths --json`: every shipped file and both data directories, absolute."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert main(["config", "--paths", "--json"]) == 0
    where = json.loads(capsys.readouterr().out)
    assert where["config"] == str(paths.DEFAULT_CONFIG)
    assert where["systemd_unit"] == str(paths.SYSTEMD_UNIT)
    assert where["profile step6nm"] == str(paths.PROFILES / "step6nm.yaml")
    assert where["recordings"] == str(tmp_path / "sea-daemon" / "runs")
    assert where["calibrations"] == str(tmp_path / "sea-daemon" / "calibration")


def test_report_latest_without_a_daemon_looks_in_the_default_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """No daemon on the socket: `sea report latest` says it found nothing under the default."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    code = main(["report", "latest", "--socket", str(tmp_path / "none.sock"), "--no-plots"])
    assert code != 0
    assert str(tmp_path / "sea-daemon" / "runs") in capsys.readouterr().err
