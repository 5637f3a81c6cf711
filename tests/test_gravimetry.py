"""Tests of the gravimetric wear evaluation: fluid-uptake correction, volumes, wear rates, uncertainties."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from warpwear.diagnose import load_bundle
from warpwear.diagnose.bundle import GravimetryTable, TestInfo
from warpwear.diagnose.gravimetry import fit_wear_rate, process_bundle_gravimetry, process_gravimetry
from warpwear.errors import BundleError

DENSITY = 0.935  # g/cm^3 = mg/mm^3
WEAR = ("W1", "W2", "W3")
SOAK = ("S1", "S2")
CYCLES = np.array([0.0, 0.25e6, 0.5e6, 1e6, 1.5e6, 2e6, 2.5e6, 3e6, 3.5e6, 4e6, 4.5e6, 5e6])
START_MASS_MG = {"W1": 15012.3, "W2": 14987.1, "W3": 15033.9, "S1": 15001.7, "S2": 14978.4}
#: The soak-control part of the mean slope's standard uncertainty for this design [mm^3/Mc]: the slope
#: weights (x - x_bar) / S_xx over 0.5, 1, ..., 5 Mc (S_xx = 20.625 Mc^2) applied to the mean of two soak
#: controls (variance sigma^2 / 2 per weighing): sigma / density / sqrt(2 S_xx).
COMMON_STD = 0.1 / DENSITY / np.sqrt(2 * 20.625)


def uptake_mg(cycles, scale_mg=0.3):
    """Fluid uptake of a soaked, loaded specimen [mg]: 0.3 mg sqrt(cycles / 1e6)."""
    return scale_mg * np.sqrt(np.asarray(cycles) / 1e6)


def masses(rates_mm3_per_Mc=(2.0, 2.0, 2.0), *, cycles=CYCLES, uptake=uptake_mg, noise_mg=0.0, rng=None):
    """Weighings [mg] of specimens that take up fluid and (the wear specimens) lose volume linearly."""
    out = {}
    for name, rate in zip(WEAR, rates_mm3_per_Mc, strict=True):
        out[name] = START_MASS_MG[name] + uptake(cycles) - rate * DENSITY * cycles / 1e6
    for name in SOAK:
        out[name] = START_MASS_MG[name] + uptake(cycles)
    if noise_mg:
        out = {k: v + rng.normal(0.0, noise_mg, v.shape) for k, v in out.items()}
    return out


def table(m, cycles=CYCLES):
    return GravimetryTable(cycles=cycles, masses_mg=m, wear_specimens=WEAR, soak_controls=SOAK)


def test_uptake_correction_recovers_exact_volumes_and_rate():
    """Remove a sqrt(t) fluid uptake exactly and give 2.0 mm^3/Mc at 0.935 g/cm^3 to 1e-9."""
    res = process_gravimetry(table(masses()), DENSITY, balance_mg=0.1)
    truth = 2.0 * CYCLES / 1e6
    for w in WEAR:
        np.testing.assert_allclose(res.volumes_mm3[w], truth, rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.mass_loss_mg[w], truth * DENSITY, rtol=0, atol=1e-9)
        assert res.specimen_wear_rates_mm3_per_Mc[w] == pytest.approx(2.0, abs=1e-9)
    np.testing.assert_allclose(res.mean_volume_mm3, truth, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.soak_uptake_mg, uptake_mg(CYCLES), rtol=0, atol=1e-9)
    assert res.wear_rate_mm3_per_Mc == pytest.approx(2.0, abs=1e-9)
    lo, hi = res.wear_rate_ci95_mm3_per_Mc  # exact weighings, but the balance's share of the soak mean stays
    half = 1.959963984540054 * COMMON_STD
    assert lo == pytest.approx(2.0 - half, abs=1e-9) and hi == pytest.approx(2.0 + half, abs=1e-9)
    assert res.pooled_fit.intercept_mm3 == pytest.approx(0.0, abs=1e-9)
    assert res.pooled_fit.r_squared == pytest.approx(1.0, abs=1e-12)
    # 0.5 .. 5 Mc inclusive: 10 times x 3 specimens
    assert res.pooled_fit.n_points == 30 and res.pooled_fit.window_cycles == (0.5e6, 5e6)
    np.testing.assert_allclose(res.mean_volume_scatter_std_mm3, 0.0, atol=1e-9)


def test_uncorrected_uptake_would_bias_the_rate():
    """Show that the soak correction matters: the raw mass change of a wear specimen hides wear."""
    res = process_gravimetry(table(masses()), DENSITY, balance_mg=0.1)
    raw_loss = -res.mass_change_mg["W1"] / DENSITY
    assert np.all(raw_loss[1:] < res.volumes_mm3["W1"][1:])


def test_specimen_rates_and_pooled_rate_are_exact_for_different_specimens():
    """Fit each specimen's own rate and pool them to their mean (same times for all)."""
    res = process_gravimetry(table(masses((1.8, 2.0, 2.3))), DENSITY, balance_mg=0.1)
    for w, rate in zip(WEAR, (1.8, 2.0, 2.3), strict=True):
        assert res.specimen_fits[w].wear_rate_mm3_per_Mc == pytest.approx(rate, abs=1e-9)
        assert res.specimen_fits[w].r_squared == pytest.approx(1.0, abs=1e-12)
    assert res.wear_rate_mm3_per_Mc == pytest.approx(np.mean([1.8, 2.0, 2.3]), abs=1e-9)
    lo, hi = res.wear_rate_ci95_mm3_per_Mc
    assert lo < 1.8 < 2.3 < hi or lo < res.wear_rate_mm3_per_Mc < hi
    # the specimen scatter of the mean volume: std of the three straight lines / sqrt(3)
    expected = np.std(np.array([1.8, 2.0, 2.3])[:, None] * CYCLES / 1e6, axis=0, ddof=1) / np.sqrt(3)
    np.testing.assert_allclose(res.mean_volume_scatter_std_mm3, expected, rtol=0, atol=1e-9)


