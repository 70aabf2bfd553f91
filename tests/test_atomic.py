"""m4jax._atomic.atomic_path: old file or whole new file, never half; no temp file left; non-regular targets refused."""

import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from m4jax._atomic import atomic_path, check_target, write_text


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_clean_write_replaces_and_leaves_no_temp(tmp_path):
    target = tmp_path / "sub" / "out.txt"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and not tmp.exists() and tmp.name.endswith(".txt")
        tmp.write_text("new")
    assert target.read_text() == "new"
    assert _leftovers(target.parent) == []


def test_exception_mid_write_keeps_the_old_file_and_removes_the_temp(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(target) as tmp:
            tmp.write_text("half of the new")
            raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert _leftovers(tmp_path) == []


def test_process_killed_mid_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.npz"
    np.savez(target, a=np.arange(3))
    code = textwrap.dedent(f"""
        import os
        from m4jax._atomic import atomic_path
        with atomic_path({str(target)!r}) as tmp:
            with open(tmp, "wb") as f:
                f.write(b"PK half a zip")
                f.flush()
                os._exit(9)  # dies inside the write: no cleanup, no rename
    """)
    assert subprocess.run([sys.executable, "-c", code]).returncode == 9
    with np.load(target) as z:
        assert np.array_equal(z["a"], np.arange(3))


def test_numpy_writes_exactly_the_target_name(tmp_path):
    for name in ("plan.npz", "plan.bin", "plan"):
        target = tmp_path / name
        with atomic_path(target, suffix=".npz") as tmp:
            np.savez(tmp, a=np.arange(4))
        with np.load(target) as z:
            assert np.array_equal(z["a"], np.arange(4))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan", "plan.bin", "plan.npz"]


def test_unique_temp_names_per_writer(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_path(target) as a, atomic_path(target) as b:
        assert a != b and str(os.getpid()) in a.name
        a.write_text("a")
        b.write_text("b")
    assert target.read_text() == "a"  # the outer writer finishes last
    assert _leftovers(tmp_path) == []


def test_mode_is_applied_under_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_text(tmp_path / "a.txt", "x")
        with atomic_path(tmp_path / "b.txt", mode=0o600) as tmp:
            tmp.write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600


def test_non_regular_targets_are_refused(tmp_path):
    folder = tmp_path / "folder"
    folder.mkdir()
    with pytest.raises(IsADirectoryError):
        with atomic_path(folder) as tmp:
            tmp.write_text("x")
    assert folder.is_dir()
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        with atomic_path(fifo) as tmp:
            tmp.write_text("x")
    sock_path = tmp_path / "sock"
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(sock_path))
        with pytest.raises(ValueError, match="not a regular file"):
            check_target(sock_path)
    if os.path.exists("/dev/null"):  # a device node (as root, a rename would replace it)
        with pytest.raises(ValueError, match="not a regular file"):
            check_target("/dev/null")
    assert _leftovers(tmp_path) == []
    link = tmp_path / "link"
    link.symlink_to(folder)
    with pytest.raises(IsADirectoryError):
        check_target(link)


def test_nothing_written_is_an_error_and_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(FileNotFoundError):
        with atomic_path(target):
            pass
    assert target.read_text() == "old"


def test_plan_cli_refuses_a_device_as_png(capsys):
    from m4jax.planning.cli import main

    assert main(["--scenario", "step", "--png", "/dev/null"]) == 74  # m4jax._exit.IO
    assert "not a regular file" in capsys.readouterr().err
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")
