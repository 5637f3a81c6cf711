"""Gravimetric wear as ISO 14243-2 and the reference paper evaluate it.

Units: masses in mg, volumes in mm^3, density in g/cm^3 (= mg/mm^3, so 1 mg at 1 g/cm^3 is 1 mm^3),
cycles as plain counts, wear rates in mm^3 per million cycles (``_per_Mc``).

Fluid-uptake correction with the loaded soak controls: for wear specimen ``w`` at time ``t``,

    loss_w(t) = -[(m_w(t) - m_w(0)) - mean_s (m_s(t) - m_s(0))]        [mg]
    V_w(t)    = loss_w(t) / density                                     [mm^3]

The wear rate is the slope of the least-squares line of volume on cycles over 0.5 to 5 million cycles
(inclusive), per specimen (robustly: a weighing whose residual exceeds :data:`OUTLIER_THRESHOLD`
standard deviations of its prediction from the others is flagged and left out, see :func:`fit_wear_rate`
and :func:`_specimen_outliers`). The test's wear rate is the
mean of the specimens' slopes (equal to the slope of the pooled regression of every (cycles, volume)
pair when all specimens are weighed at the same times) with its two-sided 95 % confidence interval from
two parts (GUM): the specimens' slopes' standard deviation over sqrt(n_w) (n_w - 1 degrees of freedom),
and the balance uncertainty of the soak-control mean, which every wear specimen shares and their scatter
therefore cannot show (known: infinite degrees of freedom). They combine in quadrature, with Student's t at
the Welch-Satterthwaite degrees of freedom. The slopes' scatter alone covers the truth in 88 % of
simulated three-specimen tests, the combined interval in 94 % (``tests/test_gravimetry.py``). Not included
(lead): the soak controls' own differences in uptake, which two controls measure too poorly to use. The
interval of the pooled regression (:attr:`GravimetryResult.pooled_fit`) treats the cumulative weighings of a specimen as independent points and its station-to-station scatter
as noise about one line: it is anti-conservative (it covers the true rate far less often than 95 % when
the stations differ) and is kept for reference only. With one wear specimen, that specimen's own
regression interval is the best there is (its stations' scatter is then not measured).

Uncertainty of the mean volume at time t (reported in its two parts and combined):

* balance: every weighing has standard deviation ``balance_mg`` (sigma), independent. A difference
  m(t) - m(0) has variance 2 sigma^2 (0 at t = 0, where it is identically zero). The soak mean over
  n_s controls has variance 2 sigma^2 / n_s and is common to all wear specimens, so the mean loss over
  n_w wear specimens, mean_w(d_w) - mean_s(d_s), has variance 2 sigma^2 (1/n_w + 1/n_s); its square root
  divided by the density is ``mean_volume_balance_std_mm3`` (one specimen: variance 2 sigma^2 (1 + 1/n_s),
  ``volume_balance_std_mm3``).
* specimen scatter: the sample standard deviation (ddof = 1) of the n_w specimen volumes divided by
  sqrt(n_w), ``mean_volume_scatter_std_mm3`` (0 for a single specimen).
* combined: ``mean_volume_std_mm3 = sqrt(balance^2 + scatter^2)``. The scatter already contains the
  balance noise of the wear specimens' own weighings, so the sum counts it twice: it is a slightly
  conservative estimate, kept this simple on purpose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from ..errors import BundleError
from ..wear.rate import fit_wear_rate as wear_rate_line
from .bundle import REGRESSION_START_CYCLES, GravimetryTable

__all__ = [
    "REGRESSION_END_CYCLES",
    "OUTLIER_THRESHOLD",
    "WearRateFit",
    "GravimetryResult",
    "fit_wear_rate",
    "process_gravimetry",
    "process_bundle_gravimetry",
]

#: End of the wear-rate regression window [cycles] (the paper: 0.5 to 5 million cycles).
REGRESSION_END_CYCLES = 5.0e6
#: A weighing is an outlier when its residual from the line through the specimen's other weighings (on the
#: other specimens' mean volume, or on the cycles for one or two specimens) exceeds this many standard
#: deviations of that prediction (the others' residual scatter, never below the balance's standard
#: deviation of a volume; see :func:`_deleted_ratios`); lead: under Gaussian balance noise a residual this
#: large has a probability below 1e-6.
OUTLIER_THRESHOLD = 5.0


@dataclass(frozen=True)
class WearRateFit:
    """Least-squares line ``volume = intercept + rate * cycles / 1e6`` over a window of cycles."""

    wear_rate_mm3_per_Mc: float
    """Slope [mm^3 per million cycles]."""
    wear_rate_std_mm3_per_Mc: float
    """Standard error of the slope [mm^3 per million cycles] (0 for a perfect line)."""
    wear_rate_ci95_mm3_per_Mc: tuple[float, float]
    """Two-sided 95 % confidence interval of the slope (Student's t, n - 2 dof) [mm^3 per million cycles]."""
    intercept_mm3: float
    """Volume of the line at 0 cycles [mm^3]."""
    r_squared: float
    """Coefficient of determination (1 for a perfect line)."""
    n_points: int
    """Number of (cycles, volume) pairs in the regression."""
    window_cycles: tuple[float, float]
    """Regression window, inclusive [cycles]."""
    outliers_cycles: tuple[float, ...] = ()
    """Weighings flagged as outliers and left out of the line (robust fits only) [cycles]."""


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope and intercept."""
    xm, ym = x.mean(), y.mean()
    slope = float(np.sum((x - xm) * (y - ym)) / np.sum((x - xm) ** 2))
    return slope, float(ym - slope * xm)


def _deleted_ratios(x: np.ndarray, y: np.ndarray, floor_mm3: float) -> tuple[np.ndarray, np.ndarray]:
    """Each point's residual from the least-squares line of ``y`` on ``x`` through the other points:
    ``(ratio, size)``, ``size`` the residual over sqrt(1 + h) for the point's leverage h [units of y] and
    ``ratio`` that in standard deviations of the prediction, the others' residual standard deviation
    (n - 3 degrees of freedom; it holds a smooth departure from a line as well as the noise), never below
    ``floor_mm3``. Judged against the others, an outlier can neither pull the line towards itself nor
    widen the scale it is judged by."""
    ratio, size = np.zeros(len(x)), np.zeros(len(x))
    for i in range(len(x)):
        xo, yo = np.delete(x, i), np.delete(y, i)
        slope, icpt = _line(xo, yo)
        r = yo - icpt - slope * xo
        s = max(math.sqrt(float(r @ r) / (len(xo) - 2)), floor_mm3, 1e-9 * (1.0 + float(np.abs(y).max())))
        h = 1.0 / len(xo) + (x[i] - xo.mean()) ** 2 / float(np.sum((xo - xo.mean()) ** 2))
        size[i] = abs(y[i] - icpt - slope * x[i]) / math.sqrt(1.0 + h)
        ratio[i] = size[i] / s
    return ratio, size


def _outliers(x: np.ndarray, y: np.ndarray, floor_mm3: float) -> np.ndarray:
    """Points of the line of ``y`` on ``x`` whose deleted residual (:func:`_deleted_ratios`) exceeds
    :data:`OUTLIER_THRESHOLD`, one at a time, the largest first, while at least four points remain (three
    are needed for the line and its interval)."""
    out = np.zeros(len(x), dtype=bool)
    while (~out).sum() > 4:
        idx = np.flatnonzero(~out)
        ratio, _ = _deleted_ratios(x[idx], y[idx], floor_mm3)
        if ratio.max() <= OUTLIER_THRESHOLD:
            break
        out[idx[int(np.argmax(ratio))]] = True
    return out


def _specimen_outliers(stack: np.ndarray, floor_mm3: float) -> np.ndarray:
    """Outlying weighings of three or more wear specimens weighed at the same times, shape (n_w, m) like
    ``stack`` (their volumes in the window) [mm^3].

    A specimen's volumes are regressed on the mean of the other specimens' (a line: the station's own
    scale and offset), not on the cycles: a test's wear history need not be straight (bedding-in, the
    soak controls' saturating uptake, kinematics that drift as the inlay wears), but its shape is shared
    by every specimen of the test, and against a line in cycles a curved history hid a 4 mg outlier among
    six weighings. One weighing at a time is considered, the largest deviation (``size``) over all
    specimens first (a bad weighing of one specimen shows at half its size in the others' references,
    which may be judged by a smaller scale), and flagged where its ratio exceeds
    :data:`OUTLIER_THRESHOLD`, else the search ends; in those references a
    flagged weighing is replaced by its specimen's line through the rest (dropping it would change the
    references' mix of stations at that time alone), and every specimen keeps at least four."""
    out = np.zeros(stack.shape, dtype=bool)
    filled = np.array(stack, dtype=np.float64)
    while True:
        largest, where = 0.0, None
        for w in range(len(stack)):
            ref = np.delete(filled, w, axis=0).mean(axis=0)
            idx = np.flatnonzero(~out[w])
            if idx.size <= 4 or np.ptp(ref[idx]) == 0:
                continue
            ratio, size = _deleted_ratios(ref[idx], stack[w, idx], floor_mm3)
            k = int(np.argmax(size))
            if size[k] > largest:
                largest, where = float(size[k]), (w, int(idx[k]), ref, float(ratio[k]))
        if where is None or where[3] <= OUTLIER_THRESHOLD:
            return out
        w, i, ref, _ = where
        out[w, i] = True
        keep = ~out[w]
        slope, icpt = _line(ref[keep], stack[w, keep])
        filled[w, i] = icpt + slope * ref[i]


def fit_wear_rate(
    cycles: np.ndarray,
    volume_mm3: np.ndarray,
    *,
    start_cycles: float = REGRESSION_START_CYCLES,
    end_cycles: float = REGRESSION_END_CYCLES,
    robust_floor_mm3: float | None = None,
    outliers: np.ndarray | None = None,
) -> WearRateFit:
    """Fit volume [mm^3] against cycles over ``start_cycles <= cycles <= end_cycles``.

    ``cycles`` and ``volume_mm3`` are paired arrays of any (equal) shape; several specimens are pooled by
    passing their pairs together (e.g. shape (n_specimens, M)). Needs at least 3 pairs in the window.
    With ``robust_floor_mm3`` (the balance's standard deviation of one volume [mm^3]) outlying weighings
    are flagged and left out (:data:`OUTLIER_THRESHOLD`, at least four points kept); ``outliers`` (a
    mask paired with ``cycles``) gives them instead (:func:`process_gravimetry` judges three or more
    specimens together).
    """
    c = np.asarray(cycles, dtype=np.float64)
    v = np.asarray(volume_mm3, dtype=np.float64)
    if c.shape != v.shape:
        c = np.broadcast_to(c, v.shape)
    c, v = c.ravel(), v.ravel()
    keep = (c >= start_cycles) & (c <= end_cycles)
    x, y = c[keep] / 1e6, v[keep]
    if not np.all(np.isfinite(y)):
        raise BundleError(f"the wear-rate regression over {start_cycles:g}..{end_cycles:g} cycles got NaN volumes")
    n = int(x.size)
    if n < 3 or np.ptp(x) == 0:
        raise BundleError(
            f"the wear-rate regression over {start_cycles:g}..{end_cycles:g} cycles needs at least 3 points at 2 "
            f"or more times, got {n}; measure more often or widen the window"
        )
    if outliers is not None:
        out = np.broadcast_to(np.asarray(outliers, dtype=bool), np.shape(cycles)).ravel()[keep]
    elif robust_floor_mm3 is not None:
        out = _outliers(x, y, robust_floor_mm3)
    else:
        out = np.zeros(n, dtype=bool)
    flagged = tuple(float(v) for v in x[out] * 1e6)
    x, y = x[~out], y[~out]
    # the line itself is the one regression of the wear runs (:func:`warpwear.wear.rate.fit_wear_rate`)
    line = wear_rate_line(x * 1e6, y, start_cycles=start_cycles, end_cycles=end_cycles)
    return WearRateFit(
        wear_rate_mm3_per_Mc=float(line.wear_rate_mm3_per_Mc),
        wear_rate_std_mm3_per_Mc=float(line.wear_rate_std_mm3_per_Mc),
        wear_rate_ci95_mm3_per_Mc=tuple(float(b) for b in line.wear_rate_ci95_mm3_per_Mc),
        intercept_mm3=float(line.intercept_mm3),
        r_squared=float(line.r_squared),
        n_points=int(line.n_points),
        window_cycles=(float(start_cycles), float(end_cycles)),
        outliers_cycles=flagged,
    )


@dataclass(frozen=True, eq=False)
class GravimetryResult:
    """Fluid-uptake-corrected gravimetric wear volumes and wear rates (see the module docstring)."""

    cycles: np.ndarray
    """Times of the weighings [cycles], shape (M,)."""
    wear_specimens: tuple[str, ...]
    soak_controls: tuple[str, ...]
    density_g_per_cm3: float
    balance_mg: float
    """Standard deviation of one weighing [mg] used for the uncertainties."""
    mass_change_mg: dict[str, np.ndarray]
    """Specimen (wear and soak) -> m(t) - m(0) [mg], shape (M,)."""
    soak_uptake_mg: np.ndarray
    """Mean mass gain of the soak controls (fluid uptake) [mg], shape (M,)."""
    soak_uptake_std_mg: np.ndarray
    """Balance standard uncertainty of ``soak_uptake_mg`` [mg], shape (M,)."""
    mass_loss_mg: dict[str, np.ndarray]
    """Wear specimen -> corrected mass loss [mg], shape (M,)."""
    volumes_mm3: dict[str, np.ndarray]
    """Wear specimen -> corrected wear volume [mm^3], shape (M,)."""
    volume_balance_std_mm3: np.ndarray
    """Balance standard uncertainty of one specimen's volume [mm^3], shape (M,)."""
    mean_volume_mm3: np.ndarray
    """Mean wear volume over the wear specimens [mm^3], shape (M,)."""
    mean_volume_balance_std_mm3: np.ndarray
    """Balance part of the standard uncertainty of ``mean_volume_mm3`` [mm^3], shape (M,)."""
    mean_volume_scatter_std_mm3: np.ndarray
    """Specimen-scatter part (std / sqrt(n)) of the uncertainty of ``mean_volume_mm3`` [mm^3], shape (M,)."""
    mean_volume_std_mm3: np.ndarray
    """Combined standard uncertainty of ``mean_volume_mm3`` [mm^3], shape (M,)."""
    specimen_fits: dict[str, WearRateFit]
    """Wear specimen -> its own regression."""
    pooled_fit: WearRateFit
    """Regression of all specimens' volumes together (its interval is anti-conservative: reference only)."""
    wear_rate_mm3_per_Mc: float
    """The test's wear rate: the mean of the specimens' slopes [mm^3 per million cycles]."""
    wear_rate_ci95_mm3_per_Mc: tuple[float, float]
    """95 % confidence interval of the test's wear rate from the specimens' slopes (see the module
    docstring) [mm^3 per million cycles]."""
    specimen_wear_rates_mm3_per_Mc: dict[str, float]
    """Wear specimen -> its wear rate [mm^3 per million cycles]."""

    @property
    def outliers(self) -> dict[str, tuple[float, ...]]:
        """Wear specimen -> the weighings its robust line left out [cycles] (only specimens with some)."""
        return {w: f.outliers_cycles for w, f in self.specimen_fits.items() if f.outliers_cycles}

    def summary(self) -> dict[str, Any]:
        """The headline numbers as a JSON-ready dictionary (units in the keys)."""
        return {
            "wear_rate_mm3_per_Mc": self.wear_rate_mm3_per_Mc,
            "wear_rate_ci95_mm3_per_Mc": list(self.wear_rate_ci95_mm3_per_Mc),
            "intercept_mm3": self.pooled_fit.intercept_mm3,
            "r_squared": self.pooled_fit.r_squared,
            "specimen_wear_rates_mm3_per_Mc": dict(self.specimen_wear_rates_mm3_per_Mc),
            "final_mean_volume_mm3": float(self.mean_volume_mm3[-1]),
            "final_mean_volume_std_mm3": float(self.mean_volume_std_mm3[-1]),
            "final_soak_uptake_mg": float(self.soak_uptake_mg[-1]),
        }


def process_gravimetry(
    table: GravimetryTable,
    density_g_per_cm3: float,
    balance_mg: float,
    *,
    regression_start_cycles: float = REGRESSION_START_CYCLES,
    regression_end_cycles: float = REGRESSION_END_CYCLES,
) -> GravimetryResult:
    """Correct the weighings for fluid uptake, convert to volume and fit the wear rates.

    ``density_g_per_cm3`` [g/cm^3] converts mg to mm^3; ``balance_mg`` [mg] is the standard deviation of
    one weighing. The regression window is inclusive [cycles]. See the module docstring for the formulas.
    """
    rho = float(density_g_per_cm3)
    sigma = float(balance_mg)
    if not (math.isfinite(rho) and rho > 0):
        raise BundleError(f"density_g_per_cm3 = {density_g_per_cm3!r} must be > 0 [g/cm^3]")
    if not (math.isfinite(sigma) and sigma >= 0):
        raise BundleError(f"balance_mg = {balance_mg!r} must be >= 0 [mg]")
    cycles = np.asarray(table.cycles, dtype=np.float64)
    change = {s: table.masses_mg[s] - table.masses_mg[s][0] for s in table.specimens}
    n_w, n_s = len(table.wear_specimens), len(table.soak_controls)
    uptake = np.mean([change[s] for s in table.soak_controls], axis=0)
    loss = {w: -(change[w] - uptake) for w in table.wear_specimens}
    volumes = {w: loss[w] / rho for w in table.wear_specimens}
    stack = np.array([volumes[w] for w in table.wear_specimens])  # (n_w, M)
    mean = stack.mean(axis=0)
    after_start = (cycles > 0).astype(np.float64)  # a difference from the reference weighing is exact at t = 0
    soak_std = sigma * np.sqrt(2.0 / n_s) * after_start
    vol_bal = sigma * np.sqrt(2.0 * (1.0 + 1.0 / n_s)) / rho * after_start
    mean_bal = sigma * np.sqrt(2.0 * (1.0 / n_w + 1.0 / n_s)) / rho * after_start
    scatter = stack.std(axis=0, ddof=1) / np.sqrt(n_w) if n_w > 1 else np.zeros_like(mean)
    combined = np.hypot(mean_bal, scatter)
    kw = dict(start_cycles=regression_start_cycles, end_cycles=regression_end_cycles)
    floor = float(np.max(vol_bal))
    window = (cycles >= regression_start_cycles) & (cycles <= regression_end_cycles)
    bad = np.zeros(stack.shape, dtype=bool)
    if n_w >= 3 and window.sum() > 4 and np.all(np.isfinite(stack[:, window])):
        bad[:, window] = _specimen_outliers(stack[:, window], floor)
    fits = {
        w: fit_wear_rate(
            cycles, volumes[w], **kw, **({"outliers": bad[k]} if n_w >= 3 else {"robust_floor_mm3": floor})
        )
        for k, w in enumerate(table.wear_specimens)
    }
    pooled = fit_wear_rate(np.broadcast_to(cycles, stack.shape), stack, **kw)
    rate, ci = _specimen_mean_rate(fits, _soak_slope_std(cycles, fits, sigma, n_s, rho))
    return GravimetryResult(
        cycles=cycles,
        wear_specimens=tuple(table.wear_specimens),
        soak_controls=tuple(table.soak_controls),
        density_g_per_cm3=rho,
        balance_mg=sigma,
        mass_change_mg=change,
        soak_uptake_mg=uptake,
        soak_uptake_std_mg=soak_std,
        mass_loss_mg=loss,
        volumes_mm3=volumes,
        volume_balance_std_mm3=vol_bal,
        mean_volume_mm3=mean,
        mean_volume_balance_std_mm3=mean_bal,
        mean_volume_scatter_std_mm3=scatter,
        mean_volume_std_mm3=combined,
        specimen_fits=fits,
        pooled_fit=pooled,
        wear_rate_mm3_per_Mc=rate,
        wear_rate_ci95_mm3_per_Mc=ci,
        specimen_wear_rates_mm3_per_Mc={w: f.wear_rate_mm3_per_Mc for w, f in fits.items()},
    )


def _soak_slope_std(cycles: np.ndarray, fits: dict[str, WearRateFit], sigma: float, n_s: int, rho: float) -> float:
    """Balance standard uncertainty of the mean slope that comes from the soak-control mean [mm^3 per
    million cycles]: the one error all wear specimens share, so that their slopes' scatter cannot see it.

    The mean slope is sum_t a_t V(t) with a_t the mean over the specimens of each one's least-squares slope
    weights (x_t - x_bar) / sum (x - x_bar)^2 over the weighings it kept (x in Mc). The soak mean enters
    every V(t) as M(t) - M(0) over the density, M(t) the mean of n_s controls' weighings (variance
    sigma^2 / n_s, independent in t), so its coefficient on M(t) is a_t and on M(0) minus the sum of the
    others."""
    x = cycles / 1e6
    a = np.zeros_like(x)
    for f in fits.values():
        lo, hi = f.window_cycles
        out = np.asarray(f.outliers_cycles, dtype=np.float64)  # recorded as (cycles / 1e6) * 1e6: match, not equal
        flagged = np.isclose(cycles[:, None], out[None, :], rtol=1e-12, atol=0.0).any(axis=1)
        used = (cycles >= lo) & (cycles <= hi) & ~flagged
        xu = x[used]
        a[used] += (xu - xu.mean()) / np.sum((xu - xu.mean()) ** 2) / len(fits)
    ref = int(np.argmin(cycles))  # the reference weighing every difference is taken from
    b = a.copy()
    b[ref] = -(a.sum() - a[ref])
    return sigma / rho * math.sqrt(float(np.sum(b**2)) / n_s)


def _specimen_mean_rate(fits: dict[str, WearRateFit], common_std: float) -> tuple[float, tuple[float, float]]:
    """The mean of the specimens' slopes and its 95 % interval [mm^3 per million cycles].

    Two parts (GUM): the slopes' own scatter, std / sqrt(n_w) with n_w - 1 degrees of freedom, and the
    soak-control mean they share, ``common_std`` from the balance (:func:`_soak_slope_std`, known, infinite
    degrees of freedom), combined in quadrature with Student's t at the Welch-Satterthwaite degrees of
    freedom. Without the shared part the interval covers the truth in 88 % of simulated tests with three
    wear specimens, two soak controls and balance noise only, not 95 %. One specimen: its own regression
    interval."""
    slopes = np.array([f.wear_rate_mm3_per_Mc for f in fits.values()])
    mean = float(slopes.mean())
    if len(slopes) == 1:
        return mean, next(iter(fits.values())).wear_rate_ci95_mm3_per_Mc
    n_w = len(slopes)
    u_scatter2 = float(slopes.var(ddof=1)) / n_w
    u2 = u_scatter2 + common_std**2
    if u2 == 0.0:
        return mean, (mean, mean)
    dof = math.inf if u_scatter2 == 0.0 else u2**2 / (u_scatter2**2 / (n_w - 1))
    k = float(stats.norm.ppf(0.975)) if math.isinf(dof) else float(stats.t.ppf(0.975, dof))
    half = k * math.sqrt(u2)
    return mean, (mean - half, mean + half)


def process_bundle_gravimetry(bundle, **kwargs: Any) -> GravimetryResult:
    """:func:`process_gravimetry` of a loaded bundle with its density and balance uncertainty."""
    return process_gravimetry(
        bundle.gravimetry, bundle.test.density_g_per_cm3, bundle.uncertainty.balance_mg, **kwargs
    )
