"""Configuration schema and loader: frozen dataclasses are the schema, YAML is the file format.

Every field carries its unit, range and a one-line doc in its metadata; `load_config` walks the
YAML against the dataclasses and collects *every* problem (unknown keys with a "did you mean",
wrong types, out-of-range values) before raising one `ConfigError` naming file and key.
Quantities are SI; a name says which side of the gear it lives on (`_motor` = before the gear,
everything else output side).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import yaml

from sea_daemon import bounds
from sea_daemon.errors import ConfigError

T = TypeVar("T")


def spec(
    default: Any,
    doc: str,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
) -> Any:
    """Declare a config field with its default, documentation, unit and inclusive range."""
    meta = {"doc": doc, "unit": unit, "lo": lo, "hi": hi}
    if isinstance(default, list | dict):
        frozen = tuple(default) if isinstance(default, list) else default
        return field(default_factory=lambda: frozen, metadata=meta)
    return field(default=default, metadata=meta)


def section(cls: type[T], doc: str) -> Any:
    """Declare a nested config section whose defaults are the section's own defaults."""
    return field(default_factory=cls, metadata={"doc": doc, "unit": "", "lo": None, "hi": None})


@dataclass(frozen=True, slots=True)
class NodeIds:
    """CAN node ids (low 4 bits of every frame id, see firmware_protocol/PROTOCOL.md)."""

    host: int = spec(1, "node id of the control host", lo=1, hi=15)
    drive: int = spec(2, "node id of the motor drive", lo=1, hi=15)
    spring: int = spec(3, "node id of the spring encoder board", lo=1, hi=15)
    tsensor: int = spec(4, "node id of the bench torque sensor board", lo=1, hi=15)


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Which CAN bus to open and how."""

    interface: str = spec("virtual", "python-can interface name (socketcan, virtual, pcan, ...)")
    channel: str = spec("sea0", "python-can channel (can0, vcan0, or a virtual bus name)")
    bitrate: int = spec(1_000_000, "nominal bitrate", "bit/s", lo=10_000, hi=1_000_000)
    node_ids: NodeIds = section(NodeIds, "node ids of the boards")
    receive_buffer_bytes: int = spec(
        1_048_576, "SocketCAN SO_RCVBUF request (avoids drops under bursts)", "B", lo=0
    )


@dataclass(frozen=True, slots=True)
class ActuatorConfig:
    """Nominal actuator parameters the controller uses (the paper's Table for the cPEA)."""

    id: str = spec("cpea-sim-01", "actuator identity; a calibration must name the same id")
    motor_inertia_motor: float = spec(6.25e-5, "J_m: rotor inertia, motor side", "kg m^2", lo=1e-9, hi=1.0)
    motor_damping_motor: float = spec(
        1.023e-4, "B_m: motor viscous damping, motor side", "N m s/rad", lo=0.0, hi=1.0
    )
    gear_ratio: float = spec(100.0, "N: motor turns per output turn", "", lo=1.0, hi=10_000.0)
    spring_stiffness: float = spec(4950.0, "K_s: spring stiffness", "N m/rad", lo=1.0, hi=1e6)
    load_inertia: float = spec(0.216, "J_l: load inertia (free-load bench)", "kg m^2", lo=0.0)
    load_damping: float = spec(5e-4, "B_l: load damping", "N m s/rad", lo=0.0)
    motor_encoder_counts_per_turn: int = spec(
        2000, "motor encoder counts per motor turn (before the gear)", "counts", lo=1, hi=2**24
    )
    spring_encoder_bits: int = spec(19, "spring encoder resolution", "bit", lo=8, hi=24)
    torque_constant_motor: float = spec(
        0.0955, "k_t: motor torque per phase current", "N m/A", lo=1e-4, hi=100.0
    )


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """Real-time set-up of the loop thread; each step is tried and reported at start."""

    sched_fifo_priority: int = spec(80, "SCHED_FIFO priority, 0 keeps SCHED_OTHER", lo=0, hi=99)
    cpu_affinity: tuple[int, ...] = spec([], "CPUs the loop thread may run on; empty: any")
    mlockall: bool = spec(True, "lock the process's memory (no page faults in the loop)")
    timer_slack_ns: int = spec(1, "prctl PR_SET_TIMERSLACK for the loop thread", "ns", lo=1)
    spin_us: float = spec(200.0, "sleep to this long before the deadline, then spin", "us", lo=0.0, hi=5000.0)
    gc_freeze: bool = spec(True, "gc.freeze() at start and gc disabled inside the loop")
    cpu_dma_latency_us: int = spec(
        0,
        "PM QoS request held on /dev/cpu_dma_latency while the loop runs: idle CPUs take no idle "
        "state slower to leave than this (0, cyclictest's default: they poll, never halt); -1: off",
        "us",
        lo=-1,
        hi=100_000,
    )
    idle_poll: Literal["auto", "on", "off"] = spec(
        "auto",
        "a SCHED_IDLE busy loop on the loop's CPU, so that CPU never halts between cycles "
        "(a halted vCPU hands its core to the host's other guests and the next cycle finds cold "
        "caches); auto: on when the CPU-latency request is 0 but the kernel has no cpuidle "
        "driver to honour it (these VMs)",
    )
    stall_probe_s: float = spec(
        1.0,
        "measure the host's stalls this long at start (a pinned probe per CPU, beside the law's "
        "design): reported, and the simulator mode's timing limits follow them; 0: not measured",
        "s",
        lo=0.0,
        hi=60.0,
    )


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """Control loop timing."""

    rate_hz: float = spec(1000.0, "control rate", "Hz", lo=10.0, hi=5000.0)
    realtime: RealtimeConfig = section(RealtimeConfig, "real-time set-up")
    telemetry_ring: int = spec(
        65_536, "cycles kept for subscribers and the recorder", "cycles", lo=1024, hi=2**22
    )
    read_ahead: bool = spec(
        True, "drain and decode the bus as the spin phase starts, before each deadline (runtime/loop.py)"
    )
    process: bool = spec(
        True,
        "run the loop in a process of its own (no client can stall it); false: a thread of the "
        "service process (tests)",
    )
    service_timeout_s: float = spec(
        2.0, "the loop acts on service loss after this long without a word from it", "s", lo=0.2, hi=60.0
    )
    on_service_loss: Literal["disable", "finish"] = spec(
        "disable",
        "when the service process dies or stalls: disable at once, or let a running profile and "
        "a torque hold run to their end, then disable",
    )


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """Force estimator and controller settings (runtime-changeable within limits)."""

    estimator: Literal["dfm", "tfob", "kalman"] = spec("tfob", "feedback estimator")
    omega_q_hz: float = spec(5.0, "Q-filter bandwidth of mDOB/TFOB", "Hz", *bounds.OMEGA_Q_HZ)
    q_discretization: Literal["tustin", "zoh"] = spec("tustin", "discretization of Q(s)")
    kp: float = spec(1.0, "proportional gain of C_f", "", *bounds.KP)
    kd: float = spec(0.014, "derivative gain of C_f", "s", *bounds.KD)
    ki: float = spec(0.0, "integral gain (0: none)", "1/s", lo=0.0, hi=1000.0)
    derivative_filter_hz: float = spec(
        0.0, "first-order filter on the D term (0: none)", "Hz", lo=0.0, hi=2000.0
    )
    feedforward: bool = spec(True, "feed the reference forward: tau_m = tau_ref + C_f e")
    velocity_filter_hz: float = spec(
        100.0,
        "low-pass F on the motor velocity, matched in the TFOB's torque and DFM paths (0: none)",
        "Hz",
        lo=0.0,
        hi=2000.0,
    )
    dfm_offset: float = spec(0.0, "DFM offset subtracted (from calibration)", "N m")
    kalman_offset_rate: float = spec(
        20.0, "Kalman: random-walk intensity of the DFM offset state", "N m/s^0.5", lo=0.0
    )
    kalman_process_torque: float = spec(
        50.0, "Kalman: random-walk intensity of the transmission torque", "N m/s^0.5", lo=0.0
    )


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    """Safety limits; the API can lower but never raise these. Every one is bounded: the upper
    bounds lie far beyond any series elastic actuator, so a typo (1e6) is refused, not obeyed."""

    torque_max: float = spec(20.0, "output-side motor torque command saturation", "N m", lo=0.0, hi=1000.0)
    torque_slew: float = spec(4000.0, "command slew-rate limit", "N m/s", lo=0.0, hi=1e6)
    # the spring encoder reads +-pi rad (sea.dbc SPRING_FB.Deflection)
    deflection_max: float = spec(0.006, "spring deflection trip", "rad", lo=0.0, hi=math.pi)
    motor_velocity_max_motor: float = spec(600.0, "motor velocity trip, motor side", "rad/s", lo=0.0, hi=1e5)
    output_position_min: float = spec(-3.2, "output position window, low", "rad", lo=-1000.0, hi=1000.0)
    output_position_max: float = spec(3.2, "output position window, high", "rad", lo=-1000.0, hi=1000.0)
    drive_current_max: float = spec(20.0, "drive phase current trip", "A", lo=0.0, hi=1000.0)
    sample_age_max: float = spec(0.005, "oldest acceptable sensor sample", "s", lo=0.0, hi=10.0)
    stuck_counter_cycles: int = spec(
        5, "cycles a sequence counter may repeat before a trip", "cycles", lo=1, hi=1_000_000
    )
    sensor_disagreement_max: float = spec(
        4.0, "|estimate - torque sensor| trip (when the sensor is present)", "N m", lo=0.0, hi=1000.0
    )
    overrun_consecutive_max: int = spec(
        20, "consecutive overruns before a trip", "cycles", lo=1, hi=1_000_000
    )
    command_hold_max: float = spec(
        600.0, "longest hold time a torque command may ask", "s", lo=0, hi=86_400.0
    )
    sim_timing: Literal["widen", "strict"] = spec(
        "widen",
        "with the built-in simulator (--sim, --sim-thread), whose boards share this host's stalls: "
        "widen: sample_age_max, stuck_counter_cycles, overrun_consecutive_max and drive.watchdog_ms "
        "rise to cover the host's stalls (measured at start, runtime/host.py; up to 250 ms); "
        "strict: the config's own. Never the physical limits, never on a real bus",
    )


@dataclass(frozen=True, slots=True)
class DriveConfig:
    """How the host commands the drive."""

    watchdog_ms: int = spec(20, "command watchdog the drive enforces", "ms", lo=1, hi=255)
    mode: Literal["torque", "current"] = spec("torque", "command the drive in torque or current")
    enable_timeout: float = spec(0.2, "time allowed for the enable handshake", "s", lo=0.001, hi=10.0)
    safe_state: Literal["disable", "damping"] = spec(
        "disable", "what a trip does: zero torque and disable, or damp the motor"
    )
    damping_gain: float = spec(
        2.0, "damping safe state: tau_m = -gain * omega_m (output side)", "N m s/rad", lo=0.0, hi=1000.0
    )


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The simulated SEA: true parameters, error sources and the bench; every default documented."""

    seed: int = spec(1, "random seed: same seed, same run")
    load: Literal["fixed", "free"] = spec("fixed", "output fixed through the torque sensor, or free")
    physics_rate_hz: float = spec(20_000.0, "physics integration rate", "Hz", lo=10_000.0, hi=1_000_000.0)
    motor_inertia_motor: float = spec(6.25e-5, "true J_m, motor side", "kg m^2", lo=1e-9)
    motor_damping_motor: float = spec(1.023e-4, "true B_m, motor side", "N m s/rad", lo=0.0)
    gear_ratio: float = spec(100.0, "true gear ratio", "", lo=1.0)
    spring_stiffness: float = spec(4950.0, "true K_s", "N m/rad", lo=1.0)
    load_inertia: float = spec(0.216, "true J_l (free load)", "kg m^2", lo=1e-6)
    load_damping: float = spec(5e-4, "true B_l (free load)", "N m s/rad", lo=0.0)
    motor_encoder_counts_per_turn: int = spec(2000, "motor encoder counts per motor turn", lo=1)
    spring_encoder_bits: int = spec(19, "spring encoder bits per turn", "bit", lo=8, hi=24)
    spring_noise_std: float = spec(0.0, "Gaussian noise on the spring angle", "rad", lo=0.0)
    mech_offset: float = spec(
        1.0, "deformation-measurement error that flips with the force direction", "N m", lo=0.0
    )
    mech_offset_width: float = spec(
        0.3, "torque over which that offset changes sign (tanh width)", "N m", lo=1e-6
    )
    backlash: float = spec(0.0, "gear backlash (dead band), output side", "rad", lo=0.0)
    coulomb_friction_motor: float = spec(0.0, "Coulomb friction, motor side", "N m", lo=0.0)
    tsensor_noise_std: float = spec(0.02, "torque sensor noise", "N m", lo=0.0)
    tsensor_offset: float = spec(0.0, "torque sensor offset", "N m")
    drive_current_max: float = spec(25.0, "drive's own current limit", "A", lo=0.0)
    torque_constant_motor: float = spec(0.0955, "true k_t", "N m/A", lo=1e-4)
    bus_voltage: float = spec(48.0, "reported bus voltage", "V", lo=0.0)
    serial: int = spec(1, "board serial number reported in VERSION", lo=0, hi=65535)


@dataclass(frozen=True, slots=True)
class ApiConfig:
    """The daemon's local API."""

    socket_path: str = spec("", "Unix socket path; empty: $XDG_RUNTIME_DIR/sea-daemon.sock")
    group: str = spec("", "extra group allowed to connect (peer credentials); empty: none")
    tcp_port: int = spec(0, "loopback TCP port with token auth; 0: no TCP", lo=0, hi=65535)
    token: str = spec("", "token required on TCP")
    telemetry_max_hz: float = spec(1000.0, "highest telemetry rate a client may ask", "Hz", lo=1)
    max_clients: int = spec(64, "concurrent clients", lo=1, hi=1024)
    max_clients_per_uid: int = spec(16, "concurrent clients of one user id", lo=1, hi=1024)
    loop_guard_us: float = spec(
        200.0,
        "the server starts a request, a flush or a telemetry batch only this long or longer "
        "before the loop wakes, else waits for the cycle to end (the GIL); 0: never waits",
        "us",
        lo=0,
        hi=2000,
    )


@dataclass(frozen=True, slots=True)
class RecordingConfig:
    """Where and how runs are recorded."""

    directory: str = spec(
        "",
        "recording directory, absolute once the daemon starts (a relative one from its working "
        "directory); empty: $XDG_DATA_HOME/sea-daemon/runs. The API cannot write elsewhere",
    )
    buffer_cycles: int = spec(200_000, "bounded buffer between loop and writer", "cycles", lo=1000)
    can_log_format: Literal["blf", "asc", "log", "none"] = spec(
        "log", "raw CAN log format (python-can writers); none: off"
    )


@dataclass(frozen=True, slots=True)
class Config:
    """The whole daemon configuration."""

    actuator: ActuatorConfig = section(ActuatorConfig, "nominal actuator parameters")
    bus: BusConfig = section(BusConfig, "CAN bus")
    loop: LoopConfig = section(LoopConfig, "control loop")
    control: ControlConfig = section(ControlConfig, "estimator and controller")
    limits: LimitsConfig = section(LimitsConfig, "safety limits")
    drive: DriveConfig = section(DriveConfig, "drive commanding")
    sim: SimConfig = section(SimConfig, "simulated SEA")
    api: ApiConfig = section(ApiConfig, "local API")
    recording: RecordingConfig = section(RecordingConfig, "recording")
    calibration: str = spec("", "calibration file to load at start; empty: none")


# ---------------------------------------------------------------------------------------------
# Loading


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin is tuple:
        return f"list of {_type_name(get_args(tp)[0])}"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, key: str, meta: Mapping[str, Any], problems: list[str]) -> Any:
    """Convert one YAML value to the field's type, appending a problem instead of raising."""
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            problems.append(f"{key}: expected a mapping (section), got {type(value).__name__}")
            return tp()
        return _build(tp, value, key, problems)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            hint = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1)
            did = f" (did you mean {hint[0]!r}?)" if hint else ""
            problems.append(f"{key}: {value!r} is not one of {_type_name(tp)}{did}")
            return choices[0]
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            problems.append(f"{key}: expected a list, got {type(value).__name__}")
            return ()
        item_tp = get_args(tp)[0]
        return tuple(_convert(v, item_tp, f"{key}[{i}]", meta, problems) for i, v in enumerate(value))
    if origin in (types.UnionType, typing.Union):
        raise TypeError(f"unsupported union in config schema at {key}")
    if tp is bool:
        if not isinstance(value, bool):
            problems.append(f"{key}: expected true/false, got {value!r}")
            return False
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            problems.append(f"{key}: expected an integer, got {value!r}")
            return 0
        return _check_range(value, key, meta, problems)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"{key}: expected a number, got {value!r}")
            return 0.0
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range (YAML allows any length)
            number = math.inf
        if not math.isfinite(number):
            problems.append(f"{key}: expected a finite number, got {_short(value)}")
            return 0.0
        _check_range(value, key, meta, problems)  # the value as written, in the problem line
        return number
    if tp is str:
        if not isinstance(value, str):
            problems.append(f"{key}: expected a string, got {value!r}")
            return ""
        return value
    raise TypeError(f"unsupported type {tp!r} in config schema at {key}")


