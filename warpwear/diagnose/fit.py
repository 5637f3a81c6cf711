"""Fitting one cause to a bundle's measurements.

:func:`fit_cause` minimises the chi-square of the fitted measures over the cause's parameters with
scipy's L-BFGS-B on the JAX gradient of the cause's surrogate (:meth:`~.model.TestModel.surrogate`, one
cycle), and a compass search on its values where L-BFGS-B stalls at a kink (:func:`~.minimise.minimise`);
the parameters' standard uncertainties come from L-BFGS-B's own curvature pairs (its inverse Hessian
approximation, no extra evaluations). :func:`polish` refits it around the exact re-run of its
extension (:func:`rerun`, every wear step), correcting the surrogate by the difference until the
estimate stops moving. A cause without free parameters is evaluated by its exact re-run alone.

A parameter set the contact solve refuses (lost contact, a femur that rides out of the dishes, Newton
that does not converge) is worse than any it can run: the objective returns a large penalty there and
the line search backs off. A cause whose start, fit or re-run fails for any reason is reported as
failed (:attr:`CauseFit.failed`) and the diagnosis goes on with the others.

Units: as the causes' parameters (each :class:`~.causes.Parameter` has its unit); chi-squares are
dimensionless.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np

from .causes import Cause
from .minimise import lbfgs_std, minimise
from .model import DiagnoseOptions, Measurements, Prediction, TestModel
from .residuals import chi_square, residuals

__all__ = [
    "FitContext",
    "CauseFit",
    "fit_cause",
    "evaluate_cause",
    "polish",
    "rerun",
    "interval_midpoints_Mc",
    "is_model_failure",
    "FitFailed",
]


@dataclass
class FitContext:
    """What every fit of a diagnosis shares: the model, the measurements, the options, the intervals'
    midpoints, the discretisation modes and the nominal model's fitted chi-square."""

    model: TestModel
    meas: Measurements
    opts: DiagnoseOptions
    tau: np.ndarray | None
    modes: list
    chi: dict
    n_fit: int
    bic: float
    compiled: dict = dataclasses.field(default_factory=dict)
    """Drive -> the compiled chi-square of a first cycle (:func:`_objective`), shared by every cause of the drive."""

    @property
    def rate(self) -> float:
        return self.model.nominal.wear_rate_mm3_per_Mc

    def chi2(self, pred: Prediction, which: str = "fit") -> dict:
        """``{measure: (chi2, n)}`` of a prediction (after the discretisation modes)."""
        return chi_square(residuals(pred, self.meas, self.opts, self.rate, which, self.modes))

    def with_model(self, model: TestModel) -> FitContext:
        """The context with another model (a worker's clone: its own solver and compiled objectives)."""
        return dataclasses.replace(self, model=model, compiled={})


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
    """Why the cause was not fitted (not applicable to this bundle), or ``None``."""
    failed: str | None = None
    """Why its evaluation failed (the error), or ``None``."""
    exact: bool = False
    """Whether chi2 and BIC are of the exact re-run (a polished fit) rather than of the surrogate."""
    prediction: Prediction | None = dataclasses.field(default=None, repr=False)
    """The exact re-run's prediction where there is one."""

    @classmethod
    def not_fitted(cls, cause: Cause, n: int, why: str, *, failed: bool = False) -> CauseFit:
        """A cause that was not fitted (not applicable, or its evaluation failed): ranked last."""
        k = len(cause.parameters)
        return cls(
            cause,
            cause.nominal,
            np.full(k, np.nan),
            np.inf,
            n,
            np.inf,
            np.inf,
            {},
            0,
            0.0,
            skipped=None if failed else why,
            failed=why if failed else None,
        )

    @property
    def ok(self) -> bool:
        return self.skipped is None and self.failed is None and np.isfinite(self.bic)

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
            "failed": self.failed,
            "exact": self.exact,
        }


class FitFailed(RuntimeError):
    """A fit could not start: the contact solve refuses its starting point."""


def is_model_failure(err: Exception) -> bool:
    """Whether an error of the JAX cycle is the contact solver refusing the point (it arrives wrapped in
    the callback's error) rather than a bug."""
    from ..errors import WarpwearError

    if isinstance(err, WarpwearError | FloatingPointError):
        return True
    text = str(err)
    return any(
        name in text for name in ("DislocationError", "ContactLostError", "ConvergenceError", "ContactError")
    )


@contextlib.contextmanager
def quiet_callbacks():
    """Silence JAX's traceback of a refused point (the contact solve raising inside its callback): the fits
    expect them and report what they could not run."""
    log = logging.getLogger("jax._src.callback")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)


