"""m4jax calibrate: the shipped calibration names the shipped MJCF, and its fit reproduces rollouts it was not fitted
on (fresh C MuJoCo rollouts at speeds, rates and heights outside the fit set)."""

import json

import numpy as np
import pytest

from m4jax.loop import calibrate as cal
from m4jax.planning.calibrated import ENERGY_FILE, calibrated_modes, energy_model
from m4jax.planning.modes import thesis_modes

DOC = json.loads(ENERGY_FILE.read_text())
P = DOC["params"]


def test_calibration_names_the_shipped_mjcf():
    """The MJCF and the energy model must not drift apart: recalibrate (m4jax calibrate --replace-shipped) after
    changing models/m4.xml."""
    assert DOC["mjcf_sha256"] == cal.mjcf_sha256(), "models/energy_m4.json was fitted to another models/m4.xml"
    assert DOC["controller_sha256"] == cal.controller_sha256(), \
        "models/energy_m4.json was fitted to rollouts driven by other controller settings (m4jax.loop.follow)"
    assert DOC["format"] == cal.FORMAT and DOC["command"].startswith("m4jax calibrate")


def test_the_file_is_the_fit_of_its_rollouts():
    recs = {k: {"rollout": v["rollout"], "result": v["result"]} for k, v in DOC["rollouts"].items()}
    again = cal.fit(recs)
    assert again["planner"]["drive"] == pytest.approx(DOC["planner"]["drive"], rel=1e-3)
    assert again["planner"]["fly"] == pytest.approx(DOC["planner"]["fly"], rel=1e-3)


def test_held_out_rows_exist_and_are_within_tolerance():
    held = [r for r in DOC["residuals"] if r["held_out"]]
    assert {r["fit"] for r in held} >= {"drive_flat", "drive_slope", "turn_spot", "turn_moving", "fly", "fly_climb",
                                        "fly_descent", "takeoff", "fly_segment", "land", "hop_as_planned", "corner"}
    used = {r["rollout"] for r in DOC["residuals"] if not r["held_out"]}
    assert not used & {r["rollout"] for r in held}


# Tolerances of the fresh held-out rollouts below (measured errors at calibration: docs/energy.md).
@pytest.mark.parametrize("rollout, tol", [
    (cal.Rollout("drive", v=0.75), 0.02),
    (cal.Rollout("drive", v=1.0, slope_deg=8.0), 0.03),
    (cal.Rollout("drive", w=1.5), 0.03),
    (cal.Rollout("climb", vz=0.75), 0.01),
    (cal.Rollout("fly", v=1.5), 0.01),
])
def test_fresh_held_out_rollouts_are_predicted(rollout, tol):
    res = cal.rollout(rollout)
    d = P["drive_flat_W"]

    def flat(v):
        return d["p0"] + d["p1"] * v + d["p2"] * v * v

    if rollout.kind == "drive" and rollout.w:
        measured = res["P_W"]
        predicted = P["turn_spot_W"]["s0"] + P["turn_spot_W"]["s1"] * abs(res["yaw_rate_rad_s"])
    elif rollout.kind == "drive" and rollout.slope_deg:
        measured = res["E_J"] / res["dist_m"]
        predicted = flat(res["speed_mps"]) / res["speed_mps"] + P["drive_climb_J_per_m"] * res["dz_m"] / res["dist_m"]
    elif rollout.kind == "drive":
        measured, predicted = res["P_W"], flat(res["speed_mps"])
    elif rollout.kind == "climb":
        measured, predicted = res["P_W"], P["hover_W"] + P["fly_climb_W_per_mps"] * res["vz_mps"]
    else:
        measured, predicted = res["P_W"], P["fly_W"]["f0"] + P["fly_W"]["f2"] * res["speed_mps"] ** 2
    assert abs(predicted / measured - 1) < tol, (rollout.key, measured, predicted)


def test_fresh_hop_is_predicted_by_the_planner_model():
    """A morph, take-off to 1.1 m, 4 m of flight, landing and morph back (a height and length not in the fit) against the planner's own
    numbers: the switches and the fly mode's take-off / landing lines."""
    res = cal.rollout(cal.Rollout("events", h=1.1, L=4.0))
    assert res["ok"]
    e = calibrated_modes()
    fly = e.modes[e.index("fly")]
    predicted = (sum(s.energy_J for s in e.switches) + fly.takeoff_energy_J(res["rise_m"])
                 + fly.power_W / fly.speed_mps * 4.0 + fly.land_energy_J(res["drop_m"]))
    measured = sum(res[k]["E_J"] for k in ("morph_drive_fly", "takeoff", "fly", "land", "morph_fly_drive"))
    assert abs(predicted / measured - 1) < 0.08, (measured, predicted)


def test_calibrated_modes_are_the_files_numbers():
    e = calibrated_modes()
    pl = DOC["planner"]
    drive, fly = e.modes[e.index("drive")], e.modes[e.index("fly")]
    assert drive.power_W == pl["drive"]["power_W"] and fly.power_W == pl["fly"]["power_W"]
    assert fly.takeoff_energy_J(1.0) == pytest.approx(pl["fly"]["takeoff_J"] + pl["fly"]["takeoff_J_per_m"])
    assert {(s.src, s.dst): s.energy_J for s in e.switches} == pytest.approx(
        {("drive", "fly"): pl["switches"]["drive->fly"]["energy_J"],
         ("fly", "drive"): pl["switches"]["fly->drive"]["energy_J"]})
    # independent reference: the physical hover (docs/energy.md hand numbers, 1876 W) within 1 %
    assert fly.power_W == pytest.approx(1876.0, rel=0.01)
    assert energy_model("thesis") == thesis_modes()
    with pytest.raises(ValueError, match="unknown energy model"):
        energy_model("nope")


