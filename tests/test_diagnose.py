"""warpwear diagnose on data it did not make: synthetic bench tests made by a finer model than the diagnosis
fits with (inlay 1.2 mm, femur 0.67 mm, 100 increments against 1.8 mm, 1.0 mm, 50), with the bench noise
model (smooth and heavy-tailed kinematic errors, heavy-tailed balance and scanner noise) and kinematics that
drift as the inlay wears, as a force-controlled test's do.

An effect of the registry is named and its magnitude recovered within 20 %; noise only is "no significant
discrepancy"; an effect outside the registry is never named; two effects at once are both named; an outlier
weighing is flagged, a missing interval and a partial scan change nothing; every cause swept over its bounds either solves or is reported; the same
bundle gives the same verdict and fitted values (1e-6) in one process and in another.

The rates over many cases come from ``studies/diagnose_identification.py``; these tests run a few cases of
it. WARPWEAR_TEST_SEED (drawn per run and printed in the header) draws the effects and their sizes: every
assertion holds for any seed. To keep the file within a few minutes the diagnoses of the narrower tests fit
the hidden cause among a few others (the blind identification over the whole registry is the study's).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

SEED = int(os.environ["WARPWEAR_TEST_SEED"])


def _report(row):
    print(
        f"hidden {row['effect']} {row['truth'].get('parameters')}; verdict {row['verdict']}, named "
        f"{row['named_causes']}, fitted {row.get('fitted')}; notes {row['diagnosis'].notes}; "
        f"{row['diagnosis'].seconds['cpu']:.0f} s CPU"
    )


@pytest.fixture(scope="module")
def cache():
    from warpwear.diagnose.cache import ModelCache

    return ModelCache(3)


@pytest.fixture(scope="module")
def generator():
    from warpwear.diagnose.trials import study_generator

    return study_generator()


def _trial(effect, seed, cache, generator, **kw):
    from warpwear.diagnose.trials import run_trial

    row = run_trial(effect, seed, generator=generator, cache=cache, noise="bench", scan_points=15_000, **kw)
    _report(row)
    return row


def test_hidden_effect_is_named_and_its_magnitude_recovered(cache, generator):
    """A cause drawn by the seed, at a realistic magnitude drawn by the seed, among three others."""
    from warpwear.diagnose.trials import hideable_causes

    rng = np.random.default_rng(SEED)
    names = hideable_causes()
    effect = names[rng.integers(len(names))]
    others = [n for n in names if n != effect]
    causes = [effect, *rng.choice(others, size=3, replace=False)]
    row = _trial(effect, int(rng.integers(1 << 30)), cache, generator, causes=causes)
    assert row["named_causes"] == [effect], row["verdict"]
    assert row["recovered"], (row["truth"], row.get("fitted"))
    assert row["held_out_gain"]


def test_noise_only_with_drifting_kinematics_is_no_discrepancy(cache, generator):
    """No effect, the whole registry: the kinematics drift with wear as the model predicts them to, the data
    come from a finer model; nothing is named and nothing is beyond the noise."""
    from warpwear.diagnose import VERDICT_NONE

    row = _trial(None, SEED + 1, cache, generator)
    assert row["verdict"] == VERDICT_NONE
    assert not any(f.failed for f in row["diagnosis"].ranking)


def test_effect_outside_the_registry_is_never_named(cache, generator):
    """A third-body patch of extra wear: the causes that could mimic part of it are fitted, none is named (a
    patch the data show is "not explained by any candidate"; a shallow one the noise hides is "no significant
    discrepancy")."""
    from warpwear.diagnose import VERDICT_NONE, VERDICT_UNEXPLAINED

    row = _trial("third-body", SEED + 2, cache, generator, causes=["creep-magnitude", "wear-factor", "load-share"])
    assert row["named_causes"] == [], row["verdict"]
    assert row["verdict"] in (VERDICT_UNEXPLAINED, VERDICT_NONE)


def test_two_effects_at_once_are_both_named(cache, generator):
    """A raised wear factor and a malposition: both are named (the pair explains what either leaves).

    The wear factor is drawn from a scale of 1.5 to 1.8, up to a little past the registry's realistic sizes
    (1.35 to 1.7). At 1.80 with a 1.51 mm malposition (``WARPWEAR_TEST_SEED=21887319``) the pair's
    L-BFGS-B fit stalled at a scale of 1.45 on a kink of the objective in the ML offset near 0 (it
    "converged" with a gradient of 2.1) and the case was "not explained by any candidate"; the compass
    search the minimiser now runs on a stall (:mod:`warpwear.diagnose.minimise`) steps on, and that seed
    names both with the scale fitted at 1.70 (2026-12-17)."""
    rng = np.random.default_rng(SEED + 3)
    parameters = ([rng.uniform(1.5, 1.8)], [rng.choice([-1, 1]) * rng.uniform(1.5, 2.5), 0.0])
    row = _trial(
        ("wear-factor", "malposition"),
        SEED + 3,
        cache,
        generator,
        parameters=parameters,
        causes=["wear-factor", "malposition", "fluid-uptake"],
    )
    assert set(row["named_causes"]) == {"wear-factor", "malposition"}, row["verdict"]
    assert row["recovered"], (row["truth"], row.get("fitted"))


def test_bench_motion_is_named_by_measured_kinematics(cache, generator):
    """The bench moved along AP and IE trajectories of its own (the model's scaled by 0.5-0.8, lagging 3-6 % of
    a cycle, distorted by a second harmonic of 15 % of their range; drawn by the seed): the model driven with
    the bundle's measured kinematics names it, against three causes drawn by the seed, and gains on the
    measures held out of the fit."""
    from warpwear.diagnose.synthetic import BENCH_MOTION
    from warpwear.diagnose.trials import hideable_causes

    rng = np.random.default_rng(SEED + 5)
    others = [str(c) for c in rng.choice(hideable_causes(), size=3, replace=False)]
    row = _trial(
        BENCH_MOTION, int(rng.integers(1 << 30)), cache, generator, causes=["measured-kinematics", *others]
    )
    assert row["named_causes"] == ["measured-kinematics"], row["verdict"]
    assert row["held_out_gain"]


def test_outlier_weighing_missing_interval_and_partial_scan(cache, generator):
    """A weighing 4 mg off is flagged and left out, an interval is missing and one after-scan misses the
    posterior lateral plateau: the hidden wear factor is still named and recovered."""
    rng = np.random.default_rng(SEED + 5)
    scale = rng.uniform(0.4, 0.65)
    row = _trial(
        "wear-factor",
        SEED + 5,
        cache,
        generator,
        parameters=[scale],
        causes=["wear-factor", "fluid-uptake"],
        outlier=("W2", 4, -4.0),
        missing_intervals=(2,),
        partial_scan=True,
    )
    d = row["diagnosis"]
    assert row["named_causes"] == ["wear-factor"] and row["recovered"], (row["verdict"], row.get("fitted"))
    assert any("W2" in n and "outlier" in n for n in d.notes), d.notes
    assert len(d.measurements.intervals_end_cycles) == 4
    assert np.isnan(d.measurements.maps["W1"][d.model.articulating_mask]).mean() > 0.05


def test_every_cause_over_its_bounds_solves_or_is_reported(cache, generator, tmp_path):
    """Each cause's surrogate at both bounds and at its realistic sizes on both sides: every point either
    solves (a finite chi-square) or is reported with the contact solver's reason, never an exception; the
    JAX replay of the nominal steps reproduces the Warp simulation."""
    from warpwear.diagnose import load_bundle
    from warpwear.diagnose.causes import CAUSES
    from warpwear.diagnose.engine import prepare
    from warpwear.diagnose.fit import try_point
    from warpwear.diagnose.model import DiagnoseOptions
    from warpwear.diagnose.synthetic import make_bundle
    from warpwear.diagnose.trials import trial_config

    path, _ = make_bundle(
        tmp_path / "b", trial_config(), rng=np.random.default_rng(SEED), cache=cache, scan_points=8000
    )
    ctx, _ = prepare(load_bundle(path), DiagnoseOptions(), cache=cache)
    reported = 0
    for cause in CAUSES.values():
        cause = cause.for_measurements(ctx.meas, ctx.model)
        points = [cause.nominal]
        for i, p in enumerate(cause.parameters):
            for v in (p.lower, p.upper, p.nominal - p.realistic[1], p.nominal + p.realistic[1]):
                x = cause.nominal.copy()
                x[i] = min(max(v, p.lower), p.upper)
                points.append(x)
        for x in points:
            chi2, why = try_point(ctx, cause, x)
            assert (chi2 is not None and np.isfinite(chi2)) != (why is not None), (cause.name, x, chi2, why)
            if why:
                reported += 1
                assert any(k in why for k in ("Error", "Dislocation", "Contact", "Convergence")), why
                print(f"{cause.name} at {cause.describe(x)}: {why}")
    print(f"{reported} points reported as failed")
    # the JAX replay (every cause's exact re-run) against the Warp simulation (the nominal model): the same
    # steps, each solved to the solver's tolerance from its own start: within half the maps' noise floor
    nom = ctx.model.nominal
    replay = ctx.model.rerun("commanded", ctx.model.theta0["commanded"])
    print(
        "replay - simulation: deviation",
        np.abs(replay.deviation_mm - nom.deviation_mm).max(),
        "mm, rate",
        replay.wear_rate_mm3_per_Mc / nom.wear_rate_mm3_per_Mc - 1,
        ", AP",
        np.abs(replay.step_ap_mm - nom.step_ap_mm).max(),
        "mm",
    )
    np.testing.assert_allclose(replay.deviation_mm, nom.deviation_mm, atol=1e-3)
    assert replay.wear_rate_mm3_per_Mc == pytest.approx(nom.wear_rate_mm3_per_Mc, rel=1e-3)
    np.testing.assert_allclose(replay.step_ap_mm, nom.step_ap_mm, atol=0.01)
    np.testing.assert_allclose(replay.step_ie_deg, nom.step_ie_deg, atol=0.02)


def test_same_verdict_and_values_in_one_process_and_in_another(cache, generator, tmp_path):
    """The same bundle diagnosed here (on this file's model cache, which made the bundle and the other
    tests' diagnoses) and by the CLI in a fresh process: the same verdict and fitted values to 1e-6 (every
    evaluation starts from the same solver state, whatever was solved before); the CLI writes its report.
    (A second diagnosis here, kept until 2026-12-17, gave the same values to the bit in every run seen and
    cost 70 of the test's 265 s.)"""
    from warpwear.diagnose import diagnose, make_bundle
    from warpwear.diagnose.trials import trial_config

    rng = np.random.default_rng(SEED + 6)
    path, truth = make_bundle(
        tmp_path / "b",
        trial_config(),
        effect="malposition",
        parameters=[rng.choice([-1, 1]) * rng.uniform(1.5, 2.5), rng.uniform(-1.0, 1.0)],
        rng=rng,
        generator=generator,
        noise="bench",
        cache=cache,
        scan_points=15_000,
    )
    causes = ["malposition"]  # one cause: the repeatability of a fit and its verdict, in the time of a test
    here = diagnose(path, causes=causes, cache=cache)
    out = tmp_path / "report"
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    cmd = [sys.executable, "-m", "warpwear.cli", "diagnose", str(path), "--out", str(out)]
    cmd += [a for c in causes for a in ("--cause", c)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    print(done.stdout[-2000:], done.stderr[-2000:])
    assert done.returncode == 0
    other = json.loads((out / "diagnosis.json").read_text())
    print(f"hidden {truth['parameters']}; fitted {here.best.x.tolist()}, CLI {other['best_fit']['parameters']}")
    assert here.named == other["named_cause"] == "malposition"
    x = here.best.x
    np.testing.assert_allclose(list(other["best_fit"]["parameters"].values()), x, rtol=1e-6, atol=1e-9)
    for name in ("report.md", "kinematics.png", "gravimetry.png", "ranking.png", "maps.png"):
        assert (out / name).exists(), name
    report = (out / "report.md").read_text()
    assert "held out" in report and "compared as the scan chain reads it" in report
    assert other["options"]["scan_read"] is True and other["options"]["significance"] == 1e-3


def test_diagnose_cli_refuses_an_unknown_cause():
    from pathlib import Path

    from warpwear.cli import main

    bundle = Path(__file__).resolve().parents[1] / "examples" / "iso14243-1-bench"
    with pytest.raises(SystemExit) as e:
        main(["diagnose", str(bundle), "--cause", "gremlins"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["diagnose", str(bundle), "--workers", "-1"])
    assert e.value.code == 2


def test_example_bundle_is_valid_and_synthetic():
    """The README's example bundle loads, says it is synthetic, and has every part of a bundle."""
    from pathlib import Path

    from warpwear.diagnose import load_bundle

    b = load_bundle(Path(__file__).resolve().parents[1] / "examples" / "iso14243-1-bench")
    assert b.synthetic is True and "SYNTHETIC" in b.description
    assert len(b.test.wear_specimens) == 3 and len(b.test.soak_controls) == 2
    assert len(b.kinematics_intervals) == 5 and set(b.scans) == set(b.test.wear_specimens)


def test_bench_diagnose_smoke(cache, capsys):
    """studies/bench_diagnose.py --smoke: a progress line per stage and per cause, the stage timings, and the
    raised wear factor named (the bundle is made by the diagnosis model itself, from this file's model
    cache: the benchmark's own figures are of a cold process)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "studies" / "bench_diagnose.py"
    spec = importlib.util.spec_from_file_location("bench_diagnose", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main(["--smoke", "--workers", "2"], cache=cache)  # two threads: the path of a machine with cores
    printed = capsys.readouterr().out
    for stage in ("nominal model:", "fitting 2 causes", "  wear-factor", "deciding:"):
        assert stage in printed, (stage, printed)
    assert out["named"] == ["wear-factor"], out["verdict"]
    assert out["fitted"]["wear_scale"] == pytest.approx(1.6, rel=0.1)
    assert {"nominal_model", "fits", "extension", "total"} <= set(out["stages_s"])


def test_causes_are_fitted_one_at_a_time_on_a_cuda_device(monkeypatch):
    """Warp's current stream is per device, not per thread: on a CUDA device the fits run one at a time
    (two at once failed on an H200); on the CPU as many as the options ask, never more than the causes, and
    where they leave it to the machine (0) one below four cores and two from four."""
    from warpwear.diagnose.engine import fit_workers
    from warpwear.diagnose.model import DiagnoseOptions

    opts = DiagnoseOptions(workers=3)
    assert fit_workers(opts, "cuda:0", 10) == 1
    assert fit_workers(opts, "cpu", 10) == 3
    assert fit_workers(opts, "cpu", 2) == 2
    assert fit_workers(opts, None, 0) == 1
    from warpwear.diagnose import engine
    from warpwear.errors import ConfigError

    for cores, expected in ((1, 1), (2, 1), (3, 1), (4, 2), (16, 2)):
        monkeypatch.setattr(engine, "usable_cores", lambda n=cores: n)
        assert fit_workers(DiagnoseOptions(), "cpu", 10) == expected, cores
    assert fit_workers(DiagnoseOptions(), "cuda:0", 10) == 1
    for bad in (-1, 1.5):
        with pytest.raises(ConfigError, match="workers"):
            DiagnoseOptions(workers=bad)