def describe_failure(err: Exception) -> str:
    """One line for the report: the error's kind and its message (the contact solver's own error where it
    arrives wrapped in JAX's callback error)."""
    text = str(err)
    for name in ("DislocationError", "ContactLostError", "ConvergenceError", "ContactError"):
        if name in text and type(err).__name__ != name:
            line = next(t for t in text.splitlines() if name in t)
            return f"{name}: {line.split(name + ':', 1)[-1].strip()}"
    lines = text.strip().splitlines()
    return f"{type(err).__name__}: {lines[0] if lines else ''}"


def interval_midpoints_Mc(meas: Measurements, model: TestModel):
    """Midpoints of the measurement intervals relative to the middle of the test [million cycles]."""
    if not meas.has_intervals:
        return None
    ends = meas.intervals_end_cycles
    starts = np.concatenate([[0.0], ends[:-1]])
    return ((starts + ends) / 2 - model.test_cycles / 2) / 1e6


def _with(pred: Prediction, cause: Cause, x, tau, correction: dict | None) -> Prediction:
    pred.interval_factors = cause.interval_factors(x, tau) if tau is not None else None
    if correction:
        pred = pred.shifted(**correction)
    return pred


def _scaled(cause: Cause):
    """Nominal values and typical sizes of the parameters (the optimiser's variables are the departures
    from nominal in typical sizes) and their bounds in those units."""
    nom = np.array([p.nominal for p in cause.parameters])
    typ = np.array([p.typical for p in cause.parameters])
    bounds = [((p.lower - p.nominal) / p.typical, (p.upper - p.nominal) / p.typical) for p in cause.parameters]
    return nom, typ, bounds


_FIELDS = ("ap_mm", "ie_deg", "step_ap_mm", "step_ie_deg", "wear_rate_mm3_per_Mc", "deviation_mm")


def _zero_correction(ctx: FitContext, drive: str) -> dict:
    """A correction of every field by zero (the fits and refits then share one compiled function)."""
    nom = ctx.model.nominal
    out = {k: np.zeros_like(np.asarray(getattr(nom, k), float)) for k in _FIELDS}
    out["step_ap_mm"] = np.zeros((len(ctx.model.steps), ctx.model.K))
    out["step_ie_deg"] = np.zeros((len(ctx.model.steps), ctx.model.K))
    return out


def _objective(ctx: FitContext, drive: str):
    """The fitted chi-square of a drive's surrogate as a function of its parameter pytree, its gravimetric
    bias, its interval factors and a correction, with its gradient: the first cycle (through the solver)
    and every step after it, compiled once per drive (a cause changes only what goes in)."""
    import jax
    import jax.numpy as jnp

    if drive not in ctx.compiled:

        def chi2(theta, bias, factors, correction):
            pred = ctx.model.from_first_cycle(drive, ctx.model.first_cycle_of(drive, theta), bias)
            pred.interval_factors = factors if ctx.tau is not None else None
            pred = pred.shifted(**correction)
            res = residuals(pred, ctx.meas, ctx.opts, ctx.rate, "fit", ctx.modes)
            return sum(jnp.sum(r**2) for r in res.values())

        ctx.compiled[drive] = jax.jit(jax.value_and_grad(chi2, argnums=(0, 1, 2)))
    return ctx.compiled[drive]


def _head(ctx: FitContext, cause: Cause):
    """What a cause puts into its drive's objective at parameters ``x``: its parameter pytree, its
    gravimetric bias and its interval factors (ones where it has none), JAX arrays differentiable in ``x``."""
    import jax.numpy as jnp

    M = 0 if ctx.tau is None else len(ctx.tau)
    theta0 = ctx.model.theta0[cause.drive]

    def head(x):
        bias = jnp.asarray(cause.gravimetry_bias_mm3_per_Mc(x), dtype=float) + 0.0 * jnp.sum(x)
        f = cause.interval_factors(x, ctx.tau) if ctx.tau is not None else None
        f = jnp.ones((M, 2)) + 0.0 * jnp.sum(x) if f is None else jnp.asarray(f)
        return cause.theta(theta0, x), bias, f

    return head


