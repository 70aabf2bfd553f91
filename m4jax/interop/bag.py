"""ROS bags through ``rosbags``: a rosbag2 writer (MCAP or sqlite3) and a streaming, type-checked reader.

A written bag is a rosbag2 folder (``metadata.yaml`` + one ``.mcap`` or ``.db3``): ``ros2 bag play FOLDER``,
Foxglove (the ``.mcap`` inside) and any MCAP or rosbag2 reader open it. It is built in a temporary folder beside
the target and renamed into place, so a reader never sees half a bag. Reading yields one message at a time in
log-time order; nothing holds the whole bag in memory.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from m4jax.interop.ros_messages import normalize_type, stamp_ns, typestore


def bag_folder(path: str | os.PathLike) -> Path:
    """The rosbag2 folder of ``path`` (the folder itself, or the folder of a ``.db3`` / ``.mcap`` inside one), or
    ``path`` for a ROS 1 ``.bag``."""
    path = Path(path)
    if path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").exists():
        return path.parent
    return path


def check_bag_target(path: str | os.PathLike) -> Path:
    """``path`` if a bag folder may be written there (absent, or a rosbag2 folder to replace), else a ValueError."""
    path = Path(path)
    if path.exists() and not (path.is_dir() and (path / "metadata.yaml").exists()):
        raise ValueError(f"{path} exists and is not a rosbag2 folder; refusing to replace it (choose a new folder)")
    return path


class BagWriter:
    """Write messages to a rosbag2 folder at ``path``; use as a context manager.

    Args:
        path: the bag folder to create (an existing bag folder there is replaced on a clean exit).
        storage: ``"mcap"`` (default) or ``"sqlite3"``.
    """

    def __init__(self, path: str | os.PathLike, storage: str = "mcap"):
        from rosbags.rosbag2 import StoragePlugin

        if storage not in ("mcap", "sqlite3"):
            raise ValueError(f"bag storage must be 'mcap' or 'sqlite3', got {storage!r}")
        self.path = check_bag_target(path)
        self._plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        # the bag is built as <tmp dir>/<name>, so the storage file inside is <name>.mcap as in the finished bag
        self._tmpdir = self.path.with_name(f".{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        self._tmp = self._tmpdir / self.path.name
        self._conns: dict[str, Any] = {}
        self._writer: Any = None

    def __enter__(self) -> BagWriter:
        from rosbags.rosbag2 import Writer

        self._tmpdir.mkdir(parents=True)
        self._writer = Writer(self._tmp, version=8, storage_plugin=self._plugin)
        self._writer.open()
        return self

    def write(self, topic: str, t_s: float, message) -> None:
        """Write ``message`` on ``topic`` with log time ``t_s`` seconds; a topic's type is fixed by its first message."""
        assert self._writer is not None, "use BagWriter as a context manager"
        msgtype = message.__msgtype__
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=typestore())
        elif conn.msgtype != msgtype:
            raise ValueError(f"topic {topic!r} carries {conn.msgtype}, not {msgtype}")
        self._writer.write(conn, stamp_ns(t_s), typestore().serialize_cdr(message, msgtype))

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._writer is not None
        try:
            self._writer.close()
            if exc_type is None:
                old = None
                if self.path.exists():
                    old = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}.old")
                    os.replace(self.path, old)
                os.replace(self._tmp, self.path)
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
        finally:
            with contextlib.suppress(FileNotFoundError):
                shutil.rmtree(self._tmpdir)


def topics(path: str | os.PathLike) -> dict[str, str]:
    """``{topic: message type}`` of a bag (types as ``pkg/msg/Name``)."""
    from rosbags.highlevel import AnyReader

    with _reader(path) as (reader, _):
        assert isinstance(reader, AnyReader)
        return {c.topic: normalize_type(c.msgtype) for c in reader.connections}


@contextlib.contextmanager
def _reader(path: str | os.PathLike):
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such bag: {path}")
    folder = bag_folder(path)
    try:
        reader = AnyReader([folder], default_typestore=typestore())
        reader.open()
    except Exception as err:  # rosbags' own errors on a file that is not a bag (ReaderError, ...)
        raise ValueError(f"{path}: not a readable ROS 1 / ROS 2 bag ({type(err).__name__}: {err}); give a ROS 1 "
                         ".bag or a rosbag2 folder (metadata.yaml + .mcap/.db3)") from None
    try:
        yield reader, folder
    finally:
        reader.close()


def iter_messages(path: str | os.PathLike, wanted: dict[str, Iterable[str]]) -> Iterator[tuple[str, str, float, Any]]:
    """Stream ``(topic, msgtype, log_time_s, message)`` of the ``wanted`` topics in log-time order.

    Args:
        path: ROS 1 ``.bag``, rosbag2 folder, or a ``.db3`` / ``.mcap`` inside one.
        wanted: ``{topic: accepted message types}`` (``pkg/msg/Name``); an empty tuple accepts any type.

    Raises:
        FileNotFoundError: no such path.
        ValueError: not a bag; a wanted topic is missing (the message lists the bag's topics) or has a type that
            is not accepted (the message names both).
    """
    with _reader(path) as (reader, _):
        have = {c.topic: normalize_type(c.msgtype) for c in reader.connections}
        for topic, types in wanted.items():
            types = tuple(types)
            if topic not in have:
                raise ValueError(f"{path}: no topic {topic!r}; the bag's topics are "
                                 + ", ".join(f"{t} ({m})" for t, m in sorted(have.items())))
            if types and have[topic] not in types:
                raise ValueError(f"{path}: topic {topic!r} is {have[topic]}, expected {' or '.join(types)}")
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, t_ns, raw in reader.messages(connections=conns):
            try:
                message = reader.deserialize(raw, conn.msgtype)
            except Exception as err:  # a message whose bytes do not match its type
                raise ValueError(f"{path}: a message on {conn.topic!r} ({conn.msgtype}) does not decode: {err}") from None
            yield conn.topic, normalize_type(conn.msgtype), t_ns * 1e-9, message
