"""The benchmark suite behind `sea bench` and `tools/bench.py`: every figure, JSON and markdown.

    sea bench [--quick] [--json PATH] [--markdown PATH] [--only codec,law,...]

Parts run in this order (pure CPU first, real-time loop next, the daemon process last):
codec, law_step, bus_load, lockstep_speed, loop (loop_work_1khz, loop_lateness, max_rate),
api (api and the GIL measurement), cli_startup (each client command against `python -c pass`),
memory. `--quick` takes under 2 minutes; `--tiny` is the
CI smoke run (the same code, blocks too short for meaningful numbers). See
docs/bench/README.md for the JSON schema.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sea_daemon.bench.common import MODES, Mode, machine
from sea_daemon.bench.options import PARTS, add_arguments
from sea_daemon.config import Config, load_config
from sea_daemon.paths import DEFAULT_CONFIG as DEFAULT_CONFIG_PATH

#: Required keys of each section (issue 10's schema); sections may carry more.
SCHEMA: dict[str, tuple[str, ...]] = {
    "codec": ("encode_us", "decode_us", "cantools_encode_us", "cantools_decode_us"),
    "law_step": ("us", "numpy_us"),
    "loop_work_1khz": ("p50_us", "p99_us", "max_us"),
    "loop_lateness": ("1000", "2000"),
    "max_rate": ("hz", "bare_hz"),
    "lockstep_speed": ("x_real_time",),
    "bus_load": ("frames_per_cycle", "bits_per_cycle", "load_at_1khz"),
    "api": ("rtt_p50_us", "rtt_p99_us"),
    "memory": ("rss_start_mb", "rss_end_mb", "seconds"),
    "hostile": ("window_s", "estop_trials"),
    "cli_startup": (
        "python_ms",
        "status_ms",
        "torque_ms",
        "set_ms",
        "enable_ms",
        "estop_ms",
        "worst_ratio",
        "rounds",
    ),
}
HOSTILE_KEYS = (
    "lateness_p99_us",
    "miss_rate",
    "trips",
    "estop_p50_ms",
    "estop_p99_ms",
    "estop_datagram_p99_ms",
    "rss_loop_mib",
)
LATENESS_KEYS = ("miss_rate", "bare_miss_rate", "p99_us")
#: Which sections each part fills.
PART_SECTIONS = {
    "codec": ("codec",),
    "law_step": ("law_step",),
    "bus_load": ("bus_load",),
    "lockstep_speed": ("lockstep_speed",),
    "loop": ("loop_work_1khz", "loop_lateness", "max_rate"),
    "api": ("api", "gil"),
    "memory": ("memory",),
    "hostile": ("hostile",),
    "cli_startup": ("cli_startup",),
}
DEFAULT_CONFIG = str(DEFAULT_CONFIG_PATH)  # the shipped cPEA config (package data)
#: The work-per-cycle goal (p50 40 us, p99 150 us) was set on a host whose cantools DRIVE_CMD
#: encode took this long [us]; each run scales the goal by its own cantools figure over this.
GOAL_HOST_CANTOOLS_ENCODE_US = 6.6
WORK_GOAL_P50_US, WORK_GOAL_P99_US = 40.0, 150.0
NOISE_NOTE = (
    "Measured on a shared machine (other jobs on the same 2 vCPUs): real-time figures are noisy "
    "and ratios to the same-run baseline matter more than absolute times. A stall of the machine "
    "(7 to 75 ms, about once or twice a second here) costs every loop 7 to 75 missed cycles in one "
    "overrun: the overrun counts say how often, the miss rates how long."
)


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def validate(results: dict[str, Any], sections: tuple[str, ...] | None = None) -> list[str]:
    """Problems with `results` against SCHEMA (empty when valid); every value a finite number."""
    problems = []
    for section in sections or tuple(SCHEMA):
        keys = SCHEMA.get(section)
        if keys is None:
            continue
        entry = results.get(section)
        if not isinstance(entry, dict):
            problems.append(f"{section}: missing")
            continue
        for key in keys:
            value = entry.get(key)
            if section == "loop_lateness":
                if not isinstance(value, dict):
                    problems.append(f"loop_lateness.{key}: missing")
                    continue
                for k in LATENESS_KEYS:
                    if not _number(value.get(k)):
                        problems.append(f"loop_lateness.{key}.{k}: {value.get(k)!r} is not a finite number")
                for k in ("miss_rate", "bare_miss_rate"):
                    if _number(value.get(k)) and not 0.0 <= value[k] <= 1.0:
                        problems.append(f"loop_lateness.{key}.{k}: {value[k]} is not a fraction")
            elif not _number(value):
                problems.append(f"{section}.{key}: {value!r} is not a finite number")
    hostile = results.get("hostile")
    if isinstance(hostile, dict) and "hostile" in (sections or tuple(SCHEMA)):
        from sea_daemon.bench.hostile import ROWS

        for row in ROWS:
            entry = (hostile.get("rows") or {}).get(row)
            if not isinstance(entry, dict):
                problems.append(f"hostile.rows.{row}: missing")
                continue
            problems += [
                f"hostile.rows.{row}.{k}: {entry.get(k)!r} is not a finite number"
                for k in HOSTILE_KEYS
                if not _number(entry.get(k))
            ]
    bl = results.get("bus_load")
    if isinstance(bl, dict) and _number(bl.get("load_at_1khz")) and not 0.0 <= bl["load_at_1khz"] <= 10.0:
        problems.append("bus_load.load_at_1khz is not a fraction")
    return problems


# -- goals -----------------------------------------------------------------------------------


def host_factor(r: dict[str, Any]) -> float:
    """How much slower this host is than the one the work goal was set on (its cantools encode
    over GOAL_HOST_CANTOOLS_ENCODE_US); 1 when the codec part did not run."""
    us: Any = (r.get("codec") or {}).get("cantools_encode_us")
    return float(us) / GOAL_HOST_CANTOOLS_ENCODE_US if _number(us) and us > 0 else 1.0


def goals(r: dict[str, Any]) -> dict[str, bool | None]:
    """Whether each goal of issue 10 is met (None: a 'report' figure or not measured)."""

    def get(section: str, *keys: str) -> Any:
        v: Any = r.get(section)
        for k in keys:
            if not isinstance(v, dict):
                return None
            v = v.get(k)
        return v

    out: dict[str, bool | None] = {}
    c = r.get("codec")
    out["codec"] = (
        None
        if not c
        else c["cantools_encode_us"] >= 5 * c["encode_us"] and c["cantools_decode_us"] >= 5 * c["decode_us"]
    )
    out["law_step"] = None if not r.get("law_step") else r["law_step"]["us"] < 10.0
    w = r.get("loop_work_1khz")
    k = host_factor(r)
    out["loop_work_1khz"] = (
        None if not w else (w["p50_us"] < WORK_GOAL_P50_US * k and w["p99_us"] < WORK_GOAL_P99_US * k)
    )
    for rate in ("1000", "2000"):
        lat = get("loop_lateness", rate)
        if not lat:
            out[f"loop_lateness_{rate}"] = None
            continue
        m, b = lat["miss_rate"], lat["bare_miss_rate"]
        out[f"loop_lateness_{rate}"] = m <= 1.5 * b if b > 0 else m == 0
    out["max_rate"] = None
    ls = r.get("lockstep_speed")
    out["lockstep_speed"] = None if not ls else ls["x_real_time"] >= 20.0
    bl = r.get("bus_load")
    out["bus_load"] = None if not bl else bl["load_at_1khz"] < 0.60
    out["api"] = None
    cli = r.get("cli_startup")
    out["cli_startup"] = None if not cli else cli["worst_ratio"] <= cli.get("goal_ratio", 10.0)
    mem = r.get("memory")
    out["memory"] = (
        None
        if not mem
        else (
            mem["rss_end_mb"] <= 1.05 * mem["rss_start_mb"]
            and not mem.get("loop_rss_end_mb", 0.0) > 1.05 * mem.get("loop_rss_start_mb", math.nan)
        )
    )  # the loop process's growth counts too (a nan, no figure, does not fail it)
    return out


# -- markdown --------------------------------------------------------------------------------


def _f(v: Any, digits: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v:.{digits}f}"


def _pct(v: Any, digits: int = 2) -> str:
    return "-" if v is None else f"{100.0 * v:.{digits}f} %"


def _met(v: bool | None) -> str:
    return "report" if v is None else ("yes" if v else "**no**")


def table_rows(r: dict[str, Any]) -> list[tuple[str, str, str, str, str]]:
    """(figure, baseline, measured, goal, met?) per figure present in `r`."""
    g = goals(r)
    rows: list[tuple[str, str, str, str, str]] = []
    if c := r.get("codec"):
        rows.append(
            (
                "codec encode / decode per frame",
                f"cantools {_f(c['cantools_encode_us'], 2)} / {_f(c['cantools_decode_us'], 2)} us",
                f"{_f(c['encode_us'], 2)} / {_f(c['decode_us'], 2)} us ({_f(c['encode_speedup'])}x / "
                f"{_f(c['decode_speedup'])}x)",
                "at least 5x faster",
                _met(g["codec"]),
            )
        )
    if law := r.get("law_step"):
        rows.append(
            (
                "control-law step (TFOB + PD + safety) per cycle",
                f"numpy scalars {_f(law['numpy_us'], 2)} us",
                f"{_f(law['us'], 2)} us",
                "under 10 us",
                _met(g["law_step"]),
            )
        )
    if w := r.get("loop_work_1khz"):
        k = host_factor(r)
        rows.append(
            (
                "loop work per cycle at 1 kHz (drain, decode, step, encode, send)",
                f"host factor {k:.2f} (cantools encode / {GOAL_HOST_CANTOOLS_ENCODE_US} us)",
                f"p50 {_f(w['p50_us'])} us, p99 {_f(w['p99_us'])} us, max {_f(w['max_us'], 0)} us",
                f"p50 under {WORK_GOAL_P50_US * k:.0f} us, p99 under {WORK_GOAL_P99_US * k:.0f} us "
                f"(40 / 150 us x {k:.2f})",
                _met(g["loop_work_1khz"]),
            )
        )
    for rate in ("1000", "2000"):
        lat = (r.get("loop_lateness") or {}).get(rate)
        if lat:
            rows.append(
                (
                    f"loop lateness and miss rate at {int(rate) // 1000} kHz",
                    f"bare loop: miss {_pct(lat['bare_miss_rate'])}, p99 {_f(lat.get('bare_p99_us'))} us",
                    f"miss {_pct(lat['miss_rate'])}, p99 {_f(lat['p99_us'])} us",
                    "miss rate within 1.5x of bare",
                    _met(g[f"loop_lateness_{rate}"]),
                )
            )
    if mr := r.get("max_rate"):
        rows.append(
            (
                "highest rate with under 1 % missed cycles",
                f"bare loop {_f(mr['bare_hz'], 0)} Hz",
                f"{_f(mr['hz'], 0)} Hz",
                "report",
                "report",
            )
        )
    if ls := r.get("lockstep_speed"):
        rows.append(
            (
                "lockstep simulation speed, 1 kHz control with physics substeps",
                "real time",
                f"{_f(ls['x_real_time'])}x (wall {_f(ls.get('x_real_time_wall'))}x)",
                "at least 20x",
                _met(g["lockstep_speed"]),
            )
        )
    if bl := r.get("bus_load"):
        rows.append(
            (
                "frames and bits per control cycle, bus load at 1 Mbit/s",
                "1 Mbit/s",
                f"{bl['frames_per_cycle']} frames, {bl['bits_per_cycle']} bits, "
                f"{_pct(bl['load_at_1khz'], 1)}",
                "under 60 % at 1 kHz",
                _met(g["bus_load"]),
            )
        )
    if api := r.get("api"):
        tel = api.get("telemetry_records_per_s")
        rows.append(
            (
                "API round trip and telemetry throughput",
                "-",
                f"ping p50 {_f(api['rtt_p50_us'], 0)} us, p99 {_f(api['rtt_p99_us'], 0)} us; status p50 "
                f"{_f(api.get('status_rtt_p50_us'), 0)} us, p99 {_f(api.get('status_rtt_p99_us'), 0)} us; "
                f"telemetry {_f(tel, 0)} records/s at {_f(api.get('telemetry_rate_hz'), 0)} Hz",
                "report p50/p99",
                "report",
            )
        )
    if gil := r.get("gil"):
        idle, busy = gil.get("idle", {}), gil.get("status", {})
        unguarded = gil.get("status_unguarded", {})
        rows.append(
            (
                f"loop at 1 kHz with {gil['clients']} busy API clients (GIL)",
                f"no clients: miss {_pct(idle.get('miss_rate'))}, p99 {_f(idle.get('lateness_p99_us'))} us",
                f"status clients: miss {_pct(busy.get('miss_rate'))}, "
                f"p99 {_f(busy.get('lateness_p99_us'))} us (server not giving way: "
                f"{_pct(unguarded.get('miss_rate'))}, {_f(unguarded.get('lateness_p99_us'))} us)",
                "report (issue 5)",
                "report",
            )
        )
    if cli := r.get("cli_startup"):
        ratios = ", ".join(
            f"{name} {_f(cli.get(f'{name}_ms'), 0)} ms ({_f(cli.get(f'{name}_ratio'))}x)"
            for name in ("status", "torque", "set", "enable", "estop")
        )
        rows.append(
            (
                f"client command wall time, median of {cli['rounds']} runs each (daemon on the simulator)",
                f"`python -c pass` {_f(cli['python_ms'], 0)} ms",
                f"{ratios}; worst {_f(cli['worst_ratio'])}x",
                f"every command within {_f(cli.get('goal_ratio', 10.0), 0)}x",
                _met(g["cli_startup"]),
            )
        )
    if mem := r.get("memory"):
        rows.append(
            (
                f"daemon memory (RSS) after {_f(mem['seconds'], 0)} s: service / loop process",
                f"at start {_f(mem['rss_start_mb'])} / {_f(mem.get('loop_rss_start_mb', math.nan))} MiB",
                f"{_f(mem['rss_end_mb'])} MiB ({_pct(mem.get('growth'), 1)}) / "
                f"{_f(mem.get('loop_rss_end_mb', math.nan))} MiB ({_pct(mem.get('loop_growth'), 1)})",
                "growth under 5 % (after 10 minutes)",
                _met(g["memory"]),
            )
        )
    return rows


def to_markdown(r: dict[str, Any]) -> str:
    """The results table with the date and machine, for docs/bench/results.md and the README."""
    m = r.get("meta", {})
    mach = m.get("machine", {})
    lines = [
        "# sea-daemon benchmark results",
        "",
        f"Measured {mach.get('date', '?')} with `{m.get('command', 'sea bench')}` "
        f"({m.get('mode', '?')} mode) "
        f"on {mach.get('nproc', '?')} CPUs, {mach.get('cpu_model', '?')}, Linux {mach.get('kernel', '?')}, "
        f"Python {mach.get('python', '?')}; load average {m.get('load_before', '?')} before, "
        f"{m.get('load_after', '?')} after; {_f(m.get('duration_s'), 0)} s.",
        "",
        "| figure | baseline (same run) | measured | goal | met? |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} | {e} |" for a, b, c, d, e in table_rows(r)]
    lines += ["", f"Simulator placement: {_sim_note(r)}.", "", NOISE_NOTE]
    rt_note = (r.get("loop_lateness") or {}).get("realtime")
    if rt_note:
        lines += ["", f"Real-time set-up, daemon and bare loop alike: {rt_note}."]
    lines += _loop_tables(r)
    lines += _hostile_table(r)
    for note in m.get("notes", []):
        lines += ["", note]
    return "\n".join(lines) + "\n"


def _hostile_table(r: dict[str, Any]) -> list[str]:
    """The loop under hostile clients (the loop in its own process), one row per load."""
    h = r.get("hostile")
    if not h:
        return []
    out = [
        "",
        f"## Loop under hostile clients ({_f(h.get('window_s'), 0)} s per row, "
        f"{h.get('estop_trials')} e-stops each; goals: miss rate within 1.5x of idle, no trip, "
        "e-stop p99 within two periods + 1 ms, loop process at most 100 MiB)",
        "",
        "| load | lateness p99 [us] | miss rate | vs idle | trips | e-stop API p50 / p99 [ms] "
        "| e-stop datagram p50 / p99 [ms] | RSS loop / service [MiB] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in (h.get("rows") or {}).items():
        ratio = row.get("miss_rate_vs_idle")
        out.append(
            f"| {name} | {_f(row.get('lateness_p99_us'))} | {_pct(row.get('miss_rate'))} | "
            f"{'-' if ratio is None else _f(ratio, 2)} | {row.get('trips')} | "
            f"{_f(row.get('estop_p50_ms'), 2)} / {_f(row.get('estop_p99_ms'), 2)} | "
            f"{_f(row.get('estop_datagram_p50_ms'), 2)} / {_f(row.get('estop_datagram_p99_ms'), 2)} | "
            f"{_f(row.get('rss_loop_mib'))} / {_f(row.get('rss_service_mib'))} |"
        )
    return out


def _loop_tables(r: dict[str, Any]) -> list[str]:
    """Issue 5's distributions: lateness and work per rate, daemon beside bare; the GIL windows."""
    out: list[str] = []
    lat = r.get("loop_lateness")
    if lat:
        out += [
            "",
            "## Loop distributions (daemon beside the bare loop, interleaved blocks)",
            "",
            "| rate | loop | miss rate (missed / due) | overruns | lateness p50 / p99 / p99.9 / max [us] "
            "| work p50 / p99 [us] |",
            "|---|---|---|---|---|---|",
        ]
        for rate in ("1000", "2000"):
            x = lat.get(rate)
            if not x:
                continue
            out.append(
                f"| {int(rate) // 1000} kHz | daemon | {_pct(x['miss_rate'])} ({x['missed']} / {x['due']}) | "
                f"{x.get('overruns', '-')} | "
                f"{_f(x['p50_us'])} / {_f(x['p99_us'])} / {_f(x['p999_us'])} / {_f(x['max_us'], 0)} | "
                f"{_f(x['work_p50_us'])} / {_f(x['work_p99_us'])} |"
            )
            out.append(
                f"| {int(rate) // 1000} kHz | bare | {_pct(x['bare_miss_rate'])} ({x['bare_missed']} / "
                f"{x['bare_due']}) | {x.get('bare_overruns', '-')} | {_f(x['bare_p50_us'])} / "
                f"{_f(x['bare_p99_us'])} / {_f(x.get('bare_p999_us'))} / {_f(x['bare_max_us'], 0)} | - |"
            )
    bd = (r.get("loop_work_1khz") or {}).get("breakdown")
    if bd:
        out += [
            "",
            f"## Where a 1 kHz cycle's work goes ({bd['cycles']} cycles, each phase timed; one timing "
            f"wrapper costs {bd['wrapper_overhead_us']:.2f} us, included)",
            "",
            "| phase | p50 per call [us] | mean per cycle [us] |",
            "|---|---|---|",
        ]
        for label, x in bd["phases"].items():
            p50 = _f(x["p50_us"]) if x["calls_per_cycle"] > 0 else "- (not called: nothing left)"
            out.append(f"| {label} | {p50} | {_f(x['per_cycle_mean_us'])} |")
        out.append(f"| rest (inputs, telemetry record, bookkeeping) | - | {_f(bd['rest_mean_us'])} |")
        out.append(f"| **whole cycle** | {_f(bd['cycle_p50_us'])} | {_f(bd['cycle_mean_us'])} |")
        out.append(
            f"| read-ahead before the deadline (drain + ingest, not in the work figure) | "
            f"{_f(bd.get('read_ahead_p50_us'))} | {_f(bd.get('read_ahead_mean_us'))} |"
        )
    mr = r.get("max_rate")
    if mr:
        cells = ", ".join(
            f"{int(k) // 1000} kHz: daemon {_pct(v.get('daemon_miss_rate'))}, "
            f"bare {_pct(v.get('bare_miss_rate'))}"
            for k, v in mr["rates"].items()
        )
        out += ["", f"Rate search (miss rate per rate, stopping at the first rate over 1 %): {cells}."]
    gil = r.get("gil")
    if gil:
        out += [
            "",
            f"## The API thread and the loop (GIL): 1 kHz, {gil['clients']} client processes, "
            f"{_f(gil['window_s'])} s windows interleaved",
            "",
            "The server gives way to the loop (`api.loop_guard_us` "
            f"{_f(gil.get('loop_guard_us'), 0)} us: no request started that close to the loop's "
            "wake-up, or during its cycle); the last three rows are the same loads with that off, "
            "in the same daemon.",
            "",
            "| clients doing | miss rate | overruns | lateness p50 / p99 / max [us] | work p99 / max [us] "
            "| load served |",
            "|---|---|---|---|---|---|",
        ]
        for name, label in (
            ("idle", "nothing (0 clients)"),
            ("status", "`status` back to back"),
            ("ping", "`ping` back to back"),
            ("telemetry", "telemetry at 1 kHz"),
            ("status_unguarded", "`status` back to back, not giving way"),
            ("ping_unguarded", "`ping` back to back, not giving way"),
            ("telemetry_unguarded", "telemetry at 1 kHz, not giving way"),
        ):
            w = gil.get(name)
            if not w:
                continue
            served = (
                f"{_f(w['requests_per_s'], 0)} requests/s"
                if "requests_per_s" in w
                else f"{_f(w['records_per_s_per_client'], 0)} records/s per client"
                if "records_per_s_per_client" in w
                else "-"
            )
            out.append(
                f"| {label} | {_pct(w['miss_rate'])} | {w.get('overruns', '-')} | "
                f"{_f(w['lateness_p50_us'])} / {_f(w['lateness_p99_us'])} / {_f(w['lateness_max_us'], 0)} | "
                f"{_f(w['work_p99_us'])} / "
                f"{_f(w['work_max_us'], 0)} | {served} |"
            )
    return out


