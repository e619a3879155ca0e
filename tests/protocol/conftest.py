"""Fixtures of the protocol tests: cantools' reference database and the project's codec."""

from __future__ import annotations

from typing import Any

import pytest
from protocol_helpers import DBC_PATH, REFERENCE_DB

from sea_daemon.protocol.codec import Codec, load_codec


@pytest.fixture(scope="session")
def db() -> Any:
    """cantools' database of sea.dbc: the reference."""
    return REFERENCE_DB


@pytest.fixture(scope="session")
def codec() -> Codec:
    """The project's codec with the default node ids, loaded from the checkout's DBC."""
    return load_codec(DBC_PATH)