def test_noisy_weighings_ci_covers_truth(rng):
    """With 0.1 mg balance noise, the rate lies within 6 standard errors of the truth (a bound any seed meets
    but with probability 1e-8) and inside its 95 % interval, which is never narrower than the soak-control
    part alone.

    One test's width is not bounded here (it is random and heavy-tailed: a bound of 0.2 mm^3/Mc fails for
    1 % of seeds); ``test_ci_coverage_is_near_nominal`` bounds the median width."""
    res = process_gravimetry(table(masses(noise_mg=0.1, rng=rng)), DENSITY, balance_mg=0.1)
    lo, hi = res.wear_rate_ci95_mm3_per_Mc
    se = np.sqrt(np.mean([res.specimen_fits[w].wear_rate_std_mm3_per_Mc ** 2 for w in WEAR]) / 3)
    assert abs(res.wear_rate_mm3_per_Mc - 2.0) < 6 * se
    assert lo < res.wear_rate_mm3_per_Mc < hi
    assert hi - lo > 2 * 1.959963984540054 * COMMON_STD  # never narrower than the shared part alone


def test_ci_coverage_is_near_nominal(rng):
    """Cover the truth in about 95 % of repeated noisy tests (balance noise only), with a median interval
    narrower than 0.11 mm^3/Mc, and a spread of the test's rate that the two parts of its uncertainty predict.

    The interval on the slopes' scatter alone covered 88 % (4000 simulated tests): the soak-control mean is
    common to the three specimens and does not show in their scatter. Bounds any seed meets: the coverage
    is 94 % (4000 tests), so 85 % of 300 lies 6.6 standard deviations below; one width exceeds 0.11 with
    probability 0.20, so 150 of 300 lie 13 standard deviations beyond the expected 59; the sample standard
    deviation of 300 draws is within 25 % of its own (6 of its standard errors)."""
    hits = 0
    n = 300
    widths, rates, scatter2 = [], [], []
    for _ in range(n):
        res = process_gravimetry(table(masses(noise_mg=0.1, rng=rng)), DENSITY, balance_mg=0.1)
        lo, hi = res.wear_rate_ci95_mm3_per_Mc
        hits += lo < 2.0 < hi
        widths.append(hi - lo)
        rates.append(res.wear_rate_mm3_per_Mc)
        scatter2.append(np.var(list(res.specimen_wear_rates_mm3_per_Mc.values()), ddof=1))
    assert 0.85 <= hits / n <= 1.0
    assert np.median(widths) < 0.11
    predicted = np.sqrt(np.mean(scatter2) / 3 + COMMON_STD**2)
    assert np.std(rates, ddof=1) == pytest.approx(predicted, rel=0.25)


