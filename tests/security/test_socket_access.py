"""The API socket: mode 0660 and a peer-credential (SO_PEERCRED) check, tried by a second user.

As root the tests create throwaway users and a group (useradd/groupadd, removed afterwards) and
connect as them from a child process: the file mode alone stops a stranger; with the file made
world-writable (a mistake an admin could make) SO_PEERCRED still refuses; a member of
`api.group` gets in. Without root these skip, saying why; the mode test runs anyway.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from security_helpers import Group, SecondUser, can_make_users

from sea_daemon.config import load_config
from sea_daemon.service.api import ApiServer
from sea_daemon.service.lockstep import Lockstep

NO_USERS = can_make_users()
needs_root = pytest.mark.skipif(bool(NO_USERS), reason=NO_USERS or "root")


@pytest.fixture()
def shared_dir() -> Iterator[Path]:
    """A folder other users may traverse (pytest's tmp_path is private to root)."""
    with tempfile.TemporaryDirectory(prefix="sea-sec-") as tmp:
        os.chmod(tmp, 0o755)
        yield Path(tmp)


def _server(folder: Path, group: str = "") -> tuple[Lockstep, ApiServer]:
    cfg = load_config(overrides={"api.group": group, "recording.directory": str(folder / "runs")})
    dut = Lockstep(cfg)
    api = ApiServer(dut.attach_service(), cfg, str(folder / "sea.sock"))
    api.start()
    return dut, api


@pytest.fixture()
def stranger() -> Iterator[SecondUser]:
    if NO_USERS:
        pytest.skip(NO_USERS)
    user = SecondUser("stranger")
    yield user
    user.remove()


def test_socket_file_is_0660_and_answers_its_owner(shared_dir: Path) -> None:
    dut, api = _server(shared_dir)
    try:
        st = os.stat(api.path)
        assert stat.S_ISSOCK(st.st_mode)
        assert stat.S_IMODE(st.st_mode) == 0o660
        assert st.st_uid == os.geteuid()
        reply = api.handle_line(b'{"v": 1, "id": 1, "op": "status"}')
        assert b'"ok": true' in reply
    finally:
        api.stop()
        dut.close()
    assert not Path(api.path).exists()  # removed on stop


@needs_root
def test_another_user_cannot_open_the_socket(shared_dir: Path, stranger: SecondUser) -> None:
    dut, api = _server(shared_dir)
    try:
        assert stranger.connect_as(api.path)["outcome"] == "EACCES"
    finally:
        api.stop()
        dut.close()


@needs_root
def test_peer_credentials_refuse_another_user_even_through_a_world_writable_socket(
    shared_dir: Path, stranger: SecondUser
) -> None:
    dut, api = _server(shared_dir)
    try:
        os.chmod(api.path, 0o666)  # an admin's mistake: the file no longer protects the API
        report = stranger.connect_as(api.path)
        assert report["outcome"] == "answer", report
        assert report["reply"]["ok"] is False and report["reply"]["error"]["code"] == "forbidden"
        assert api.requests == 0  # the request was never read
    finally:
        api.stop()
        dut.close()


@needs_root
def test_a_member_of_the_api_group_is_let_in_and_a_non_member_is_not(shared_dir: Path) -> None:
    group = Group("api")
    member = SecondUser("member", extra_group=group.name)
    outsider = SecondUser("outsider")
    try:
        dut, api = _server(shared_dir, group=group.name)
        try:
            st = os.stat(api.path)
            assert st.st_gid == group.gid and stat.S_IMODE(st.st_mode) == 0o660
            report = member.connect_as(api.path)
            assert report["outcome"] == "answer" and report["reply"]["ok"] is True, report
            assert report["reply"]["id"] == 7 and "lifecycle" in report["reply"]["result"]
            assert outsider.connect_as(api.path)["outcome"] == "EACCES"
            os.chmod(api.path, 0o666)
            refused = outsider.connect_as(api.path)
            assert refused["reply"]["error"]["code"] == "forbidden", refused
        finally:
            api.stop()
            dut.close()
    finally:
        member.remove()
        outsider.remove()
        group.remove()
