"""`m4jax run` on a user's map and on generated worlds, the navigation benchmark's bookkeeping, the run figure."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.loop import outcome
from m4jax.loop.queries import mark_blocked
from m4jax.loop.worlds import EDGE_M, PAD_RADIUS_M, TIERS, WorldSpec, generated_world
from m4jax.planning.modes import thesis_modes


def _user_map(tmp_path):
    """6 m x 5 m at 0.1 m: flat, with a 0.8 m wall block at x 2.0-2.4 m, y 0-1.0 m (off the straight line)."""
    h = np.zeros((50, 60), np.float32)
    h[:10, 20:24] = 0.8
    path = tmp_path / "user.npz"
    np.savez(path, height=h, resolution=np.float64(0.1))
    return path


@pytest.fixture(scope="module")
def user_run(tmp_path_factory):
    from m4jax.loop.cli import main

    tmp = tmp_path_factory.mktemp("run")
    path = _user_map(tmp)
    png = tmp / "run.png"
    rc = main(["--heightmap", str(path), "--start", "1.0,2.5", "--goal", "5.0,2.5", "--robot", "m4", "--map",
               "truth", "--out", str(tmp), "--png", str(png), "--quiet", "--json"])
    return rc, tmp / "user_m4_truth.npz", png


@pytest.mark.slow
def test_run_heightmap_reaches_the_goal_and_plays_back(user_run):
    from m4jax.viewer.io import load_run

    rc, log_path, png = user_run
    assert rc == 0
    log = load_run(log_path)  # what `m4jax view --run` reads
    with np.load(log_path, allow_pickle=False) as d:
        summary = json.loads(str(d["summary_json"]))
        groups, e_groups, e_total = list(d["energy_groups"]), d["energy_group_J"], d["energy_actuator_J"]
        pred_t, pred_J = d["predicted_t"], d["predicted_J"]
    # Success agrees with the final pose: within the goal tolerance of (5, 2.5), upright.
    end = log.poses[-1]
    assert summary["success"] and summary["cause"] == "success"
    assert np.hypot(end[0] - 5.0, end[1] - 2.5) <= 0.35
    assert np.hypot(end[0] - 5.0, end[1] - 2.5) == pytest.approx(summary["goal_dist_m"], abs=2e-3)
    # Per-group energy adds up to the meter's total at every frame; the prediction curve ends at the plan's energy.
    assert groups == ["wheels", "hips", "rotors", "avionics"]
    np.testing.assert_allclose(e_groups.sum(1), e_total, rtol=1e-9, atol=1e-6)
    assert pred_t[0] == 0 and pred_J[-1] == pytest.approx(summary["predicted_J"], abs=0.06)
    assert summary["planned"]["time_s"] == pytest.approx(pred_t[-1], abs=0.01)
    # The figure is a PNG of the size draw_run asks for (14 x 5.5 in at 110 dpi).
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert img.shape[:2] == (605, 1540)


def _stderr_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    return err[-1].split("error: ", 1)[1]


@pytest.mark.parametrize("start, goal", [("9,1", "5,2.5"), ("2.2,0.5", "5,2.5"), ("1,2.5", "nan,2"), ("1;2", "5,2.5")])
def test_run_heightmap_refuses_bad_tasks_like_plan(tmp_path, capsys, start, goal):
    """Off the map, on the wall, non-finite, malformed: the same exit code and message as `m4jax plan`."""
    from m4jax.loop.cli import main as run_main
    from m4jax.planning.cli import main as plan_main

    path = _user_map(tmp_path)
    args = ["--heightmap", str(path), "--start", start, "--goal", goal]
    rc_plan = plan_main(args)
    msg_plan = _stderr_line(capsys)
    rc_run = run_main([*args, "--robot", "m4", "--out", str(tmp_path)])
    msg_run = _stderr_line(capsys)
    assert rc_plan == rc_run == 64
    assert msg_run == msg_plan
    assert not list(tmp_path.glob("*_m4_*.npz"))  # refused before the loop started


def test_run_heightmap_bad_file_is_data_or_no_input(tmp_path, capsys):
    from m4jax.loop.cli import main as run_main
    from m4jax.planning.cli import main as plan_main

    bad = tmp_path / "bad.npz"
    np.savez(bad, height=np.full((5, 5), np.nan), resolution=np.float64(0.1))
    for path, code in ((tmp_path / "missing.npz", 66), (bad, 65)):
        args = ["--heightmap", str(path), "--start", "1,1", "--goal", "2,2"]
        assert plan_main(args) == code
        msg = _stderr_line(capsys)
        assert run_main(args) == code
        assert _stderr_line(capsys) == msg
    assert run_main(["--world", "1", "--heightmap", str(bad)]) == 64
    assert run_main(["--world", "1", "--tier", "open", "--size", "3,3"]) == 64


def test_generated_world_is_deterministic_and_well_posed():
    """Same spec, same world; pads flat, inside the edge margin; the planner reaches the goal (checked inside)."""
    spec = WorldSpec(7, (6.0, 5.0), "cluttered")  # the user map's shape: its plan compiles once
    a, b = generated_world(spec), generated_world(spec)
    np.testing.assert_array_equal(a.height, b.height)
    assert a.start == b.start and a.goal == b.goal and a.name == "cluttered-6x5-s7"
    x, y = a.grid.cell_centers()
    for p in (a.start, a.goal):
        assert EDGE_M - 1e-9 <= p[0] <= 6.0 - EDGE_M + 1e-9 and EDGE_M - 1e-9 <= p[1] <= 5.0 - EDGE_M + 1e-9
        pad = (x - p[0]) ** 2 + (y - p[1]) ** 2 <= (PAD_RADIUS_M - 0.06) ** 2
        assert np.ptp(a.height[pad]) == 0.0  # flattened
    with pytest.raises(ValueError, match="unknown tier"):
        generated_world(WorldSpec(1, (12.0, 8.0), "lava"))
    with pytest.raises(ValueError, match="world size"):
        generated_world(WorldSpec(1, (3.0, 8.0), "open"))
    assert TIERS == ("open", "cluttered", "walled", "enclosed", "steps")


def test_enclosed_tier_walls_the_goal_in():
    """The box round the goal: a closed ring of cells 0.5-1.0 m above the floor at its half-size, but for at most
    two gaps; measured by walking the ring's cells."""
    from m4jax.loop.worlds import _box_ring

    grid = GridSpec(0.1, (80, 80))
    for seed in range(6):
        h = np.zeros(grid.shape)
        _box_ring(h, grid, (4.0, 4.0), np.random.default_rng(seed))
        wall = h > 0.0
        assert 0.5 <= h.max() <= 1.0 and np.unique(h[wall]).size == 1
        x, y = grid.cell_centers()
        cheb = np.maximum(np.abs(x - 4.0), np.abs(y - 4.0))
        assert not wall[cheb < 0.85].any() and not wall[cheb > 2.05].any()  # inner side >= 1.2 - 0.3 m
        # The gaps: runs of missing wall along the outermost ring of wall cells, at most two of them.
        half = cheb[wall].max()
        ring = np.isclose(cheb, half)
        from scipy import ndimage

        _, gaps = ndimage.label(ring & ~wall, structure=np.ones((3, 3)))
        assert gaps <= 2


