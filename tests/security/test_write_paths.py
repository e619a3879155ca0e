"""No API request writes outside the recording directory.

The only operations that create files are `record_start` (a run name) and `run_profile` with
`record: true` (a name built from the client's profile name): both go through
`recorder.run_directory`. The property test throws any text at it; the end-to-end tests send
hostile names through the API's own request handler and then check the file system around the
recording directory for anything new.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sea_daemon.config import load_config
from sea_daemon.errors import ApiError
from sea_daemon.service.api import ApiServer
from sea_daemon.service.lockstep import Lockstep
from sea_daemon.service.recorder import run_directory
from sea_daemon.service.wire import OPS

HOSTILE_NAMES = [
    "../escape",
    "..",
    ".",
    "/etc/passwd",
    "a/../../b",
    "a/b",
    "..\\x",
    "runs/../../x",
    "~root",
    "x" * 300,
    " lead",
    "-rf",
    "\x00",
    "ok\x00../x",
    "link-out",  # a symlink planted in the recording directory, pointing outside
]


@settings(max_examples=500, deadline=None)
@given(
    name=st.one_of(
        st.text(max_size=40),
        st.lists(st.sampled_from(["..", ".", "/", "a", "\\", "\x00", "~", "-"]), max_size=8).map("".join),
    )
)
def test_run_directory_is_inside_the_root_or_refused(
    tmp_path_factory: pytest.TempPathFactory, name: str
) -> None:
    root = tmp_path_factory.getbasetemp() / "prop-runs"
    root.mkdir(exist_ok=True)
    try:
        path = run_directory(root, name)
    except ApiError as exc:
        assert exc.code == "bad_args"
        return
    assert path.parent == root.resolve()
    assert path.name == name and ".." not in path.parts


@pytest.fixture()
def server(tmp_path: Path) -> Iterator[tuple[ApiServer, Path]]:
    outside = tmp_path / "outside"
    outside.mkdir()
    root = tmp_path / "runs"
    root.mkdir()
    (root / "link-out").symlink_to(outside, target_is_directory=True)
    cfg = load_config(overrides={"recording.directory": str(root)})
    dut = Lockstep(cfg)
    api = ApiServer(dut.attach_service(), cfg, str(tmp_path / "sea.sock"))
    yield api, tmp_path
    api.stop()
    dut.close()


def _tree(top: Path) -> set[str]:
    return {str(Path(d) / f) for d, dirs, files in os.walk(top) for f in [*dirs, *files]}


def _request(op: str, args: dict[str, object]) -> bytes:
    return json.dumps({"v": 1, "id": 1, "op": op, "args": args}).encode()


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_record_start_with_a_hostile_name_writes_nothing(server: tuple[ApiServer, Path], name: str) -> None:
    api, top = server
    before = _tree(top)
    reply = json.loads(api.handle_line(_request("record_start", {"name": name})))
    assert reply["ok"] is False and reply["error"]["code"] == "bad_args", reply
    assert _tree(top) == before


@pytest.mark.parametrize("name", ["../../escape", "/tmp/x", "a/b", "..", "link-out"])
def test_a_recorded_profile_with_a_hostile_name_writes_nothing(
    server: tuple[ApiServer, Path], name: str
) -> None:
    api, top = server
    before = _tree(top)
    profile = {"name": name, "segments": [{"type": "hold", "duration": 0.1}]}
    reply = json.loads(api.handle_line(_request("run_profile", {"profile": profile, "record": True})))
    assert reply["ok"] is False, reply
    assert _tree(top) == before


def test_a_plain_name_records_inside_the_recording_directory(server: tuple[ApiServer, Path]) -> None:
    api, top = server
    reply = json.loads(api.handle_line(_request("record_start", {"name": "run-1"})))
    assert reply["ok"] is True, reply
    assert Path(reply["result"]["directory"]).parent == (top / "runs").resolve()
    stopped = json.loads(api.handle_line(_request("record_stop", {})))
    assert stopped["ok"] is True
    assert not list((top / "outside").iterdir())


def test_only_the_recording_ops_take_a_name_or_path() -> None:
    """Tripwire: a new op with a string argument must be added here after checking it writes nothing."""
    with_strings = {op for op, spec in OPS.items() if any(a.kind == "str" for a in spec.values())}
    assert with_strings <= {"record_start", "run_profile", "set_estimator", "auth"}, with_strings