def _sim_note(r: dict[str, Any]) -> str:
    from sea_daemon.bench.loop import SIM_PLACEMENT

    return str((r.get("loop_lateness") or {}).get("sim", SIM_PLACEMENT))


# -- running ---------------------------------------------------------------------------------


def _progress(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def _subscriber(load: Any) -> Callable[[str, float], Callable[[], object]]:
    """A function starting a 100 Hz telemetry subscriber (client process 0) for the memory run."""

    def start(path: str, seconds: float) -> Callable[[], object]:
        ids = load.send(f"telemetry {path} {seconds} 100", [0])
        return lambda: load.replies(ids)

    return start


def run_suite(
    mode: Mode,
    cfg: Config,
    config_path: str | None,
    parts: tuple[str, ...] = PARTS,
    command: str = "sea bench",
    progress: Callable[[str], None] = _progress,
) -> dict[str, Any]:
    """Run the chosen parts in order and return the results dict (with `meta`)."""
    from sea_daemon.bench import api as bench_api
    from sea_daemon.bench import busload, codec, law, loop, memory, simspeed

    t_start = time.monotonic()
    results: dict[str, Any] = {}
    meta: dict[str, Any] = {
        "mode": mode.name,
        "command": command,
        "config": config_path or "defaults",
        "machine": machine(),
        "load_before": machine()["load_average"],
        "parts": list(parts),
        "times_s": {},
        "units": "times in microseconds, miss_rate and load as fractions, memory in MiB",
    }
    workdir = Path(tempfile.mkdtemp(prefix="sea-bench-"))
    load: loop.ApiLoad | None = None
    try:
        if "api" in parts or "memory" in parts:
            load = loop.ApiLoad(mode.gil_clients if "api" in parts else 1)
        for part in parts:
            t0 = time.monotonic()
            progress(f"{part} ...")
            if part == "codec":
                results["codec"] = codec.measure(mode)
            elif part == "law_step":
                results["law_step"] = law.measure(mode, cfg)
            elif part == "bus_load":
                results["bus_load"] = busload.measure(cfg)
            elif part == "lockstep_speed":
                results["lockstep_speed"] = simspeed.measure(mode, cfg)
            elif part == "loop":
                lateness, work, blocks = loop.lateness_and_work(mode, cfg, workdir)
                results["loop_lateness"] = lateness
                results["loop_work_1khz"] = work
                results["max_rate"] = loop.max_rate(mode, cfg, workdir, blocks)
                work["breakdown"] = loop.phase_breakdown(cfg, workdir, min(mode.block_s, 5.0))
            elif part == "api":
                assert load is not None
                gil, own_api = loop.gil_and_api(mode, cfg, workdir, load)
                results["gil"] = gil
                tool_api = None if mode.name == "tiny" else bench_api.measure(quick=mode.name != "full")
                results["api"] = tool_api or own_api
            elif part == "cli_startup":
                from sea_daemon.bench import clistart

                results["cli_startup"] = clistart.measure(mode, cfg, workdir)
            elif part == "hostile":
                from sea_daemon.bench import hostile

                results["hostile"] = hostile.measure(mode, cfg, workdir)
            elif part == "memory":
                assert load is not None
                results["memory"] = memory.measure(
                    cfg, config_path, mode.memory_s, workdir, _subscriber(load)
                )
            else:
                raise ValueError(f"unknown part {part!r}; choose from {', '.join(PARTS)}")
            meta["times_s"][part] = round(time.monotonic() - t0, 1)
            progress(f"{part} done in {meta['times_s'][part]} s")
    finally:
        if load is not None:
            load.close()
        shutil.rmtree(workdir, ignore_errors=True)
    meta["load_after"] = machine()["load_average"]
    meta["duration_s"] = round(time.monotonic() - t_start, 1)
    meta["goals_met"] = goals(results)
    meta["notes"] = []
    results["meta"] = meta
    return results


def build_parser(prog: str = "sea bench") -> argparse.ArgumentParser:
    """Arguments of `tools/bench.py` (the same as `sea bench`)."""
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    add_arguments(p)
    p.add_argument("--config", help="config file (default: the shipped cpea.yaml)")
    return p


def run_from_args(args: argparse.Namespace, command: str) -> int:
    """Run the suite as the parsed arguments say; print the table; exit code 1 if invalid."""
    mode = MODES["tiny" if args.tiny else "quick" if args.quick else "full"]
    parts = tuple(p.strip() for p in args.only.split(",")) if args.only else PARTS
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        print(f"unknown part(s) {unknown}; choose from {', '.join(PARTS)}", file=sys.stderr)
        return 2
    config_path = args.config
    if config_path is None and Path(DEFAULT_CONFIG).exists():
        config_path = DEFAULT_CONFIG
    cfg = load_config(config_path)
    logging.getLogger("sea_daemon").setLevel(logging.WARNING)
    results = run_suite(mode, cfg, config_path, parts, command)
    sections = tuple(s for p in parts for s in PART_SECTIONS[p])
    problems = validate(results, sections)
    text = to_markdown(results)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2, default=float) + "\n")
    if args.markdown:
        Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown).write_text(text)
    print(text)
    if problems:
        print("benchmark results are incomplete:\n  " + "\n  ".join(problems), file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `tools/bench.py`."""
    args = build_parser("tools/bench.py").parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    cmd = "tools/bench.py" + (" --quick" if args.quick else " --tiny" if args.tiny else "")
    return run_from_args(args, cmd)
