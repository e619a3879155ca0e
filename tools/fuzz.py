"""Coverage-guided fuzzing (atheris/libFuzzer) of the daemon's input surfaces, for a bounded time.

    .venv/bin/python tools/fuzz.py --seconds 60                # all four targets, 60 s in total
    .venv/bin/python tools/fuzz.py --seconds 300 --targets config_loader,api_request

Targets (oracles in tests/fuzz/fuzz_oracles.py): frame_decoder (codec.decode), config_loader
(load_config on a file), profile_loader (load_profile as the API checks it), api_request
(wire.parse_request). Each runs in its own process with sea_daemon and PyYAML instrumented,
starting from the seeds in tests/data/fuzz/<target>/ (read only; the grown corpus goes to a
temporary folder, or to --corpus-dir) with the token dictionary in tests/data/fuzz/dicts/.
A finding (an exception other than the project's error type, a broken invariant, a hang over
--timeout seconds per input, or memory over --rss-mb) is saved by libFuzzer as
tests/data/fuzz/<target>/crash-*|timeout-*|oom-*, where tests/fuzz/test_fuzz_regressions.py
replays it for good. Exit status: 0 no findings, 1 findings, 2 atheris missing.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FUZZ_TESTS = ROOT / "tests" / "fuzz"
DATA = ROOT / "tests" / "data" / "fuzz"
TARGETS = ("frame_decoder", "config_loader", "profile_loader", "api_request")
FINDING = re.compile(r"^(crash|timeout|oom|leak)-")
#: Seconds a worker needs to import and instrument before fuzzing (refined after each target).
STARTUP_GUESS_S = 6.0


def _worker(target: str, libfuzzer_args: list[str]) -> None:
    """Inside the child: instrument, then hand the target to libFuzzer (which exits the process)."""
    import atheris

    sys.path.insert(0, str(FUZZ_TESTS))
    with atheris.instrument_imports(include=["sea_daemon", "yaml"]):
        import fuzz_oracles
    import warnings

    warnings.simplefilter("ignore", RuntimeWarning)  # numpy on profiles that are then refused
    oracle = fuzz_oracles.TARGETS[target]
    if target == "frame_decoder":
        # the per-message codecs are generated with exec, past the import hook: instrument each
        for fc in fuzz_oracles.codec()._by_id.values():
            atheris.instrument_func(fc.decode)
            atheris.instrument_func(fc.encode)
    atheris.Setup([sys.argv[0], *libfuzzer_args], oracle)
    atheris.Fuzz()


def _findings(target: str) -> set[str]:
    folder = DATA / target
    return {p.name for p in folder.iterdir() if FINDING.match(p.name)} if folder.is_dir() else set()


def _stats(log: str) -> dict[str, str]:
    """Runs, coverage and corpus size from libFuzzer's last status lines."""
    out: dict[str, str] = {}
    done = re.findall(r"Done (\d+) runs in (\d+) second", log)
    if done:
        out["runs"], out["secs"] = done[-1]
    status = re.findall(r"cov: (\d+) ft: (\d+) corp: (\d+)/", log)
    if status:
        out["cov"], out["ft"], out["corpus"] = status[-1]
    return out