def test_balance_uncertainty_matches_monte_carlo(rng):
    """Propagate the balance noise through the differences and the soak mean as a simulation shows."""
    sigma = 0.1
    reps = np.array(
        [
            process_gravimetry(table(masses(noise_mg=sigma, rng=rng)), DENSITY, balance_mg=sigma).mean_volume_mm3
            for _ in range(3000)
        ]
    )
    res = process_gravimetry(table(masses()), DENSITY, balance_mg=sigma)
    empirical = reps.std(axis=0, ddof=1)
    assert res.mean_volume_balance_std_mm3[0] == 0.0
    np.testing.assert_allclose(empirical[1:], res.mean_volume_balance_std_mm3[1:], rtol=0.06)
    # sqrt(2 sigma^2 (1/3 + 1/2)) / density
    assert res.mean_volume_balance_std_mm3[-1] == pytest.approx(np.sqrt(2 * sigma**2 * (1 / 3 + 1 / 2)) / DENSITY)
    assert res.volume_balance_std_mm3[-1] == pytest.approx(np.sqrt(2 * sigma**2 * 1.5) / DENSITY)
    assert np.all(res.mean_volume_std_mm3 >= res.mean_volume_balance_std_mm3)


def test_regression_window_is_inclusive_and_excludes_outside():
    """Ignore weighings before 0.5 Mc and after 5 Mc; include both ends."""
    cycles = np.array([0.0, 0.2e6, 0.5e6, 2e6, 5e6, 6e6])
    # the line 5 + 2 (c - 0.2) from 0.2 Mc on (this test had 4.5 for 4.8 at 5 Mc: off the line, the code was right)
    # a run-in of 5 mm^3 by 0.2 Mc and a different slope after 5 Mc must not change the fitted rate
    vol = np.array([0.0, 5.0, 5.0 + 2.0 * 0.3, 5.0 + 2.0 * 1.8, 5.0 + 2.0 * 4.8, 100.0])
    fit = fit_wear_rate(cycles, vol)
    assert fit.n_points == 3
    assert fit.wear_rate_mm3_per_Mc == pytest.approx(2.0, abs=1e-9)
    assert fit.intercept_mm3 == pytest.approx(5.0 - 2.0 * 0.2, abs=1e-9)


def test_too_few_points_in_window_is_refused():
    """Refuse a regression with fewer than 3 points in the window."""
    with pytest.raises(BundleError, match="at least 3 points"):
        fit_wear_rate(np.array([0.0, 0.5e6, 1e6]), np.array([0.0, 1.0, 2.0]))


def test_bundle_round_trip_gives_the_same_rate(tmp_path):
    """Write the weighings into a bundle, read them back and get the exact rate."""
    from test_bundle import valid_bundle_kwargs

    from warpwear.diagnose import write_bundle

    kwargs = valid_bundle_kwargs()
    kwargs["gravimetry"] = table(masses())
    kwargs["test"] = TestInfo(1.0, DENSITY, 5e6, WEAR, SOAK)
    path = write_bundle(tmp_path / "b", **kwargs)
    res = process_bundle_gravimetry(load_bundle(path))
    assert res.wear_rate_mm3_per_Mc == pytest.approx(2.0, abs=1e-9)
    np.testing.assert_allclose(res.mean_volume_mm3, 2.0 * CYCLES / 1e6, atol=1e-9)


