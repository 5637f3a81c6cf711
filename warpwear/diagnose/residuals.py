"""Standardised residuals of a prediction against the measurements, their chi-squares and the
regions a misfit is judged in.

Each measured value ``m`` with standard uncertainty ``s`` and a model tolerance ``t`` (from
:class:`~.model.DiagnoseOptions`) gives ``(m - prediction) / sqrt(s^2 + t^2)``; ``which="fit"`` takes
the measures the fits see, ``which="held"`` the held-out ones (the last wear specimen, the last interval).

Units: the residuals are dimensionless; inputs as :mod:`.model`.
"""

from __future__ import annotations

import numpy as np

from .model import DiagnoseOptions, Measurements, Prediction, TestModel

__all__ = [
    "residuals",
    "model_map",
    "with_modes",
    "mode_amplitudes",
    "chi_square",
    "p_values",
    "region_chi_square",
    "significant",
]


def _kin_terms(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, which: str):
    """Standardised kinematic residuals of the fit (``which="fit"``) or of the held-out interval."""
    import jax.numpy as jnp

    s_ap = np.hypot(meas.sigma_ap_mm, opts.ap_tolerance_mm)
    s_ie = np.hypot(meas.sigma_ie_deg, opts.ie_tolerance_deg)
    if not meas.has_intervals:
        if which != "fit":
            return None
        return jnp.concatenate([(meas.ap_mm - pred.ap_mm) / s_ap, (meas.ie_deg - pred.ie_deg) / s_ie])
    # an interval's motion: the mean of the wear steps' cycles during it (the motion drifts as the inlay wears)
    W = jnp.asarray(meas.interval_weights)
    iap, iie = W @ pred.step_ap_mm, W @ pred.step_ie_deg
    rows = []
    for j in range(len(meas.intervals_end_cycles)):
        held = j == meas.held_out_interval
        if (which == "fit") == held:
            continue
        f = pred.interval_factors
        fa = 1.0 if f is None else f[j, 0]
        fi = 1.0 if f is None else f[j, 1]
        rows.append((meas.intervals_ap_mm[j] - fa * iap[j]) / s_ap)
        rows.append((meas.intervals_ie_deg[j] - fi * iie[j]) / s_ie)
    return jnp.concatenate(rows) if rows else None


def _grav_terms(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, nominal_rate: float, which: str):
    import jax.numpy as jnp

    sel = [i for i, s in enumerate(meas.specimens) if (s == meas.held_out_specimen) == (which != "fit")]
    if not sel:
        return None
    sig = np.hypot(meas.wear_rate_std_mm3_per_Mc[sel], opts.wear_rate_rel_tolerance * abs(nominal_rate))
    return (jnp.asarray(meas.wear_rate_mm3_per_Mc[sel]) - pred.wear_rate_mm3_per_Mc) / sig


def model_map(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, spec: str, xp=np):
    """The model's deviation map of specimen ``spec`` as it is compared with the measured one (N,) [mm]: as
    the scan chain reads it (:attr:`~.model.DiagnoseOptions.scan_read`, where the specimen was scanned), or
    node by node."""
    read = meas.map_reads.get(spec) if opts.scan_read else None
    return pred.deviation_mm if read is None else read.apply(pred.deviation_mm, xp=xp)


def _map_terms(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, which: str):
    """Standardised residuals of the deviation maps. A scanned specimen's map may sit on a plane (height and
    tilt) its alignment left uncertain: the plane that best explains its residuals under the alignment's
    covariance (:attr:`Measurements.map_planes`) is taken out, and its prior's term added, as for the
    discretisation modes (the minimum over the plane)."""
    import jax.numpy as jnp

    rows, priors = [], []
    for spec, m in meas.maps.items():
        held = spec == meas.held_out_specimen
        if (which == "fit") == held:
            continue
        ok = np.isfinite(m)
        sig = np.sqrt(
            meas.map_sigma_mm[spec][ok] ** 2 + opts.map_tolerance_mm**2 + (opts.map_rel_tolerance * m[ok]) ** 2
        )
        r = (jnp.asarray(m[ok]) - model_map(pred, meas, opts, spec, xp=jnp)[ok]) / sig
        if spec in meas.map_planes:
            centre, cov = meas.map_planes[spec]
            xy = np.asarray(meas.nodes_xy)[ok] - centre
            A = np.column_stack([np.ones(len(xy)), xy]) / sig[:, None]
            prec = np.linalg.inv(cov)
            b = jnp.linalg.solve(jnp.asarray(A.T @ A + prec), jnp.asarray(A.T) @ r)
            L = np.linalg.cholesky(prec)
            rows.append(r - jnp.asarray(A) @ b)
            priors.append(jnp.asarray(L.T) @ b)
        else:
            rows.append(r)
    return (jnp.concatenate(rows) if rows else None), (jnp.concatenate(priors) if priors else None)


def _raw(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, nominal_rate: float, which: str) -> dict:
    maps, planes = _map_terms(pred, meas, opts, which)
    out = {
        "kinematics": _kin_terms(pred, meas, opts, which),
        "gravimetry": _grav_terms(pred, meas, opts, nominal_rate, which),
        "deviation map": maps,
        "scan alignment": planes,
    }
    return {k: v for k, v in out.items() if v is not None and v.size > 0}


