"""The verdict of a diagnosis from the ranked fits of the causes.

The rule (the README's "decision rule", with its false-alarm rate from ``studies/diagnose_identification.py``):

1. Every residual allows for the measurement noise, fixed model tolerances and the model's own
   discretisation error (:mod:`.discretisation`: its measured shape, with a fitted amplitude).
2. The nominal model departs from the data where a region of the fitted measures (the kinematics per
   channel, the gravimetry, eight regions of the deviation maps) has a chi-square beyond the noise at
   p < 1e-3 / (number of regions) (:func:`~.residuals.significant`), or where a cause lowers the nominal
   BIC by ``min_evidence`` (10, strong evidence) or more: a small effect seen consistently over many
   values is a discrepancy even where no region alone is beyond the noise.
3. The two best causes with strong evidence (the second where it lowers the BIC by half as much as the
   best or more) are refitted around their exact re-runs (:func:`~.fit.polish`); where none keeps strong
   evidence there (its re-run failed, or the surrogate overrated it), the next strong causes are tried,
   one at a time, up to :data:`MAX_POLISHED` in all. The lower exact BIC wins and is named where its exact
   re-run keeps strong evidence and leaves no region unexplained (:func:`unexplained`: beyond the noise
   and either made by the cause or keeping more than ``residual_fraction``, 10 %, of the nominal model's
   excess chi-square there: the remainder of a right cause fitted by an imperfect model is not a misfit).
4. Where it leaves a misfit, the best cause is fitted together with the next one (:mod:`.combined`): both
   are named where the pair leaves no misfit and lowers the BIC by ``min_evidence`` more than the best
   alone.
5. Otherwise: "not explained by any candidate", with the best candidate and what it leaves unexplained
   in the notes. No discrepancy: "no significant discrepancy".

A cause whose evaluation failed is ranked last with its error and the others are judged.

Units: chi-squares and BICs are dimensionless.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .fit import CauseFit, FitContext, evaluate_cause, fit_cause, polish
from .model import Prediction
from .residuals import p_values, region_chi_square, significant

__all__ = ["VERDICT_NONE", "VERDICT_NAMED", "VERDICT_UNEXPLAINED", "Decision", "decide"]

VERDICT_NONE = "no significant discrepancy"
VERDICT_NAMED = "named"
VERDICT_UNEXPLAINED = "not explained by any candidate"
#: The most causes refitted around their exact re-runs in one decision (the next strong one is tried only
#: where every one before it failed its re-run or lost its evidence there).
MAX_POLISHED = 4


@dataclass
class Decision:
    """What :func:`decide` concludes: the verdict, the named causes (the dominant first), the ranking
    (polished fits in place of their surrogate fits), the best fit and its exact prediction with its
    chi-squares, and notes."""

    verdict: str
    named: tuple[str, ...]
    ranking: list[CauseFit]
    best: CauseFit | None
    extended: Prediction | None = None
    extended_chi2: dict | None = None
    extended_p: dict | None = None
    notes: list[str] = field(default_factory=list)


def _regions(ctx: FitContext, pred: Prediction) -> dict:
    return region_chi_square(pred, ctx.meas, ctx.opts, ctx.rate, ctx.model, modes=ctx.modes)


def unexplained(nominal: dict, extended: dict, opts) -> list[str]:
    """The regions an extended model leaves unexplained: beyond the noise (:func:`~.residuals.significant`)
    and either within the noise for the nominal model (the cause made the misfit) or keeping more than
    ``opts.residual_fraction`` of the nominal model's excess chi-square there. A cause that removes nearly
    all of a region's misfit and leaves a remainder beyond the measurement noise is the right cause met
    by the model-form error of the fitting model (its mesh, increments and surrogate, which the data's
    source does not share): on a malposition of 2 mm made by the finer generator, the
    correct fit leaves 4.7 % of the IE trace's excess (chi2 448 for 200 values, against 5518 nominally)."""
    beyond = significant(extended, opts)
    if not beyond:
        return []
    nominal_beyond = set(significant(nominal, opts))
    out = []
    for m in beyond:
        c, n = extended[m]
        c0, _ = nominal.get(m, (0.0, n))
        if m not in nominal_beyond or c - n > opts.residual_fraction * max(c0 - n, 0.0):
            out.append(m)
    return out


def _strong(ctx: FitContext, fits) -> list[CauseFit]:
    return [f for f in fits if f.ok and f.delta_bic <= -ctx.opts.min_evidence]


def _pair(ctx: FitContext, best: CauseFit, others: list[CauseFit], notes: list):
    """The best cause together with the strongest other one it combines with: (fit, prediction) or None."""
    from .combined import CombinedCause, combinable

    other = next((f for f in others if combinable(best.cause, f.cause)), None)
    if other is None:
        return None
    pair = CombinedCause(best.cause, other.cause)
    x0 = np.concatenate([best.x, other.x])
    try:
        x, std, chi2v, evals, msg = fit_cause(ctx, pair, x0=x0)
    except Exception:  # noqa: BLE001 (a pair that cannot be fitted is not named; the note says so)
        fit = evaluate_cause(ctx, pair)
    else:
        bic = chi2v + pair.degrees_of_freedom * np.log(ctx.n_fit)
        fit = CauseFit(pair, x, std, chi2v, ctx.n_fit, bic, bic - ctx.bic, {}, evals, 0.0, msg)
    if not fit.ok:
        notes.append(f"the pair {pair.name} could not be fitted ({fit.failed})")
        return None
    fit, pred = polish(ctx, fit, notes)
    return None if pred is None else (fit, pred)


