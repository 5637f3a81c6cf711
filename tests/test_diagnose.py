"""warpwear diagnose on synthetic bench tests: an effect is hidden in the data (seeded random choice of
the effect and of its magnitude, realistic noise: 0.1 mg balance, 3 % station scatter, 0.02 mm scanner,
0.05 mm / 0.1 deg kinematics) and the diagnosis, not told what was hidden, must name it, recover its
magnitude (within 25 % of the effect or 3 standard uncertainties: ``trials.MAGNITUDE_TOLERANCE``) and
improve the held-out measures (the last specimen's gravimetry and scan, the last interval's kinematics).
Noise only: nothing is named. An effect outside the registry: "not explained by any candidate".

The identification rates over many cases per effect come from ``studies/diagnose_identification.py``
(see its docstring); these tests run a few seeded cases of it. WARPWEAR_TEST_SEED changes the draw.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

SEED = int(os.environ.get("WARPWEAR_TEST_SEED", "20261214"))


def _report(row):
    print(
        f"hidden {row['effect']} {row['truth'].get('parameters')}; verdict {row['verdict']}, named "
        f"{row['named']}, fitted {row.get('fitted')} +- {row.get('std')}; held-out chi2 {row['held_out_chi2']}"
    )


def _hidden_cases(n=2):
    from warpwear.diagnose.causes import CAUSES

    rng = np.random.default_rng(SEED)
    names = sorted(CAUSES)
    picks = rng.choice(len(names), size=n, replace=False)
    return [(names[i], int(rng.integers(1 << 30))) for i in picks]


@pytest.mark.parametrize("effect,seed", _hidden_cases())
def test_hidden_effect_is_named_and_its_magnitude_recovered(effect, seed):
    from warpwear.diagnose.trials import run_trial

    row = run_trial(effect, seed)
    _report(row)
    assert row["named"] == effect, row["verdict"]
    assert row["recovered"]
    assert row["held_out_gain"]


def test_noise_only_names_no_cause():
    from warpwear.diagnose.engine import VERDICT_NONE
    from warpwear.diagnose.trials import run_trial

    row = run_trial(None, SEED + 1)
    _report(row)
    assert row["named"] is None
    assert row["verdict"] == VERDICT_NONE


def test_effect_outside_the_registry_is_not_explained():
    from warpwear.diagnose.engine import VERDICT_UNEXPLAINED
    from warpwear.diagnose.trials import run_trial

    row = run_trial("third-body", SEED + 2)
    _report(row)
    assert row["named"] is None
    assert row["verdict"] == VERDICT_UNEXPLAINED


def test_diagnose_cli_writes_the_report(tmp_path):
    """The CLI on a bundle with the wear factor hidden, restricted to two causes: report.md, diagnosis.json
    and the figures are written, and the verdict names the wear factor."""
    import json

    from warpwear.cli import main
    from warpwear.diagnose.synthetic import make_bundle
    from warpwear.diagnose.trials import trial_config

    path, truth = make_bundle(
        tmp_path / "b", trial_config(), effect="wear-factor", parameters=[0.6], rng=np.random.default_rng(SEED)
    )
    out = tmp_path / "report"
    code = main(["diagnose", str(path), "--out", str(out), "--cause", "wear-factor", "--cause", "fluid-uptake"])
    assert code in (0, None)
    for name in ("report.md", "diagnosis.json", "kinematics.png", "gravimetry.png", "ranking.png", "maps.png"):
        assert (out / name).exists(), name
    d = json.loads((out / "diagnosis.json").read_text())
    assert d["named_cause"] == "wear-factor" and d["synthetic"] is True
    assert d["best_fit"]["parameters"]["wear_scale"] == pytest.approx(0.6, rel=0.1)
    assert "held out" in (out / "report.md").read_text()


def test_diagnose_cli_refuses_an_unknown_cause(tmp_path):
    from warpwear.cli import main
    from warpwear.diagnose.synthetic import make_bundle
    from warpwear.diagnose.trials import trial_config

    path, _ = make_bundle(
        tmp_path / "b", trial_config(), effect=None, rng=np.random.default_rng(1), scan_points=5000, specimens=2
    )
    with pytest.raises(SystemExit) as e:
        main(["diagnose", str(path), "--cause", "gremlins"])
    assert e.value.code == 2


def test_example_bundle_is_valid_and_synthetic():
    """The README's example bundle loads, says it is synthetic, and has every part of a bundle."""
    from pathlib import Path

    from warpwear.diagnose import load_bundle

    b = load_bundle(Path(__file__).resolve().parents[1] / "examples" / "iso14243-1-bench")
    assert b.synthetic is True and "SYNTHETIC" in b.description
    assert len(b.test.wear_specimens) == 3 and len(b.test.soak_controls) == 2
    assert len(b.kinematics_intervals) == 5 and set(b.scans) == set(b.test.wear_specimens)
