"""The polish of a fitted cause (warpwear.diagnose.fit.polish) where a re-run fails: the first re-run
failing leaves the cause ranked on its surrogate (it cannot be named); a later one failing, after a refit
moved the estimate to where the coarse model loses its equilibrium, ranks it on the last re-run that ran
(the failure of WARPWEAR_TEST_SEED=593447465 in tests/test_diagnose.py: a malposition refitted from ML
0.39 to 0.46 mm, whose re-run dislocated at 60 % of the cycle). Stand-ins for the model: no solve."""

from types import SimpleNamespace

import numpy as np
import pytest

from warpwear.diagnose import fit as fit_module
from warpwear.diagnose.causes import CAUSES
from warpwear.diagnose.fit import CauseFit, polish
from warpwear.errors import DislocationError


def _prediction(level: float):
    return SimpleNamespace(
        ap_mm=np.full(4, level),
        ie_deg=np.zeros(4),
        step_ap_mm=np.zeros((2, 4)),
        step_ie_deg=np.zeros((2, 4)),
        wear_rate_mm3_per_Mc=10.0 + level,
        deviation_mm=np.zeros(3),
    )


def _setup(monkeypatch, fail_at: set):
    """A context whose re-runs fail at the calls numbered in ``fail_at`` (0 first) and whose refits move
    the malposition's ML offset by 0.4 mm each (more than 2 % of its typical size: the loop goes on)."""
    cause = CAUSES["malposition"]
    calls = {"rerun": 0}

    def rerun(model, c, x, tau):
        k = calls["rerun"]
        calls["rerun"] += 1
        if k in fail_at:
            raise DislocationError("increment 30 (60.0 % of the cycle): the femur would snap out")
        return _prediction(float(x[1]))

    def fit_cause(ctx, c, x0=None, correction=None):
        x = np.asarray(x0, float) + np.array([0.0, 0.4])
        return x, np.full(2, 0.01), 1.0, 5, "ok"

    monkeypatch.setattr(fit_module, "rerun", rerun)
    monkeypatch.setattr(fit_module, "fit_cause", fit_cause)
    model = SimpleNamespace(surrogate=lambda c, x: _prediction(0.0))
    ctx = SimpleNamespace(
        model=model,
        tau=None,
        n_fit=100,
        bic=500.0,
        chi2=lambda pred: {"kinematics AP": (float(np.sum(pred.ap_mm**2)) + 100.0, 100)},
    )
    start = CauseFit(cause, np.array([-1.8, 0.2]), np.full(2, 0.02), 120.0, 100, 130.0, -370.0, {}, 10, 1.0)
    return ctx, start


def test_a_later_re_run_that_fails_ranks_the_cause_on_the_last_one_that_ran(monkeypatch):
    ctx, start = _setup(monkeypatch, fail_at={2})  # the third re-run (after two refits) fails
    notes: list = []
    out, pred = polish(ctx, start, notes)
    assert pred is not None and out.exact and out.failed is None
    assert out.x == pytest.approx([-1.8, 0.6])  # the second re-run's estimate: the first refit's
    assert out.prediction is pred and float(pred.ap_mm[0]) == pytest.approx(0.6)
    assert out.chi2 == pytest.approx(4 * 0.6**2 + 100.0)
    assert len(notes) == 1 and "where its refit moved, failed" in notes[0] and "DislocationError" in notes[0]
    assert "ml_mm = 1 mm" in notes[0] and "last exact re-run, at" in notes[0]


def test_the_first_re_run_failing_leaves_the_cause_unnamed(monkeypatch):
    ctx, start = _setup(monkeypatch, fail_at={0})
    notes: list = []
    out, pred = polish(ctx, start, notes)
    assert pred is None and out.failed.startswith("exact re-run failed: DislocationError")
    assert out.x == pytest.approx(start.x) and not out.exact
    assert len(notes) == 1 and "cannot be named" in notes[0]
