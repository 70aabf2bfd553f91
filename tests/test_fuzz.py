"""CI slice of the seeded fuzz (tools/fuzz.py): every case ends ok or as a clean error, never BAD."""

import importlib.util
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("m4jax_fuzz", Path(__file__).resolve().parents[1] / "tools" / "fuzz.py")
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["m4jax_fuzz"] = fuzz  # its dataclasses look their module up
_spec.loader.exec_module(fuzz)

SLICE = {"plan": 12, "update": 20, "loader": 30, "cli-plan": 30, "cli-map": 16, "loop": 4, "label": 6}


@pytest.mark.parametrize("target", list(SLICE))
def test_fuzz_slice_has_no_bad_case(target, tmp_path):
    cases = fuzz.fuzz(SLICE[target], seed=0, targets=(target,), slow_s=60.0, tmp=tmp_path)
    bad = [f"#{c.seed}: {c.detail}\n    {c.desc}" for c in cases if c.outcome == "BAD"]
    assert not bad, "\n".join(bad)
    assert len(cases) == SLICE[target] and {c.outcome for c in cases} <= {"ok", "error"}
