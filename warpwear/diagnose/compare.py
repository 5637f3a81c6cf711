"""How far a prediction is from every measurement, in the measurement's own terms (the report's tables):
RMS and peak differences of the kinematics, the wear rate against the measured one and its confidence
interval, and per deviation map the RMS difference, the correlation and the shift of the worn centroids.

Units: mm, deg, N; wear rates mm^3 per million cycles.
"""

from __future__ import annotations

import numpy as np

from .model import Measurements, Prediction, TestModel

__all__ = ["compare"]


def compare(pred: Prediction, meas: Measurements, model: TestModel, opts=None) -> dict:
    """How far a prediction is from every measurement, in the measurement's own terms (a map as the fits
    compare it: read by the scan chain with ``opts.scan_read``, :func:`~.residuals.model_map`)."""
    from .residuals import model_map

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
        pp = pred.deviation_mm if opts is None else model_map(pred, meas, opts, spec_name)
        mm, pp = m[ok], np.asarray(pp)[ok]
        a = model.areas[ok]
        entry = {
            "rms_difference_mm": float(np.sqrt(np.mean((mm - pp) ** 2))),
            "correlation": float(np.corrcoef(mm, pp)[0, 1]) if np.std(pp) > 0 and np.std(mm) > 0 else float("nan"),
            "max_measured_mm": float(np.max(mm)),
            "max_model_mm": float(np.max(pp)),
            "uncertainty_mm": float(np.median(meas.map_sigma_mm[spec_name][ok])),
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
