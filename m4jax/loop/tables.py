"""Tables of ``m4jax run``: per-run success and energy beside the thesis's table 4.1, predicted vs measured energy
per mode, and the M4-vs-drone verdict per terrain. Each takes ``{name: {robot: summary}}``."""

from __future__ import annotations

from m4jax.planning.cli import THESIS_TABLE, _table


def _fmt(v, nd=0):
    return "-" if v is None else f"{v:.{nd}f}"


def summary_table(results: dict) -> str:
    """Scenario rows: success, actuator and model energy, plan energy, thesis energy, time, distance, morphs."""
    rows = []
    for name, r in results.items():
        th = THESIS_TABLE.get(name)
        for robot in ("m4", "drone"):
            s = r.get(robot)
            if s is None:
                continue
            plan_e = s["planned"]["energy_J"]
            rows.append((
                name, robot, "yes" if s["success"] else "NO", _fmt(s["energy_actuator_J"]), _fmt(s["energy_model_J"]),
                _fmt(plan_e), f"{100 * (plan_e / s['energy_actuator_J'] - 1):+.0f}%" if s["energy_actuator_J"] else "-",
                _fmt(th and th[robot][0]), _fmt(s["time_s"], 1), _fmt(th and th[robot][1], 2),
                _fmt(s["distance_m"], 1), _fmt(th and th[robot][2]), s["morphs"], ",".join(m for m in s["modes_used"]),
            ))
    header = ("scenario", "robot", "goal", "measured J", "model J", "plan J", "plan vs measured", "thesis J", "time s",
              "thesis s", "dist m", "thesis m", "morphs", "modes")
    return _table(rows, header)


def mode_table(results: dict) -> str:
    """Predicted (the plan on the true map) vs measured (the meter) energy per mode, J."""
    rows = []
    for name, r in results.items():
        for robot in ("m4", "drone"):
            s = r.get(robot)
            if s is None:
                continue
            pred, meas = s.get("predicted_by_mode_J", {}), s["energy_actuator_by_mode_J"]
            for mode in sorted(set(pred) | set(meas)):
                p, m = pred.get(mode), meas.get(mode)
                rows.append((name, robot, mode, _fmt(p), _fmt(m),
                             f"{100 * (p / m - 1):+.0f}%" if p is not None and m else "-"))
    return _table(rows, ("scenario", "robot", "mode", "predicted J", "measured J", "predicted vs measured"))


def verdicts(results: dict) -> list[str]:
    """One line per terrain that ran both robots: measured and model energy, M4 vs drone, and whether the M4 flew."""
    out = []
    for name, r in results.items():
        m4, dr = r.get("m4"), r.get("drone")
        if m4 and dr:
            out.append(f"{name}: M4 measured {m4['energy_actuator_J']:.0f} J vs drone {dr['energy_actuator_J']:.0f} J "
                       f"({'M4 lower' if m4['energy_actuator_J'] < dr['energy_actuator_J'] else 'M4 NOT lower'}); "
                       f"model {m4['energy_model_J']:.0f} vs {dr['energy_model_J']:.0f} J; M4 flew: "
                       f"{'fly' in m4['modes_used']}")
    return out