def test_hand_computed_uptake_correction():
    """Correct one wear specimen by the mean gain of two soak controls: (1.37 + 0.5) mg / 0.935 = 2 mm^3."""
    cycles = np.array([0.0, 0.5e6, 1e6, 2e6])
    m = {
        "W": np.array([15000.0, 14999.0, 14998.63, 14997.0]),
        "S1": np.array([14000.0, 14000.2, 14000.4, 14000.5]),
        "S2": np.array([14500.0, 14500.4, 14500.6, 14500.9]),
    }
    t = GravimetryTable(cycles=cycles, masses_mg=m, wear_specimens=("W",), soak_controls=("S1", "S2"))
    res = process_gravimetry(t, 0.935, balance_mg=0.1)
    np.testing.assert_allclose(res.soak_uptake_mg, [0.0, 0.3, 0.5, 0.7], atol=1e-9)
    np.testing.assert_allclose(res.mass_loss_mg["W"], [0.0, 1.3, 1.87, 3.7], atol=1e-9)
    np.testing.assert_allclose(res.volumes_mm3["W"], np.array([0.0, 1.3, 1.87, 3.7]) / 0.935, atol=1e-9)
    # one wear specimen: no scatter, balance variance 2 sigma^2 (1 + 1/2) of the volume
    np.testing.assert_allclose(res.mean_volume_scatter_std_mm3, 0.0)
    assert res.volume_balance_std_mm3[-1] == pytest.approx(np.sqrt(2 * 0.01 * 1.5) / 0.935)
    np.testing.assert_allclose(res.mean_volume_std_mm3, res.volume_balance_std_mm3)


def test_soak_controls_losing_mass_are_corrected_too():
    """Add back a soak loss (drying, leaching): a wear specimen losing only that has zero wear."""
    loss = lambda c: -0.2 * np.asarray(c) / 1e6  # noqa: E731
    res = process_gravimetry(table(masses((0.0, 0.0, 0.0), uptake=loss)), DENSITY, balance_mg=0.1)
    for w in WEAR:
        np.testing.assert_allclose(res.volumes_mm3[w], 0.0, atol=1e-9)
    assert res.wear_rate_mm3_per_Mc == pytest.approx(0.0, abs=1e-9)


def test_wear_rate_and_ci_match_a_hand_computation():
    """Compare slope, intercept, standard error, 95 % CI and R^2 with the textbook sums and t(0.975, n - 2)."""
    from scipy import stats

    c = np.array([0.0, 0.25e6, 0.5e6, 1e6, 2e6, 3e6, 4e6, 5e6, 5.5e6])
    v = np.array([0.0, 0.9, 1.1, 2.0, 4.3, 5.8, 8.4, 9.9, 30.0])
    fit = fit_wear_rate(c, v)
    x, y = c[2:8] / 1e6, v[2:8]  # 0.5 .. 5 Mc
    n = 6
    slope = (n * np.sum(x * y) - x.sum() * y.sum()) / (n * np.sum(x**2) - x.sum() ** 2)
    intercept = (y.sum() - slope * x.sum()) / n
    resid = y - intercept - slope * x
    se = np.sqrt(np.sum(resid**2) / (n - 2) / (np.sum(x**2) - x.sum() ** 2 / n))
    half = stats.t.ppf(0.975, n - 2) * se  # 2.776 x se
    assert stats.t.ppf(0.975, 4) == pytest.approx(2.7764451, abs=1e-6)
    assert fit.n_points == 6
    assert fit.wear_rate_mm3_per_Mc == pytest.approx(slope, rel=1e-12)
    assert fit.intercept_mm3 == pytest.approx(intercept, rel=1e-12)
    assert fit.wear_rate_std_mm3_per_Mc == pytest.approx(se, rel=1e-12)
    lo, hi = fit.wear_rate_ci95_mm3_per_Mc
    assert lo == pytest.approx(slope - half, rel=1e-12) and hi == pytest.approx(slope + half, rel=1e-12)
    assert fit.r_squared == pytest.approx(1 - np.sum(resid**2) / np.sum((y - y.mean()) ** 2), rel=1e-12)
    # and with scipy's independent implementation
    ref = stats.linregress(x, y)
    assert fit.wear_rate_mm3_per_Mc == pytest.approx(ref.slope, rel=1e-10)
    assert fit.wear_rate_std_mm3_per_Mc == pytest.approx(ref.stderr, rel=1e-10)


