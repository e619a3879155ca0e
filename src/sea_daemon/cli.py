"""`sea`: one entry point with subcommands for the daemon, the simulator and their clients.

Exit codes: 0 ok, 1 failure, 2 usage, 65 bad data, 69 daemon/boards unavailable, 74 bus I/O,
78 bad config (sysexits). `--json` prints machine-readable output where a script would parse it.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sea_daemon import __version__, paths
from sea_daemon.errors import ApiError, SeaError
from sea_daemon.textout import LazyConsole

if TYPE_CHECKING:  # the config module (and YAML) only for the commands that read a config
    from sea_daemon.config import Config

console = LazyConsole(stderr=False)
err_console = LazyConsole(stderr=True)

#: The shipped config (package data), the default of every command that takes --config.
DEFAULT_CONFIG = paths.DEFAULT_CONFIG


def _load_cfg(args: argparse.Namespace, overrides: dict[str, Any] | None = None) -> Config:
    """--config, else the shipped config (wherever the command runs: no cwd-relative lookup)."""
    from sea_daemon.config import load_config  # 40 ms a client command does not pay

    return load_config(args.config or DEFAULT_CONFIG, overrides)


def _client(args: argparse.Namespace, timeout: float = 5.0) -> Any:
    from sea_daemon.client import Client

    tcp = getattr(args, "tcp", None)
    if tcp:
        return Client(tcp_port=tcp, timeout=timeout)  # the token from $SEA_API_TOKEN, never argv
    return Client(args.socket, timeout=timeout)


def _print(args: argparse.Namespace, result: Any, text: str | None = None) -> None:
    if getattr(args, "json", False):
        print(json.dumps(result, indent=2, default=str))
    else:
        console.print(text if text is not None else result)


# -- subcommands -----------------------------------------------------------------------------


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job on the built-in simulator: the 6 N m step with DFM vs TFOB-PD."""
    from sea_daemon.demo import run_demo

    out = Path(args.out) if args.out else paths.data_home() / "demo"
    return run_demo(args.config, out, args.json, quick=args.quick)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """The paper's experiments on the simulator: report + figures (+ JSON), as tools/reproduce_paper.py."""
    from sea_daemon.reproduce import main as reproduce_main

    argv = ["--out", args.out] + (["--quick"] if args.quick else [])
    argv += ["--json", args.json] if args.json else []
    return reproduce_main(argv + (["--config", args.config] if args.config else []))


def cmd_daemon(args: argparse.Namespace) -> int:
    """Run the daemon: on a named bus, or with the simulated SEA in-process (--sim)."""
    from sea_daemon.service.app import Daemon, run_daemon

    overrides: dict[str, Any] = {}
    if args.rate:
        overrides["loop.rate_hz"] = args.rate
    if args.calibration:
        overrides["calibration"] = args.calibration
    cfg = _load_cfg(args, overrides)
    # --sim: the simulated boards in a child process on a sea_pipe link (see service.app);
    # --sim-thread: in a thread of this process on the in-process loopback bus
    sim = args.sim or args.sim_thread
    interface = "loopback" if sim else (args.interface or cfg.bus.interface)
    channel = args.channel or (f"sea-sim-{__import__('os').getpid()}" if sim else cfg.bus.channel)
    # --socket, else $SEA_SOCKET (where every client looks), else api.socket_path, else the default
    socket_path = args.socket or os.environ.get("SEA_SOCKET") or None
    daemon = Daemon(cfg, interface, channel, sim=sim, sim_process=args.sim, socket_path=socket_path)
    daemon.force_calibration = args.force_calibration
    return run_daemon(daemon, args.duration)


