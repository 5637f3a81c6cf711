"""``diagnose``: from a measured-data bundle to what the model gets wrong, why, and the gain from fixing it.

1. The nominal model of the test (:class:`~.model.TestModel`) is compared with every measurement
   (:func:`compare`): kinematics per degree of freedom, the gravimetric wear rate, the deviation map,
   each against its uncertainty (a chi-square p-value per measure).
2. Every applicable cause of the registry (:mod:`warpwear.diagnose.causes`) is fitted to the measures
   that are not held out, by L-BFGS-B on the JAX gradient of the chi-square of the cause's surrogate
   (:meth:`~.model.TestModel.surrogate`); its parameter uncertainties come from the curvature of the
   chi-square (a finite difference of the gradient).
3. The causes are ranked by the Bayesian information criterion ``BIC = chi2 + k ln n`` (k parameters,
   n fitted residuals): a cause must lower the nominal model's BIC by ``min_evidence`` (10: strong
   evidence) to be named.
4. The best cause is refitted around its exact re-run (the whole wear-step loop with the extension),
   and the verdict is one of ``"no significant discrepancy"`` (the nominal model is within the
   uncertainties and no cause is strongly better), ``"named"`` (the best cause explains every fitted
   measure within its uncertainty) or ``"not explained by any candidate"``.
5. The extended model's error on every measure is reported next to the nominal one, including the
   held-out measures (the last wear specimen's gravimetry and scan, the last interval's kinematics),
   which the fit did not see.

Units: mm, N, MPa, s, deg; wear rates in mm^3 per million cycles.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .causes import CAUSES, Cause
from .model import DiagnoseOptions, Measurements, Prediction, TestModel, measurements_from_bundle

__all__ = ["diagnose", "Diagnosis", "CauseFit", "compare", "chi_square", "DiagnoseOptions"]

VERDICT_NONE = "no significant discrepancy"
VERDICT_NAMED = "named"
VERDICT_UNEXPLAINED = "not explained by any candidate"


# --------------------------------------------------------------------------------------------------
# residuals
# --------------------------------------------------------------------------------------------------


def _kin_terms(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, which: str):
    """Standardised kinematic residuals of the fit (``which="fit"``) or of the held-out interval."""
    import jax.numpy as jnp

    s_ap = np.hypot(meas.sigma_ap_mm, opts.ap_tolerance_mm)
    s_ie = np.hypot(meas.sigma_ie_deg, opts.ie_tolerance_deg)
    if not meas.has_intervals:
        if which != "fit":
            return None
        return jnp.concatenate([(meas.ap_mm - pred.ap_mm) / s_ap, (meas.ie_deg - pred.ie_deg) / s_ie])
    rows = []
    for j in range(len(meas.intervals_end_cycles)):
        held = j == meas.held_out_interval
        if (which == "fit") == held:
            continue
        f = pred.interval_factors
        fa = 1.0 if f is None else f[j, 0]
        fi = 1.0 if f is None else f[j, 1]
        rows.append((meas.intervals_ap_mm[j] - fa * pred.ap_mm) / s_ap)
        rows.append((meas.intervals_ie_deg[j] - fi * pred.ie_deg) / s_ie)
    return jnp.concatenate(rows) if rows else None


def _grav_terms(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, nominal_rate: float, which: str):
    import jax.numpy as jnp

    sel = [i for i, s in enumerate(meas.specimens) if (s == meas.held_out_specimen) == (which != "fit")]
    if not sel:
        return None
    sig = np.hypot(meas.wear_rate_std_mm3_per_Mc[sel], opts.wear_rate_rel_tolerance * abs(nominal_rate))
    return (jnp.asarray(meas.wear_rate_mm3_per_Mc[sel]) - pred.wear_rate_mm3_per_Mc) / sig


def _map_terms(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, which: str):
    import jax.numpy as jnp

    rows = []
    for spec, m in meas.maps.items():
        held = spec == meas.held_out_specimen
        if (which == "fit") == held:
            continue
        ok = np.isfinite(m)
        sig = np.sqrt(
            meas.map_sigma_mm[spec] ** 2 + opts.map_tolerance_mm**2 + (opts.map_rel_tolerance * m[ok]) ** 2
        )
        rows.append((jnp.asarray(m[ok]) - pred.deviation_mm[ok]) / sig)
    return jnp.concatenate(rows) if rows else None


def residuals(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, nominal_rate: float, which="fit"):
    """Standardised residuals per measure: ``{"kinematics", "gravimetry", "deviation map"}`` (those present)."""
    out = {
        "kinematics": _kin_terms(pred, meas, opts, which),
        "gravimetry": _grav_terms(pred, meas, opts, nominal_rate, which),
        "deviation map": _map_terms(pred, meas, opts, which),
    }
    return {k: v for k, v in out.items() if v is not None and v.size > 0}


def chi_square(res: dict) -> dict:
    """``{measure: (chi2, n)}`` of standardised residuals."""
    return {k: (float(np.sum(np.asarray(v) ** 2)), int(np.size(v))) for k, v in res.items()}


def _p_values(chi: dict, k: int = 0) -> dict:
    from scipy.stats import chi2

    return {m: float(chi2.sf(c, max(n - k, 1))) for m, (c, n) in chi.items()}


def region_chi_square(
    pred: Prediction, meas: Measurements, opts: DiagnoseOptions, nominal_rate: float, model: TestModel, which="fit"
) -> dict:
    """``{region: (chi2, n)}``: the fitted measures split where a local misfit would hide in a global sum:
    the kinematics per channel (AP, IE), the gravimetry, and the deviation maps in eight regions (medial
    and lateral plateau, each in four AP bands of equal node count)."""
    res = residuals(pred, meas, opts, nominal_rate, which)
    out = {}
    if "kinematics" in res:
        r = np.asarray(res["kinematics"]).reshape(-1, 2, model.K)
        out["kinematics AP"] = (float(np.sum(r[:, 0] ** 2)), int(r[:, 0].size))
        out["kinematics IE"] = (float(np.sum(r[:, 1] ** 2)), int(r[:, 1].size))
    if "gravimetry" in res:
        out["gravimetry"] = (float(np.sum(np.asarray(res["gravimetry"]) ** 2)), int(res["gravimetry"].size))
    if "deviation map" in res:
        xy = model.nodes_xy
        mask = model.articulating_mask
        labels = np.full(model.N, -1)
        for side, sel in ((0, xy[:, 1] > 0), (1, xy[:, 1] <= 0)):
            idx = np.flatnonzero(sel & mask)
            edges = np.quantile(xy[idx, 0], [0.25, 0.5, 0.75])
            labels[idx] = 4 * side + np.searchsorted(edges, xy[idx, 0])
        r = np.asarray(res["deviation map"])
        lab = np.concatenate(
            [
                labels[np.isfinite(m)]
                for spec, m in meas.maps.items()
                if (spec == meas.held_out_specimen) == (which != "fit")
            ]
        )
        names = ["medial", "lateral"]
        for j in range(8):
            sel = lab == j
            if sel.any():
                out[f"map {names[j // 4]} AP band {j % 4 + 1}"] = (float(np.sum(r[sel] ** 2)), int(sel.sum()))
    return out


def _significant(chi: dict, opts: DiagnoseOptions, k: int = 0) -> list[str]:
    """The regions whose chi-square exceeds the noise at the significance level (Bonferroni over regions)
    by a material amount (mean square above ``1 + material_excess``: a misfit of a few per cent of the
    variance over hundreds of values is significant but is the model's discretisation, not a cause)."""
    p = _p_values(chi, k)
    return [
        m
        for m, v in p.items()
        if v < opts.significance / max(len(p), 1) and chi[m][0] / max(chi[m][1], 1) > 1.0 + opts.material_excess
    ]


# --------------------------------------------------------------------------------------------------
# comparison metrics (the report's table)
# --------------------------------------------------------------------------------------------------


def compare(pred: Prediction, meas: Measurements, model: TestModel) -> dict:
    """How far a prediction is from every measurement, in the measurement's own terms."""
    out: dict = {"kinematics": {}, "gravimetry": {}, "deviation map": {}}
    for name, m, p, s, unit in (
        ("ap", meas.ap_mm, pred.ap_mm, meas.sigma_ap_mm, "mm"),
        ("ie", meas.ie_deg, pred.ie_deg, meas.sigma_ie_deg, "deg"),
    ):
        d = np.asarray(m) - np.asarray(p)
        out["kinematics"][name] = {
            "rms": float(np.sqrt(np.mean(d**2))),
            "peak": float(np.max(np.abs(d))),
            "range_measured": float(np.ptp(m)),
            "range_model": float(np.ptp(p)),
            "uncertainty": float(s),
            "unit": unit,
        }
    # the commanded channels (the model applies them exactly): how well the bench followed its command
    bc = model.problem("commanded").bc0
    for name, m, p, unit in (
        ("flexion", meas.flexion_deg, np.asarray(bc.flexion_deg), "deg"),
        ("axial_force", meas.axial_force_N, np.asarray(bc.axial_force_N), "N"),
    ):
        d = np.asarray(m) - p
        out["kinematics"][name] = {
            "rms": float(np.sqrt(np.mean(d**2))),
            "peak": float(np.max(np.abs(d))),
            "range_measured": float(np.ptp(m)),
            "range_model": float(np.ptp(p)),
            "uncertainty": float("nan"),
            "unit": unit,
            "commanded": True,
        }
    g = meas.gravimetry
    rate = float(pred.wear_rate_mm3_per_Mc)
    lo, hi = g.wear_rate_ci95_mm3_per_Mc
    spec = {s: float(r) for s, r in zip(meas.specimens, meas.wear_rate_mm3_per_Mc, strict=True)}
    out["gravimetry"] = {
        "model_mm3_per_Mc": rate,
        "measured_mm3_per_Mc": float(g.wear_rate_mm3_per_Mc),
        "measured_ci95_mm3_per_Mc": [float(lo), float(hi)],
        "specimens_mm3_per_Mc": spec,
        "measured_range_mm3_per_Mc": [min(spec.values()), max(spec.values())],
        "within_ci95": bool(lo <= rate <= hi),
        "ratio_model_to_measured": rate / float(g.wear_rate_mm3_per_Mc)
        if g.wear_rate_mm3_per_Mc
        else float("nan"),
    }
    maps = {}
    xy = model.nodes_xy
    for spec_name, m in meas.maps.items():
        ok = np.isfinite(m)
        mm, pp = m[ok], np.asarray(pred.deviation_mm)[ok]
        a = model.areas[ok]
        entry = {
            "rms_difference_mm": float(np.sqrt(np.mean((mm - pp) ** 2))),
            "correlation": float(np.corrcoef(mm, pp)[0, 1]) if np.std(pp) > 0 and np.std(mm) > 0 else float("nan"),
            "max_measured_mm": float(np.max(mm)),
            "max_model_mm": float(np.max(pp)),
            "uncertainty_mm": float(meas.map_sigma_mm[spec_name]),
            "held_out": spec_name == meas.held_out_specimen,
        }
        for side, sel in (("medial", xy[ok, 1] > 0), ("lateral", xy[ok, 1] <= 0)):
            wm = np.clip(mm[sel], 0, None) * a[sel]
            wp = np.clip(pp[sel], 0, None) * a[sel]
            if wm.sum() > 0 and wp.sum() > 0:
                cm = (xy[ok][sel] * wm[:, None]).sum(0) / wm.sum()
                cp = (xy[ok][sel] * wp[:, None]).sum(0) / wp.sum()
                entry[f"{side}_centroid_shift_ap_mm"] = float(cm[0] - cp[0])
                entry[f"{side}_centroid_shift_ml_mm"] = float(cm[1] - cp[1])
        maps[spec_name] = entry
    out["deviation map"] = maps
    return out


# --------------------------------------------------------------------------------------------------
# fitting
# --------------------------------------------------------------------------------------------------


@dataclass
class CauseFit:
    """One cause fitted to the bundle."""

    cause: Cause
    x: np.ndarray
    std: np.ndarray
    chi2: float
    n: int
    bic: float
    delta_bic: float
    chi2_by_measure: dict
    evaluations: int
    seconds: float
    message: str = ""
    skipped: str | None = None

    @classmethod
    def not_fitted(cls, cause: Cause, n: int, why: str) -> CauseFit:
        """A cause that could not be fitted (not applicable, or the model cannot run its start): ranked last."""
        k = len(cause.parameters)
        return cls(cause, cause.nominal, np.full(k, np.nan), np.inf, n, np.inf, np.inf, {}, 0, 0.0, skipped=why)

    def summary(self) -> dict:
        return {
            "cause": self.cause.name,
            "title": self.cause.title,
            "parameters": {p.name: float(v) for p, v in zip(self.cause.parameters, self.x, strict=True)},
            "std": {p.name: float(v) for p, v in zip(self.cause.parameters, self.std, strict=True)},
            "units": {p.name: p.unit for p in self.cause.parameters},
            "chi2": self.chi2,
            "n": self.n,
            "bic": self.bic,
            "delta_bic": self.delta_bic,
            "chi2_by_measure": self.chi2_by_measure,
            "evaluations": self.evaluations,
            "seconds": self.seconds,
            "skipped": self.skipped,
        }


def _with(pred: Prediction, cause: Cause, x, tau, correction: dict | None) -> Prediction:
    pred.interval_factors = cause.interval_factors(x, tau) if tau is not None else None
    if correction:
        for k, v in correction.items():
            setattr(pred, k, getattr(pred, k) + v)
    return pred


def _fit(
    model: TestModel,
    meas: Measurements,
    cause: Cause,
    opts: DiagnoseOptions,
    tau,
    x0=None,
    correction=None,
    exact: bool = False,
):
    """Minimise the fitted chi-square of ``cause`` with L-BFGS-B on JAX gradients; returns (x, chi2, evals, msg)."""
    import jax
    import jax.numpy as jnp
    from scipy.optimize import minimize

    nom = np.array([p.nominal for p in cause.parameters])
    typ = np.array([p.typical for p in cause.parameters])
    bounds = [((p.lower - p.nominal) / p.typical, (p.upper - p.nominal) / p.typical) for p in cause.parameters]
    rate0 = model.nominal.wear_rate_mm3_per_Mc

    def loss(u):
        x = jnp.asarray(nom) + u * jnp.asarray(typ)
        if exact:
            th = cause.theta(model.theta0[cause.drive], x)
            pred = model.rerun_jax(cause.drive, th, bias_mm3_per_Mc=cause.gravimetry_bias_mm3_per_Mc(x))
            pred.interval_factors = cause.interval_factors(x, tau) if tau is not None else None
        else:
            pred = _with(model.surrogate(cause, x), cause, x, tau, correction)
        res = residuals(pred, meas, opts, rate0, "fit")
        return sum(jnp.sum(r**2) for r in res.values())

    # the objective in units of its value at the start: L-BFGS-B's first step is the gradient itself (its
    # initial Hessian is the identity), which on a raw chi-square of thousands would jump to a bound
    u0 = np.zeros(len(nom)) if x0 is None else (np.asarray(x0) - nom) / typ
    if x0 is None:  # every fit of a cause starts from the nominal model's solution (a refit, from its own)
        model.problem(cause.drive)._last_poses = model.nominal_poses(cause.drive)
    scale = None
    for start in ("current", "nominal"):
        if start == "nominal":  # the warm start at hand led the solve astray: start from the nominal solution
            model.problem(cause.drive)._last_poses = model.nominal_poses(cause.drive)
        try:
            scale = max(float(loss(jnp.asarray(u0))), 1.0)
            break
        except Exception as err:
            if not _is_model_failure(err):
                raise
    if scale is None:
        raise _FitFailed(f"the model cannot run {cause.name} at its start {cause.describe(nom + u0 * typ)}")
    vg = jax.value_and_grad(lambda u: loss(u) / scale)
    count = {"n": 1}

    def fg(u):
        count["n"] += 1
        try:
            v, g = vg(jnp.asarray(u))
        except Exception as err:  # noqa: BLE001 (the contact solve refuses this point: lost contact, dislocation)
            if not _is_model_failure(err):
                raise
            # a point the model cannot run is worse than any it can: the line search backs off from it
            return 1e6 * (1.0 + float(np.sum(np.asarray(u) ** 2))), 2e6 * np.asarray(u, dtype=float)
        return float(v), np.asarray(g, dtype=float)

    import logging

    quiet = logging.getLogger("jax._src.callback")  # refused points are expected: no traceback per point
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        r = minimize(
            fg,
            u0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={
                "maxiter": 4 if exact else opts.max_iterations,
                "maxfun": 5 if exact else 15000,
                "ftol": 1e-12,
                "gtol": 1e-8,
            },
        )
    finally:
        quiet.setLevel(level)
    k = len(nom)
    if exact:  # the curvature of the exact chi-square costs k more re-runs: the caller keeps its estimate
        return nom + r.x * typ, np.full(k, np.nan), float(r.fun) * scale, count["n"], str(r.message)
    # curvature of chi2 in u: one-sided differences of the gradient
    g0 = fg(r.x)[1]
    H = np.zeros((k, k))
    for j in range(k):
        e = np.zeros(k)
        e[j] = 1e-2
        H[:, j] = (fg(r.x + e)[1] - g0) / 1e-2
    H = 0.5 * (H + H.T) * scale
    try:
        cov_u = 2.0 * np.linalg.inv(H)
        var = np.diag(cov_u)
        std = typ * np.sqrt(np.where(var > 0, var, np.nan))  # NaN: the curvature does not bound it
    except np.linalg.LinAlgError:
        std = np.full(k, np.inf)
    return nom + r.x * typ, std, float(r.fun) * scale, count["n"], str(r.message)


class _FitFailed(RuntimeError):
    """A fit could not start: the contact solve refuses its starting point."""


def _is_model_failure(err: Exception) -> bool:
    """Whether an error of the JAX cycle is the contact solver refusing the point (it arrives wrapped in
    the callback's error) rather than a bug."""
    from ..errors import WarpwearError

    if isinstance(err, WarpwearError):
        return True
    text = str(err)
    return any(
        name in text for name in ("DislocationError", "ContactLostError", "ConvergenceError", "ContactError")
    )


def _tau(meas: Measurements, model: TestModel):
    """Midpoints of the measurement intervals relative to the middle of the test [million cycles]."""
    if not meas.has_intervals:
        return None
    ends = meas.intervals_end_cycles
    starts = np.concatenate([[0.0], ends[:-1]])
    return ((starts + ends) / 2 - model.test_cycles / 2) / 1e6


# --------------------------------------------------------------------------------------------------
# the diagnosis
# --------------------------------------------------------------------------------------------------


@dataclass
class Diagnosis:
    """The outcome of :func:`diagnose` (see the module docstring); :meth:`summary` is the report's JSON."""

    bundle_name: str
    synthetic: bool
    verdict: str
    named: str | None
    ranking: list[CauseFit]
    nominal_chi2: dict
    nominal_p: dict
    nominal_bic: float
    nominal_compare: dict
    extended_compare: dict | None
    extended_chi2: dict | None
    extended_p: dict | None
    held_out_nominal_chi2: dict
    held_out_extended_chi2: dict | None
    best: CauseFit | None
    nominal: Prediction
    extended: Prediction | None
    measurements: Measurements
    model: TestModel
    seconds: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        def chi(d):
            return None if d is None else {k: {"chi2": c, "n": n} for k, (c, n) in d.items()}

        return {
            "bundle": self.bundle_name,
            "synthetic": self.synthetic,
            "verdict": self.verdict,
            "named_cause": self.named,
            "best_fit": None if self.best is None else self.best.summary(),
            "ranking": [f.summary() for f in self.ranking],
            "nominal": {
                "chi2": chi(self.nominal_chi2),
                "p_value": self.nominal_p,
                "bic": self.nominal_bic,
                "compare": self.nominal_compare,
            },
            "extended": None
            if self.extended_compare is None
            else {"chi2": chi(self.extended_chi2), "p_value": self.extended_p, "compare": self.extended_compare},
            "held_out": {
                "specimen": self.measurements.held_out_specimen,
                "interval": self.measurements.held_out_interval,
                "nominal_chi2": chi(self.held_out_nominal_chi2),
                "extended_chi2": chi(self.held_out_extended_chi2),
            },
            "seconds": self.seconds,
            "notes": self.notes,
        }

    def held_out_gain(self) -> dict:
        """Per held-out measure: chi2 of the nominal and of the extended model (lower is better)."""
        if self.held_out_extended_chi2 is None:
            return {}
        return {
            k: (self.held_out_nominal_chi2[k][0], self.held_out_extended_chi2[k][0])
            for k in self.held_out_nominal_chi2
        }


_MODEL_CACHE: dict = {}


def test_model_for(bundle, *, device: str | None = None) -> TestModel:
    """The nominal model of a bundle's test (cached: bundles of the same test share it)."""
    cfg = bundle.load_config()
    return model_of_test(
        cfg, bundle.test.cycles, bundle.gravimetry.cycles, bundle.test.frequency_Hz, device=device
    )


def model_of_test(
    cfg, cycles: float, weigh_cycles, frequency_Hz: float, *, device: str | None = None
) -> TestModel:
    """The nominal :class:`TestModel` of a configuration run for ``cycles`` at ``frequency_Hz`` and weighed at
    ``weigh_cycles`` (cached per configuration, test length and weighing times)."""
    if device:
        cfg = cfg.replace(device=device)
    key = (repr(cfg.to_dict()), float(cycles), tuple(np.asarray(weigh_cycles, float)), float(frequency_Hz))
    if key not in _MODEL_CACHE:
        _MODEL_CACHE.clear()
        _MODEL_CACHE[key] = TestModel(
            cfg, test_cycles=cycles, weigh_cycles=weigh_cycles, frequency_Hz=frequency_Hz, device=device
        )
    return _MODEL_CACHE[key]


def diagnose(
    bundle, *, causes=None, options: DiagnoseOptions | None = None, device: str | None = None, progress=None
) -> Diagnosis:
    """Diagnose a loaded bundle (:func:`~warpwear.diagnose.load_bundle`) or a bundle folder."""
    from .bundle import load_bundle

    if not hasattr(bundle, "gravimetry"):
        bundle = load_bundle(bundle)
    opts = options or DiagnoseOptions()
    t0 = time.perf_counter()
    model = test_model_for(bundle, device=device).fresh()
    t_model = time.perf_counter() - t0
    meas = measurements_from_bundle(bundle, model)
    tau = _tau(meas, model)
    nominal = model.nominal
    rate0 = nominal.wear_rate_mm3_per_Mc
    nom_chi = chi_square(residuals(nominal, meas, opts, rate0, "fit"))
    nom_p = _p_values(nom_chi)
    n_fit = sum(n for _, n in nom_chi.values())
    nom_bic = sum(c for c, _ in nom_chi.values())
    notes = []
    if meas.held_out_specimen is None and meas.held_out_interval is None:
        notes.append("one wear specimen and fewer than four intervals: no measure could be held out of the fit")

    fits: list[CauseFit] = []
    selected = CAUSES if causes is None else {k: CAUSES[k] for k in causes}
    t1 = time.perf_counter()
    for cause in selected.values():
        why = cause.applicable(bundle)
        k = len(cause.parameters)
        if why:
            fits.append(CauseFit.not_fitted(cause, n_fit, why))
            continue
        ts = time.perf_counter()
        try:
            x, std, chi2v, evals, msg = _fit(model, meas, cause, opts, tau)
        except _FitFailed as err:
            fits.append(CauseFit.not_fitted(cause, n_fit, str(err)))
            continue
        bic = chi2v + k * np.log(n_fit)
        fits.append(
            CauseFit(cause, x, std, chi2v, n_fit, bic, bic - nom_bic, {}, evals, time.perf_counter() - ts, msg)
        )
        if progress:
            progress(cause.name, fits[-1])
    t_fit = time.perf_counter() - t1
    ranking = sorted(fits, key=lambda f: f.bic)
    best = ranking[0] if ranking and np.isfinite(ranking[0].bic) else None

    extended = ext_chi = ext_p = held_ext = None
    verdict, named = VERDICT_NONE, None
    t2 = time.perf_counter()
    nom_regions = region_chi_square(nominal, meas, opts, rate0, model)
    discrepancy = bool(_significant(nom_regions, opts))
    # a cause is named only where the nominal model departs from the data beyond their uncertainty: a small
    # BIC gain on data the nominal model already explains is the noise (or the scan processing) talking
    contenders = [f for f in ranking[:2] if np.isfinite(f.bic) and f.delta_bic <= -opts.min_evidence]
    if not discrepancy:
        contenders = []
    if contenders:
        # refit the two best around the exact re-run of their extension (the surrogate is first order in the
        # change of the contact) and judge on the exact re-runs: the lower exact BIC wins
        polished = [_polish(model, meas, opts, tau, f, n_fit, nom_bic, notes) for f in contenders]
        best, extended, ext_chi = min(polished, key=lambda t: t[0].bic)
        cause = best.cause
        k = len(cause.parameters)
        ext_p = _p_values(ext_chi, k)
        held_ext = chi_square(residuals(extended, meas, opts, rate0, "held"))
        ext_regions = region_chi_square(extended, meas, opts, rate0, model)
        misfit = _significant(ext_regions, opts, 0)
        worst_ratio = max((ext_regions[m][0] / ext_regions[m][1] for m in misfit), default=0.0)
        if misfit and worst_ratio <= 2.5:
            # last resort before "not explained", where the misfit is modest (a local misfit several times
            # the noise is not an estimate a little off): refine the best on the exact re-run's own gradient
            std0 = best.std
            refined = _polish(model, meas, opts, tau, best, n_fit, nom_bic, notes, exact=True)
            if refined[0].bic < best.bic:
                best, extended, ext_chi = refined
                best = dataclasses.replace(best, std=std0)
                ext_p = _p_values(ext_chi, k)
                held_ext = chi_square(residuals(extended, meas, opts, rate0, "held"))
                ext_regions = region_chi_square(extended, meas, opts, rate0, model)
                misfit = _significant(ext_regions, opts, 0)
        if not misfit:
            verdict, named = VERDICT_NAMED, cause.name
        else:
            verdict = VERDICT_UNEXPLAINED
            rp = _p_values(ext_regions)
            worst = min(misfit, key=rp.get)
            notes.append(
                f"the best candidate, {cause.name}, lowers the BIC by {-best.delta_bic:.0f} but leaves the "
                f"{worst} off by chi2 {ext_regions[worst][0]:.0f} for {ext_regions[worst][1]} values "
                f"(p = {rp[worst]:.1e}; {len(misfit)} of {len(rp)} regions beyond the noise)"
            )
        ranking = sorted(
            [next((p[0] for p in polished if p[0].cause is f.cause), f) for f in ranking], key=lambda f: f.bic
        )
    elif discrepancy:
        verdict = VERDICT_UNEXPLAINED
        notes.append(
            "the nominal model departs from the measurements beyond their uncertainty, and no candidate "
            f"lowers the BIC by {opts.min_evidence:g} or more"
        )
    t_ext = time.perf_counter() - t2
    held_nom = chi_square(residuals(nominal, meas, opts, rate0, "held"))
    return Diagnosis(
        bundle_name=bundle.name,
        synthetic=bundle.synthetic,
        verdict=verdict,
        named=named,
        ranking=ranking,
        nominal_chi2=nom_chi,
        nominal_p=nom_p,
        nominal_bic=nom_bic,
        nominal_compare=compare(nominal, meas, model),
        extended_compare=None if extended is None else compare(extended, meas, model),
        extended_chi2=ext_chi,
        extended_p=ext_p,
        held_out_nominal_chi2=held_nom,
        held_out_extended_chi2=held_ext,
        best=best,
        nominal=nominal,
        extended=extended,
        measurements=meas,
        model=model,
        seconds={"nominal_model": t_model, "fits": t_fit, "extension": t_ext, "total": time.perf_counter() - t0},
        notes=notes,
    )


def _polish(model, meas, opts, tau, fit: CauseFit, n_fit: int, nom_bic: float, notes: list, exact: bool = False):
    """Refit ``fit`` with its surrogate corrected by the exact re-run at the current estimate, until the
    estimate stops moving (2 % of a typical size); returns (fit, exact prediction, fitted chi-square)."""
    cause = fit.cause
    rate0 = model.nominal.wear_rate_mm3_per_Mc
    typ = np.array([p.typical for p in cause.parameters])
    x, std, evals = fit.x, fit.std, 0
    for _ in range(3):
        try:
            surr = _with(model.surrogate(cause, x), cause, x, tau, None)
            exact = _rerun(model, cause, x, tau)
        except Exception as err:
            if not _is_model_failure(err):
                raise
            notes.append(f"the exact re-run of {cause.name} at {cause.describe(x)} failed ({type(err).__name__})")
            x = fit.x
            break
        corr = {
            k: np.asarray(getattr(exact, k)) - np.asarray(getattr(surr, k))
            for k in ("ap_mm", "ie_deg", "wear_rate_mm3_per_Mc", "deviation_mm")
        }
        try:
            x_new, std, _, n_ev, _ = _fit(model, meas, cause, opts, tau, x0=x, correction=corr)
        except _FitFailed as err:
            notes.append(str(err))
            break
        evals += n_ev
        moved = np.max(np.abs(x_new - x) / typ)
        x = x_new
        if moved < 0.02:
            break
    # with ``exact``, a few L-BFGS-B steps on the exact re-run itself (its JAX gradient through every wear
    # step; the corrected surrogate's gradient is still the surrogate's): slow, used where the corrected
    # surrogate's optimum still misfits
    try:
        if exact:
            x, _, _, n_ev, _ = _fit(model, meas, cause, opts, tau, x0=x, exact=True)
            evals += n_ev
        extended = _rerun(model, cause, x, tau)
    except _FitFailed as err:
        notes.append(str(err))
        return dataclasses.replace(fit, bic=np.inf, delta_bic=np.inf), model.nominal, {}
    except Exception as err:
        if not _is_model_failure(err):
            raise
        return dataclasses.replace(fit, bic=np.inf, delta_bic=np.inf), model.nominal, {}
    ext_chi = chi_square(residuals(extended, meas, opts, rate0, "fit"))
    chi_total = sum(c for c, _ in ext_chi.values())
    k = len(cause.parameters)
    bic = chi_total + k * np.log(n_fit)
    out = dataclasses.replace(
        fit,
        x=x,
        std=std,
        chi2=chi_total,
        bic=bic,
        delta_bic=bic - nom_bic,
        chi2_by_measure=ext_chi,
        evaluations=fit.evaluations + evals,
    )
    return out, extended, ext_chi


def _rerun(model: TestModel, cause: Cause, x, tau) -> Prediction:
    """The exact re-run of the extended model (whole wear-step loop) at parameters ``x`` (retried from the
    nominal solution if the warm start at hand leads the solve astray)."""
    try:
        return _rerun_once(model, cause, x, tau)
    except Exception as err:
        if not _is_model_failure(err):
            raise
        model.problem(cause.drive)._last_poses = model.nominal_poses(cause.drive)
        return _rerun_once(model, cause, x, tau)


def _rerun_once(model: TestModel, cause: Cause, x, tau) -> Prediction:
    """One exact re-run from the warm start at hand."""
    import jax.numpy as jnp

    xj = jnp.asarray(np.asarray(x, float))
    th = cause.theta(model.theta0[cause.drive] if cause.drive in model.theta0 else _theta0(model, cause), xj)
    factors = cause.interval_factors(xj, tau) if tau is not None else None
    return model.rerun(
        cause.drive,
        th,
        bias_mm3_per_Mc=float(cause.gravimetry_bias_mm3_per_Mc(np.asarray(x))),
        interval_factors=factors,
    )


def _theta0(model: TestModel, cause: Cause):
    model.problem(cause.drive)
    return model.theta0[cause.drive]