def with_modes(pred: Prediction, modes, a) -> Prediction:
    """The prediction with ``a[m]`` times each discretisation mode added (:mod:`.discretisation`)."""
    if not modes:
        return pred
    d_ap = sum(a[i] * m.ap_mm for i, m in enumerate(modes))
    d_ie = sum(a[i] * m.ie_deg for i, m in enumerate(modes))
    return pred.shifted(
        ap_mm=d_ap,
        ie_deg=d_ie,
        step_ap_mm=d_ap[None, :],
        step_ie_deg=d_ie[None, :],
        # the rate's discretisation error is a fraction of the rate (a cause that halves the wear halves it)
        wear_rate_mm3_per_Mc=pred.wear_rate_mm3_per_Mc * sum(a[i] * m.rate_fraction for i, m in enumerate(modes)),
        deviation_mm=sum(a[i] * m.deviation_mm for i, m in enumerate(modes)),
    )


def mode_amplitudes(pred: Prediction, meas: Measurements, opts: DiagnoseOptions, nominal_rate: float, modes):
    """The amplitudes of the discretisation modes that best explain the fitted residuals of ``pred`` under
    their Gaussian prior (mean ``mu``, standard deviation ``tau``: :attr:`DiagnoseOptions.mode_prior`):
    the minimum of ``|r0 - U a|^2 + |(a - mu) / tau|^2`` with ``U`` the modes' standardised residuals
    (closed form; differentiable)."""
    import jax.numpy as jnp

    def flat(p):
        r = _raw(p, meas, opts, nominal_rate, "fit")
        return jnp.concatenate([r[k] for k in sorted(r)])

    mu, tau = opts.mode_prior
    r0 = flat(pred)
    U = jnp.stack([r0 - flat(with_modes(pred, [m], [1.0])) for m in modes], axis=1)
    A = U.T @ U + jnp.eye(len(modes)) / tau**2
    return jnp.linalg.solve(A, U.T @ r0 + mu / tau**2)


def residuals(
    pred: Prediction, meas: Measurements, opts: DiagnoseOptions, nominal_rate: float, which="fit", modes=()
):
    """Standardised residuals per measure: ``{"kinematics", "gravimetry", "deviation map"}`` (those present).

    With discretisation ``modes``, the prediction first gets the modes at the amplitudes the fitted
    measures give (:func:`mode_amplitudes`), and the fitted residuals get their prior's term,
    ``"discretisation"``: ``(a - mu) / tau``, so that a chi-square is the minimum over the modes."""
    if not modes:
        return _raw(pred, meas, opts, nominal_rate, which)
    a = mode_amplitudes(pred, meas, opts, nominal_rate, modes)
    out = _raw(with_modes(pred, modes, a), meas, opts, nominal_rate, which)
    if which == "fit":
        mu, tau = opts.mode_prior
        out["discretisation"] = (a - mu) / tau
    return out


def chi_square(res: dict) -> dict:
    """``{measure: (chi2, n)}`` of standardised residuals."""
    return {k: (float(np.sum(np.asarray(v) ** 2)), int(np.size(v))) for k, v in res.items()}


def p_values(chi: dict, k: int = 0) -> dict:
    """``{measure: p-value}`` of chi-squares ``{measure: (chi2, n)}`` with ``n - k`` degrees of freedom."""
    from scipy.stats import chi2

    return {m: float(chi2.sf(c, max(n - k, 1))) for m, (c, n) in chi.items()}


def region_chi_square(
    pred: Prediction,
    meas: Measurements,
    opts: DiagnoseOptions,
    nominal_rate: float,
    model: TestModel,
    which="fit",
    modes=(),
) -> dict:
    """``{region: (chi2, n)}``: the fitted measures split where a local misfit would hide in a global sum:
    the kinematics per channel (AP, IE), the gravimetry, and the deviation maps in eight regions (medial
    and lateral plateau, each in four AP bands of equal node count). With ``modes``, after the
    discretisation modes (:func:`residuals`)."""
    res = residuals(pred, meas, opts, nominal_rate, which, modes)
    out = {}
    if "kinematics" in res:
        r = np.asarray(res["kinematics"]).reshape(-1, 2, model.K)
        out["kinematics AP"] = (float(np.sum(r[:, 0] ** 2)), int(r[:, 0].size))
        out["kinematics IE"] = (float(np.sum(r[:, 1] ** 2)), int(r[:, 1].size))
    if "gravimetry" in res:
        out["gravimetry"] = (float(np.sum(np.asarray(res["gravimetry"]) ** 2)), int(res["gravimetry"].size))
    if "deviation map" in res:
        labels = model.region_labels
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


def significant(chi: dict, opts: DiagnoseOptions, k: int = 0) -> list[str]:
    """The regions whose chi-square exceeds the noise at the significance level, Bonferroni over the
    regions (p below ``opts.significance`` divided by their number). The model's discretisation error is
    allowed for by the modes of the residuals, not by a threshold on the size of a misfit: a small misfit
    over many values is evidence."""
    p = p_values(chi, k)
    return [m for m, v in p.items() if v < opts.significance / max(len(p), 1)]
