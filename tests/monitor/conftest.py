"""Fixtures of the dashboard tests (defined in monitor_helpers)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from monitor_helpers import SimSnapshot, sim_snapshot


@pytest.fixture
def snapshot(tmp_path: Path) -> Iterator[SimSnapshot]:
    """An enabled simulated SEA in virtual time, its status, and a monitor state fed from it."""
    yield from sim_snapshot(tmp_path)