def run_target(
    target: str, seconds: int, args: argparse.Namespace, scratch: Path
) -> tuple[int, str, set[str]]:
    """Fuzz one target for `seconds`; returns (exit code, libFuzzer log, new finding file names)."""
    before = _findings(target)
    corpus = (Path(args.corpus_dir) / target) if args.corpus_dir else scratch / f"corpus-{target}"
    corpus.mkdir(parents=True, exist_ok=True)
    seeds = DATA / target
    lib_args = [
        f"-max_total_time={seconds}",
        f"-timeout={args.timeout}",
        f"-rss_limit_mb={args.rss_mb}",
        f"-max_len={args.max_len}",
        f"-artifact_prefix={seeds}/",
        "-print_final_stats=1",
    ]
    dictionary = DATA / "dicts" / f"{target}.dict"
    if dictionary.exists():
        lib_args.append(f"-dict={dictionary}")
    if args.seed is not None:
        lib_args.append(f"-seed={args.seed}")
    lib_args += [str(corpus), str(seeds)]
    env = {**os.environ, "SEA_FUZZ_SCRATCH": str(scratch), "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", target, "--", *lib_args]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=seconds + 120)
    log = proc.stdout + proc.stderr
    return proc.returncode, log, _findings(target) - before


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, fuzz each target in turn, print a summary; 1 if anything was found."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--worker"]:
        target = argv[1]
        rest = argv[3:] if argv[2:3] == ["--"] else argv[2:]
        _worker(target, rest)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="wall-clock budget for all targets together")
    ap.add_argument(
        "--targets", default=",".join(TARGETS), help="comma-separated subset of " + ", ".join(TARGETS)
    )
    ap.add_argument("--timeout", type=int, default=10, help="seconds one input may take before it is a hang")
    ap.add_argument("--rss-mb", type=int, default=2048, help="memory per process before it is a finding")
    ap.add_argument("--max-len", type=int, default=4096, help="longest input libFuzzer generates [bytes]")
    ap.add_argument("--corpus-dir", help="keep the grown corpora here (default: a temporary folder)")
    ap.add_argument("--seed", type=int, help="libFuzzer's random seed (default: random)")
    ap.add_argument("-v", "--verbose", action="store_true", help="print libFuzzer's whole log")
    args = ap.parse_args(argv)
    targets = [t.strip() for t in args.targets.split(",") if t.strip()]
    unknown = sorted(set(targets) - set(TARGETS))
    if unknown:
        ap.error(f"unknown targets {unknown}; known: {', '.join(TARGETS)}")
    try:
        import atheris  # noqa: F401
    except ImportError:
        print("tools/fuzz.py: atheris is not installed: .venv/bin/pip install atheris", file=sys.stderr)
        return 2
    print(
        f"fuzzing {len(targets)} targets for {args.seconds:.0f} s in total, start-up included "
        f"(atheris/libFuzzer, Python {sys.version.split()[0]})"
    )
    total_findings: dict[str, set[str]] = {}
    start = time.monotonic()
    deadline = start + args.seconds
    overhead = STARTUP_GUESS_S
    with tempfile.TemporaryDirectory(prefix="sea-fuzz-") as tmp:
        for i, target in enumerate(targets):
            # share what is left of the wall-clock budget, less the last worker's start-up time
            share = (deadline - time.monotonic()) / (len(targets) - i)
            seconds = max(1, int(share - overhead))
            began = time.monotonic()
            code, log, found = run_target(target, seconds, args, Path(tmp))
            overhead = max(0.0, time.monotonic() - began - seconds)
            if args.verbose:
                print(log)
            st = _stats(log)
            print(
                f"  {target:15s} {seconds:3d} s  runs {st.get('runs', '?'):>9s}  "
                f"cov {st.get('cov', '?'):>5s}  "
                f"features {st.get('ft', '?'):>5s}  corpus {st.get('corpus', '?'):>5s}  "
                f"findings {len(found)}  (exit {code})"
            )
            if code != 0 and not found:
                # libFuzzer failed without an artifact (e.g. the worker could not start)
                print(log[-3000:], file=sys.stderr)
                found = {f"<exit {code} without artifact>"}
            if found:
                total_findings[target] = found
                tail = [line for line in log.splitlines() if "Error" in line or "Traceback" in line][:5]
                for line in tail:
                    print(f"    {line}")
    elapsed = time.monotonic() - start
    if total_findings:
        for target, names in total_findings.items():
            for name in sorted(names):
                print(f"FINDING {target}: tests/data/fuzz/{target}/{name}")
        print(f"{sum(map(len, total_findings.values()))} finding(s) in {elapsed:.0f} s")
        return 1
    print(f"no findings in {elapsed:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