def _short(value: Any, limit: int = 40) -> str:
    """repr of a value for a problem line, cut to `limit` characters (YAML numbers can be huge)."""
    try:
        text = repr(value)
    except ValueError:  # an int over sys.get_int_max_str_digits
        return f"<{type(value).__name__} too large to print>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_range(value: float, key: str, meta: Mapping[str, Any], problems: list[str]) -> float:
    lo, hi, unit = meta.get("lo"), meta.get("hi"), meta.get("unit", "")
    unit_s = f" {unit}" if unit else ""
    if lo is not None and value < lo:
        problems.append(f"{key}: {value}{unit_s} is below the minimum {lo}{unit_s}")
    if hi is not None and value > hi:
        problems.append(f"{key}: {value}{unit_s} is above the maximum {hi}{unit_s}")
    return value


def _build(cls: type[T], data: Mapping[str, Any], prefix: str, problems: list[str]) -> T:
    """Build dataclass `cls` from a mapping, collecting problems; unknown keys get a suggestion."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for raw_key, value in data.items():
        key = str(raw_key)
        path = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            hint = difflib.get_close_matches(key, list(fields), n=1, cutoff=0.6)
            did = f" (did you mean {hint[0]!r}?)" if hint else ""
            problems.append(f"{path}: unknown key{did}")
            continue
        kwargs[key] = _convert(value, hints[key], path, fields[key].metadata, problems)
    return cls(**kwargs)


def config_from_mapping(data: Mapping[str, Any] | None, source: str = "") -> Config:
    """Validate a parsed mapping into a `Config`, raising one ConfigError listing every problem."""
    problems: list[str] = []
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError([f"top level must be a mapping, got {type(data).__name__}"], source)
    cfg = _build(Config, data, "", problems)
    problems.extend(_cross_checks(cfg))
    if problems:
        raise ConfigError(problems, source)
    return cfg


def _cross_checks(cfg: Config) -> list[str]:
    """Checks that involve more than one field."""
    problems = []
    if cfg.limits.output_position_min >= cfg.limits.output_position_max:
        problems.append("limits.output_position_min must be below limits.output_position_max")
    ids = dataclasses.astuple(cfg.bus.node_ids)
    if len(set(ids)) != len(ids):
        problems.append(f"bus.node_ids: node ids must be distinct, got {ids}")
    if cfg.loop.rate_hz <= 0.0:  # already reported as a field problem; the checks below divide by it
        return problems
    watchdog_s = cfg.drive.watchdog_ms / 1000.0
    if watchdog_s < 2.0 / cfg.loop.rate_hz:
        problems.append(f"drive.watchdog_ms: {cfg.drive.watchdog_ms} ms is shorter than two control periods")
    period = 1.0 / cfg.loop.rate_hz
    if cfg.limits.sample_age_max < 2.0 * period:
        # a sample answers the previous cycle's SYNC: its normal age at a deadline is one period
        problems.append(
            f"limits.sample_age_max: {cfg.limits.sample_age_max * 1e3:g} ms is shorter than two control "
            f"periods at {cfg.loop.rate_hz:g} Hz ({2e3 * period:g} ms): every sample would trip SAMPLE_STALE"
        )
    nyquist = cfg.loop.rate_hz / 2.0
    if cfg.control.omega_q_hz >= nyquist:
        problems.append(f"control.omega_q_hz must be below the Nyquist rate {nyquist} Hz")
    return problems


#: Deepest [ ] / { } nesting a YAML file may have (PyYAML's cost grows with depth x tokens).
MAX_YAML_FLOW_DEPTH = 64
_FLOW = re.compile(r"[\[\]{}]")


def _flow_depth(text: str) -> int:
    """Deepest flow-collection nesting in `text`, counting brackets inside strings too (an
    upper bound: only a pathological file comes near the limit)."""
    depth = deepest = 0
    for m in _FLOW.finditer(text):
        if m.group() in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif depth:
            depth -= 1
    return deepest


class NumberSafeLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that also reads `1e6`, `2.5E-3` or `1e+6` as floats (YAML 1.2 does;
    PyYAML's YAML 1.1 resolver wants a dot and a signed exponent and made `1e6` a string)."""


NumberSafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file with a safe loader only (plain data; `1e6` is a float), turning read and
    parse errors into ConfigError."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([f"cannot read: {exc.strerror or exc}"], str(p)) from exc
    except UnicodeDecodeError as exc:
        raise ConfigError([f"not UTF-8 text: {exc}"], str(p)) from exc
    depth = _flow_depth(text)
    if depth > MAX_YAML_FLOW_DEPTH:
        # PyYAML's scanner is quadratic in the flow nesting: 1 kB of '[' took 0.2 s, 4 kB
        # seconds (found by fuzzing); no config or profile nests like that
        problem = f"not valid YAML: [ / {{ nested {depth} deep (at most {MAX_YAML_FLOW_DEPTH})"
        raise ConfigError([problem], str(p))
    try:
        return yaml.load(text, Loader=NumberSafeLoader)  # a SafeLoader subclass: plain data only
    except yaml.YAMLError as exc:
        raise ConfigError([f"not valid YAML: {exc}"], str(p)) from exc
    except Exception as exc:
        # PyYAML's constructors raise plain built-in errors too (found by fuzzing): ValueError
        # for a date like 2001-02-30 or an integer over Python's digit limit, IndexError for
        # `!!int ""`, AttributeError for `!!timestamp x`, RecursionError for deep nesting.
        # safe_load only builds plain data, so any of them means "not a valid document".
        raise ConfigError([f"not valid YAML: {type(exc).__name__}: {exc}"], str(p)) from exc


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """Load and validate a config file (None: defaults), then apply dotted-key overrides."""
    data: dict[str, Any] = {}
    source = "<defaults>"
    if path is not None:
        loaded = load_yaml(path)
        source = str(path)
        if loaded is not None and not isinstance(loaded, Mapping):
            raise ConfigError([f"top level must be a mapping, got {type(loaded).__name__}"], source)
        data = dict(loaded or {})
    return config_from_mapping(apply_overrides(data, overrides or {}), source)


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """`data` (a nested mapping, changed in place) with dotted-key values set: {"a.b": 1}."""
    for dotted, value in overrides.items():
        node = data
        *parents, leaf = dotted.split(".")
        for part in parents:
            child = node.get(part)
            if not isinstance(child, dict):
                child = dict(child) if isinstance(child, Mapping) else {}
                node[part] = child
            node = child
        node[leaf] = value
    return data