def test_mark_blocked_marks_the_strip_ahead():
    """Against a brute-force test of every cell centre: inside the strip (shrunk by half a cell) -> marked; farther
    than a cell from it -> not."""
    grid = GridSpec(0.1, (40, 50))
    mask = np.zeros(grid.shape, bool)
    xy, yaw = np.array([2.0, 2.0]), 0.6
    mark_blocked(mask, grid, xy, yaw, ahead_m=(0.1, 0.55), half_width_m=0.25)
    x, y = grid.cell_centers()
    u = (x - xy[0]) * np.cos(yaw) + (y - xy[1]) * np.sin(yaw)
    v = -(x - xy[0]) * np.sin(yaw) + (y - xy[1]) * np.cos(yaw)
    inside = (u >= 0.15) & (u <= 0.5) & (np.abs(v) <= 0.2)
    far = (u < 0.0) | (u > 0.65) | (np.abs(v) > 0.35)
    assert inside.sum() > 10 and mask[inside].all() and not mask[far].any()
    # With the map: the rail the strip meets is forbidden along its length within 2.5 m, a separate post is not.
    h = np.zeros(grid.shape, np.float32)
    h[:, 25] = 0.15  # a rail at x = 2.55 m across the map
    h[5, 10] = 0.3  # a post at (1.05, 0.55) m, not connected to it
    mask = np.zeros(grid.shape, bool)
    mark_blocked(mask, grid, np.array([2.2, 2.0]), 0.0, height=h)
    rows = np.flatnonzero(mask[:, 25])
    assert rows.min() == 0 and rows.max() == 39 and not mask[5, 10]


