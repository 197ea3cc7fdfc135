"""A folder's lock, so that one process at a time writes into a run folder.

    with FolderLock(folder / "lock.json", "runs/cartpole"):
        ...   # errors.FolderInUse, in one line, while another live process holds it

The lock is the kernel's (fcntl.flock on the lock file), so it ends with its process however that
ends, SIGKILL included; the file names the holder (process id, host, command, start) for the
message of a process refused. A lock file left by a process that is gone is stale: it is taken over
with a warning. On another host, or without flock, whether its process is gone cannot be told: the
lock is then refused, saying which file to delete once that process has ended. Reentrant within a
process; released on leaving the outermost `with`.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path

from psrl_jax.errors import FolderInUse

try:
    import fcntl
except ImportError:  # not a POSIX system: the lock file alone
    fcntl = None

_HELD: dict[str, list] = {}  # resolved lock file -> [its descriptor, how many `with`s hold it] in this process


def _flocked(path: Path) -> tuple[int | None, bool]:
    """Open `path` (made if missing) and flock it -> (descriptor, whether flock works here); descriptor
    None where another process holds it. Retries where the holder removed the file meanwhile."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        if fcntl is None:
            return fd, False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None, True
        except OSError:  # a file system without flock
            return fd, False
        try:
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                return fd, True
        except FileNotFoundError:
            pass
        os.close(fd)  # released and removed between our open and our flock: lock the file there now


def _holder(path: Path) -> dict:
    """The holder the lock file names ({} where it names none or is being written)."""
    try:
        holder = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return {}
    return holder if isinstance(holder, dict) else {}


def _alive(pid) -> bool:
    """Whether a process of this host has the id `pid` (on Windows, where signal 0 is Ctrl-C, assumed)."""
    if os.name == "nt":
        return True
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def _gone(holder: dict, exclusive: bool) -> bool:
    """Whether the holder a lock file names, once its flock is ours, has no claim on it: it names none
    or this process, or a process of this host that flock (`exclusive`: it works here) or its id shows
    gone. A process of another host cannot be seen from here."""
    if holder.get("pid") in (None, os.getpid()):
        return True
    return holder.get("host") == socket.gethostname() and (exclusive or not _alive(holder["pid"]))


def _who(holder: dict) -> str:
    """"process 4242 on host (train.py, since 2026-12-24 09:41:32)": the holder a lock file names."""
    program = os.path.basename(str(holder.get("command", "?")).split(" ")[0])
    return f"process {holder.get('pid', '?')} on {holder.get('host', '?')} ({program}, since {holder.get('since', '?')})"


class FolderLock:
    """The lock of one folder, held while in a `with` block (see the module docstring)."""

    def __init__(self, path: Path, folder: str):
        self.path, self.folder = Path(path), folder
        self._key = str(self.path.resolve())

    def __enter__(self) -> FolderLock:
        if self._key in _HELD:
            _HELD[self._key][1] += 1
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, exclusive = _flocked(self.path)
        holder = _holder(self.path)
        if fd is None:
            raise self._in_use(holder)
        if not _gone(holder, exclusive):
            os.close(fd)
            raise self._in_use(holder, stale=f"; if that process has ended, delete {self.path}")
        if holder.get("pid") not in (None, os.getpid()):
            print(f"warning: {self.path} names {_who(holder)}, which is gone (killed?): its lock is taken over",
                  file=sys.stderr, flush=True)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S"),
              "command": " ".join([sys.argv[0] or "python", *sys.argv[1:]])[:1000]}
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, json.dumps(me).encode())
        _HELD[self._key] = [fd, 1]
        return self

    def __exit__(self, *exc) -> None:
        held = _HELD[self._key]
        held[1] -= 1
        if held[1] == 0:
            del _HELD[self._key]
            self.path.unlink(missing_ok=True)  # while still locked: a process waiting on it opens a new one
            os.close(held[0])

    def _in_use(self, holder: dict, stale: str = "") -> FolderInUse:
        pid = holder.get("pid")
        stop = f", or stop it with kill -INT {pid} (it checkpoints first)" if pid and not stale else ""
        return FolderInUse(f"{self.folder} is in use by {_who(holder) if holder else 'another process'}; wait for "
                           f"it to end{stop}, then try again{stale}")
