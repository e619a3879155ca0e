"""Helpers of the dashboard tests: a daemon-side snapshot in virtual time, tmux, SGR parsing."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from sea_daemon.config import SHARED_MACHINE_OVERRIDES, load_config
from sea_daemon.monitor.state import TELEMETRY_FIELDS, MonitorState
from sea_daemon.paths import DEFAULT_CONFIG
from sea_daemon.runtime.loop import LoopStats
from sea_daemon.service import wire
from sea_daemon.service.api import ApiServer
from sea_daemon.service.lockstep import Lockstep
from sea_daemon.service.telemetry import FIELDS

ROOT = Path(__file__).resolve().parents[2]

#: The overrides the daemon tests use on a loaded shared machine (see tests/service/test_api.py).
LENIENT = {**SHARED_MACHINE_OVERRIDES, "control.estimator": "dfm"}


def over_the_wire(result: Any) -> Any:
    """A result as the client receives it (JSON: nan becomes null)."""
    return json.loads(wire.encode_reply(1, result))["result"]


@dataclass
class SimSnapshot:
    """A lockstep engine (virtual time) with an ApiServer for `status`, feeding a MonitorState."""

    lockstep: Lockstep
    api: ApiServer
    state: MonitorState

    def run(self, seconds: float) -> None:
        """Advance `seconds` of virtual time, handing the monitor a 50 Hz telemetry subset and a
        status every 0.1 s, as the daemon does over the socket."""
        e = self.lockstep.engine
        decimation = max(1, round(e.rate_hz / 50.0))
        idx = [FIELDS.index(n) for n in TELEMETRY_FIELDS]
        cursor = e.telemetry.cursor(from_now=True)
        steps = max(1, round(seconds / 0.1))
        for _ in range(steps):
            self.lockstep.run_for(0.1)
            rows = [[r[i] for i in idx] for r in cursor.read() if r[1] % decimation == 0]
            self.state.on_telemetry(over_the_wire({"telemetry": rows, "dropped": 0}))
            stats = e.loop_stats
            if stats is not None:
                for _ in range(int(0.1 * e.rate_hz)):
                    stats.record(20e-6, 150e-6)
            self.state.on_status(over_the_wire(self.api.status()))

    def act(self, action: Callable[[float], Any]) -> Any:
        """Run an engine action at the current virtual time (as a request would)."""
        return action(self.lockstep.now)


def sim_snapshot(tmp: Path) -> Iterator[SimSnapshot]:
    """A configured, enabled simulated SEA, its status server (not serving) and a monitor state."""
    cfg = load_config(DEFAULT_CONFIG, overrides={**LENIENT, "recording.directory": str(tmp)})
    with Lockstep(cfg) as ls:
        ls.engine.loop_stats = LoopStats(4096)
        ls.bring_up(enable=True)
        api = ApiServer(ls.attach_service(), cfg, socket_path=str(tmp / "unused.sock"))
        try:
            state = MonitorState(api.path, window_s=10.0, telemetry_hz=50.0)
            state.on_connected()
            yield SimSnapshot(ls, api, state)
        finally:
            api.stop()


# -- tmux ------------------------------------------------------------------------------------------


def tmux_binary() -> str | None:
    """The tmux executable, or None."""
    return shutil.which("tmux")


class Tmux:
    """A private tmux server (its own socket) with one session, for driving a full-screen app."""

    def __init__(self, name: str, cols: int, rows: int, command: str, env: dict[str, str]) -> None:
        self.name = name
        self.env = env
        subprocess.run(
            [
                "tmux",
                "-L",
                name,
                "-f",
                "/dev/null",
                "new-session",
                "-d",
                "-s",
                "t",
                "-x",
                str(cols),
                "-y",
                str(rows),
                command,
            ],
            check=True,
            env=env,
        )
        # keep the pane after the program exits, so the test can read what it left behind
        self.tmux("set-option", "-t", "t", "remain-on-exit", "on")
        self.socket_path = Path(self.display("#{socket_path}"))

    def tmux(self, *args: str) -> str:
        out = subprocess.run(
            ["tmux", "-L", self.name, *args], check=True, capture_output=True, text=True, env=self.env
        )
        return out.stdout

    def keys(self, *keys: str) -> None:
        """Send keys (tmux key names, e.g. 'Space', 'C-c', or literal characters)."""
        self.tmux("send-keys", "-t", "t", *keys)

    def capture(self, escapes: bool = False) -> str:
        """The visible screen; with `escapes`, with SGR codes (capture-pane -e)."""
        args = ["capture-pane", "-p", "-t", "t"] + (["-e"] if escapes else [])
        return self.tmux(*args)

    def display(self, fmt: str) -> str:
        """A tmux format evaluated for the pane (e.g. '#{alternate_on}', '#{pane_dead}')."""
        return self.tmux("display-message", "-p", "-t", "t", fmt).strip()

    def resize(self, cols: int, rows: int) -> None:
        self.tmux("resize-window", "-t", "t", "-x", str(cols), "-y", str(rows))

    def wait_for(self, predicate: Callable[[str], bool], timeout: float, escapes: bool = False) -> str:
        """Poll the screen until `predicate(screen)`; return the screen or fail with it."""
        deadline = time.monotonic() + timeout
        screen = ""
        while time.monotonic() < deadline:
            screen = self.capture(escapes)
            if predicate(screen):
                return screen
            time.sleep(0.2)
        raise AssertionError(f"screen did not show what was expected within {timeout} s:\n{screen}")

    def kill(self) -> None:
        subprocess.run(["tmux", "-L", self.name, "kill-server"], capture_output=True, env=self.env)
        self.socket_path.unlink(missing_ok=True)  # a killed server leaves its socket file


# -- reading colours from capture-pane -e --------------------------------------------------------

SGR = re.compile(r"\x1b\[([0-9;:]*)m")
RED_CODES = {"31", "91", "41", "101"}


@dataclass(frozen=True)
class Cell:
    """One character of a captured screen with its foreground and background colour codes."""

    char: str
    fg: str
    bg: str
    bold: bool


def parse_sgr_line(line: str) -> list[Cell]:
    """The cells of one `capture-pane -e` line with the colour in force at each character."""
    cells: list[Cell] = []
    fg, bg, bold = "", "", False
    pos = 0
    for m in SGR.finditer(line):
        cells += [Cell(ch, fg, bg, bold) for ch in line[pos : m.start()]]
        pos = m.end()
        params = m.group(1).replace(":", ";").split(";") if m.group(1) else ["0"]
        i = 0
        while i < len(params):
            p = params[i] or "0"
            if p == "0":
                fg, bg, bold = "", "", False
            elif p == "1":
                bold = True
            elif p == "22":
                bold = False
            elif p in ("39",):
                fg = ""
            elif p in ("49",):
                bg = ""
            elif p in ("38", "48") and i + 1 < len(params):
                n = 3 if params[i + 1] == "5" else 5
                value = ";".join(params[i : i + n])
                if p == "38":
                    fg = value
                else:
                    bg = value
                i += n - 1
            elif p.isdigit() and (30 <= int(p) <= 37 or 90 <= int(p) <= 97):
                fg = p
            elif p.isdigit() and (40 <= int(p) <= 47 or 100 <= int(p) <= 107):
                bg = p
            i += 1
    cells += [Cell(ch, fg, bg, bold) for ch in line[pos:]]
    return cells


def is_red(code: str) -> bool:
    """Whether an SGR colour (as parsed) is red: basic/bright red, 256-colour 1/9/196, or RGB."""
    if code in RED_CODES:
        return True
    parts = code.split(";")
    if parts[:2] in (["38", "5"], ["48", "5"]):
        return parts[2] in ("1", "9", "160", "196")
    if parts[:2] in (["38", "2"], ["48", "2"]) and len(parts) == 5:
        r, g, b = (int(x) for x in parts[2:])
        return r > 150 and g < 100 and b < 100
    return False


def red_text(screen_with_escapes: str) -> list[str]:
    """Every run of characters drawn in red (foreground or background), per line."""
    runs = []
    for line in screen_with_escapes.splitlines():
        run = ""
        for cell in parse_sgr_line(line):
            if is_red(cell.fg) or is_red(cell.bg):
                run += cell.char
            elif run:
                runs.append(run)
                run = ""
        if run:
            runs.append(run)
    return runs


# -- the daemon as a subprocess ------------------------------------------------------------------


def write_daemon_config(tmp: Path, overrides: dict[str, Any] | None = None) -> Path:
    """The shipped cpea.yaml with the lenient overrides, as a file for `sea daemon --config`."""
    cfg: dict[str, Any] = yaml.safe_load(DEFAULT_CONFIG.read_text())
    for key, value in {**LENIENT, "recording.directory": str(tmp / "runs"), **(overrides or {})}.items():
        node = cfg
        *path, leaf = key.split(".")
        for part in path:
            node = node.setdefault(part, {})
        node[leaf] = value
    path = tmp / "daemon.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def start_daemon(cfg: Path, sock: Path, log: Path) -> subprocess.Popen[bytes]:
    """`sea daemon --sim` on its own socket (a process of its own, like in real use)."""
    with log.open("wb") as out:
        return subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sea_daemon.cli",
                "daemon",
                "--sim",
                "--config",
                str(cfg),
                "--socket",
                str(sock),
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