def cmd_sim(args: argparse.Namespace) -> int:
    """Run the simulated SEA's boards on a named bus until SIGINT/SIGTERM."""
    import threading

    from sea_daemon.sim.runner import serve

    cfg = _load_cfg(args)
    stop = threading.Event()
    if args.duration:
        threading.Timer(args.duration, stop.set).start()
    code: int = serve(
        args.interface,
        args.channel,
        config=cfg,
        faults_path=args.faults,
        stop=stop,
        priority=args.priority,
        mlockall=args.mlockall,
        anticipate_s=args.anticipate_us * 1e-6,
    )
    return code


def cmd_status(args: argparse.Namespace) -> int:
    """Print the daemon's status."""
    with _client(args) as c:
        st = c.status()
    if args.json:
        _print(args, st)
        return 0
    from sea_daemon.protocol.messages import fault_text

    tel = st.get("telemetry", {})
    loop = st.get("loop", {})
    trip = st["trip"]
    fault = st.get("drive_fault") or 0
    drive = f"{st['drive_state']}" + (f", fault {fault_text(fault)}" if fault else "")
    console.print(
        f"lifecycle [bold]{st['lifecycle']}[/]  drive {drive}  "
        f"estimator {st['estimator']} (omega_Q {st['omega_q_hz']:.2f} Hz, Kp {st['kp']}, Kd {st['kd']})"
    )
    console.print("trip: " + (f"[bold red]{trip}[/] {st['trip_detail']}" if trip else "[green]none[/]"))
    lif = st.get("limits_in_force") or {}
    host = lif.get("host") or {}
    stalls = "stalls not measured"
    if host.get("probe_s"):
        stalls = f"worst host stall {host['stall_max_ms']:g} ms in {host['probe_s']:g} s"
    if lif.get("widened"):  # the simulator mode's timing limits (runtime.host); --json says why
        keys = ", ".join(f"{k.split('.')[-1]} {v['value']:g} {v['unit']}" for k, v in lif["widened"].items())
        console.print(f"limits: simulator mode, timing widened ({stalls}): {keys}", highlight=False)
    elif lif and not lif.get("real_time_capable", True):
        why = "; ".join(lif.get("not_real_time", []))
        console.print(f"limits: the config's; this host is not real-time capable ({why})", highlight=False)
    if tel:
        sensor = tel.get("tau_sensor")
        sensor_text = f"{sensor:+.3f}" if isinstance(sensor, int | float) else "absent"
        console.print(
            f"tau_ref {tel['tau_ref']:+.3f}  tau_hat {tel['tau_hat']:+.3f}  "
            f"DFM {tel['tau_dfm']:+.3f}  TFOB {tel['tau_tfob']:+.3f}  sensor {sensor_text}  N m"
        )
    if loop:
        lat = loop["lateness_us"]
        console.print(
            f"loop {st['rate_hz']:.0f} Hz: lateness p50 {lat['p50']:.0f} us p99 {lat['p99']:.0f} us, "
            f"overruns {loop['overruns']}, miss rate {loop['miss_rate']:.4%}"
        )
    procs = st.get("processes") or {}
    if procs:
        parts = []
        for name, proc in procs.items():
            alive = "alive" if proc.get("alive") else "gone"
            parts.append(f"{name} {proc.get('pid')} ({alive}, {(proc.get('rss_mib') or 0):.0f} MiB)")
        line = "processes: " + ", ".join(parts) + f"; ring drops {(st.get('ring') or {}).get('dropped', 0)}"
        lost = (st.get("service") or {}).get("lost")
        console.print(line + (f"; [bold red]service lost[/]: {lost}" if lost else ""))
    dirs = st.get("directories") or {}
    if dirs.get("recordings"):
        console.print(f"recordings: {dirs['recordings']}", highlight=False)
    return 0


def _simple(op: str) -> Any:
    def run(args: argparse.Namespace) -> int:
        with _client(args) as c:
            result = c.call(op)
        _print(args, {"result": result}, str(result))
        return 0

    run.__doc__ = f"Send {op} to the daemon."
    return run