def surrogate_chi2(ctx: FitContext, cause: Cause, x=None, correction=None) -> float:
    """The fitted chi-square of a cause's surrogate at parameters ``x`` (default: nominal), from the drive's
    nominal solution."""
    import jax.numpy as jnp

    drive = cause.drive
    ctx.model.nominal_poses(drive)
    corr = _zero_correction(ctx, drive)
    corr.update({k: np.asarray(v, float) for k, v in (correction or {}).items()})
    x = jnp.asarray(cause.nominal if x is None else np.asarray(x, float))
    try:
        ctx.model.begin_evaluation(drive)
        return float(_objective(ctx, drive)(*_head(ctx, cause)(x), corr)[0])
    except Exception as err:  # noqa: BLE001 (re-raised unless the solve refused the nominal start)
        if not is_model_failure(err):
            raise
    # a motion far from the drive's nominal one (a measured trajectory) can fail from the nominal solution
    # as its start, where the solver's own cold sweep finds it
    ctx.model.begin_evaluation(drive, cold=True)
    return float(_objective(ctx, drive)(*_head(ctx, cause)(x), corr)[0])


def try_point(ctx: FitContext, cause: Cause, x) -> tuple[float | None, str | None]:
    """The surrogate's fitted chi-square of ``cause`` at ``x``, or why it cannot be evaluated there:
    ``(chi2, None)`` or ``(None, failure)``; never raises for a point the model refuses."""
    try:
        with quiet_callbacks():
            return surrogate_chi2(ctx, cause, x), None
    except Exception as err:  # noqa: BLE001 (the point is reported, as a diagnosis reports it)
        if not is_model_failure(err):
            raise
        return None, describe_failure(err)


def fit_cause(ctx: FitContext, cause: Cause, x0=None, correction=None):
    """Minimise the fitted chi-square of ``cause`` with L-BFGS-B on JAX gradients of its surrogate; returns
    ``(x, std, chi2, evaluations, message)``. ``x0`` starts a refit (default: the nominal parameters),
    ``correction`` (prediction field -> array) is added to the surrogate (:func:`polish`). The fit's
    first evaluation starts the solver from the drive's nominal solution and every later one from the
    fit's own previous solution, with every cache forgotten (:meth:`~.model.TestModel.begin_evaluation`):
    a fit does not depend on what was solved before it."""
    import jax
    import jax.numpy as jnp

    model, opts, drive = ctx.model, ctx.opts, cause.drive
    model.nominal_poses(drive)
    nom, typ, bounds = _scaled(cause)
    corr = _zero_correction(ctx, drive)
    corr.update({k: np.asarray(v, float) for k, v in (correction or {}).items()})
    value_grad = _objective(ctx, drive)
    head = _head(ctx, cause)
    warm = {"poses": None}

    def evaluate(u, grad: bool):
        model.begin_evaluation(drive, warm["poses"])
        x = jnp.asarray(nom + np.asarray(u, float) * typ)
        if not grad:
            v = float(value_grad(*head(x), corr)[0])
        else:
            out, vjp = jax.vjp(head, x)
            v, g_out = value_grad(*out, corr)
            (gx,) = vjp(g_out)
            v, g = float(v), np.asarray(gx, dtype=float) * typ
        warm["poses"] = model.last_solution(drive)
        return (v, g) if grad else (v, None)

    u0 = np.zeros(len(nom)) if x0 is None else (np.asarray(x0) - nom) / typ
    try:
        scale = max(evaluate(u0, False)[0], 1.0)
    except Exception as err:
        if not is_model_failure(err):
            raise
        raise FitFailed(
            f"the model cannot run {cause.name} at {cause.describe(nom + u0 * typ)} ({describe_failure(err)})"
        ) from None
    # the objective in units of its value at the start: L-BFGS-B's first step is the gradient itself (its
    # initial Hessian is the identity), which on a raw chi-square of thousands would jump to a bound
    count = {"n": 1}

    def scaled(u, grad: bool):
        """The scaled chi-square (and its gradient) at ``u``, or None where the model refuses the point."""
        count["n"] += 1
        try:
            v, g = evaluate(u, grad)
            if not (np.isfinite(v) and (g is None or np.all(np.isfinite(g)))):
                raise FloatingPointError("the chi-square or its gradient is not finite")
        except Exception as err:  # noqa: BLE001 (the contact solve refuses this point: lost contact, dislocation)
            if not is_model_failure(err):
                raise
            return None
        return v / scale, None if g is None else g / scale

    def fg(u):
        out = scaled(u, True)
        if out is None:  # a point the model cannot run is worse than any it can: the line search backs off
            return 1e6 * (1.0 + float(np.sum(np.asarray(u) ** 2))), 2e6 * np.asarray(u, dtype=float)
        return out

    def f(u):  # the values alone, for the compass search
        out = scaled(u, False)
        return np.inf if out is None else out[0]

    r, message = minimise(fg, f, u0, bounds, opts.max_iterations)
    return nom + r.x * typ, lbfgs_std(r, typ, scale), float(r.fun) * scale, count["n"], message


