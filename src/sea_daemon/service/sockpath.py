"""Claiming a Unix socket's path: whatever is there is reported, never followed or deleted,
except a stale socket (one nobody listens on, left by a daemon that died)."""

from __future__ import annotations

import os
import socket
import stat

from sea_daemon.errors import SeaError

#: The e-stop datagram socket sits beside the API socket, with this suffix.
ESTOP_SUFFIX = ".estop"


def default_socket_path() -> str:
    """$XDG_RUNTIME_DIR/sea-daemon.sock, else /run/sea-daemon.sock (root) or /tmp/sea-daemon-UID."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime:
        return os.path.join(runtime, "sea-daemon.sock")
    if os.geteuid() == 0:
        return "/run/sea-daemon.sock"
    return f"/tmp/sea-daemon-{os.geteuid()}.sock"


def send_estop_datagram(api_path: str) -> bool:
    """One datagram to the loop's e-stop socket beside `api_path`: latched in the loop's next
    cycle whatever the service process is doing. True if it was delivered to the socket."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        try:
            sock.sendto(b"estop", api_path + ESTOP_SUFFIX)
        except OSError:
            return False
    return True


def claim_socket_path(path: str) -> None:
    """Make `path` free for bind(): remove a stale socket there, refuse anything else."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise SeaError(f"cannot inspect the socket path {path}: {exc.strerror}") from exc
    mode = st.st_mode
    if stat.S_ISLNK(mode):
        target = os.readlink(path)
        raise SeaError(
            f"{path} is a symbolic link (to {target}), not a socket: not followed; "
            "remove it or set api.socket_path elsewhere"
        )
    if stat.S_ISDIR(mode):
        raise SeaError(f"{path} is a directory, not a socket: remove it or set api.socket_path elsewhere")
    if not stat.S_ISSOCK(mode):
        raise SeaError(
            f"{path} is a {_kind(mode)}, not a socket: not deleted; "
            "remove it or set api.socket_path elsewhere"
        )
    kind = socket.SOCK_DGRAM if path.endswith(ESTOP_SUFFIX) else socket.SOCK_STREAM
    probe = socket.socket(socket.AF_UNIX, kind)
    try:
        probe.connect(path)
    except (ConnectionRefusedError, FileNotFoundError):
        os.unlink(path)  # a stale socket from a daemon that died
        return
    except OSError as exc:
        raise SeaError(f"cannot probe the socket at {path}: {exc.strerror}") from exc
    finally:
        probe.close()
    raise SeaError(f"another daemon is already serving {path}")


def _kind(mode: int) -> str:
    if stat.S_ISREG(mode):
        return "regular file"
    if stat.S_ISFIFO(mode):
        return "named pipe"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "device file"
    return "file of an unknown kind"