def cmd_estop(args: argparse.Namespace) -> int:
    """E-stop: a datagram straight to the loop (queued behind no client and no service work),
    then the API's confirmation. Succeeds if either got through."""
    from sea_daemon.client import DaemonNotRunning
    from sea_daemon.service.sockpath import default_socket_path, send_estop_datagram

    direct = False
    if not getattr(args, "tcp", None):
        direct = send_estop_datagram(args.socket or os.environ.get("SEA_SOCKET") or default_socket_path())
    try:
        # the datagram got through: the API's word is only a confirmation, not worth a long wait
        with _client(args, timeout=1.0 if direct else 5.0) as c:
            result = c.call("estop")
    except (DaemonNotRunning, ApiError) as exc:
        if not direct:
            raise
        result = f"estop (sent to the loop directly; the API did not confirm: {exc})"
    _print(args, {"result": result, "direct": direct}, str(result))
    return 0


def cmd_enable(args: argparse.Namespace) -> int:
    """Enable the actuator and, unless --wait 0, return only once it is active (or say why not)."""
    with _client(args) as c:
        result = c.enable(wait=args.wait)
    if args.wait > 0:
        result = "active"
    _print(args, {"result": result}, str(result))
    return 0


def cmd_torque(args: argparse.Namespace) -> int:
    """Hold a torque reference for a time, then zero (a bad hold time refused before connecting)."""
    from sea_daemon.service import wire

    wire.check_args("set_torque", {"value": args.value, "hold": args.hold})
    with _client(args) as c:
        result = c.set_torque(args.value, args.hold)
    _print(args, {"result": result}, f"holding {args.value} N m for {args.hold} s")
    return 0


#: `sea set WHAT VALUE`: the API op it sends and the op's one argument.
SET_OPS = {
    "estimator": ("set_estimator", "estimator"),
    "omega-q": ("set_omega_q", "hz"),
    "kp": ("set_gains", "kp"),
    "kd": ("set_gains", "kd"),
}


def _set_request(what: str, text: str) -> tuple[str, dict[str, Any]]:
    """The request `sea set WHAT VALUE` sends, checked against the API's schema before anything
    connects: not a number or not an estimator is a usage error (exit 2), a number out of the
    schema's range bad input (exit 65); the daemon still narrows ranges to its config."""
    from sea_daemon.errors import UsageError
    from sea_daemon.service import wire

    op, name = SET_OPS[what]
    arg = wire.OPS[op][name]
    value: Any = text
    if arg.kind == "num":
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"sea set {what}: {text!r} is not a number") from None
    elif arg.choices and text not in arg.choices:
        raise UsageError(f"sea set {what}: {text!r} is not one of {', '.join(arg.choices)}")
    return op, wire.check_args(op, {name: value})


