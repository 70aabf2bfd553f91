"""Hostile command lines, files and disks: each repro of issue 29 is a clear error with its documented exit code
(m4jax/_exit.py, docs/cli-exit-codes.md) or a correct answer, and leaves no temporary file behind."""

import errno
import os
from pathlib import Path

import numpy as np
import pytest

from m4jax import _exit

S = ["--start", "0.6,1.5", "--goal", "2.4,1.5"]


def _leftovers(folder):
    return [p.name for p in folder.rglob("*") if ".tmp" in p.name]


@pytest.fixture
def flat(tmp_path):
    p = tmp_path / "W.npz"
    np.savez(p, height=np.zeros((30, 30), np.float32), resolution=0.1)
    return p


def _plan(argv, capsys):
    from m4jax.planning.cli import main

    rc = main(argv)
    return rc, capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ plan outputs


@pytest.mark.parametrize("flag", ["--png", "--save"])
def test_plan_refuses_a_directory_as_output_before_planning(flag, flat, tmp_path, capsys):
    rc, err = _plan(["--heightmap", str(flat), *S, flag, str(tmp_path)], capsys)
    assert rc == _exit.IO and f"{flag} {tmp_path}: {tmp_path} is a directory" in err


def test_plan_refuses_dev_full_and_a_path_through_a_file(flat, capsys):
    rc, err = _plan(["--heightmap", str(flat), *S, "--png", "/dev/full"], capsys)
    assert rc == _exit.IO and "/dev/full exists and is not a regular file" in err
    assert os.path.exists("/dev/full") and not os.path.isfile("/dev/full")
    rc, err = _plan(["--heightmap", str(flat), *S, "--png", f"{flat}/x.png"], capsys)
    assert rc == _exit.IO and f"--png {flat}/x.png: Not a directory" in err


