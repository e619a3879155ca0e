"""Property tests over the daemon's four input surfaces: a value or the project's error, nothing else.

Each surface gets raw bytes (what a bus, a file or a socket can deliver) and structured inputs
that get past the first parse (schema keys and op names with values of every type, huge
integers, non-finite floats), so the validators themselves are exercised. The oracles are
shared with the atheris targets (`fuzz_oracles.py`, `tools/fuzz.py`).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterator
from typing import Any

import pytest
import yaml
from fuzz_oracles import (
    check_api_request,
    check_config_loader,
    check_config_mapping,
    check_frame_decoder,
    check_profile_loader,
    codec,
    frame_bytes,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sea_daemon.config import schema_rows
from sea_daemon.profiles import SEGMENT_KEYS
from sea_daemon.service import wire

SETTINGS = settings(
    deadline=None,
    max_examples=400,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(autouse=True)
def _quiet_numpy() -> Iterator[None]:
    """Overflowing profiles make numpy warn before they are refused; the refusal is what counts."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


# -- values a YAML or JSON document can hold -------------------------------------------------------

HUGE_INTS = st.sampled_from([2**63, -(2**63) - 1, 10**308, 10**400, -(10**400)])
NUMBERS = st.one_of(
    st.integers(-(2**40), 2**40),
    HUGE_INTS,
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 0.0, -0.0, 1e-300, 1e308, -1e308, 1, -1]),
)
SCALARS = st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=12))


def nested(leaf: st.SearchStrategy[Any], keys: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """Lists and mappings of `leaf`, a few levels deep."""
    return st.recursive(
        leaf,
        lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(keys, inner, max_size=4)),
        max_leaves=12,
    )


ANY_VALUE = nested(SCALARS, st.text(max_size=8))


def yaml_bytes(value: Any) -> bytes:
    """A document as a YAML file (safe_dump; non-finite floats are fine in YAML)."""
    return yaml.safe_dump(value, allow_unicode=True).encode()


# -- frame decoder ------------------------------------------------------------------------------------


@SETTINGS
@given(
    frame_id=st.one_of(st.sampled_from(sorted(codec().known_ids())), st.integers(0, 0x7FF)),
    payload=st.binary(max_size=16),
)
def test_frame_decoder_gives_a_message_or_a_protocol_error(frame_id: int, payload: bytes) -> None:
    check_frame_decoder(frame_bytes(frame_id, payload))


@SETTINGS
@given(frame_id=st.sampled_from(sorted(codec().known_ids())), data=st.data())
def test_frames_of_the_right_length_decode_or_are_refused_by_range(
    frame_id: int, data: st.DataObject
) -> None:
    length = codec().codec_for(codec().name_of(frame_id)).layout.length
    check_frame_decoder(frame_bytes(frame_id, data.draw(st.binary(min_size=length, max_size=length))))


# -- config loader ------------------------------------------------------------------------------------

SCHEMA_KEYS = [row[0] for row in schema_rows()]


