"""The four fuzz targets as byte-input oracles, shared by the hypothesis tests and atheris.

Each `check_<target>(data)` feeds arbitrary bytes to one input surface of the daemon and
returns normally when the result honours the contract: either a valid value (with its own
invariants checked) or the project's own error type. Anything else escapes: another exception
type, or an AssertionError when a returned value breaks an invariant. `tools/fuzz.py` runs them
under atheris (coverage-guided); `test_fuzz_properties.py` under hypothesis; the regression
test replays every input kept in `tests/data/fuzz/<target>/`.
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from sea_daemon.config import Config, config_from_mapping, load_config, to_mapping
from sea_daemon.errors import ApiError, ConfigError, ProtocolError
from sea_daemon.profiles import MAX_DURATION_S, Profile, load_profile
from sea_daemon.protocol.codec import Codec, load_codec
from sea_daemon.protocol.messages import MESSAGE_TYPES
from sea_daemon.service import wire

#: The API's ceiling on a profile's peak (limits.torque_max default) and the loop rate used to
#: compile accepted profiles, as `ApiServer._run_profile` does.
PROFILE_MAX_TORQUE = 20.0
PROFILE_RATE_HZ = 1000.0

_codec: Codec | None = None
_scratch: Path | None = None


def codec() -> Codec:
    """The default-node-id codec, loaded once."""
    global _codec
    if _codec is None:
        _codec = load_codec()
    return _codec


def _scratch_file(suffix: str) -> Path:
    """A per-process file the loaders read the input from (the real path: bytes on disk)."""
    global _scratch
    if _scratch is None:
        given = os.environ.get("SEA_FUZZ_SCRATCH")  # tools/fuzz.py passes a folder it removes
        if given:
            _scratch = Path(given)
        else:
            base = Path("/dev/shm") if os.access("/dev/shm", os.W_OK) else Path(tempfile.gettempdir())
            _scratch = Path(tempfile.mkdtemp(prefix="sea-fuzz-", dir=base))
            atexit.register(shutil.rmtree, _scratch, True)
    return _scratch / f"input{suffix}"


def frame_of(data: bytes) -> tuple[int, bytes]:
    """Bytes -> (frame id, payload): the first two bytes give an 11-bit id, the rest the data."""
    if len(data) < 2:
        return (data[0] if data else 0), b""
    return int.from_bytes(data[:2], "little") & 0x7FF, data[2:]


def frame_bytes(frame_id: int, payload: bytes) -> bytes:
    """The inverse of `frame_of`, for writing seeds."""
    return (frame_id & 0x7FF).to_bytes(2, "little") + payload


# -- the targets -------------------------------------------------------------------------------


def check_frame_decoder(data: bytes) -> None:
    """codec.decode on any id and bytes: a typed message that re-encodes to itself, or ProtocolError."""
    c = codec()
    frame_id, payload = frame_of(data)
    try:
        msg = c.decode(frame_id, payload)
    except ProtocolError:
        return
    assert type(msg) in MESSAGE_TYPES.values(), type(msg)
    fid, encoded = c.encode(msg)
    assert c.decode(fid, encoded) == msg, (msg, encoded.hex())
    assert len(encoded) == len(payload)


def check_config_loader(data: bytes) -> None:
    """load_config on any file content: a Config that round-trips, or ConfigError."""
    path = _scratch_file(".yaml")
    path.write_bytes(data)
    try:
        cfg = load_config(path)
    except ConfigError:
        return
    assert isinstance(cfg, Config)
    assert config_from_mapping(to_mapping(cfg)) == cfg


def check_config_mapping(value: object) -> None:
    """config_from_mapping on any parsed value: a Config, or ConfigError."""
    try:
        cfg = config_from_mapping(value)  # type: ignore[arg-type]
    except ConfigError:
        return
    assert isinstance(cfg, Config)


def check_profile_loader(data: bytes) -> None:
    """load_profile on any file content, as the API loads one: a profile whose compiled
    reference is finite and within the torque limit, or ConfigError."""
    path = _scratch_file(".profile.yaml")
    path.write_bytes(data)
    try:
        profile = load_profile(path, PROFILE_MAX_TORQUE)
    except ConfigError:
        return
    check_profile_value(profile)


def check_profile_value(profile: Profile) -> None:
    """Invariants of an accepted profile."""
    assert isinstance(profile, Profile)
    assert 0.0 < profile.duration <= MAX_DURATION_S
    ref = profile.compile(PROFILE_RATE_HZ)
    assert ref, "an accepted profile has at least one sample"
    assert all(math.isfinite(v) and abs(v) <= PROFILE_MAX_TORQUE for v in ref), "reference out of bounds"


def check_api_request(data: bytes) -> None:
    """wire.parse_request on any bytes: a checked (id, op, args), or ApiError."""
    try:
        rid, op, args = wire.parse_request(data)
    except ApiError:
        return
    assert rid is None or (isinstance(rid, int) and not isinstance(rid, bool))
    assert op in wire.OPS
    schema = wire.OPS[op]
    assert set(args) <= set(schema)
    for name, spec in schema.items():
        if spec.required:
            assert name in args
    for name, value in args.items():
        if schema[name].kind == "num":
            assert isinstance(value, float) and math.isfinite(value)


TARGETS: dict[str, Callable[[bytes], None]] = {
    "frame_decoder": check_frame_decoder,
    "config_loader": check_config_loader,
    "profile_loader": check_profile_loader,
    "api_request": check_api_request,
}

#: Where seeds and regression inputs of each target live.
DATA_DIR = Path(__file__).resolve().parents[1] / "data" / "fuzz"


def corpus_files(target: str) -> list[Path]:
    """Every kept input of `target` (seeds, crashes found, hand-written regressions)."""
    folder = DATA_DIR / target
    return (
        sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
        if folder.is_dir()
        else []
    )
