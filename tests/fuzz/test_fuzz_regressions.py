"""Every input kept in tests/data/fuzz/<target>/ (seeds, crashes found, regressions) still passes.

The `crash-*` files are what atheris found (tools/fuzz.py) and `regress-*` the hand-minimised
bugs found by the property tests; each once raised a non-project exception or broke an
invariant. The check also pins down that a few of them really do reach the validators.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from fuzz_oracles import DATA_DIR, TARGETS, corpus_files

from sea_daemon.config import load_config
from sea_daemon.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
CASES = [(target, path) for target in TARGETS for path in corpus_files(target)]


@pytest.mark.parametrize(("target", "path"), CASES, ids=[f"{t}/{p.name}" for t, p in CASES])
def test_kept_input_honours_the_contract(target: str, path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        TARGETS[target](path.read_bytes())


def test_every_target_has_seeds_and_the_bugs_found_are_kept() -> None:
    for target in TARGETS:
        names = [p.name for p in corpus_files(target)]
        assert any(n.startswith("seed-") for n in names), target
    kept = [p.name for t in TARGETS for p in corpus_files(t) if p.name.startswith(("crash-", "regress-"))]
    assert len(kept) >= 10


@pytest.mark.parametrize(
    ("name", "problem"),
    [
        ("regress-rate-zero-divides", "loop.rate_hz"),
        ("regress-int-beyond-float", "limits.torque_max: expected a finite number"),
        ("regress-impossible-date", "day is out of range"),
        ("regress-not-utf8", "not UTF-8"),
        ("crash-17d6dafc-int-tag-empty", "not valid YAML"),
    ],
)
def test_config_regressions_are_clear_config_errors(name: str, problem: str) -> None:
    with pytest.raises(ConfigError, match=problem):
        load_config(DATA_DIR / "config_loader" / name)


def test_fuzz_tool_runs_a_target_briefly() -> None:
    pytest.importorskip("atheris", reason="atheris not installed (.venv/bin/pip install atheris)")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "fuzz.py"), "--seconds", "3", "--targets", "api_request"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "no findings" in proc.stdout
    assert "api_request" in proc.stdout and "runs" in proc.stdout