def test_pooled_fit_is_the_regression_of_all_pairs():
    """Pool the specimens as one regression of all (cycles, volume) pairs, with its own t interval."""
    rng = np.random.default_rng(3)
    res = process_gravimetry(table(masses((1.8, 2.0, 2.3), noise_mg=0.2, rng=rng)), DENSITY, balance_mg=0.2)
    stack = np.array([res.volumes_mm3[w] for w in WEAR])
    x = np.tile(CYCLES, 3)[np.tile(CYCLES, 3) >= 0.5e6] / 1e6
    y = stack.ravel()[np.tile(CYCLES, 3) >= 0.5e6]
    from scipy import stats

    ref = stats.linregress(x, y)
    assert res.pooled_fit.n_points == 30
    assert res.wear_rate_mm3_per_Mc == pytest.approx(ref.slope, rel=1e-10)
    half = stats.t.ppf(0.975, 28) * ref.stderr
    lo, hi = res.pooled_fit.wear_rate_ci95_mm3_per_Mc
    np.testing.assert_allclose((lo, hi), (ref.slope - half, ref.slope + half), rtol=1e-10)


def test_test_interval_combines_the_specimens_scatter_and_the_shared_soak_mean():
    """The test's 95 % interval: mean of the specimens' slopes +- t(nu) sqrt(s^2 / n_w + u_c^2), u_c the
    balance part of the soak-control mean (:data:`COMMON_STD` scaled to the balance), nu from
    Welch-Satterthwaite (s^2 / n_w with n_w - 1 dof, u_c known)."""
    from scipy import stats

    rng = np.random.default_rng(4)
    res = process_gravimetry(table(masses((1.8, 2.0, 2.3), noise_mg=0.2, rng=rng)), DENSITY, balance_mg=0.2)
    slopes = np.array([res.specimen_fits[w].wear_rate_mm3_per_Mc for w in WEAR])
    u_s2, u_c = slopes.var(ddof=1) / 3, 2 * COMMON_STD
    u2 = u_s2 + u_c**2
    half = stats.t.ppf(0.975, u2**2 / (u_s2**2 / 2)) * np.sqrt(u2)
    np.testing.assert_allclose(
        res.wear_rate_ci95_mm3_per_Mc, (slopes.mean() - half, slopes.mean() + half), rtol=1e-12
    )
    one = process_gravimetry(
        GravimetryTable(CYCLES, {k: v for k, v in masses().items() if k in ("W1", "S1", "S2")}, ("W1",), SOAK),
        DENSITY,
        balance_mg=0.2,
    )
    assert one.wear_rate_ci95_mm3_per_Mc == one.specimen_fits["W1"].wear_rate_ci95_mm3_per_Mc