def test_plan_refuses_a_read_only_folder(flat, tmp_path, capsys, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    if os.geteuid() == 0:  # root may write anywhere: make the permission check see what a user would
        real = os.access
        monkeypatch.setattr(_exit.os, "access", lambda p, m: False if Path(p) == ro else real(p, m))
    rc, err = _plan(["--heightmap", str(flat), *S, "--save", str(ro / "p.npz")], capsys)
    assert rc == _exit.IO and f"folder {ro} is not writable" in err
    assert list(ro.iterdir()) == []


def test_plan_makes_a_missing_folder(flat, tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "p.npz"
    rc, _ = _plan(["--heightmap", str(flat), *S, "--save", str(out)], capsys)
    assert rc == _exit.OK and set(np.load(out).files) >= {"height", "value", "waypoints", "resolution", "origin", "frame_id"}


@pytest.mark.parametrize("flag", ["--png", "--save"])
def test_full_disk_names_the_file_and_leaves_no_temp(flag, flat, tmp_path, capsys, monkeypatch):
    import m4jax._atomic as atomic

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full)
    out = tmp_path / ("p.png" if flag == "--png" else "p.npz")
    rc, err = _plan(["--heightmap", str(flat), *S, flag, str(out)], capsys)
    assert rc == _exit.IO and f"cannot write {out}: No space left on device" in err
    assert not out.exists() and _leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------------ exit codes


def test_plan_exit_codes(flat, tmp_path, capsys):
    assert _plan(["--bogus"], capsys)[0] == _exit.USAGE  # tyro's own usage error (2) is mapped to 64
    rc, err = _plan(["--energy.drive-power-W", "0"], capsys)
    assert rc == _exit.USAGE and "power_W must be finite, > 0" in err
    rc, err = _plan(["--heightmap", str(flat), "--start", "99,99", "--goal", "1,1"], capsys)
    assert rc == _exit.USAGE and "start (99, 99) is off the map" in err
    bad = tmp_path / "g.npz"
    bad.write_bytes(b"garbage")
    rc, err = _plan(["--heightmap", str(bad), *S], capsys)
    assert rc == _exit.DATA and "not a readable .npz file" in err
    rc, err = _plan(["--heightmap", str(tmp_path / "none.npz"), *S], capsys)
    assert rc == _exit.NO_INPUT and "does not exist" in err
    wall = tmp_path / "wall.npz"
    h = np.zeros((30, 30), np.float32)
    h[:, 15] = 1.0
    np.savez(wall, height=h, resolution=0.1)
    rc, _ = _plan(["--heightmap", str(wall), *S, "--modes", "drive"], capsys)
    assert rc == _exit.NO_PLAN


def test_scenarios_usage_error(capsys):
    from m4jax.planning.cli import scenarios_main

    assert scenarios_main(["--energy.speed-mps", "nan"]) == _exit.USAGE
    assert "speed_mps must be finite" in capsys.readouterr().err


def test_dispatcher_maps_tyro_usage_errors():
    from m4jax.cli import main

    assert main(["plan", "--no-such-flag"]) == _exit.USAGE
    assert main(["no-such-command"]) == _exit.USAGE


# ------------------------------------------------------------------------------------------------ m4jax map


def _seq(path, t=3, **over):
    rng = np.random.default_rng(0)
    pts = rng.normal(0, 1, (t, 40, 3)).astype(np.float32)
    pts[..., 2] = -1.0 - np.abs(pts[..., 2])
    poses = np.tile(np.array([1.0, 0, 0, 0, 0, 0, 1.0]), (t, 1))
    poses[:, 4] = np.arange(t) * 0.3
    arrays = dict(points=pts, poses=poses, stamps=0.1 * np.arange(t))
    arrays.update(over)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


def _map(argv, capsys):
    from m4jax.mapping.cli import main

    rc = main(argv)
    return rc, capsys.readouterr()


@pytest.mark.parametrize("content, code, words", [
    (b"", _exit.DATA, "empty, truncated or corrupt"),
    (None, _exit.DATA, "empty, truncated or corrupt"),  # a truncated npz
    ("pickle", _exit.DATA, "never loaded"),
])
def test_map_unreadable_sequences(tmp_path, capsys, content, code, words):
    p = tmp_path / "s.npz"
    if content == "pickle":  # an object array: numpy would advise allow_pickle=True
        np.savez(p, points=np.array([{}], dtype=object), poses=np.zeros((1, 7)))
    elif content is None:
        _seq(p)
        p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    else:
        p.write_bytes(content)
    rc, out = _map(["--sequence", str(p), "--out", str(tmp_path / "m")], capsys)
    assert rc == code and words in out.err and str(p) in out.err
    assert "allow_pickle" not in out.err and "Traceback" not in out.err


def test_map_random_bytes_never_advise_allow_pickle(tmp_path, capsys):
    rng = np.random.default_rng(1)
    for i in range(20):
        p = tmp_path / f"r{i}.npz"
        p.write_bytes(rng.bytes(int(rng.integers(1, 300))))
        rc, out = _map(["--sequence", str(p), "--out", str(tmp_path / "m")], capsys)
        assert rc == _exit.DATA and "allow_pickle" not in out.err and str(p) in out.err


@pytest.mark.parametrize("over, words", [
    ({"stamps": np.zeros((3, 2))}, "stamps must be (T,) = (3,), one per pose, got (3, 2)"),
    ({"stamps": np.zeros(1)}, "stamps must be (T,) = (3,), one per pose, got (1,)"),
    ({"truth_height": np.zeros((8, 8))}, "truth_height needs truth_resolution"),
])
def test_map_inconsistent_sequences(tmp_path, capsys, over, words):
    p = _seq(tmp_path / "s.npz", **over)
    rc, out = _map(["--sequence", str(p), "--out", str(tmp_path / "m")], capsys)
    assert rc == _exit.DATA and words in out.err


def test_map_negative_counts(tmp_path, capsys):
    p = tmp_path / "s.npz"
    np.savez(p, points_flat=np.zeros((4, 3), np.float32), counts=np.array([5, -1]), poses=np.tile([1.0, 0, 0, 0, 0, 0, 1], (2, 1)))
    rc, out = _map(["--sequence", str(p), "--out", str(tmp_path / "m")], capsys)
    assert rc == _exit.DATA and "counts must be >= 0, got -1 at cloud 1" in out.err


def test_map_skips_a_nan_pose_and_counts_it(tmp_path, capsys):
    import json

    poses = np.tile(np.array([1.0, 0, 0, 0, 0, 0, 1.0]), (3, 1))
    poses[:, 4] = [0.0, 0.3, 0.6]
    poses[1, 5] = np.nan
    p = _seq(tmp_path / "s.npz", poses=poses)
    rc, out = _map(["--sequence", str(p), "--out", str(tmp_path / "m"), "--json"], capsys)
    assert rc == _exit.OK, out.err
    assert "skipped 1 cloud(s) whose pose is not finite" in out.err
    m = json.loads(out.out)
    assert m["skipped_bad_pose"] == 1 and m["clouds"] == 2


def test_map_usage_and_output_errors(tmp_path, capsys):
    p = _seq(tmp_path / "s.npz")
    rc, out = _map(["--sequence", str(p), "--resolution", "0", "--out", str(tmp_path / "m")], capsys)
    assert rc == _exit.USAGE and "resolution must be a finite number of metres" in out.err
    rc, out = _map(["--sequence", str(p), "--out", str(tmp_path)], capsys)  # tmp_path.npz beside it is fine...
    assert rc == _exit.OK
    (tmp_path / "d.npz").mkdir()
    rc, out = _map(["--sequence", str(p), "--out", str(tmp_path / "d")], capsys)
    assert rc == _exit.IO and f"--out {tmp_path / 'd.npz'}: {tmp_path / 'd.npz'} is a directory" in out.err
    rc, out = _map(["--sequence", str(p), "--out", f"{p}/m"], capsys)
    assert rc == _exit.IO and "Not a directory" in out.err
    rc, out = _map(["--scenario", "step", "--sequence", str(p)], capsys)
    assert rc == _exit.USAGE and "exactly one of" in out.err


def test_map_bag_on_a_non_bag_file(tmp_path, capsys):
    p = tmp_path / "x.bag"
    p.write_bytes(b"this is not a bag" * 10)
    rc, out = _map(["--bag", str(p), "--out", str(tmp_path / "m")], capsys)
    assert rc == _exit.DATA and f"{p}: not a readable ROS 1 / ROS 2 bag" in out.err


# ------------------------------------------------------------------------------------------------ label / train


def test_second_run_on_a_locked_folder_is_refused(tmp_path, capsys):
    from m4jax._lock import folder_lock
    from m4jax.sim.cli import main as label
    from m4jax.traversability.train_cli import main as train

    out = tmp_path / "labels"
    with folder_lock(out, "m4jax label") as lock:
        assert lock.name == ".m4jax.lock" and f'"pid": {os.getpid()}' in lock.read_text()
        assert label(["--out", str(out), "--n", "4", "--backend", "mujoco", "--quiet"]) == _exit.BUSY
        err = capsys.readouterr().err
        assert f"{out} is in use by another run: pid {os.getpid()}" in err and "(m4jax label," in err
        assert train(["--data", str(out), "--out", str(out)]) == _exit.BUSY
        assert "is in use by another run" in capsys.readouterr().err
    assert not (out / ".m4jax.lock").exists()  # released on exit


def test_a_stale_lock_is_taken_over(tmp_path):
    import json
    import socket
    import subprocess
    import sys

    from m4jax._lock import FolderLocked, folder_lock

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ".m4jax.lock").write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    with folder_lock(tmp_path, "test") as lock:
        assert json.loads(lock.read_text())["pid"] == os.getpid()
        with pytest.raises(FolderLocked, match="in use by another run"):
            with folder_lock(tmp_path, "second"):
                pass


