"""The diagnosis report: ``report.md`` (Markdown with figures), ``report.html`` (the same, self-contained, with
the provenance: :func:`~warpwear.jobs.results.report.write_diagnosis_html`), ``diagnosis.json`` and the figures, written
whole or not at all (:func:`~warpwear.io.files.result_folder`).

Units: mm, N, s, deg; wear rates in mm^3 per million cycles.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.files import atomic_write_text, result_folder, write_json
from ..jobs.results.report import write_diagnosis_html

__all__ = ["write_report", "report_markdown"]


def _fmt(v, digits=3):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}g}"


def _verdict_section(d) -> list[str]:
    L = [f"# Diagnosis of {d.bundle_name}", ""]
    if d.synthetic:
        L += ["*Synthetic bundle: the data were made by a model (a virtual bench test), not measured.*", ""]
    if len(d.named_causes) > 1:
        verdict = "named: " + " and ".join(f"`{n}`" for n in d.named_causes) + f" ({d.best.cause.title})"
    else:
        verdict = d.verdict if d.named is None else f"named: `{d.named}` ({d.best.cause.title})"
    L += [f"**Verdict**: {verdict}.", ""]
    for n in d.notes:
        L.append(f"- {n}")
    if d.best is not None and d.named:
        L += [
            "",
            f"Extension: {d.best.cause.extension}; fitted {d.best.cause.describe(d.best.x, d.best.std)}.",
            "",
        ]
    return L


def _nominal_section(d, s) -> list[str]:
    L = ["## What the nominal model gets wrong", ""]
    L += [
        "Each measure against its uncertainty (chi-square of the standardised differences, p-value: the "
        "chance of a chi-square this large from the measurement noise alone).",
        "",
    ]
    L += ["| measure | chi2 | n | p-value |", "|---|---:|---:|---:|"]
    for m, (c, n) in d.nominal_chi2.items():
        L.append(f"| {m} | {c:.1f} | {n} | {d.nominal_p[m]:.2g} |")
    L += [
        "",
        "| kinematics | RMS difference | peak difference | measured range | model range | uncertainty |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for dof, k in s["nominal"]["compare"]["kinematics"].items():
        label = f"{dof} [{k['unit']}]" + (" (commanded)" if k.get("commanded") else "")
        L.append(
            f"| {label} | {k['rms']:.3f} | {k['peak']:.3f} | {k['range_measured']:.2f} | "
            f"{k['range_model']:.2f} | {_fmt(k['uncertainty'])} |"
        )
    g = s["nominal"]["compare"]["gravimetry"]
    lo, hi = g["measured_ci95_mm3_per_Mc"]
    L += [
        "",
        f"Gravimetric wear rate (regression 0.5 to 5 million cycles, fluid-uptake corrected): measured "
        f"{g['measured_mm3_per_Mc']:.2f} mm^3/Mc (95 % CI {lo:.2f} to {hi:.2f}; specimens "
        + ", ".join(f"{k} {v:.2f}" for k, v in g["specimens_mm3_per_Mc"].items())
        + f"), model {g['model_mm3_per_Mc']:.2f} mm^3/Mc ({g['ratio_model_to_measured']:.2f} times the measured).",
    ]
    L += [
        "",
        "| deviation map | RMS difference [mm] | correlation | max measured [mm] | max model [mm] | "
        "medial centroid shift AP / ML [mm] | lateral centroid shift AP / ML [mm] | held out |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for spec, m in s["nominal"]["compare"]["deviation map"].items():
        L.append(
            f"| {spec} | {m['rms_difference_mm']:.4f} | {_fmt(m['correlation'])} | {m['max_measured_mm']:.3f} | "
            f"{m['max_model_mm']:.3f} | {_fmt(m.get('medial_centroid_shift_ap_mm'))} / "
            f"{_fmt(m.get('medial_centroid_shift_ml_mm'))} | {_fmt(m.get('lateral_centroid_shift_ap_mm'))} / "
            f"{_fmt(m.get('lateral_centroid_shift_ml_mm'))} | {'yes' if m['held_out'] else ''} |"
        )
    L += [
        "",
        "Gravimetry weighs wear but not creep; a scan sees wear plus creep; the kinematic traces see the "
        "motion. ![kinematics](kinematics.png) ![gravimetry](gravimetry.png)",
        "",
    ]
    return L


def _ranking_section(d) -> list[str]:
    L = [
        "## Candidate causes, ranked by the evidence",
        "",
        "BIC = chi2 + k ln n over the fitted measures (k parameters, n values); a cause is named only if it "
        f"lowers the nominal BIC ({d.nominal_bic:.1f}) by 10 or more and its exact re-run leaves no region of the "
        "fitted measures beyond the noise (p < 1e-3 over the regions). Every residual allows for the model's "
        "measured discretisation error (its modes).",
        "",
        "| rank | cause | fitted parameters | delta BIC | L-BFGS-B evaluations |",
        "|---:|---|---|---:|---:|",
    ]
    for i, f in enumerate(d.ranking):
        if f.skipped or (f.failed and not np.isfinite(f.bic)):
            why = f"not fitted: {f.skipped}" if f.skipped else f"**{f.failed}**"
            L.append(f"| - | {f.cause.name} | {why} | - | - |")
            continue
        if f.failed:  # its exact re-run failed: ranked on its surrogate fit
            L.append(
                f"| {i + 1} | {f.cause.name} | {f.cause.describe(f.x, f.std)} (**{f.failed}**) | "
                f"{f.delta_bic:.1f} (surrogate) | {f.evaluations} |"
            )
            continue
        L.append(
            f"| {i + 1} | {f.cause.name} | {f.cause.describe(f.x, f.std)} | {f.delta_bic:.1f} | {f.evaluations} |"
        )
    L += ["", "![ranking](ranking.png)", ""]
    return L


def _extended_section(d, s) -> list[str]:
    L = []
    if d.extended is not None:
        g = s["nominal"]["compare"]["gravimetry"]
        L += [
            "## The extended model: error before and after",
            "",
            f"The best candidate ({d.best.cause.name}) applied and the whole test re-run (every wear step).",
            "",
            "| measure | nominal chi2 | extended chi2 | n | used in the fit |",
            "|---|---:|---:|---:|---|",
        ]
        for m, (c, n) in d.nominal_chi2.items():
            L.append(f"| {m} | {c:.1f} | {d.extended_chi2[m][0]:.1f} | {n} | yes |")
        for m, (c, n) in d.held_out_nominal_chi2.items():
            e = d.held_out_extended_chi2.get(m, (float("nan"), n))[0]
            L.append(f"| {m} (held out) | {c:.1f} | {e:.1f} | {n} | **no** |")
        ge = s["extended"]["compare"]["gravimetry"]
        L += [
            "",
            f"Wear rate: nominal {g['model_mm3_per_Mc']:.2f}, extended {ge['model_mm3_per_Mc']:.2f}, measured "
            f"{g['measured_mm3_per_Mc']:.2f} mm^3/Mc (within the 95 % CI: {'yes' if ge['within_ci95'] else 'no'}).",
            "",
            "![maps](maps.png)",
            "",
        ]
    return L


def report_markdown(d) -> str:
    """The Markdown text of a :class:`~warpwear.diagnose.engine.Diagnosis`."""
    s = d.summary()
    L = _verdict_section(d) + _nominal_section(d, s) + _ranking_section(d) + _extended_section(d, s)
    L += [
        "## How this was done",
        "",
        "The nominal model is warpwear's wear simulation of the bundle's configuration for the test's cycles. "
        "Each cause is fitted with scipy's L-BFGS-B on JAX gradients of a one-cycle surrogate (the cause's "
        "change to a cycle added to the nominal run); the best is refitted around its exact re-run. Held out "
        f"of every fit: specimen {d.measurements.held_out_specimen} (gravimetry and scan) and measurement "
        f"interval {d.measurements.held_out_interval} of the kinematics. {_map_read_sentence(d)}",
        "",
    ]
    return "\n".join(L)


def _map_read_sentence(d) -> str:
    """How the model's deviation map was compared with the scanned ones."""
    if not d.measurements.map_reads:
        return "The deviation map is compared node by node (no scans: a given map)."
    if d.options is not None and d.options.scan_read:
        return (
            "The model's deviation map is compared as the scan chain reads it: the plane fits through each "
            "after-scan's points, applied to the model's map."
        )
    return (
        "The model's deviation map is compared node by node with the scanned maps (``--node-read``; by "
        "default it is compared as the scan chain reads them)."
    )


