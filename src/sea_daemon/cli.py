"""`sea`: one entry point with subcommands for the daemon, the simulator and their clients.

Exit codes: 0 ok, 1 failure, 2 usage, 65 bad data, 69 daemon/boards unavailable, 74 bus I/O,
78 bad config (sysexits). `--json` prints machine-readable output where a script would parse it.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from rich.console import Console

from sea_daemon import __version__
from sea_daemon.config import Config, load_config, load_yaml
from sea_daemon.errors import ApiError, SeaError

console = Console(stderr=False)
err_console = Console(stderr=True)

DEFAULT_CONFIG = "config/cpea.yaml"


def _load_cfg(args: argparse.Namespace, overrides: dict[str, Any] | None = None) -> Config:
    path = args.config
    if path is None and Path(DEFAULT_CONFIG).exists():
        path = DEFAULT_CONFIG
    return load_config(path, overrides)


def _client(args: argparse.Namespace) -> Any:
    from sea_daemon.client import Client

    return Client(args.socket)


def _print(args: argparse.Namespace, result: Any, text: str | None = None) -> None:
    if getattr(args, "json", False):
        print(json.dumps(result, indent=2, default=str))
    else:
        console.print(text if text is not None else result)


# -- subcommands -----------------------------------------------------------------------------


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job on the built-in simulator: the 6 N m step with DFM vs TFOB-PD."""
    from sea_daemon.demo import run_demo

    return run_demo(args.config, Path(args.out), args.json, quick=args.quick)


def cmd_daemon(args: argparse.Namespace) -> int:
    """Run the daemon: on a named bus, or with the simulated SEA in-process (--sim)."""
    from sea_daemon.service.app import Daemon, run_daemon

    overrides: dict[str, Any] = {}
    if args.rate:
        overrides["loop.rate_hz"] = args.rate
    cfg = _load_cfg(args, overrides)
    interface = "virtual" if args.sim else (args.interface or cfg.bus.interface)
    channel = args.channel or (f"sea-sim-{__import__('os').getpid()}" if args.sim else cfg.bus.channel)
    daemon = Daemon(cfg, interface, channel, sim=args.sim, socket_path=args.socket)
    return run_daemon(daemon, args.duration)


def cmd_sim(args: argparse.Namespace) -> int:
    """Run the simulated SEA's boards on a named bus until SIGINT/SIGTERM."""
    import threading

    from sea_daemon.sim.runner import serve

    cfg = _load_cfg(args)
    stop = threading.Event()
    if args.duration:
        threading.Timer(args.duration, stop.set).start()
    code: int = serve(args.interface, args.channel, config=cfg, faults_path=args.faults, stop=stop)
    return code


def cmd_status(args: argparse.Namespace) -> int:
    """Print the daemon's status."""
    with _client(args) as c:
        st = c.status()
    if args.json:
        _print(args, st)
        return 0
    tel = st.get("telemetry", {})
    loop = st.get("loop", {})
    trip = st["trip"]
    console.print(
        f"lifecycle [bold]{st['lifecycle']}[/]  drive {st['drive_state']}  "
        f"estimator {st['estimator']} (omega_Q {st['omega_q_hz']:.2f} Hz, Kp {st['kp']}, Kd {st['kd']})"
    )
    console.print("trip: " + (f"[bold red]{trip}[/] {st['trip_detail']}" if trip else "[green]none[/]"))
    if tel:
        console.print(
            f"tau_ref {tel['tau_ref']:+.3f}  tau_hat {tel['tau_hat']:+.3f}  "
            f"DFM {tel['tau_dfm']:+.3f}  TFOB {tel['tau_tfob']:+.3f}  sensor {tel['tau_sensor']}  N m"
        )
    if loop:
        lat = loop["lateness_us"]
        console.print(
            f"loop {st['rate_hz']:.0f} Hz: lateness p50 {lat['p50']:.0f} us p99 {lat['p99']:.0f} us, "
            f"overruns {loop['overruns']}, miss rate {loop['miss_rate']:.4%}"
        )
    return 0


def _simple(op: str) -> Any:
    def run(args: argparse.Namespace) -> int:
        with _client(args) as c:
            result = c.call(op)
        _print(args, {"result": result}, str(result))
        return 0

    run.__doc__ = f"Send {op} to the daemon."
    return run


def cmd_torque(args: argparse.Namespace) -> int:
    """Hold a torque reference for a time, then zero."""
    with _client(args) as c:
        result = c.set_torque(args.value, args.hold)
    _print(args, {"result": result}, f"holding {args.value} N m for {args.hold} s")
    return 0