def test_concurrent_trainers_never_both_write(tmp_path):
    """Many threads racing for one folder: exactly one holds it at a time."""
    import threading

    from m4jax._lock import FolderLocked, folder_lock

    holders, refused, lock = [], [], threading.Lock()
    inside = [0]

    def worker():
        try:
            with folder_lock(tmp_path, "t"):
                with lock:
                    inside[0] += 1
                    holders.append(inside[0])
                threading.Event().wait(0.01)
                with lock:
                    inside[0] -= 1
        except FolderLocked:
            refused.append(1)

    threads = [threading.Thread(target=worker) for _ in range(16)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert holders and max(holders) == 1 and len(holders) + len(refused) == 16


def test_label_and_train_output_and_input_errors(tmp_path, capsys):
    from m4jax.sim.cli import main as label
    from m4jax.traversability.train_cli import main as train

    f = tmp_path / "file"
    f.write_text("x")
    assert label(["--out", f"{f}/labels", "--quiet"]) == _exit.IO
    assert "is not a writable folder" in capsys.readouterr().err
    assert label(["--out", str(tmp_path / "l"), "--n", "0", "--quiet"]) == _exit.USAGE
    assert "--n must be >= 1, got 0" in capsys.readouterr().err
    assert train(["--data", str(tmp_path / "none"), "--out", str(tmp_path / "t")]) == _exit.NO_INPUT
    assert "--data" in capsys.readouterr().err
    assert train(["--data", str(tmp_path), "--out", str(f)]) == _exit.IO
    assert "exists and is not a folder" in capsys.readouterr().err
    assert label(["--bogus"]) == _exit.USAGE


def test_run_bench_and_view_exit_codes(tmp_path, capsys):
    from m4jax.cli import main

    assert main(["run", "--scenario", "nowhere"]) == _exit.USAGE
    assert main(["bench", "no-such-bench"]) == _exit.USAGE  # bench's own 2, mapped by the dispatcher
    assert main(["view", "--map", str(tmp_path / "none.npz")]) == _exit.NO_INPUT
    assert "m4jax view: error:" in capsys.readouterr().err


def test_label_shard_size_zero_is_a_usage_error(tmp_path, capsys):
    from m4jax.sim.cli import main as label

    # found by the fuzz: DatasetConfig(shard_size=0) divided by zero
    assert label(["--out", str(tmp_path / "l"), "--shard-size", "0", "--labels-per-terrain", "1", "--quiet"]) == _exit.USAGE
    assert "shard_size=0 must be a positive multiple of labels_per_terrain=1" in capsys.readouterr().err