def cmd_set(args: argparse.Namespace) -> int:
    """Change the estimator, omega_Q or gains (bumpless); the value is checked before connecting."""
    op, request = _set_request(args.what, args.value)
    with _client(args) as c:
        result = c.call(op, **request)
    _print(args, {"result": result}, f"{args.what} = {args.value}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Run a profile inside the daemon, with live progress, optionally recorded."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from sea_daemon.profiles import profile_from_mapping

    source = paths.resolve_profile(args.profile)  # a file, or a shipped profile by name
    from sea_daemon.config import load_yaml

    profile = load_yaml(source)
    profile_from_mapping(profile, str(source))  # a bad file fails here, naming file and key
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:5.1f}/{task.total:.1f} s"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[live]}"),
    )
    bar_ = Progress(*columns, console=err_console.rich, transient=True, disable=args.json)
    with _client(args) as c, bar_ as bar:
        task: Any = None

        def progress(started: dict[str, Any], st: dict[str, Any]) -> None:
            nonlocal task
            duration = float(started["duration"])
            if task is None:
                task = bar.add_task(f"profile {started['name']}", total=duration, live="")
            prog = st.get("profile_progress")
            tel = st.get("telemetry") or {}
            live = (
                f"ref {tel.get('tau_ref', 0.0):+6.2f}  sensor {tel.get('tau_sensor') or 0.0:+6.2f}  "
                f"est {tel.get('tau_hat', 0.0):+6.2f} N m"
                + (f"  [red]trip {st['trip']}[/]" if st.get("trip") else "")
                + ("  [dim]recording[/]" if st.get("recording") else "")
            )
            bar.update(task, completed=duration * (prog if prog is not None else 1.0), live=live)

        out = c.run_profile_and_wait(profile, record=args.record, source=str(source), progress=progress)
    started, st, metrics = out["started"], out["status"], out["metrics"] or {}
    result = {
        "profile": started["name"],
        "trip": st["trip"],
        "how": metrics.get("how"),
        "metrics": metrics,
        "recording": started["recording"],
        "last_recording": st.get("last_recording") if started["recording"] else None,
    }
    text = f"profile {started['name']} {metrics.get('how', 'done')}; trip: {st['trip'] or 'none'}"
    if metrics.get("rmse_tracking") is not None:
        est = metrics.get("rmse_estimate", {}).get("tau_hat")
        text += f"; tracking RMSE {metrics['rmse_tracking']:.3f} N m, estimate RMSE {est or 0.0:.3f} N m"
        steady = [s for s in metrics.get("segments", []) if s.get("steady_state_error") is not None]
        if steady:
            text += "; steady-state error " + ", ".join(
                f"{s['level']:g} N m: {s['steady_state_error']:+.3f}" for s in steady
            )
    if started["recording"]:
        rec = st.get("last_recording") or {}
        text += f"\nrecorded in {started['recording']['directory']} ({rec.get('rows', '?')} rows, "
        text += f"{rec.get('lost', '?')} lost{', ' + rec['error'] if rec.get('error') else ''})"
    _print(args, result, text)
    return 1 if st["trip"] or metrics.get("how") not in (None, "finished") else 0


def _recording_dir(args: argparse.Namespace) -> Path:
    """Where `sea report` looks up a run name: the --config's recording directory if one is
    named, else the running daemon's (it reports it in status), else the default directory."""
    if args.config is None and not Path(args.run).exists():
        try:
            with _client(args, timeout=2.0) as c:
                reported = (c.status().get("directories") or {}).get("recordings")
            if reported:
                return Path(reported)
        except (SeaError, OSError) as exc:  # no daemon (DaemonNotRunning), or one that cannot answer
            logging.getLogger(__name__).debug("no daemon to ask for its recording directory: %s", exc)
    return paths.runs_dir(_load_cfg(args).recording.directory)


def cmd_report(args: argparse.Namespace) -> int:
    """Metrics and PNG plots of a recorded run (a folder, a name under the recording dir, latest)."""
    from sea_daemon.report import print_report, report

    out = Path(args.out) if args.out else None
    result = report(args.run, _recording_dir(args), out, not args.no_plots)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print_report(result, console.rich)
        for path in result.get("plots", []):
            console.print(f"wrote {path}")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    """Start or stop recording every cycle (and the raw CAN traffic) in the daemon."""
    with _client(args) as c:
        if args.action == "start":
            result = c.record_start(args.name)
            text = f"recording to {result['directory']}"
        else:
            result = c.record_stop()
            text = f"stopped: {result['rows']} rows, {result['lost']} lost, "
            text += f"{result['can_frames']} CAN frames in {result['directory']}"
            if result.get("error"):
                text += f" [red]{result['error']}[/]"
    _print(args, result, text)
    return 1 if result.get("error") else 0


