"""The CLI start-up part's commands are valid `sea` invocations, and its round budget holds."""

from __future__ import annotations

import sys
from pathlib import Path

from sea_daemon.bench import clistart
from sea_daemon.bench.common import MODES
from sea_daemon.bench.options import PARTS
from sea_daemon.cli import build_parser
from sea_daemon.config import load_config


def test_every_timed_command_parses_as_the_cli_defines_it() -> None:
    cmds = clistart.commands(load_config())
    assert list(cmds) == ["status", "torque", "set", "enable", "estop"]  # the e-stop last
    parser = build_parser()
    for args in cmds.values():
        ns = parser.parse_args([*args, "--socket", "/nonexistent.sock"])
        assert ns.command == args[0] and ns.socket == "/nonexistent.sock"
    assert parser.parse_args([*cmds["torque"]]).hold == 0.1
    assert float(cmds["set"][2]) == load_config().control.kp


def test_the_cli_is_run_as_a_user_runs_it() -> None:
    argv, said = clistart.sea_command()
    script = Path(sys.executable).parent / "sea"
    if script.is_file():
        assert argv == [str(script)] and "console script" in said
    else:
        assert argv == [sys.executable, "-m", "sea_daemon.cli"]


def test_rounds_and_budgets_exist_for_every_mode_and_the_part_is_in_the_suite() -> None:
    for mode in MODES:
        assert 1 <= clistart.MIN_ROUNDS[mode] <= clistart.ROUNDS[mode]
        assert clistart.BUDGET_S[mode] > 0
    assert clistart.BUDGET_S["tiny"] <= 3.0 and clistart.BUDGET_S["quick"] <= 15.0
    assert "cli_startup" in PARTS and clistart.GOAL_RATIO == 10.0
