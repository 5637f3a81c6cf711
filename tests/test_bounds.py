"""The documented bounds are the ones that run: each end of every tested bound (friction, modulus, loads,
positions; warpwear.plausibility.TESTED_BOUNDS) runs a whole 5-million-cycle job at smoke size (1.8 mm
inlay, 40 increments). The same sweep at full size is `python studies/bounds_sweep.py` (marked slow
here: `WARPWEAR_SLOW=1 python -m pytest tests/test_bounds.py -m slow`)."""

from __future__ import annotations

import importlib.util
import logging
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("bounds_sweep", ROOT / "studies" / "bounds_sweep.py")
sweep = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sweep)


@pytest.mark.parametrize(("what", "kind", "value"), sweep.cases(), ids=lambda v: str(v).replace(" ", "_"))
def test_each_end_of_each_tested_bound_runs_five_million_cycles(tmp_path, what, kind, value):
    row = sweep.run_case(what, kind, value, tmp_path, smoke=True, cycles=5e6, device="cpu")
    assert row["ok"], row["outcome"]


def test_the_sweep_covers_friction_modulus_loads_and_positions():
    whats = {c[0] for c in sweep.cases()}
    assert {"[contact] friction_coefficient", "[contact] elastic_modulus_MPa", "peak axial force"} <= whats
    assert {"largest AP force", "largest IE torque", "largest AP displacement", "largest IE rotation"} <= whats


def test_outside_the_bounds_a_user_implant_is_warned_not_refused(tmp_path, caplog):
    """The bounds were found with the built-in implant: a user's implant beyond them runs, with a warning."""
    import dataclasses

    from warpwear.build import setup
    from warpwear.config import load_config

    sys.path.insert(0, str(ROOT / "examples"))
    import make_user_implant

    cfg = load_config(make_user_implant.main([str(tmp_path / "user")]) / "config.toml")
    cfg = cfg.replace(contact=dataclasses.replace(cfg.contact, friction_coefficient=0.08))
    with caplog.at_level(logging.WARNING, logger="warpwear"):
        setup(cfg)
    assert any(
        "friction_coefficient = 0.08" in r.message and "a user implant" in r.message for r in caplog.records
    )


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("WARPWEAR_SLOW"), reason="full-size sweep: set WARPWEAR_SLOW=1")
def test_full_size_sweep():
    rows = sweep.main([])
    assert all(r["ok"] for r in rows), [r for r in rows if not r["ok"]]