def test_outcome_causes_in_order_of_precedence():
    base = {"status": "done", "success": False, "plans": 3, "last_plan_failed": False, "tipped": False}
    assert outcome.cause({**base, "success": True}) == "success"
    assert outcome.cause({**base, "status": "crashed: RuntimeError: x"}) == "crash"
    assert outcome.cause({**base, "status": "failed: fell off the terrain at t = 3 s"}) == "fell"
    assert outcome.cause({**base, "status": "failed: tipped over at t = 3.00 s near (1, 2) m"}) == "fell"
    assert outcome.cause({**base, "tipped": True, "status": "failed: time limit"}) == "fell"
    assert outcome.cause({**base, "status": "failed: stuck (no 0.5 m closer ...)"}) == "stuck"
    assert outcome.cause({**base, "status": "failed: time limit"}) == "timeout"
    assert outcome.cause({**base, "plans": 0}) == "plan failure"
    assert outcome.cause({**base, "last_plan_failed": True}) == "plan failure"
    assert outcome.cause(base) == "short"
    assert set(outcome.CAUSES) >= {"crash", "fell", "stuck", "timeout", "plan failure"}


def test_a_chassis_tilted_past_tipped_rad_for_tipped_s_ends_the_run_as_fallen():
    """``_check_fall`` on a chassis rolled about x by an angle a (the rotation matrix built from a): past
    ``tipped_rad`` for ``tipped_s`` it stops the run; a shorter tilt, or one below ``tipped_rad``, does not, and
    righting the chassis restarts the clock."""
    from types import SimpleNamespace

    from m4jax.loop.run import LoopConfig, LoopState, _check_fall

    cfg, dt = LoopConfig(), 0.005

    def roll(deg, seconds, s):
        a = np.radians(deg)
        rot = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
        data = SimpleNamespace(qpos=np.array([0.0, 0.0, 0.2, np.cos(a / 2), np.sin(a / 2), 0.0, 0.0]))
        r = SimpleNamespace(world=SimpleNamespace(data=data, rotation=lambda: rot), cfg=cfg, z_floor=-1.0)
        for _ in range(int(round(seconds / dt))):
            s = _check_fall(r, dataclasses.replace(s, t=s.t + dt))
            if s.fell:
                break
        return s

    edge = np.degrees(cfg.tipped_rad)
    s = roll(edge - 3, 3 * cfg.tipped_s, LoopState())
    assert not s.fell and s.tipped_since is None
    s = roll(edge + 3, cfg.tipped_s - 0.1, s)
    assert not s.fell and s.tipped_since is not None
    s = roll(0.0, 0.01, s)  # righted: the clock restarts
    assert s.tipped_since is None
    s = roll(180.0, cfg.tipped_s + 0.1, s)
    assert s.fell.startswith("tipped over") and outcome.cause({"status": f"failed: {s.fell}"}) == "fell"
    assert s.t == pytest.approx(3 * cfg.tipped_s + cfg.tipped_s - 0.1 + 0.01 + cfg.tipped_s, abs=2 * dt)