def cmd_set(args: argparse.Namespace) -> int:
    """Change the estimator, omega_Q or gains (bumpless)."""
    with _client(args) as c:
        if args.what == "estimator":
            result = c.call("set_estimator", estimator=args.value)
        elif args.what == "omega-q":
            result = c.call("set_omega_q", hz=float(args.value))
        else:
            result = c.call("set_gains", **{args.what: float(args.value)})
    _print(args, {"result": result}, f"{args.what} = {args.value}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Run a profile inside the daemon, with a progress bar, optionally recorded."""
    from rich.progress import Progress

    profile = load_yaml(args.profile)
    with _client(args) as c:
        started = c.run_profile(profile, record=args.record, source=str(args.profile))
        duration = float(started["duration"])
        with Progress(console=err_console, transient=True, disable=args.json) as bar:
            task = bar.add_task(f"profile {started['name']}", total=duration)
            while True:
                done = c.call("wait_profile", timeout=0.2)
                st = c.status()
                prog = st.get("profile_progress")
                bar.update(task, completed=duration * (prog if prog is not None else 1.0))
                if done["done"] or st["profile"] is None:
                    break
        st = c.status()
    result = {
        "profile": started["name"],
        "trip": st["trip"],
        "recording": started["recording"],
        "last_recording": st.get("last_recording"),
    }
    _print(
        args,
        result,
        f"profile {started['name']} done; trip: {st['trip'] or 'none'}"
        + (f"; recorded in {started['recording']['directory']}" if started["recording"] else ""),
    )
    return 1 if st["trip"] else 0


def cmd_config(args: argparse.Namespace) -> int:
    """Validate a config file and print it (or the documented schema)."""
    from sea_daemon.config import schema_rows, to_mapping

    if args.schema:
        from rich.table import Table

        table = Table("key", "type", "default", "unit / range", "meaning")
        for row in schema_rows():
            table.add_row(*row)
        console.print(table)
        return 0
    cfg = _load_cfg(args)
    _print(args, to_mapping(cfg), f"[green]{args.config or DEFAULT_CONFIG}: valid[/]")
    return 0


# -- parser ------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used to document the CLI)."""
    p = argparse.ArgumentParser(
        prog="sea",
        description="sea-daemon: force control (TFOB-PD) of series elastic actuators over CAN.",
    )
    p.add_argument("--version", action="version", version=f"sea-daemon {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, fn: Any, help_: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=help_)
        sp.set_defaults(fn=fn)
        sp.add_argument("--config", help=f"config file (default {DEFAULT_CONFIG} if present)")
        return sp

    def client_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--socket", help="daemon API socket (default $XDG_RUNTIME_DIR/sea-daemon.sock)")
        sp.add_argument("--json", action="store_true", help="machine-readable output")

    sp = add("demo", cmd_demo, "run the 6 N m step with DFM and TFOB-PD on the simulator and compare")
    sp.add_argument("--out", default="runs/demo", help="where to write the plot and JSON")
    sp.add_argument("--json", action="store_true", help="print the results as JSON")
    sp.add_argument("--quick", action="store_true", help="shorter run (for tests)")

    sp = add("daemon", cmd_daemon, "run the control daemon")
    sp.add_argument("--interface", help="python-can interface (default from config)")
    sp.add_argument("--channel", help="CAN channel, e.g. can0 or vcan0")
    sp.add_argument("--sim", action="store_true", help="built-in simulated SEA in this process")
    sp.add_argument("--rate", type=float, help="loop rate [Hz] (overrides the config)")
    sp.add_argument("--socket", help="API socket path")
    sp.add_argument("--duration", type=float, help="stop after this many seconds")

    sp = add("sim", cmd_sim, "run the simulated SEA's boards on a CAN bus")
    sp.add_argument("--interface", default="socketcan", help="python-can interface")
    sp.add_argument("--channel", default="vcan0", help="CAN channel")
    sp.add_argument("--faults", help="fault plan (YAML list of timed fault events)")
    sp.add_argument("--duration", type=float, help="stop after this many seconds")

    sp = add("status", cmd_status, "show the daemon's status")
    client_args(sp)
    for name, op, help_ in (
        ("enable", "enable", "enable the actuator (drive enable handshake)"),
        ("disable", "disable", "zero torque and disable the drive"),
        ("estop", "estop", "emergency stop: latch a trip, disable, ESTOP on the bus"),
        ("clear", "clear", "clear a latched trip once its condition is gone"),
        ("stop", "stop_profile", "stop the running profile"),
    ):
        client_args(add(name, _simple(op), help_))
    sp = add("torque", cmd_torque, "hold a torque reference [N m] for --hold seconds, then zero")
    sp.add_argument("value", type=float, help="output torque [N m]")
    sp.add_argument("--hold", type=float, default=1.0, help="hold time [s] (default 1)")
    client_args(sp)
    sp = add("set", cmd_set, "change estimator, omega-q [Hz], kp or kd while running (bumpless)")
    sp.add_argument("what", choices=["estimator", "omega-q", "kp", "kd"])
    sp.add_argument("value")
    client_args(sp)
    sp = add("run", cmd_run, "run a torque profile (YAML) inside the daemon")
    sp.add_argument("profile", help="profile file, e.g. config/profiles/step6nm.yaml")
    sp.add_argument("--record", action="store_true", help="record the run")
    client_args(sp)
    sp = add("config", cmd_config, "validate a config file, or print the schema")
    sp.add_argument("--schema", action="store_true", help="print every key with its unit and range")
    sp.add_argument("--json", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of `sea`."""
    parser = build_parser()
    args = parser.parse_args(argv)
    quiet = args.command in ("demo", "status", "config") and not args.verbose
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else (logging.WARNING if quiet else logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        code: int = args.fn(args)
        return code
    except SeaError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", markup=True, highlight=False)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["ApiError", "main"]
