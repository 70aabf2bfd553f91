"""Exit codes of every ``m4jax`` command (docs/exit-codes.md), and the one place errors become them.

====  ==========  ===============================================================================================
code  name        meaning
====  ==========  ===============================================================================================
0     OK          done
2     NO_PLAN     the command ran, but there is no plan: the goal is unreachable
64    USAGE       bad command line: unknown flag, a value out of its range, options that contradict each other
65    DATA        an input file's contents are wrong (malformed, truncated, wrong shape, non-finite, out of range)
66    NO_INPUT    an input file or folder is missing or cannot be read
73    BUSY        another run holds the output folder's lock
74    IO          an output cannot be written (read-only or impossible folder, a directory or device as target,
                  disk full); nothing half-written is left behind
====  ==========  ===============================================================================================
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

OK, NO_PLAN, USAGE, DATA, NO_INPUT, BUSY, IO = 0, 2, 64, 65, 66, 73, 74


class CliError(Exception):
    """An error a command reports as ``PROG: error: MESSAGE`` and exits with ``code``."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


@contextlib.contextmanager
def usage() -> Iterator[None]:
    """Inside: a ``ValueError``/``KeyError`` is a usage error (the command line's numbers or names)."""
    try:
        yield
    except CliError:
        raise
    except (ValueError, KeyError) as err:
        raise CliError(USAGE, _text(err)) from err


@contextlib.contextmanager
def data() -> Iterator[None]:
    """Inside: reading input files. Bad contents -> DATA, a missing/unreadable file -> NO_INPUT."""
    try:
        yield
    except CliError:
        raise
    except (FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError) as err:
        raise CliError(NO_INPUT, _text(err)) from err
    except (ValueError, KeyError, EOFError) as err:
        raise CliError(DATA, _text(err)) from err


def _text(err: BaseException) -> str:
    return str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)


def check_output(path: str | os.PathLike, what: str = "output") -> Path:
    """``path`` if a file can be written there: absent or a regular file, in a folder that exists (or can be
    made) and is writable. Else ``CliError(IO)`` naming ``what`` and ``path``. Call it before the work."""
    from m4jax._atomic import check_target

    path = Path(path)
    try:
        check_target(path)
    except (OSError, ValueError) as err:  # a directory, a device, a path through a file
        raise CliError(IO, f"{what} {path}: {getattr(err, 'strerror', None) if isinstance(err, NotADirectoryError) else err}") from None
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise CliError(IO, f"{what} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CliError(IO, f"{what} {path}: folder {parent} is not writable")
    return path


def check_output_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """A folder to write into: existing and writable, or creatable. Else ``CliError(IO)``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise CliError(IO, f"{what} {path} exists and is not a folder")
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise CliError(IO, f"{what} {path}: {probe} is not a writable folder")
    return path


def parse(cls, argv, **kw):
    """``tyro.cli(cls, args=argv, **kw)`` with tyro's usage exit (2) mapped to :data:`USAGE`."""
    import tyro

    try:
        return tyro.cli(cls, args=argv, **kw)
    except SystemExit as err:
        if err.code == 2:
            raise SystemExit(USAGE) from None
        raise


def run(prog: str, fn: Callable[[], int | None]) -> int:
    """Call ``fn`` and turn its errors into the documented exit codes, printing ``PROG: error: ...``."""
    try:
        return int(fn() or 0)
    except SystemExit as err:  # tyro's usage error (2, mapped to 64 by parse) or --help (0)
        if err.code in (2, USAGE):
            return USAGE
        if err.code in (0, None):
            return OK
        raise
    except CliError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return err.code
    except OSError as err:  # writing an output failed mid-way (disk full, permissions changed)
        print(f"{prog}: error: {err}", file=sys.stderr)
        return IO