def test_bench_loop_resumes_from_its_results_and_counts_causes(tmp_path, capsys):
    """Every run of the quick suite already in the results file: nothing runs again, the report counts the rows."""
    from m4jax.bench import loop

    rows = []
    for i, w in enumerate(loop.QUICK):
        for robot, ok, J in (("m4", i == 0, 300.0 + i), ("drone", True, 30000.0)):
            rows.append({"world": w.name, "tier": w.tier, "size_m": list(w.size_m), "seed": w.seed, "robot": robot,
                         "success": ok, "cause": "success" if ok else "stuck", "time_s": 10.0, "distance_m": 8.0,
                         "morphs": 0, "energy_actuator_J": J, "goal_dist_m": 0.1 if ok else 4.0,
                         "modes_used": ["drive"] if robot == "m4" else ["fly"]})
    results = tmp_path / "r.json"
    loop.save_rows(results, rows, "test")
    assert loop.main(["--quick", "--workers", "1", "--results", str(results), "--no-write",
                      "--png", str(tmp_path / "s.png")]) == 0
    out = capsys.readouterr().out
    assert json.loads(results.read_text())["rows"] == rows  # nothing was run or appended
    assert loop.ratios(rows) == {loop.QUICK[0].name: pytest.approx(300.0 / 30000.0)}
    assert "M4 success 1/2 (50 %" in out and "| m4 | 0 | 0 | 1 | 0 | 0 | 0 |" in out
    assert (tmp_path / "s.png").stat().st_size > 1000


def _unicycle(path, headings, yaw0=0.0, seconds=30.0, dt=0.02, drift=(0.0, 0.0), g=None, stall=False):
    """Integrate heading_command on an ideal unicycle (no slip, speed = command; ``drift``: a constant world-frame
    velocity added, m/s, as ground that pushes the robot sideways; ``stall``: a turn on the spot does not turn the
    body, as on twisted ground): ``(xy, yaw, log)``."""
    from m4jax.loop import control as C

    g = g or C.GroundGains()
    xy, yaw, err, st, v_prev, w_prev = np.array(path[0], float), yaw0, 0.0, ("drive", 0.0, -1), 0.0, 0.0
    log = []
    for _ in range(int(seconds / dt)):
        v, w, err, end, st = C.heading_command(np.asarray(path, float), np.asarray(headings, float), xy, yaw, err,
                                               dt, g, st, abs(v_prev), w_prev)
        log.append((xy.copy(), yaw, v, w, st[0]))
        if end < 0.05:
            break
        xy = xy + dt * (v * np.array([np.cos(yaw), np.sin(yaw)]) + np.asarray(drift))
        w_body = 0.0 if stall and v == 0.0 else w
        yaw = float(C.wrap(yaw + dt * w_body))
        v_prev, w_prev = v, w_body
    return xy, yaw, log


def test_heading_command_turns_in_place_at_the_planned_headings():
    """An L path with headings (0, pi/2, pi/2): it drives along x, stops at the corner, turns in place at exactly
    the least on-the-spot command to pi/2, and drives along y; a leg whose heading points against its direction is
    driven backward."""
    from m4jax.loop import control as C

    g = C.GroundGains()
    path = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)]
    xy, yaw, log = _unicycle(path, [0.0, np.pi / 2, np.pi / 2])
    assert np.linalg.norm(xy - path[-1]) < g.heading_switch_m + 0.02
    assert abs(C.wrap(yaw - np.pi / 2)) < g.turn_done_rad + 1e-9
    stopped = [(p, v, w) for p, _, v, w, mode in log if mode in ("turn", "align")]  # braking, then turning
    assert all(v == 0.0 for _, v, _ in stopped)
    turning = [(p, v, w) for p, v, w in stopped if w != 0.0]
    assert turning and all(abs(w) == g.min_turn_rad_s for _, v, w in turning)
    # While driving, only the line-tracking trim steers (the yaw left within turn_done of the leg's heading).
    assert all(abs(w) <= g.track_trim_rad_s for _, _, v, w, mode in log if mode == "drive")
    # Every turn happens at the corner (within the leg switch distance + one step of travel).
    assert max(np.linalg.norm(p - np.array(path[1])) for p, _, _ in turning) < g.heading_switch_m + 0.03
    turned = sum(abs(w) * 0.02 for _, _, w in turning)
    assert turned == pytest.approx(np.pi / 2, abs=g.turn_done_rad + 0.03)
    # Backward: heading pi on a leg toward +x.
    xy, yaw, log = _unicycle([(0.0, 0.0), (1.5, 0.0)], [np.pi, np.pi], yaw0=np.pi)
    assert np.linalg.norm(xy - [1.5, 0.0]) < 0.06 and abs(C.wrap(yaw - np.pi)) < 0.06
    assert all(v <= 0.0 for _, _, v, _, _ in log) and min(v for _, _, v, _, _ in log) < -0.5


