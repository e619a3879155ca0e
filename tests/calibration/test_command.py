"""`sea calibrate` writes where it is told or under the XDG data home, never over tracked files."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from calib_helpers import COMMITTED, run_cli


def _tracked(path: Path) -> bool:
    try:
        out = subprocess.run(
            ["git", "-C", str(path.parent), "ls-files", "--", str(path)], capture_output=True, text=True
        )
    except OSError:
        return False
    return out.returncode == 0 and bool(out.stdout.strip())


@pytest.mark.skipif(not _tracked(COMMITTED), reason="not a git checkout (or no git)")
def test_refuses_to_overwrite_a_tracked_calibration(capsys: pytest.CaptureFixture[str]) -> None:
    """--out at the checkout's example calibration: exit 78 before any motion, file untouched."""
    before = COMMITTED.read_bytes()
    code, _ = run_cli(["calibrate", "--sim", "--quick", "--out", str(COMMITTED.parent)])
    assert code == 78
    err = capsys.readouterr().err
    assert "tracked by git" in err and "--force" in err and "calibrating" not in err
    assert COMMITTED.read_bytes() == before
