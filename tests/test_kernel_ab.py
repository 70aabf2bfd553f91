"""``python tools/kernel_ab.py``: each config really is solved with its own settings (values against scipy's
Dijkstra, batch counts against a direct ``solve_tiles`` call), and bad config lists get a clear error."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from m4jax.planning.reference import scipy_graph, scipy_value
from m4jax.planning.solve import solve_tiles

_TOOL = Path(__file__).resolve().parents[1] / "tools" / "kernel_ab.py"
_spec = importlib.util.spec_from_file_location("kernel_ab", _TOOL)
kab = importlib.util.module_from_spec(_spec)
sys.modules["kernel_ab"] = kab  # its dataclasses look their module up there
_spec.loader.exec_module(kab)

CONFIGS = [["small tiles", {}, {"tile": 8, "local_rounds": 1}], ["big tiles", {}, {"tile": 16, "local_rounds": 2}]]


@pytest.fixture(scope="module")
def graph():
    return kab._graph(48)


def test_each_config_is_solved_with_its_own_schedule(graph):
    move, switch, gv = (np.asarray(x) for x in graph)
    ref = scipy_value(scipy_graph(move, switch), gv)
    rows = kab.time_all(CONFIGS, kab.Config(rounds=2, reps=1), graph)
    batches = []
    for config in CONFIGS:
        v, b = kab._solve(graph, config)
        v = np.asarray(v)
        fin = np.isfinite(ref)
        assert np.array_equal(np.isfinite(v), fin)
        assert np.max(np.abs(v[fin] - ref[fin]) / np.maximum(np.abs(ref[fin]), 1e-9)) <= 1e-5
        _, direct = solve_tiles(*graph, max_iters=100_000, tile=config[2]["tile"],
                                local_rounds=config[2]["local_rounds"])
        assert [r["batches"] for r in rows[config[0]]] == [int(direct)] * 2
        assert all(r["identical"] for r in rows[config[0]])  # no GPU: the XLA path on both sides
        batches.append(int(direct))
    assert batches[0] != batches[1]  # the two schedules differ, so neither run reused the other's trace
    body = kab.report(CONFIGS, rows, {}, kab.Config(rounds=2, reps=1), "cpu")
    assert "| small tiles | default | tile 8, 1 round(s), batch auto |" in body


@pytest.mark.parametrize("text, message", [
    ("[", "not valid JSON"),
    ("[]", "non-empty JSON list"),
    ('[["a", {}]]', "[name, kernel_overrides, schedule]"),
    ('[["a", {}, {}], ["a", {}, {}]]', "appears twice"),
    ('[["a", {}, {"tiles": 8}]]', "schedule keys"),
    ('[["a", {}, {"tile": 0}]]', "schedule keys"),
    ('[["a", {"pakced": true}, {}]]', "unknown kernel option"),
    ('[["a", {"depth": 0}, {}]]', "depth must be"),
])
def test_bad_configs_get_a_clear_error(text, message, capsys):
    with pytest.raises(ValueError, match=message.replace("[", r"\[")):
        kab.load_configs(text)
    assert kab.main(["--configs", text, "--no-write"]) == 2
    assert message.split()[0] in capsys.readouterr().err


def test_configs_from_a_file_and_the_defaults(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(CONFIGS))
    assert kab.load_configs(str(path)) == CONFIGS
    assert [c[0] for c in kab.load_configs("")] == [c[0] for c in kab.DEFAULT_CONFIGS]


def test_a_config_whose_compile_failed_is_reported_not_timed(graph):
    ok, bad = CONFIGS
    compiled = {bad[0]: "timed out", f"xla {kab._schedule(bad[2])}": "timed out"}
    cfg = kab.Config(rounds=1, reps=1)
    rows = kab.time_all(CONFIGS, cfg, graph, compiled)
    assert rows[bad[0]] == [] and len(rows[ok[0]]) == 1 and rows[ok[0]][0]["identical"] is True
    body = kab.report(CONFIGS, rows, compiled, cfg, "cpu")
    assert f"| {bad[0]} | default | tile 16, 2 round(s), batch auto | not timed |" in body
    assert body.count("timed out") == 1
