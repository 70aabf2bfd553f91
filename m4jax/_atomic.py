"""Atomic file writes: readers see the old file or the whole new one, never half of it."""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    """The process's umask, read without changing it (Linux ``/proc``), else by setting and restoring it."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    umask = os.umask(0)
    os.umask(umask)
    return umask


def check_target(path: str | os.PathLike) -> Path:
    """``path`` as a :class:`Path` if it is absent or a regular file (a symlink counts as what it points at).

    Raises:
        IsADirectoryError: ``path`` is a directory.
        ValueError: ``path`` is another kind of file (a device such as ``/dev/full``, a FIFO, a socket), which a
            rename would replace by a regular file.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return path
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(f"{path} is a directory, not a file to write")
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{path} exists and is not a regular file (a device, FIFO or socket); refusing to replace it")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, mode: int = 0o666, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit, flush it to disk and rename it onto ``path``.

    The caller writes the whole file to the yielded path (it does not exist yet). The temporary name is
    ``.<name>.<pid>.<random>.tmp<suffix>`` in ``path``'s folder (created if missing), unique per writer, so
    concurrent writers of one target never share a temporary file; ``suffix`` defaults to ``path``'s own
    extension, so writers that choose a format or append an extension by the name (``np.savez`` adds
    ``.npz``, ``savefig`` picks the format) write the same bytes as to ``path`` itself.

    On an exception the temporary file is removed and ``path`` is left as it was; so is ``path`` when the
    process dies mid-write (a temporary file may then remain). ``mode`` is the permission of the finished file
    before the umask (``0o666``: what a plain ``open(path, "w")`` gives).

    Raises:
        IsADirectoryError, ValueError: ``path`` exists and is not a regular file (:func:`check_target`), before
            anything is written.
        FileNotFoundError: the caller wrote nothing to the temporary path.
        OSError: writing, flushing or renaming failed (disk full, read-only folder); the message names ``path``
            and the temporary file is gone.
    """
    path = check_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(err.errno, f"cannot write {path}: cannot create its folder ({err.strerror or err})") from err
    suffix = path.suffix if suffix is None else suffix
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{suffix}")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, mode & ~_umask())
        check_target(path)  # it may have become a directory or a device while the file was written
        os.replace(tmp, path)
    except OSError as err:  # disk full, folder read-only...: say which file, whatever call failed
        if isinstance(err, IsADirectoryError | FileNotFoundError) and str(path) in str(err):
            raise
        raise OSError(err.errno, f"cannot write {path}: {err.strerror or err}") from err
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_bytes(path: str | os.PathLike, data: bytes, mode: int = 0o666) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`); returns ``path``."""
    with atomic_path(path, mode=mode) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str, mode: int = 0o666) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_path`); returns ``path``."""
    with atomic_path(path, mode=mode) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
