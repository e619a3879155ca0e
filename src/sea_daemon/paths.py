"""Where sea-daemon finds the files it ships and keeps the files it writes.

Shipped, read-only, inside the package (so a wheel has them as well as a checkout):
`sea_daemon/data/` holds the paper's cPEA config, the deliberately miscalibrated simulator
config, the torque profiles and the systemd unit. Written: recordings and calibrations go under
the XDG data home ($XDG_DATA_HOME/sea-daemon, default ~/.local/share/sea-daemon) or a path the
user configures, never into the working directory. Standard library only: clients import it.
"""

from __future__ import annotations

import os
from pathlib import Path

from sea_daemon.errors import ConfigError

__all__ = [
    "APP",
    "DATA",
    "DEFAULT_CONFIG",
    "PROFILES",
    "SIM_CONFIG",
    "SYSTEMD_UNIT",
    "calibration_dir",
    "data_home",
    "resolve_profile",
    "runs_dir",
    "shipped_files",
    "shipped_profiles",
]

APP = "sea-daemon"
#: The package's data directory (package data: in the wheel and in the checkout alike).
DATA = Path(__file__).resolve().parent / "data"
#: The paper's cPEA on a real SocketCAN bus: the default config of every command.
DEFAULT_CONFIG = DATA / "cpea.yaml"
#: The simulator with a nominal actuator section off by a documented amount (`sea calibrate --sim`).
SIM_CONFIG = DATA / "sim-miscalibrated.yaml"
PROFILES = DATA / "profiles"
SYSTEMD_UNIT = DATA / "systemd" / "sea-daemon.service"


def _xdg(var: str, fallback: str) -> Path:
    """An XDG base directory: $var when it is an absolute path (the spec ignores relative ones),
    else ~/fallback."""
    value = os.environ.get(var, "")
    if value and os.path.isabs(value):
        return Path(value)
    return Path.home() / fallback


def data_home() -> Path:
    """$XDG_DATA_HOME/sea-daemon (default ~/.local/share/sea-daemon): recordings, calibrations."""
    return _xdg("XDG_DATA_HOME", ".local/share") / APP


def runs_dir(configured: str = "") -> Path:
    """The absolute recording directory: `recording.directory` (~ expanded, a relative path
    taken from the working directory now), or data_home()/runs when it is empty."""
    if not configured:
        return data_home() / "runs"
    return Path(os.path.abspath(os.path.expanduser(configured)))


def calibration_dir() -> Path:
    """Where `sea calibrate` writes unless --out says otherwise: data_home()/calibration."""
    return data_home() / "calibration"


def shipped_profiles() -> dict[str, Path]:
    """The shipped torque profiles by name (file stem), sorted."""
    return {p.stem: p for p in sorted(PROFILES.glob("*.yaml"))}


def resolve_profile(arg: str | Path) -> Path:
    """A profile file: `arg` itself when that file exists, else the shipped profile of that name
    (`step6nm` or `step6nm.yaml`); ConfigError naming the shipped ones when neither is there."""
    path = Path(arg)
    if path.is_file():
        return path
    if path.name == str(arg):  # a bare name, not a path into some directory
        found = shipped_profiles().get(path.name.removesuffix(".yaml").removesuffix(".yml"))
        if found is not None:
            return found
    names = ", ".join(shipped_profiles())
    raise ConfigError(
        [f"no such profile file, nor a shipped profile of that name (shipped: {names})"], str(arg)
    )


def shipped_files() -> dict[str, str]:
    """Every shipped file by a short name, as absolute paths (for `sea config --paths`)."""
    out = {"config": str(DEFAULT_CONFIG), "sim_config": str(SIM_CONFIG), "systemd_unit": str(SYSTEMD_UNIT)}
    out.update({f"profile {name}": str(path) for name, path in shipped_profiles().items()})
    return out