def _misfit_note(ctx: FitContext, fit: CauseFit, regions: dict, misfit: list[str]) -> str:
    rp = p_values(regions)
    worst = min(misfit, key=rp.get)
    excess = sum(max(c - n, 0.0) for c, n in ctx.chi.values())
    explained = 1.0 - max(fit.chi2 - ctx.n_fit, 0.0) / excess if excess > 0 else float("nan")
    return (
        f"the best candidate, {fit.cause.name}, lowers the BIC by {-fit.delta_bic:.0f} (it explains "
        f"{max(explained, 0.0):.0%} of the nominal model's excess chi-square) but leaves the {worst} off by "
        f"chi2 {regions[worst][0]:.0f} for {regions[worst][1]} values (p = {rp[worst]:.1e}; {len(misfit)} of "
        f"{len(rp)} regions beyond the noise)"
    )


def decide(ctx: FitContext, fits: list[CauseFit], notes: list[str]) -> Decision:
    """The verdict (see the module docstring) from the nominal comparison and the causes' fits."""
    opts = ctx.opts
    ranking = sorted(fits, key=lambda f: (f.bic, f.cause.name))
    notes.extend(
        f"{f.cause.name} could not be evaluated ({f.failed}); the others were judged" for f in fits if f.failed
    )
    best = ranking[0] if ranking and ranking[0].ok else None
    nominal_regions = _regions(ctx, ctx.model.nominal)
    misfit_nominal = significant(nominal_regions, opts)
    strong = _strong(ctx, ranking)
    if not misfit_nominal and not strong:
        return Decision(VERDICT_NONE, (), ranking, best, notes=notes)
    if not strong:
        notes.append(
            "the nominal model departs from the measurements beyond their uncertainty ("
            + ", ".join(misfit_nominal)
            + f"), and no candidate lowers the BIC by {opts.min_evidence:g} or more"
        )
        return Decision(VERDICT_UNEXPLAINED, (), ranking, best, notes=notes)
    # refit the two best around the exact re-run of their extension (the surrogate is first order in the
    # change of the contact) and judge on the exact re-runs: the lower exact BIC wins
    # the second only where it comes near the best: the surrogate misjudges a cause by far less than half
    contenders = [f for f in strong[:2] if f is strong[0] or f.delta_bic <= 0.5 * strong[0].delta_bic]
    polished = [polish(ctx, f, notes) for f in contenders]
    # a contender whose exact re-run fails (or loses its evidence there) makes way for the next strong one
    rest = [f for f in strong if all(f is not c for c in contenders)][: MAX_POLISHED - len(contenders)]
    for f in rest:
        if any(pred is not None and g.delta_bic <= -opts.min_evidence for g, pred in polished):
            break
        polished.append(polish(ctx, f, notes))
    done = {p[0].cause.name: p[0] for p in polished}
    ranking = sorted([done.get(f.cause.name, f) for f in ranking], key=lambda f: (not f.ok, f.bic, f.cause.name))
    exact = [(f, pred) for f, pred in polished if pred is not None and f.delta_bic <= -opts.min_evidence]
    if not exact:
        first = ranking[0] if ranking[0].ok else None
        if not misfit_nominal:  # the surrogate's evidence was its own first-order error
            return Decision(VERDICT_NONE, (), ranking, first, notes=notes)
        notes.append(
            "the nominal model departs from the measurements beyond their uncertainty ("
            + ", ".join(misfit_nominal)
            + "), and no candidate keeps strong evidence in its exact re-run"
        )
        return Decision(VERDICT_UNEXPLAINED, (), ranking, first, notes=notes)
    best, extended = min(exact, key=lambda t: (t[0].bic, t[0].cause.name))
    regions = _regions(ctx, extended)
    misfit = unexplained(nominal_regions, regions, opts)
    if misfit and opts.pair_of_causes:
        others = [f for f in _strong(ctx, ranking) if f.cause.name != best.cause.name]
        pair = _pair(ctx, best, others, notes)
        if pair is not None and pair[0].bic <= best.bic - opts.min_evidence:
            pair_misfit = unexplained(nominal_regions, _regions(ctx, pair[1]), opts)
            if not pair_misfit:
                fit, pred = pair
                chi = ctx.chi2(pred)
                names = tuple(c.name for c in fit.cause.causes)
                return Decision(VERDICT_NAMED, names, ranking, fit, pred, chi, p_values(chi, len(fit.x)), notes)
    chi = ctx.chi2(extended)
    p = p_values(chi, len(best.x))
    if not misfit:
        return Decision(VERDICT_NAMED, (best.cause.name,), ranking, best, extended, chi, p, notes)
    notes.append(_misfit_note(ctx, best, regions, misfit))
    return Decision(VERDICT_UNEXPLAINED, (), ranking, best, extended, chi, p, notes)