def cmd_monitor(args: argparse.Namespace) -> int:
    """The live dashboard: state, torques, plots, loop health; keys for e-stop, clear, enable."""
    import os

    from sea_daemon.monitor.app import run_monitor
    from sea_daemon.service.sockpath import default_socket_path

    if not (0.5 <= args.rate <= 60.0 and 1.0 <= args.telemetry_rate <= 1000.0):
        err_console.print("[bold red]error:[/] --rate must be in 0.5..60 Hz, --telemetry-rate in 1..1000 Hz")
        return 2
    path = args.socket or os.environ.get("SEA_SOCKET") or default_socket_path()
    code: int = run_monitor(path, rate_hz=args.rate, telemetry_hz=args.telemetry_rate)
    return code


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Identify the actuator on the torque-sensor bench (or the simulator); write its calibration."""
    from sea_daemon.calibration.command import run_command

    return run_command(args)


def cmd_config(args: argparse.Namespace) -> int:
    """Validate a config file and print it (or the documented schema)."""
    from sea_daemon.config import schema_entries, schema_rows, to_mapping

    if args.paths:
        cfg = _load_cfg(args)
        where = {
            **paths.shipped_files(),
            "recordings": str(paths.runs_dir(cfg.recording.directory)),
            "calibrations": str(paths.calibration_dir()),
        }
        _print(args, where, "\n".join(f"{k:<18} {v}" for k, v in where.items()))
        return 0
    if args.schema:
        if args.json:
            print(json.dumps(schema_entries(), indent=1, default=str))
        elif not console.is_terminal:
            # piped: one full, tab-separated row per key (a table would cut them at 80 columns)
            for row in schema_rows():
                print("\t".join(row))
        else:
            from rich.table import Table

            table = Table("key", "type", "default", "unit / range", "meaning")
            table.columns[0].no_wrap = True  # a key is what one copies: never folded or cut
            for row in schema_rows():
                table.add_row(*row)
            console.print(table)
        return 0
    cfg = _load_cfg(args)
    _print(args, to_mapping(cfg), f"[green]{args.config or DEFAULT_CONFIG}: valid[/]")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmark suite (issue 10): every figure beside its same-run baseline."""
    from sea_daemon.bench.suite import run_from_args

    return run_from_args(args, "sea bench" + (" --quick" if args.quick else " --tiny" if args.tiny else ""))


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
        sp.add_argument("--config", help="config file (default: the shipped one, see `sea config --paths`)")
        return sp

    def client_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--socket", help="daemon API socket (default $SEA_SOCKET, else $XDG_RUNTIME_DIR/sea-daemon.sock)"
        )
        sp.add_argument(
            "--tcp", type=int, metavar="PORT", help="loopback TCP port instead (token from $SEA_API_TOKEN)"
        )
        sp.add_argument("--json", action="store_true", help="machine-readable output (errors too)")

    sp = add("demo", cmd_demo, "run the 6 N m step with DFM and TFOB-PD on the simulator and compare")
    sp.add_argument("--out", help="where to write the plot and JSON (default $XDG_DATA_HOME/sea-daemon/demo)")
    sp.add_argument("--json", action="store_true", help="print the results as JSON")
    sp.add_argument("--quick", action="store_true", help="shorter run (for tests)")

    sp = add("reproduce", cmd_reproduce, "reproduce the paper's experiments on the simulator (report + PNGs)")
    sp.add_argument("--out", default="docs/reproduce", help="report directory")
    sp.add_argument("--json", default=None, help="also write the numbers as JSON to this path")
    sp.add_argument("--quick", action="store_true", help="short runs (under 2 minutes)")

    sp = add("daemon", cmd_daemon, "run the control daemon")
    sp.add_argument("--interface", help="python-can interface (default from config)")
    sp.add_argument("--channel", help="CAN channel, e.g. can0 or vcan0")
    sp.add_argument(
        "--sim", action="store_true", help="built-in simulated SEA (a child process on a sea_pipe link)"
    )
    sp.add_argument(
        "--sim-thread", action="store_true", help="built-in simulated SEA in a thread of this process"
    )
    sp.add_argument("--rate", type=float, help="loop rate [Hz] (overrides the config)")
    sp.add_argument("--socket", help="API socket path (default $SEA_SOCKET, else api.socket_path)")
    sp.add_argument("--duration", type=float, help="stop after this many seconds")
    sp.add_argument("--calibration", help="calibration file to load (overrides the config's `calibration`)")
    sp.add_argument(
        "--force-calibration", action="store_true", help="use a foreign or stale calibration anyway (warns)"
    )

    sp = add("sim", cmd_sim, "run the simulated SEA's boards on a CAN bus")
    sp.add_argument("--interface", default="socketcan", help="python-can interface")
    sp.add_argument("--channel", default="vcan0", help="CAN channel")
    sp.add_argument("--faults", help="fault plan (YAML list of timed fault events)")
    sp.add_argument("--duration", type=float, help="stop after this many seconds")
    sp.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority of the boards (0: normal)")
    sp.add_argument("--mlockall", action="store_true", help="lock the simulator's memory")
    sp.add_argument(
        "--anticipate-us",
        type=float,
        default=0.0,
        help="be awake this long before the host's next frame is due, polling (0: sleep until it comes)",
    )

    sp = add("status", cmd_status, "show the daemon's status")
    client_args(sp)
    for name, op, help_ in (
        ("disable", "disable", "zero torque and disable the drive"),
        ("clear", "clear", "clear a latched trip once its condition is gone"),
        ("stop", "stop_profile", "stop the running profile"),
    ):
        client_args(add(name, _simple(op), help_))
    client_args(add("estop", cmd_estop, "emergency stop: latch a trip, disable, ESTOP on the bus"))
    sp = add("enable", cmd_enable, "enable the actuator (drive enable handshake) and wait until active")
    sp.add_argument(
        "--wait", type=float, default=2.0, help="seconds to wait for the handshake (0: do not wait)"
    )
    client_args(sp)
    sp = add("torque", cmd_torque, "hold a torque reference [N m] for --hold seconds, then zero")
    sp.add_argument("value", type=float, help="output torque [N m]")
    sp.add_argument("--hold", type=float, default=1.0, help="hold time [s] (default 1)")
    client_args(sp)
    from sea_daemon.service.wire import OPS  # light: the schema the client checks requests with

    estimators = ", ".join(OPS["set_estimator"]["estimator"].choices)
    sp = add(
        "set",
        cmd_set,
        f"change the estimator ({estimators}), omega-q [Hz], kp or kd while running (bumpless)",
    )
    sp.add_argument("what", choices=list(SET_OPS), help="what to change")
    sp.add_argument(
        "value",
        help=f"estimator: one of {estimators}; omega-q: Q-filter bandwidth [Hz]; "
        "kp: proportional gain [N m/N m]; kd: derivative gain [s]",
    )
    client_args(sp)
    sp = add("run", cmd_run, "run a torque profile (YAML) inside the daemon, sample-exact at the loop rate")
    sp.add_argument(
        "profile", help="profile file, or a shipped profile's name: step6nm, sine3nm, chirp_frf, measstep"
    )
    sp.add_argument("--record", action="store_true", help="record the run (then: sea report latest)")
    client_args(sp)
    sp = add("record", cmd_record, "start or stop a full-rate recording (telemetry.csv, meta.json, can.log)")
    sp.add_argument("action", choices=["start", "stop"], help="start a recording, or stop the one running")
    sp.add_argument(
        "name", nargs="?", help="start: the run folder under recording.directory (default run-TIME)"
    )
    client_args(sp)
    sp = add("report", cmd_report, "RMSE, step metrics, Bode (chirp) and PNG plots of a recorded run")
    sp.add_argument("run", help="run folder, a run name under recording.directory, or 'latest'")
    sp.add_argument("--out", help="where to write the plots and report.json (default: the run folder)")
    sp.add_argument("--no-plots", action="store_true", help="metrics only")
    sp.add_argument("--json", action="store_true", help="print the metrics as JSON")
    sp.add_argument("--socket", help="daemon to ask for its recording directory (default $SEA_SOCKET)")
    sp = add("monitor", cmd_monitor, "live dashboard of the running daemon (keys: space e-stop, q quit)")
    sp.add_argument("--socket", help="daemon API socket (default $XDG_RUNTIME_DIR/sea-daemon.sock)")
    sp.add_argument("--rate", type=float, default=10.0, help="screen refresh rate [Hz] (default 10)")
    sp.add_argument(
        "--telemetry-rate", type=float, default=50.0, help="telemetry rate for the plots [Hz] (default 50)"
    )
    sp = add("config", cmd_config, "validate a config file, or print the schema")
    sp.add_argument("--schema", action="store_true", help="print every key with its unit and range")
    sp.add_argument(
        "--paths", action="store_true", help="print where the shipped configs, profiles, unit and data are"
    )
    sp.add_argument(
        "--json", action="store_true", help="print the config (or --schema, --paths) as JSON, errors too"
    )
    sp = add("calibrate", cmd_calibrate, "identify K_s, J_m, B_m, DFM offset, omega_Q; write the calibration")
    sp.add_argument(
        "--sim",
        action="store_true",
        help="on the simulated SEA (default --config: the shipped sim-miscalibrated.yaml, K_s +10 %%)",
    )
    sp.add_argument("--interface", help="python-can interface of a real bus (default from config)")
    sp.add_argument("--channel", help="CAN channel of a real bus, e.g. can0")
    sp.add_argument("--socket", help="API socket while calibrating on a real bus")
    sp.add_argument("--out", help="output directory (default $XDG_DATA_HOME/sea-daemon/calibration)")
    sp.add_argument("--force", action="store_true", help="overwrite a calibration that git tracks")
    sp.add_argument("--torque", type=float, help="ramp amplitude [N m] (default min(6, limits))")
    sp.add_argument("--quick", action="store_true", help="half the motion: one ramp cycle, no validation")
    sp.add_argument("--faults", help="--sim only: fault plan (YAML) injected into the simulator")
    sp.add_argument("--json", action="store_true", help="print the identified values as JSON")
    sp = add("bench", cmd_bench, "run the benchmark suite and print the performance table")
    from sea_daemon.bench.options import add_arguments as add_bench_arguments

    add_bench_arguments(sp)
    return p