def test_pooled_interval_is_anti_conservative_under_station_scatter(rng):
    """With 8 % station-to-station scatter of the wear (three stations), the per-specimen interval covers the
    mean rate about 95 % of the time, the pooled regression's (cumulative weighings as independent points)
    far less often.

    Bounds any seed meets: in 3000 simulated tests the coverages are 93.7 % and 68.0 %; of 600, 87 % lies
    6.7 and 78 % 5.3 binomial standard deviations from them (the earlier 300 tests and a bound of 75 %,
    2.6 standard deviations, failed for about one seed in 200)."""
    hits = {"specimens": 0, "pooled": 0}
    n = 600
    for _ in range(n):
        rates = 2.0 * (1.0 + rng.normal(0.0, 0.08, 3))
        res = process_gravimetry(table(masses(tuple(rates), noise_mg=0.1, rng=rng)), DENSITY, balance_mg=0.1)
        for key, (lo, hi) in (
            ("specimens", res.wear_rate_ci95_mm3_per_Mc),
            ("pooled", res.pooled_fit.wear_rate_ci95_mm3_per_Mc),
        ):
            hits[key] += lo < 2.0 < hi
    assert 0.87 <= hits["specimens"] / n
    assert hits["pooled"] / n < 0.78


def test_an_outlier_weighing_is_flagged_and_left_out(rng):
    """A weighing 3 mg off (30 balance sigmas) is flagged and the specimen's rate is that of the others; with
    balance noise only, no weighing of 100 tests is flagged."""
    m = masses(noise_mg=0.1, rng=rng)
    m["W2"][6] -= 3.0
    res = process_gravimetry(table(m), DENSITY, balance_mg=0.1)
    assert res.outliers == {"W2": (float(CYCLES[6]),)}
    fit = res.specimen_fits["W2"]
    assert fit.n_points == 9
    # left out means exactly the line of the other nine weighings ...
    others = np.delete(np.arange(CYCLES.size), 6)
    plain = fit_wear_rate(CYCLES[others], res.volumes_mm3["W2"][others])
    assert fit.wear_rate_mm3_per_Mc == pytest.approx(plain.wear_rate_mm3_per_Mc, abs=1e-12)
    # ... whose rate is the true 2.0 within its own scatter: one slope standard error is about 0.03 mm^3/Mc
    # here (0.13 mm^3 per volume over 0.5..5 Mc), so the tolerance follows the fit's CI, not a fixed number
    lo, hi = fit.wear_rate_ci95_mm3_per_Mc
    half = (hi - lo) / 2.0
    assert 0.01 < half < 0.15
    assert abs(fit.wear_rate_mm3_per_Mc - 2.0) < 2.5 * half  # about 5 standard errors
    flagged = sum(
        bool(process_gravimetry(table(masses(noise_mg=0.1, rng=rng)), DENSITY, balance_mg=0.1).outliers)
        for _ in range(100)
    )
    assert flagged == 0


def test_an_outlier_in_a_curved_wear_history_is_flagged():
    """The recorded case (tests/data/gravimetry_curved_outlier.csv): six weighings in the window, a wear
    history that is not straight, W2 weighed 4 mg light at 3 Mc. A line in cycles through W2's own
    weighings, with the MAD of its residuals as the scale, left it 4.9 'robust' standard deviations off
    and kept it; judged against the other specimens' mean it is flagged, and nothing else is."""
    path = Path(__file__).parent / "data" / "gravimetry_curved_outlier.csv"
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    names = lines[0].split(",")
    cols = dict(zip(names, np.loadtxt(lines[1:], delimiter=",", unpack=True), strict=True))
    c = cols.pop("cycles")
    res = process_gravimetry(
        GravimetryTable(cycles=c, masses_mg=cols, wear_specimens=WEAR, soak_controls=SOAK), DENSITY, balance_mg=0.1
    )
    assert res.outliers == {"W2": (3e6,)}
    others = (c >= 0.5e6) & (c != 3e6)
    plain = fit_wear_rate(c[others], res.volumes_mm3["W2"][others])
    assert res.specimen_fits["W2"].wear_rate_mm3_per_Mc == pytest.approx(plain.wear_rate_mm3_per_Mc, abs=1e-12)


