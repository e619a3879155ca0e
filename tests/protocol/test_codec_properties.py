"""Property tests: the project's codec against cantools for every message over full ranges.

For every DBC message (parametrized) hypothesis draws physical values anywhere in the DBC
ranges and checks: identical bytes to cantools' strict encode, decoded values equal to
cantools' decode and within half a scale step of the input, and a byte-exact round trip.
Arbitrary bytes of the right length decode to cantools' values, or raise SignalRangeError
exactly when cantools' decoded value lies outside [min|max] (cantools' strict-encode tolerance
of 1e-6 scale steps included, so that everything encodable decodes).
"""

from __future__ import annotations

import math
from typing import Any

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from protocol_helpers import (
    CANTOOLS_TOL,
    MESSAGE_NAMES,
    REFERENCE_DB,
    in_range,
    signal_values,
    typed,
)

from sea_daemon.errors import FrameLengthError, SignalRangeError, UnknownFrameError
from sea_daemon.protocol.codec import Codec

EXAMPLES = 1000
#: Examples of the refusal path (the same: the file stays near 30 s).
OUT_OF_RANGE_EXAMPLES = 1000
COMMON = {
    "deadline": None,
    "suppress_health_check": [HealthCheck.function_scoped_fixture],
    "derandomize": False,
}


def is_integer_signal(sig: Any) -> bool:
    """Raw and physical are the same integer (scale 1, offset 0)."""
    return bool(sig.scale == 1 and sig.offset == 0)


def valid_value(sig: Any) -> st.SearchStrategy[Any]:
    """Any physical value of `sig` inside its DBC range, edges and zero favoured."""
    if is_integer_signal(sig):
        return st.integers(math.ceil(sig.minimum), math.floor(sig.maximum))
    edges = [sig.minimum, sig.maximum] + ([0.0] if sig.minimum <= 0 <= sig.maximum else [])
    return st.one_of(
        st.sampled_from(edges),
        st.floats(sig.minimum, sig.maximum, allow_nan=False, allow_infinity=False),
    )


def invalid_value(sig: Any) -> st.SearchStrategy[Any]:
    """A physical value of `sig` outside its range by more than cantools' tolerance."""
    if is_integer_signal(sig):
        lo, hi = math.ceil(sig.minimum), math.floor(sig.maximum)
        return st.one_of(st.integers(lo - 2**40, lo - 1), st.integers(hi + 1, hi + 2**40))
    tol = abs(sig.conversion.scale) * CANTOOLS_TOL
    below = st.floats(max_value=sig.minimum - tol, exclude_max=True, allow_nan=False)
    above = st.floats(min_value=sig.maximum + tol, exclude_min=True, allow_nan=False)
    return st.one_of(below, above)


def values_of(name: str) -> st.SearchStrategy[dict[str, Any]]:
    """Physical values, by signal name, of one valid instance of message `name`."""
    msg = REFERENCE_DB.get_message_by_name(name)
    return st.fixed_dictionaries({s.name: valid_value(s) for s in msg.signals})


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_encode_and_decode_match_cantools(name: str, codec: Codec) -> None:
    """Same bytes as cantools, same decoded values, within half a step, exact round trip."""
    ref = REFERENCE_DB.get_message_by_name(name)

    @settings(max_examples=EXAMPLES, **COMMON)
    @given(values=values_of(name))
    def check(values: dict[str, Any]) -> None:
        expected = ref.encode(values, strict=True)
        frame_id, data = codec.encode(typed(name, values))
        assert frame_id == ref.frame_id
        assert data == expected
        decoded = codec.decode(frame_id, data)
        got = signal_values(name, decoded)
        assert got == ref.decode(data, decode_choices=False)
        for sig in ref.signals:
            assert abs(got[sig.name] - values[sig.name]) <= abs(sig.scale) / 2 * (1 + 1e-9)
        assert codec.encode(decoded) == (frame_id, data)

    check()


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_decode_of_arbitrary_bytes_matches_cantools(name: str, codec: Codec) -> None:
    """Any payload of the right length: cantools' values, or SignalRangeError iff out of range."""
    ref = REFERENCE_DB.get_message_by_name(name)

    @settings(max_examples=EXAMPLES, **COMMON)
    @given(data=st.binary(min_size=ref.length, max_size=ref.length))
    def check(data: bytes) -> None:
        expected = ref.decode(data, decode_choices=False)
        outside = [s.name for s in ref.signals if not in_range(s, expected[s.name])]
        if outside:
            with pytest.raises(SignalRangeError, match="|".join(outside)):
                codec.decode(ref.frame_id, data)
        else:
            assert signal_values(name, codec.decode(ref.frame_id, data)) == expected

    check()


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_encode_out_of_range_raises_like_cantools(name: str, codec: Codec) -> None:
    """One signal beyond its range: cantools' strict encode and the codec both refuse."""
    ref = REFERENCE_DB.get_message_by_name(name)

    @st.composite
    def bad_values(draw: st.DrawFn) -> tuple[str, dict[str, Any]]:
        values = draw(values_of(name))
        sig = draw(st.sampled_from(ref.signals))
        values[sig.name] = draw(invalid_value(sig))
        return sig.name, values

    @settings(max_examples=OUT_OF_RANGE_EXAMPLES, **COMMON)
    @given(case=bad_values())
    def check(case: tuple[str, dict[str, Any]]) -> None:
        sig_name, values = case
        # cantools refuses with EncodeError, or OverflowError for values so large that its
        # raw-value computation overflows before its range check (e.g. -1.8e306 V).
        with pytest.raises((cantools.database.EncodeError, OverflowError)):
            ref.encode(values, strict=True)
        with pytest.raises(SignalRangeError, match=sig_name):
            codec.encode(typed(name, values))

    check()


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_wrong_length_raises_frame_length_error(name: str, codec: Codec) -> None:
    """Any payload length other than the DBC's (0..64 bytes) is a FrameLengthError."""
    ref = REFERENCE_DB.get_message_by_name(name)

    @settings(max_examples=200, **COMMON)
    @given(data=st.binary(max_size=64).filter(lambda d: len(d) != ref.length))
    def check(data: bytes) -> None:
        with pytest.raises(FrameLengthError, match=name):
            codec.decode(ref.frame_id, data)

    check()


@settings(max_examples=EXAMPLES, **COMMON)
@given(
    frame_id=st.one_of(st.integers(0, 0x7FF), st.integers(0x800, 0x1FFF_FFFF)),
    data=st.binary(max_size=8),
)
def test_unknown_ids_raise_unknown_frame_error(frame_id: int, data: bytes, codec: Codec) -> None:
    """Every id outside the DBC (11-bit or 29-bit) is an UnknownFrameError, whatever the data."""
    if frame_id in codec.known_ids():
        assert codec.name_of(frame_id)
        return
    with pytest.raises(UnknownFrameError):
        codec.decode(frame_id, data)
    assert frame_id not in codec.decoders()
