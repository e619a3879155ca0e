"""Fixtures of the simulator tests (helpers live in sim_helpers.py)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from sim_helpers import Rig


@pytest.fixture
def rig_factory() -> Iterator[Any]:
    """Build rigs (`rig_factory(config=..., faults=...)`) that are closed after the test."""
    rigs: list[Rig] = []

    def make(**kw: Any) -> Rig:
        rig = Rig(**kw)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()