#: API error codes that mean "your input was bad" (EX_DATAERR) rather than "refused now" (1).
_BAD_INPUT = {"bad_args", "out_of_range", "bad_profile", "bad_json", "bad_request", "unknown_op", "too_large"}


def _exit_code(exc: SeaError) -> int:
    if isinstance(exc, ApiError) and exc.code in _BAD_INPUT:
        return 65
    return exc.exit_code


def _single_threaded_blas() -> None:
    """One BLAS thread unless the user chose otherwise, set before numpy is first imported.

    OpenBLAS keeps its worker threads spinning after each call: the simulator's small matrix
    exponentials made an idle `sea sim` burn about one CPU (108 % against 16 % with one thread,
    measured), which an in-process simulator takes from the control loop. Nothing here gains
    from BLAS threads (4x4 matrices)."""
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def main(argv: list[str] | None = None) -> int:
    """Entry point of `sea`."""
    _single_threaded_blas()
    parser = build_parser()
    args = parser.parse_args(argv)
    quiet_commands = ("demo", "status", "config", "monitor", "report", "run", "calibrate")
    quiet = args.command in quiet_commands and not args.verbose
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else (logging.WARNING if quiet else logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        code: int = args.fn(args)
        return code
    except SeaError as exc:
        code = _exit_code(exc)
        if getattr(args, "json", False):
            err = {"code": getattr(exc, "code", type(exc).__name__), "message": str(exc), "exit_code": code}
            print(json.dumps({"error": err}))
        from rich.markup import escape

        # the message as one line a script can grep (no wrap at 80 columns when piped), and
        # its brackets (ranges, file names) printed, not read as markup
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        return code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["ApiError", "main"]
