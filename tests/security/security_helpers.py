"""A throwaway second user (and group) for the API socket tests, created with useradd as root.

`SecondUser` makes a system user with its own primary group plus, optionally, membership of
an extra group; `connect_as` runs a stdlib-only client in a child process with that user's
uid/gids and reports what happened: "EACCES" (the socket file's mode refused it), the
daemon's "forbidden" answer (SO_PEERCRED refused it) or the status answer (allowed).
"""

from __future__ import annotations

import grp
import json
import os
import pwd
import shutil
import subprocess
import sys
from typing import Any

CLIENT = r"""
import json, socket, sys
s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
s.settimeout(5)
try:
    s.connect(sys.argv[1])
except PermissionError:
    print(json.dumps({"outcome": "EACCES"})); sys.exit(0)
try:
    s.sendall(b'{"v": 1, "id": 7, "op": "status"}\n')
except OSError:
    pass  # a refusing server may already have answered and closed: read what it sent
data = b""
try:
    while not data.endswith(b"\n"):
        chunk = s.recv(65536)
        if not chunk:
            break
        data += chunk
except OSError as exc:
    if not data:
        print(json.dumps({"outcome": "closed", "error": str(exc)})); sys.exit(0)
print(json.dumps({"outcome": "answer", "reply": json.loads(data) if data else None}))
"""


def client_python() -> str | None:
    """An interpreter other users can run (the venv's may live in a private home)."""
    for candidate in (sys.executable, "/usr/bin/python3", "/usr/local/bin/python3", shutil.which("python3")):
        if not candidate:
            continue
        path = os.path.realpath(candidate)
        parts = [os.path.dirname(path)]
        while parts[-1] != "/":
            parts.append(os.path.dirname(parts[-1]))
        # executable by "other", and every folder above it traversable by "other"
        if os.stat(path).st_mode & 0o001 and all(os.stat(d).st_mode & 0o001 for d in parts):
            return path
    return None


def can_make_users() -> str:
    """'' when this process may create users and run a client as them, else why not."""
    if os.geteuid() != 0:
        return "needs root to create a second user (useradd)"
    missing = [t for t in ("useradd", "userdel", "groupadd", "groupdel") if shutil.which(t) is None]
    if missing:
        return f"missing {', '.join(missing)}"
    if client_python() is None:
        return "no Python interpreter that another user may run"
    return ""


class SecondUser:
    """A system user `sea-t<pid>-<tag>` with its own group, optionally in `extra_group` too."""

    def __init__(self, tag: str, extra_group: str | None = None) -> None:
        self.name = f"sea-t{os.getpid()}-{tag}"[:31]
        args = ["useradd", "--system", "--no-create-home", "--user-group", "--shell", "/usr/sbin/nologin"]
        if extra_group:
            args += ["--groups", extra_group]
        subprocess.run([*args, self.name], check=True, capture_output=True)
        pw = pwd.getpwnam(self.name)
        self.uid, self.gid = pw.pw_uid, pw.pw_gid
        self.groups = os.getgrouplist(self.name, self.gid)

    def remove(self) -> None:
        """Delete the user (and its user group)."""
        subprocess.run(["userdel", self.name], capture_output=True)
        subprocess.run(["groupdel", self.name], capture_output=True)

    def connect_as(self, socket_path: str) -> dict[str, Any]:
        """Run the client as this user against `socket_path`; its report."""
        proc = subprocess.run(
            [client_python() or sys.executable, "-I", "-c", CLIENT, socket_path],
            user=self.uid,
            group=self.gid,
            extra_groups=self.groups,
            capture_output=True,
            text=True,
            timeout=30,
            cwd="/",
        )
        assert proc.returncode == 0, proc.stderr
        report: dict[str, Any] = json.loads(proc.stdout)
        return report


class Group:
    """A throwaway system group."""

    def __init__(self, tag: str) -> None:
        self.name = f"sea-g{os.getpid()}-{tag}"[:31]
        subprocess.run(["groupadd", "--system", self.name], check=True, capture_output=True)
        self.gid = grp.getgrnam(self.name).gr_gid

    def remove(self) -> None:
        """Delete the group."""
        subprocess.run(["groupdel", self.name], capture_output=True)