def _bench_masses(rng, outlier_mg):
    """Weighings [mg] of a bench-like test at 0, 0.5, 1, 2, ..., 5 Mc: a curved wear history (bedding-in
    and a rising rate), 3 % station-to-station scatter, each soak control taking up its own share of a
    saturating uptake, heavy-tailed balance noise (Student's t, 5 degrees of freedom, 0.1 mg standard
    deviation); ``outlier_mg`` added to W2's weighing at 3 Mc."""
    t = np.array([0.0, 0.5e6, 1e6, 2e6, 3e6, 4e6, 5e6])
    s = t / 1e6
    vol = 6.0 * s + 0.3 * s**2 + 1.5 * (1.0 - np.exp(-s / 0.4))  # [mm^3]
    uptake = 3.0 * (1.0 - np.exp(-s / 1.5))  # [mg]

    def noise():
        return 0.1 * rng.standard_t(5, t.size) / np.sqrt(5.0 / 3.0)

    m = {w: 15000.0 + uptake - DENSITY * vol * (1 + rng.normal(0, 0.03)) + noise() for w in WEAR}
    m.update({c: 15000.0 + uptake * (1 + rng.normal(0, 0.05)) + noise() for c in SOAK})
    m["W2"][4] += outlier_mg
    return GravimetryTable(cycles=t, masses_mg=m, wear_specimens=WEAR, soak_controls=SOAK)


def test_outliers_among_curved_heavy_tailed_weighings(rng):
    """300 simulated bench tests (see :func:`_bench_masses`): a 4 mg light weighing is flagged in all but at
    most 1 %, and other weighings (heavy-tailed noise makes an occasional one that is really bad) in at most
    2 %; without the outlier, at most 2 % of the tests flag a weighing (0.1 % expected)."""
    n = 300
    hit = other = null = 0
    for _ in range(n):
        out = process_gravimetry(_bench_masses(rng, -4.0), DENSITY, balance_mg=0.1).outliers
        hit += 3e6 in out.get("W2", ())
        other += sum(len(v) for v in out.values()) - (3e6 in out.get("W2", ()))
        null += bool(process_gravimetry(_bench_masses(rng, 0.0), DENSITY, balance_mg=0.1).outliers)
    assert hit >= 0.99 * n and other <= 0.02 * n and null <= 0.02 * n, (hit, other, null)


def test_custom_window_and_edge_cases():
    """Honour a custom window; refuse one time only, NaN volumes, a bad density or a negative balance."""
    c = np.array([0.0, 1e6, 2e6, 3e6])
    v = np.array([0.0, 1.0, 2.0, 4.0])
    fit = fit_wear_rate(c, v, start_cycles=0.0, end_cycles=2e6)
    assert fit.n_points == 3 and fit.wear_rate_mm3_per_Mc == pytest.approx(1.0, abs=1e-12)
    assert fit.wear_rate_ci95_mm3_per_Mc == pytest.approx((1.0, 1.0), abs=1e-9)  # a perfect line
    with pytest.raises(BundleError, match="2 or more times"):
        fit_wear_rate(np.full(4, 1e6), np.arange(4.0))
    with pytest.raises(BundleError, match="NaN"):
        fit_wear_rate(c, np.array([0.0, np.nan, 2.0, 4.0]), start_cycles=0.0)
    t = table(masses())
    with pytest.raises(BundleError, match="density"):
        process_gravimetry(t, 0.0, balance_mg=0.1)
    with pytest.raises(BundleError, match="balance_mg"):
        process_gravimetry(t, DENSITY, balance_mg=-0.1)
    res = process_gravimetry(t, DENSITY, balance_mg=0.0)
    np.testing.assert_allclose(res.mean_volume_std_mm3, 0.0, atol=1e-9)
    with pytest.raises(BundleError, match="milligrams"):
        GravimetryTable(
            cycles=CYCLES,
            masses_mg={k: v / 1000 for k, v in masses().items()},
            wear_specimens=WEAR,
            soak_controls=SOAK,
        )
