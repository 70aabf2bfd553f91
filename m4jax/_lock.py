"""One run per output folder: an advisory lock file holding its owner's pid, with stale-lock detection.

``with folder_lock(out, "m4jax train"):`` creates ``out/.m4jax.lock`` exclusively (``O_CREAT | O_EXCL``), writing
``{"pid", "host", "command", "started"}``. A second run on the same folder finds the file and raises
:class:`FolderLocked` naming the owner, unless the owner is gone (same host, pid not alive, or the file is
unreadable and older than a minute): that stale lock is removed and taken over. The lock file is removed on exit.
Advisory: it keeps m4jax's own writers (``label``, ``train``) apart, not other programs.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

LOCK_NAME = ".m4jax.lock"


class FolderLocked(RuntimeError):
    """Another live run holds the folder's lock."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _stale(lock: Path) -> bool | None:
    """Whether the lock file's owner is gone; None when the file itself is gone (released meanwhile)."""
    try:
        info = json.loads(lock.read_text())
        pid, host = int(info["pid"]), str(info["host"])
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError):  # torn or foreign: stale once it is old
        try:
            return time.time() - lock.stat().st_mtime > 60
        except FileNotFoundError:
            return None
    return host == socket.gethostname() and not _alive(pid)


def _owner(lock: Path) -> str:
    try:
        info = json.loads(lock.read_text())
        return f"pid {info['pid']} on {info['host']} ({info.get('command', '?')}, since {info.get('started', '?')})"
    except (OSError, ValueError, KeyError, TypeError):
        return "an unknown process"


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, command: str) -> Iterator[Path]:
    """Hold ``folder``'s lock for the block (the folder is created if missing); see the module doc."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    body = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                       "started": time.strftime("%Y-%m-%dT%H:%M:%S")}).encode()
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            stale = _stale(lock)
            if stale is None:  # released between the two calls: try again (never unlink: it may be a new owner's)
                continue
            if stale:
                with contextlib.suppress(FileNotFoundError):
                    lock.unlink()
                continue
            raise FolderLocked(f"{folder} is in use by another run: {_owner(lock)}; wait for it, or remove "
                               f"{lock} if that run is gone") from None
        with os.fdopen(fd, "wb") as f:
            f.write(body)
        break
    else:
        raise FolderLocked(f"{folder}: could not take the lock {lock} (another run keeps taking it)")
    try:
        yield lock
    finally:
        with contextlib.suppress(FileNotFoundError):
            if lock.read_bytes() == body:
                lock.unlink()