def test_heading_command_tracks_the_leg_against_a_sideways_drift():
    """A straight 12 m leg with ground pushing the robot sideways at 0.05 m/s. Without line tracking the offset grows
    as drift x time until an unplanned turn in place; with it, the robot settles where its heading cancels the drift,
    ``v sin(theta) = drift`` with the lookahead geometry ``tan(theta) = offset / L``: offset
    ``L tan(asin(drift / v))``, and never stops to turn."""
    from m4jax.loop import control as C

    g = C.GroundGains()
    drift, path = 0.05, [(0.0, 0.0), (12.0, 0.0)]
    _, _, log = _unicycle(path, [0.0, 0.0], seconds=14.0, drift=(0.0, drift))
    assert max(p[0] for p, *_ in log) > 11.5
    assert not any(mode in ("turn", "align", "arc") for *_, mode in log)
    mid = [p[1] for p, _, v, _, _ in log if 5.0 < p[0] < 9.0]  # steady cruise, before the end's braking
    want = g.track_lookahead_m * np.tan(np.arcsin(drift / g.speed_mps))
    assert np.mean(mid) == pytest.approx(want, rel=0.1) and np.ptp(mid) < 0.2 * want
    off = dataclasses.replace(g, track_trim_rad_s=0.0)
    _, _, log = _unicycle(path, [0.0, 0.0], seconds=14.0, drift=(0.0, drift), g=off)
    assert any(mode == "align" for *_, mode in log)  # the offset grew into a turn in place


def test_a_stalled_turn_is_finished_slowly_close_to_the_corner():
    """A 90 deg corner whose turn on the spot stalls (the body does not turn): after ``stall_s`` below
    ``stall_rad_s`` the follower finishes it while driving, backing up at most ``arc_mps`` (over the ground it came
    along, never past the corner), so the footprint stays near the corner (a cruise-speed arc swings out by about a
    metre) and the robot still ends at the goal."""
    from m4jax.loop import control as C

    g = C.GroundGains()
    path = [(0.0, 0.0), (2.0, 0.0), (2.0, 3.0)]
    xy, _, log = _unicycle(path, [0.0, np.pi / 2, np.pi / 2], stall=True)
    assert np.linalg.norm(xy - path[-1]) < 0.1
    arc = [(p, v) for p, _, v, _, mode in log if mode == "arc"]
    assert arc and max(abs(v) for _, v in arc) <= g.arc_mps + 1e-9 and max(v for _, v in arc) <= 0.0
    off = max(float(np.linalg.norm(p - C.closest_on_path(np.asarray(path), p)[2])) for p, _ in arc)
    assert off < 0.15 and max(p[0] for p, _ in arc) <= path[1][0] + 0.05
    # On a slope (the chassis tilted by arc_level_rad or more) the arc keeps cruise speed; backing up, its speed is
    # v_arc |sin e| (it stops as the heading comes right).
    args = (np.asarray(path), np.array([0.0, np.pi / 2, np.pi / 2]), np.array([0.5, 0.0]), 0.3, -0.3, 0.02, g,
            ("arc", 0.0, 0), 0.5, 0.0)
    level, slope = (C.heading_command(*args, tilt_rad=t)[0] for t in (0.0, g.arc_level_rad))
    assert level == pytest.approx(-g.arc_mps * np.sin(0.3)) and slope == pytest.approx(-g.speed_mps * np.sin(0.3))
    # An arc that itself turns slower than stall_rad_s for arc_stall_s goes on at cruise speed; a turning one does not.
    for rate, cruise in ((0.0, True), (2 * g.stall_rad_s, False)):
        st = ("arc", 0.0, 0)
        for _ in range(int(g.arc_stall_s / 0.02) + 2):
            v, *_, st = C.heading_command(*args[:7], st, 0.5, rate)
        assert v == pytest.approx(-(g.speed_mps if cruise else g.arc_mps) * np.sin(0.3))