def _kinematics_figure(plt, d):
    m = d.measurements
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    for ax, key, unit in ((axs[0], "ap_mm", "mm"), (axs[1], "ie_deg", "deg")):
        ax.plot(m.percent, getattr(m, key), "k.", ms=3, label="measured")
        ax.plot(m.percent, getattr(d.nominal, key), label="nominal model")
        if d.extended is not None:
            ax.plot(m.percent, getattr(d.extended, key), label="extended model")
        ax.set_xlabel("% of cycle")
        ax.set_ylabel(f"{key.split('_')[0].upper()} [{unit}] (mean cycle)")
    axs[0].legend(fontsize=8)
    return fig


def _gravimetry_figure(plt, d):
    """Each specimen's volumes, the test's wear rate as a line through the mean volumes with the band of its
    95 % interval (from the specimens' slopes), and the models' volumes."""
    g, model = d.measurements.gravimetry, d.model
    fig, ax = plt.subplots(figsize=(5.6, 3.8), layout="constrained")
    for s in g.wear_specimens:
        ax.plot(g.cycles / 1e6, g.volumes_mm3[s], "o", ms=4, label=f"{s} (measured)")
    lo, hi = g.wear_rate_ci95_mm3_per_Mc
    t = np.linspace(0.0, g.cycles.max() / 1e6, 50)
    c0 = g.cycles / 1e6
    v0 = float(np.mean(g.mean_volume_mm3) - g.wear_rate_mm3_per_Mc * np.mean(c0))
    tm = float(np.mean(c0))
    ax.plot(t, v0 + g.wear_rate_mm3_per_Mc * t, "k-", lw=1, label=f"measured rate {g.wear_rate_mm3_per_Mc:.2f}")
    band_lo = v0 + g.wear_rate_mm3_per_Mc * tm + np.minimum(lo * (t - tm), hi * (t - tm))
    band_hi = v0 + g.wear_rate_mm3_per_Mc * tm + np.maximum(lo * (t - tm), hi * (t - tm))
    ax.fill_between(t, band_lo, band_hi, color="k", alpha=0.12, lw=0, label="95 % interval of the rate")
    ax.plot(model.weigh_cycles / 1e6, d.nominal.volumes_mm3, "-", label="nominal model")
    if d.extended is not None and d.extended.volumes_mm3 is not None:
        bias = d.extended.wear_rate_mm3_per_Mc - _slope(model.weigh_cycles, d.extended.volumes_mm3)
        ax.plot(
            model.weigh_cycles / 1e6,
            d.extended.volumes_mm3 + bias * model.weigh_cycles / 1e6,
            "--",
            label="extended model",
        )
    ax.set_xlabel("million cycles")
    ax.set_ylabel("wear volume [mm^3]")
    ax.legend(fontsize=7)
    return fig