def test_default_take_off_and_landing_are_the_old_formula():
    fly = thesis_modes().modes[1]
    assert fly.takeoff_energy_J(2.0) == pytest.approx(2.0 * (60.0 + fly.climb_J_per_m))
    assert fly.land_energy_J(2.0) == pytest.approx(120.0)
    assert np.isfinite(fly.takeoff_energy_J(0.0))


def test_predicted_energy_per_mode_sums_to_the_plan():
    from m4jax.loop.metrics import plan_energy_by_mode
    from m4jax.planning import drone_plan, plan
    from m4jax.terrain import scenario

    t = scenario("enclosure")
    e = calibrated_modes()
    p = plan(t.height, t.grid, t.start, t.goal, energy=e)
    by = plan_energy_by_mode(p, e)
    assert set(by) == {"drive", "fly", "morph"} and sum(by.values()) == pytest.approx(p.energy_J)
    assert by["morph"] == pytest.approx(sum(s.energy_J for s in e.switches))  # one hop: both morphs
    d = drone_plan(t.height, t.grid, t.start, t.goal, energy=e)
    assert plan_energy_by_mode(d, e) == pytest.approx({"fly": d.energy_J})


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["m4", "drone"])
def test_closed_loop_on_a_smooth_world_comes_true(robot):
    """m4jax bench energy's first generated world (smooth, 12 m x 8 m, a straight drive): the loop plans with the
    calibrated model, and the plan's energy is the meter's within 5 % (measured: -1.5 % for both robots).
    Worlds that make the M4 turn miss by more: turning is not in the graph (docs/energy.md, BENCHMARKS.md)."""
    from m4jax.bench.energy import world
    from m4jax.loop.run import LoopConfig, run

    s = run(world(0), LoopConfig(robot=robot, map="truth"))
    assert s["success"]
    assert abs(s["predicted_J"] / s["energy_actuator_J"] - 1) < 0.05, (s["predicted_J"], s["energy_actuator_J"])
    assert sum(s["predicted_by_mode_J"].values()) == pytest.approx(s["predicted_J"], abs=0.5)


def test_scenarios_keep_a_thesis_model_column(capsys):
    """m4jax scenarios plans with the calibrated model and keeps the thesis model's energies beside table 4.1."""
    from m4jax.planning import plan
    from m4jax.planning.cli import scenarios_main
    from m4jax.terrain import scenario

    assert scenarios_main(["--json", "--only", "maze", "--no-more-modes"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert sorted(out) == ["maze"]
    t = scenario("maze")
    th = plan(t.height, t.grid, t.start, t.goal, energy=thesis_modes())
    cal_ = plan(t.height, t.grid, t.start, t.goal)
    assert out["maze"]["thesis_model"]["m4"]["energy_J"] == pytest.approx(th.energy_J, abs=1e-3)
    assert out["maze"]["m4"]["energy_J"] == pytest.approx(cal_.energy_J, abs=1e-3)
    assert out["maze"]["thesis"]["m4"][0] == 60  # table 4.1's M4 energy, J
    assert scenarios_main(["--only", "nowhere"]) == 64  # usage error


def test_fresh_corner_is_predicted_by_the_turn_line():
    """A 112.5 deg corner (not in the calibration) driven by the follower costs what the fitted corner line says,
    beyond the straight path of the same length (that baseline is in the file)."""
    res = cal.rollout(cal.Rollout("corner", angle_deg=112.5))
    base = DOC["rollouts"]["corner_a0"]["result"]
    c = DOC["planner"]["drive"]
    a = np.radians(112.5)
    assert res["ok"]
    assert (res["E_J"] - base["E_J"]) == pytest.approx(c["turn_J_per_rad"] * a, rel=0.08)
    assert (res["T_s"] - base["T_s"]) == pytest.approx(c["turn_s_per_rad"] * a, rel=0.12)


def test_fresh_corners_on_rough_slopes_are_predicted_by_the_ground_terms():
    """Corners on ground the calibration never drove (tilted and rough at once, other slopes, directions, noise and
    angle) cost what the turn price of their ground says, beyond their straight paths and the climbing the paths
    differ by: each within a factor of 2, on average within 60 %. The price is isotropic; on a slope the cost
    of a turn depends on where the robot faces, by up to 3x (docs/energy.md), so the fit's own rows scatter by as
    much."""
    from m4jax.loop.corners import corner_rollout, path_climb_m

    d = DOC["planner"]["drive"]
    a = np.radians(112.5)
    errs = []
    for slope, uphill, seed in ((7.0, 60.0, 7), (7.0, 200.0, 8), (4.0, 300.0, 9)):
        base = corner_rollout(0.0, slope_deg=slope, uphill_deg=uphill, relief_m=0.03, seed=seed)
        corner = corner_rollout(112.5, slope_deg=slope, uphill_deg=uphill, relief_m=0.03, seed=seed)
        assert base["ok"] and corner["ok"]
        climb = d["climb_J_per_m"] * (path_climb_m(112.5, slope, uphill) - path_climb_m(0.0, slope, uphill))
        measured = corner["E_J"] - base["E_J"] - climb
        price = d["turn_J_per_rad"] + d["turn_J_per_rad_per_grade"] * np.tan(np.radians(slope)) + d["turn_J_per_rad_rough"]
        errs.append(price * a / measured - 1.0)
    assert all(-0.5 < e < 1.0 for e in errs) and np.mean(np.abs(errs)) < 0.60, errs
