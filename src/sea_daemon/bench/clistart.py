"""CLI start-up figure: each client command's wall time against the interpreter's own start-up.

A daemon on the simulator (`loop.running_daemon`: the loop in its own process, enabled, holding
a torque) serves the commands. Each round runs `python -c pass` and then `sea status`, `sea
torque`, `sea set kp`, `sea enable` and `sea estop` once each as subprocesses, as a script
would (the venv's `sea` console script, else `python -m sea_daemon.cli`), so that a change in
the machine's load hits the baseline and the commands alike; between rounds the actuator is
re-armed (untimed). Reported: each command's median wall time and its ratio to the
interpreter's median. Goal (issue 18): every command within 10x. A command that cannot run at
all (usage error, no daemon, a traceback) fails the part; a slow one never does.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from sea_daemon.bench.common import Mode
from sea_daemon.config import Config

#: The goal: every client command within this many times `python -c pass` [ratio].
GOAL_RATIO = 10.0
#: Rounds per mode at most, and the wall time [s] after which no new round starts.
ROUNDS = {"full": 21, "quick": 9, "tiny": 2}
BUDGET_S = {"full": 90.0, "quick": 10.0, "tiny": 2.0}
MIN_ROUNDS = {"full": 5, "quick": 3, "tiny": 1}
#: Exit codes that mean the command could not be run as written: usage, no daemon (sysexits).
BROKEN_EXIT_CODES = (2, 69)
#: A single run taking longer than this [s] is killed (the machine, not the benchmark, is stuck).
RUN_TIMEOUT_S = 300.0


def sea_command() -> tuple[list[str], str]:
    """How to run the CLI: the `sea` console script beside this interpreter when there is one
    (what the README's commands run), else `python -m sea_daemon.cli`; and how to say so."""
    script = Path(sys.executable).parent / "sea"
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)], f"`sea` console script ({script})"
    return [sys.executable, "-m", "sea_daemon.cli"], f"`{Path(sys.executable).name} -m sea_daemon.cli`"


def commands(cfg: Config) -> dict[str, list[str]]:
    """The timed client commands (name: arguments after `sea`), in the order each round runs
    them: the e-stop last, since it leaves the actuator tripped until the next round re-arms it."""
    return {
        "status": ["status"],
        "torque": ["torque", "0.5", "--hold", "0.1"],
        "set": ["set", "kp", f"{cfg.control.kp:g}"],  # the configured gain: always a valid setting
        "enable": ["enable"],
        "estop": ["estop"],
    }


def _env() -> dict[str, str]:
    """The subprocesses' environment: this one, with the package's source directory on the path
    (a checkout that is not installed still runs `python -m sea_daemon.cli`)."""
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("SEA_SOCKET", None)  # the socket is given on the command line
    return env


def _timed(argv: list[str], env: dict[str, str], cwd: Path) -> tuple[float, int, str]:
    """Run `argv` to its end: (wall time [s], exit code, its stderr)."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        argv, env=env, cwd=cwd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False
    )
    return time.perf_counter() - t0, proc.returncode, proc.stderr


def _broken(label: str, code: int, stderr: str) -> RuntimeError:
    tail = " | ".join(stderr.strip().splitlines()[-3:])
    return RuntimeError(f"cli_startup: `{label}` could not run (exit {code}): {tail}")


def measure(mode: Mode, cfg: Config, workdir: Path) -> dict[str, Any]:
    """The `cli_startup` section: medians [ms] of `python -c pass` and of each command, ratios."""
    from sea_daemon.bench.loop import ensure_active, running_daemon

    sea, invocation = sea_command()
    env = _env()
    cmds = commands(cfg)
    baseline = [sys.executable, "-c", "pass"]
    times: dict[str, list[float]] = {"python": [], **{name: [] for name in cmds}}
    failed: dict[str, list[str]] = {name: [] for name in cmds}
    rounds_max, budget, rounds_min = ROUNDS[mode.name], BUDGET_S[mode.name], MIN_ROUNDS[mode.name]
    with running_daemon(cfg, 1000.0, workdir) as daemon:
        assert daemon.socket_path is not None
        socket = ["--socket", daemon.socket_path]
        t_start = time.monotonic()
        rounds = 0
        while rounds < rounds_max and (rounds < rounds_min or time.monotonic() - t_start < budget):
            ensure_active(daemon)  # re-arm after the previous round's e-stop (untimed)
            dt, code, err = _timed(baseline, env, workdir)
            if code != 0:
                raise _broken("python -c pass", code, err)
            times["python"].append(dt)
            for name, args in cmds.items():
                dt, code, err = _timed([*sea, *args, *socket], env, workdir)
                if code in BROKEN_EXIT_CODES or "Traceback" in err:
                    raise _broken("sea " + " ".join(args), code, err)
                times[name].append(dt)
                if code != 0:  # refused by the daemon (e.g. a trip from a stall): timed all the same
                    failed[name].append(f"exit {code}: {err.strip().splitlines()[-1] if err.strip() else ''}")
            rounds += 1
        wall = time.monotonic() - t_start
    python_s = statistics.median(times["python"])
    out: dict[str, Any] = {
        "python_ms": python_s * 1e3,
        "python_min_ms": min(times["python"]) * 1e3,
        "rounds": rounds,
        "wall_s": wall,
        "goal_ratio": GOAL_RATIO,
        "invocation": invocation,
        "commands": {},
    }
    for name, args in cmds.items():
        median = statistics.median(times[name])
        ratio = median / python_s
        out[f"{name}_ms"] = median * 1e3
        out[f"{name}_ratio"] = ratio
        out["commands"][name] = {
            "argv": "sea " + " ".join(args),
            "median_ms": median * 1e3,
            "min_ms": min(times[name]) * 1e3,
            "max_ms": max(times[name]) * 1e3,
            "ratio": ratio,
            "failed_runs": len(failed[name]),
            "failures": failed[name][:3],
        }
    worst = max(cmds, key=lambda n: float(out[f"{n}_ratio"]))
    out["worst_command"] = worst
    out["worst_ratio"] = out[f"{worst}_ratio"]
    return out