def _ranking_figure(plt, d):
    ok = [f for f in d.ranking if np.isfinite(f.delta_bic)]
    fig, ax = plt.subplots(figsize=(6.5, 0.4 * max(len(ok), 1) + 1.2), layout="constrained")
    ax.barh([f.cause.name for f in ok][::-1], [-f.delta_bic for f in ok][::-1])
    ax.set_xscale("symlog")
    ax.axvline(10, color="k", lw=0.8)
    ax.set_xlabel("evidence: BIC reduction against the nominal model")
    return fig


def _maps_figure(d):
    """The measured deviation map of the first scanned specimen, the nominal and extended models' maps on
    one scale, and measured minus each model (the run maps' view convention: :mod:`warpwear.io.maps`)."""
    from ..io.maps import figure_difference_maps

    m, model = d.measurements, d.model
    spec = next(iter(m.maps))
    mask = model.articulating_mask

    def only(v):
        return np.where(mask, np.asarray(v, float), np.nan)

    fields = [only(m.maps[spec]), only(d.nominal.deviation_mm)]
    titles = [f"measured {spec}", "nominal model"]
    if d.extended is not None:
        fields.append(only(d.extended.deviation_mm))
        titles.append("extended model")
    inlay = model.implant.inlay
    return figure_difference_maps(
        model.nodes_xy,
        inlay.triangles,
        fields,
        titles,
        label="axial deviation, wear + creep [mm]",
        differences=[(0, i) for i in range(1, len(fields))],
        side=getattr(inlay, "knee_side", "right"),
    )


def _figures(d, folder: Path) -> None:
    from ..io import save_figure
    from ..io.figures import _pyplot

    plt = _pyplot()
    save_figure(_kinematics_figure(plt, d), folder / "kinematics.png")
    save_figure(_gravimetry_figure(plt, d), folder / "gravimetry.png")
    save_figure(_ranking_figure(plt, d), folder / "ranking.png")
    if d.measurements.maps:
        save_figure(_maps_figure(d), folder / "maps.png")


def _slope(c, v):
    from .model import _regression_slope

    return float(_regression_slope(c, np.asarray(v)))


def write_report(d, out) -> Path:
    """Write ``report.md``, ``report.html`` (self-contained), ``diagnosis.json`` and the figures to ``out``
    (whole or not at all)."""
    with result_folder(out) as tmp:
        _figures(d, tmp)
        summary = d.summary()
        text = report_markdown(d)
        write_json(tmp / "diagnosis.json", summary)
        atomic_write_text(tmp / "report.md", text)
        write_diagnosis_html(tmp, text, summary)
    return Path(out)