def evaluate_cause(ctx: FitContext, cause: Cause) -> CauseFit:
    """Fit one cause (a cause without free parameters: its exact re-run) and rank it by its BIC; every
    failure is caught and reported in the returned fit."""
    ts = time.perf_counter()
    k = len(cause.parameters)
    x, std, evals, msg = cause.nominal, np.zeros(k), 1, ""
    try:
        if k == 0:
            chi2v = surrogate_chi2(ctx, cause)
        else:
            x, std, chi2v, evals, msg = fit_cause(ctx, cause)
    except Exception as err:  # noqa: BLE001 (a cause that cannot be evaluated is a result, not the end)
        return CauseFit.not_fitted(cause, ctx.n_fit, f"evaluation failed: {describe_failure(err)}", failed=True)
    bic = chi2v + cause.degrees_of_freedom * np.log(ctx.n_fit)
    seconds = time.perf_counter() - ts
    return CauseFit(cause, x, std, chi2v, ctx.n_fit, bic, bic - ctx.bic, {}, evals, seconds, msg)


def polish(ctx: FitContext, fit: CauseFit, notes: list) -> tuple[CauseFit, Prediction | None]:
    """Refit ``fit`` with its surrogate corrected by the exact re-run at the current estimate, until the
    estimate stops moving (2 % of a typical size), and rank it by its exact re-run; returns (fit, exact
    prediction). Where the first re-run fails, the note says so and the fit keeps its surrogate ranking
    (and no prediction: it cannot be named); where a later one fails (a refit moved the estimate to where
    the coarse model loses its equilibrium), the fit is ranked on the last re-run that ran, and the note
    says so."""
    cause = fit.cause
    if fit.exact and fit.prediction is not None:
        return fit, fit.prediction
    typ = np.array([p.typical for p in cause.parameters])
    x, std, evals = fit.x, fit.std, 0
    ran = None  # (x, std, exact prediction) of the last re-run that ran
    try:
        for _ in range(3 if len(typ) else 0):  # nothing to refit without parameters: its exact re-run only
            surr = _with(ctx.model.surrogate(cause, x), cause, x, ctx.tau, None)
            ex = rerun(ctx.model, cause, x, ctx.tau)
            ran = (x, std, ex)
            corr = {k: np.asarray(getattr(ex, k)) - np.asarray(getattr(surr, k)) for k in _FIELDS}
            x_new, std, _, n_ev, _ = fit_cause(ctx, cause, x0=x, correction=corr)
            evals += n_ev
            moved = np.max(np.abs(x_new - x) / typ)
            x = x_new
            if moved < 0.02:
                break
        extended = rerun(ctx.model, cause, x, ctx.tau)
    except Exception as err:  # noqa: BLE001 (reported: the others go on)
        if ran is None:
            notes.append(
                f"the exact re-run of {cause.name} near {cause.describe(x)} failed ({describe_failure(err)}): "
                "it is ranked on its surrogate fit and cannot be named"
            )
            return dataclasses.replace(fit, failed=f"exact re-run failed: {describe_failure(err)}"), None
        notes.append(
            f"the exact re-run of {cause.name} near {cause.describe(x)}, where its refit moved, failed "
            f"({describe_failure(err)}): it is ranked on its last exact re-run, at {cause.describe(ran[0])}"
        )
        x, std, extended = ran
    ext_chi = ctx.chi2(extended)
    chi_total = sum(c for c, _ in ext_chi.values())
    bic = chi_total + cause.degrees_of_freedom * np.log(ctx.n_fit)
    out = dataclasses.replace(
        fit,
        x=x,
        std=std,
        chi2=chi_total,
        bic=bic,
        delta_bic=bic - ctx.bic,
        chi2_by_measure=ext_chi,
        evaluations=fit.evaluations + evals,
        exact=True,
        prediction=extended,
    )
    return out, extended


def rerun(model: TestModel, cause: Cause, x, tau) -> Prediction:
    """The exact re-run of the extended model (whole wear-step loop) at parameters ``x``."""
    import jax.numpy as jnp

    xj = jnp.asarray(np.asarray(x, float))
    drive = cause.drive
    model.problem(drive)
    th = cause.theta(model.theta0[drive], xj)
    factors = cause.interval_factors(xj, tau) if tau is not None else None
    return model.rerun(
        drive,
        th,
        bias_mm3_per_Mc=float(cause.gravimetry_bias_mm3_per_Mc(np.asarray(x))),
        interval_factors=factors,
        step_thetas=cause.step_thetas(th, model),
    )