def test_follower_executes_headings_in_mujoco():
    """C MuJoCo, flat ground: the follower given an L-shaped drive task with headings turns in place at the
    corner (chassis nearly still, turning at the rate the follower commands) and ends at the goal."""
    from types import SimpleNamespace

    from m4jax.loop.follow import Follower, tasks_from_plan
    from m4jax.loop.world import build_world, reset
    from m4jax.terrain import Terrain

    grid = GridSpec(0.1, (60, 60))
    t = Terrain("flat", np.zeros(grid.shape, np.float32), grid, start=(1.5, 1.5), goal=(3.5, 3.5))
    world = build_world(t)
    reset(world, yaw=0.0)
    wps = np.array([[1.5, 1.5, 0.0], [3.5, 1.5, 0.0], [3.5, 3.5, 0.0]])
    seg = SimpleNamespace(mode="drive", waypoints=wps, headings=np.array([0.0, np.pi / 2, np.pi / 2]))
    plan = SimpleNamespace(reachable=True, segments=(seg,))
    from m4jax.planning.calibrated import calibrated_modes

    assert tasks_from_plan(plan, thesis_modes())[0].headings is None  # a heading-free mode: the follower's own turns
    tasks = tasks_from_plan(plan, calibrated_modes())  # drive with heading states: the plan's turns
    assert len(tasks) == 1 and tasks[0].headings is not None
    f = Follower(world, flight_posture=False)
    f.set_tasks(tasks)
    d, dt = world.data, world.model.opt.timestep
    import mujoco

    spin = []
    for _ in range(int(25.0 / dt)):
        f.step(dt)
        mujoco.mj_step(world.model, d)
        if f.done:
            break
        if 0.3 < world.yaw() < 1.2:
            spin.append((d.qpos[:2].copy(), float(np.hypot(*d.qvel[:2])), float(d.qvel[5])))
    assert f.done and np.hypot(d.qpos[0] - 3.5, d.qpos[1] - 3.5) < 0.2
    assert abs(world.yaw() - np.pi / 2) < 0.15
    pos = np.array([p for p, _, _ in spin])
    assert len(spin) > 50 and np.linalg.norm(pos - [3.5, 1.5], axis=1).max() < 0.3  # turned at the corner
    assert np.median([s for _, s, _ in spin]) < 0.1  # in place
    assert 0.3 < np.median([w for _, _, w in spin]) < 1.0  # commanded 1 rad/s; the skid-steer body turns slower


def test_unseen_ahead_finds_the_shadow_the_robot_faces():
    """A straight path along +x; the map has never seen the cells at x in [2.5, 2.7) m (the shadow past an edge).
    Facing the path from x = 2.0 m: exactly the unseen cells the path crosses within 0.35-0.8 m; turned away, or
    with the shadow beyond 0.8 m: none."""
    from m4jax.loop.queries import unseen_ahead

    grid = GridSpec(0.1, (40, 60))
    known = np.ones(grid.shape, bool)
    known[:, 25:27] = False
    path = np.array([[1.0, 2.0], [5.0, 2.0]])
    cells = unseen_ahead(path, np.array([2.0, 2.0]), 0.0, known, grid)
    assert sorted(map(tuple, cells)) == [(20, 25), (20, 26)]
    assert len(unseen_ahead(path, np.array([2.0, 2.0]), 1.0, known, grid)) == 0
    assert len(unseen_ahead(path, np.array([1.5, 2.0]), 0.0, known, grid)) == 0