def overrides_yaml(overrides: Mapping[str, Any]) -> str:
    """A config file's text holding just these dotted-key overrides (for a child `sea` process)."""
    return yaml.safe_dump(apply_overrides({}, overrides))


#: The daemon with its in-process simulator on a loaded, shared machine (the tests, the soak,
#: the fault campaign): soft real-time, and timing limits that a stall of tens of ms (measured
#: on this project's machines) does not trip. Never for a real actuator.
SHARED_MACHINE_OVERRIDES: dict[str, Any] = {
    "loop.rate_hz": 500,
    "limits.sample_age_max": 0.2,
    "limits.stuck_counter_cycles": 100,
    "limits.overrun_consecutive_max": 1000,
    "drive.watchdog_ms": 250,
    "loop.realtime.sched_fifo_priority": 0,
    "loop.realtime.mlockall": False,
    "loop.realtime.cpu_dma_latency_us": -1,  # idle CPUs polling is not for a shared machine
    "loop.realtime.idle_poll": "off",
    "loop.realtime.stall_probe_s": 0.0,  # known to stall: no second spent measuring it per start
}


def schema_entries(cls: type[Any] = Config, prefix: str = "") -> list[dict[str, Any]]:
    """{key, type, default, unit, lo, hi, doc} for every leaf field, values as plain data: the
    documented schema for a script (`sea config --schema --json`)."""
    entries: list[dict[str, Any]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            entries.extend(schema_entries(tp, key + "."))  # type: ignore[arg-type]
            continue
        if f.default is not dataclasses.MISSING:
            default: Any = f.default
        else:
            default = f.default_factory()  # type: ignore[operator]
        meta = f.metadata
        entries.append(
            {
                "key": key,
                "type": _type_name(tp),
                "default": default,
                "unit": meta.get("unit", ""),
                "lo": meta.get("lo"),
                "hi": meta.get("hi"),
                "doc": meta["doc"],
            }
        )
    return entries


def schema_rows(cls: type[Any] = Config, prefix: str = "") -> list[tuple[str, str, str, str, str]]:
    """(key, type, default, unit/range, doc) for every leaf field: the documented schema."""
    rows: list[tuple[str, str, str, str, str]] = []
    for e in schema_entries(cls, prefix):
        lo, hi = e["lo"], e["hi"]
        rng = ""
        if lo is not None or hi is not None:
            rng = f"[{'' if lo is None else lo}, {'' if hi is None else hi}]"
        rows.append((e["key"], e["type"], repr(e["default"]), f"{e['unit']} {rng}".strip(), e["doc"]))
    return rows


def to_mapping(cfg: Any) -> dict[str, Any]:
    """Plain nested dict of a config value (for recordings' metadata and `sea config show`)."""
    out = dataclasses.asdict(cfg)
    return typing.cast(dict[str, Any], _lists(out))


def _lists(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_lists(v) for v in value]
    return value