def config_documents() -> st.SearchStrategy[Any]:
    """Mappings built from real schema keys (some misspelt) holding values of every type."""

    def build(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        doc: dict[str, Any] = {}
        for dotted, value in pairs:
            node = doc
            *parents, leaf = dotted.split(".")
            for part in parents:
                child = node.get(part)
                if not isinstance(child, dict):
                    child = node[part] = {}
                node = child
            node[leaf] = value
        return doc

    key = st.one_of(st.sampled_from(SCHEMA_KEYS), st.sampled_from(SCHEMA_KEYS).map(lambda k: k[:-1]))
    return st.lists(st.tuples(key, ANY_VALUE), max_size=8).map(build)


@SETTINGS
@given(doc=config_documents())
def test_config_with_schema_keys_gives_a_config_or_a_config_error(doc: dict[str, Any]) -> None:
    check_config_mapping(doc)
    check_config_loader(yaml_bytes(doc))


@SETTINGS
@given(doc=ANY_VALUE)
def test_config_of_any_shape_gives_a_config_or_a_config_error(doc: Any) -> None:
    check_config_mapping(doc)
    check_config_loader(yaml_bytes(doc))


YAML_TOKENS = st.sampled_from(
    [":", " ", "\n", "- ", "[", "]", "{", "}", ",", "&a ", "*a", "!!", "!!python/object:os.system", "<<: ",
     "? ", "'", '"', "#", "|", ">", "---", "...", "%YAML 1.1", "2001-02-30", "0x", "1e400", ".nan", "~",
     "loop", "rate_hz", "control", "estimator", "10", "-1", "\t", "\x00", "\ufeff"]
)  # fmt: skip


@SETTINGS
@given(parts=st.lists(st.one_of(YAML_TOKENS, st.text(max_size=4)), max_size=30))
def test_config_text_of_yaml_tokens_gives_a_config_or_a_config_error(parts: list[str]) -> None:
    check_config_loader("".join(parts).encode("utf-8", "surrogatepass"))


@SETTINGS
@given(data=st.binary(max_size=200))
def test_config_bytes_give_a_config_or_a_config_error(data: bytes) -> None:
    check_config_loader(data)


# -- profile loader -----------------------------------------------------------------------------------

PROFILE_NUMBERS = st.one_of(
    st.floats(-30, 30),
    st.floats(1e-4, 3.0),
    st.sampled_from([0, -1, 1e-300, 1e308, -1e308, math.inf, math.nan, 10**400, 3600.0, 2.5e3]),
)


def segment() -> st.SearchStrategy[dict[str, Any]]:
    """A segment of a known type with its keys (sometimes one missing or extra) and wild values."""

    def of_kind(kind: str) -> st.SearchStrategy[dict[str, Any]]:
        keys = SEGMENT_KEYS[kind]
        value = st.one_of(
            PROFILE_NUMBERS,
            st.lists(PROFILE_NUMBERS, max_size=5),
            st.sampled_from(["linear", "log", "cubic", None, True, -3, 2**70]),
        )
        return st.fixed_dictionaries(
            {"type": st.just(kind)},
            optional={**{k: value for k in keys}, "amplitud": value},
        )

    return st.sampled_from(sorted(SEGMENT_KEYS)).flatmap(of_kind)


PROFILES = st.fixed_dictionaries(
    {"segments": st.one_of(st.lists(segment(), max_size=4), ANY_VALUE)},
    optional={
        "name": st.one_of(st.text(max_size=8), SCALARS),
        "repeat": st.one_of(st.integers(-2, 5), HUGE_INTS, st.sampled_from([10**6, True, 2.0])),
        "max_torque": PROFILE_NUMBERS,
        "inject": st.one_of(
            st.fixed_dictionaries({}, optional={"theta_s": st.lists(segment(), max_size=2)}), ANY_VALUE
        ),
        "description": SCALARS,
    },
)


@SETTINGS
@given(doc=PROFILES)
def test_profile_gives_a_bounded_finite_profile_or_a_config_error(doc: dict[str, Any]) -> None:
    check_profile_loader(yaml_bytes(doc))


@SETTINGS
@given(doc=ANY_VALUE)
def test_profile_of_any_shape_gives_a_profile_or_a_config_error(doc: Any) -> None:
    check_profile_loader(yaml_bytes(doc))


# -- API request parser ---------------------------------------------------------------------------------

JSON_VALUES = nested(st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=10)), st.text(max_size=6))


def requests() -> st.SearchStrategy[dict[str, Any]]:
    """Request objects with known ops and their argument names, values of every JSON type."""

    def of_op(op: str) -> st.SearchStrategy[dict[str, Any]]:
        args = st.fixed_dictionaries(
            {}, optional={name: JSON_VALUES for name in [*wire.OPS.get(op, {}), "extra"]}
        )
        return st.fixed_dictionaries(
            {"op": st.just(op)},
            optional={
                "v": st.sampled_from([1, 1.0, True, 2, "1", None]),
                "id": st.one_of(st.integers(), JSON_VALUES),
                "args": st.one_of(args, JSON_VALUES),
            },
        )

    return st.one_of(st.sampled_from(sorted(wire.OPS)), st.text(max_size=8)).flatmap(of_op)


@SETTINGS
@given(req=requests())
def test_api_request_gives_a_checked_request_or_an_api_error(req: dict[str, Any]) -> None:
    line = json.dumps(req, allow_nan=True).encode()
    check_api_request(line)
    check_api_request(line.decode())  # the str path as well


@SETTINGS
@given(data=st.binary(max_size=300))
def test_api_bytes_give_a_request_or_an_api_error(data: bytes) -> None:
    check_api_request(data)


def test_api_oversized_and_deep_lines_are_api_errors() -> None:
    check_api_request(b"[" * 100_000)
    check_api_request(b" " * (wire.MAX_LINE_BYTES + 1))
    check_api_request(b'{"v": 1, "op": "status", "args": ' + b"[" * 60_000 + b"]" * 60_000 + b"}")
