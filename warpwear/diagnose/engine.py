"""``diagnose``: from a measured-data bundle to what the model gets wrong, why, and the gain from fixing it.

1. The nominal model of the test (:class:`~.model.TestModel`) is built (its wear run) while the scans are
   aligned (:mod:`.measurements`), its discretisation error is measured (:mod:`.discretisation`), and it
   is compared with every measurement (:mod:`.compare`): kinematics per interval and degree of freedom,
   the gravimetric wear rate, the deviation map, each against its uncertainty.
2. Every applicable cause of the registry (:mod:`warpwear.diagnose.causes`) is fitted to the measures
   that are not held out, by L-BFGS-B on the JAX gradient of the chi-square of the cause's surrogate
   (:mod:`.fit`), in threads of their own on a CPU with cores to spare (one at a time on two cores and on a
   CUDA device: :func:`fit_workers`); a cause whose evaluation fails is ranked last with its error.
3. The causes are ranked by the Bayesian information criterion ``BIC = chi2 + k ln n`` (k parameters,
   n fitted residuals) and the verdict is decided (:mod:`.decide`: "no significant discrepancy", "named"
   or "not explained by any candidate").
4. The extended model's error on every measure is reported next to the nominal one, including the
   held-out measures (the last wear specimen's gravimetry and scan, the last interval's kinematics),
   which the fit did not see.

``progress(line)`` hears one line per stage and per cause (``warpwear diagnose`` prints them).

Units: mm, N, MPa, s, deg; wear rates in mm^3 per million cycles.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from ..warp_runtime import cpu_threads_shared, usable_cores
from .causes import CAUSES
from .compare import compare
from .decide import VERDICT_NAMED, VERDICT_NONE, VERDICT_UNEXPLAINED, Decision, decide
from .fit import CauseFit, FitContext, evaluate_cause, interval_midpoints_Mc, quiet_callbacks
from .model import DiagnoseOptions, Measurements, Prediction, TestModel
from .residuals import p_values

__all__ = [
    "diagnose",
    "prepare",
    "fit_causes",
    "Diagnosis",
    "CauseFit",
    "DiagnoseOptions",
    "VERDICT_NONE",
    "VERDICT_NAMED",
    "VERDICT_UNEXPLAINED",
]


@dataclass
class Diagnosis:
    """The outcome of :func:`diagnose` (see the module docstring); :meth:`summary` is the report's JSON."""

    bundle_name: str
    synthetic: bool
    verdict: str
    named: str | None
    """The named cause (the dominant one where two are named), or ``None``."""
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
    named_causes: tuple[str, ...] = ()
    """Every named cause, the dominant first (two where the bundle has two effects)."""
    options: DiagnoseOptions | None = None
    """The options the diagnosis ran with (tolerances, decision rule, map read), recorded in its JSON."""

    def summary(self) -> dict:
        def chi(d):
            return None if d is None else {k: {"chi2": c, "n": n} for k, (c, n) in d.items()}

        return {
            "bundle": self.bundle_name,
            "synthetic": self.synthetic,
            "verdict": self.verdict,
            "named_cause": self.named,
            "named_causes": list(self.named_causes),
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
            "options": None if self.options is None else dataclasses.asdict(self.options),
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


def _say(progress, line: str) -> None:
    if progress is not None:
        progress(line)


def prepare(bundle, opts: DiagnoseOptions, device=None, cache=None, progress=None) -> tuple[FitContext, dict]:
    """Build (or take from ``cache``) the nominal model while the scans are aligned in a thread of their
    own, measure its discretisation error, read the measurements onto its grid and compare."""
    from .cache import test_model
    from .measurements import InlayGrid, deviation_maps, measurements_from_bundle

    t0, c0 = time.perf_counter(), time.process_time()
    config = bundle.load_config()
    with ThreadPoolExecutor(1) as pool:
        scans = pool.submit(deviation_maps, bundle, InlayGrid.of(config))
        model = test_model(
            config,
            cycles=bundle.test.cycles,
            weigh_cycles=bundle.gravimetry.cycles,
            frequency_Hz=bundle.test.frequency_Hz,
            device=device,
            cache=cache,
        ).fresh()
        t_model = time.perf_counter() - t0
        _say(
            progress,
            f"nominal model: {len(model.steps)} wear steps, {model.N} nodes, {model.K} increments ({t_model:.1f} s)",
        )
        modes = model.modes(opts)
        t_modes = time.perf_counter() - t0 - t_model
        if modes:
            _say(progress, f"discretisation modes: {', '.join(m.name for m in modes)} ({t_modes:.1f} s)")
        maps = scans.result()
    t_scans = time.perf_counter() - t0
    meas = measurements_from_bundle(bundle, model, maps=maps)
    if maps[0]:
        _say(progress, f"measurements: {len(maps[0])} deviation map(s) from the scans (done at {t_scans:.1f} s)")
    ctx = FitContext(model, meas, opts, interval_midpoints_Mc(meas, model), modes, {}, 0, 0.0)
    chi = ctx.chi2(model.nominal)
    ctx.chi, ctx.n_fit, ctx.bic = chi, sum(n for _, n in chi.values()), sum(c for c, _ in chi.values())
    seconds = {"nominal_model": t_model, "discretisation": t_modes, "measurements": time.perf_counter() - t0}
    seconds["cpu_measurements"] = time.process_time() - c0
    return ctx, seconds


#: The fewest cores of a process that fits two causes at once when the options leave it to the machine
#: (``workers = 0``): below it, the second thread's own compilations and its share of the GIL cost more than
#: it gains (the README's example on the 2-core CPU, 2026-12-17: fits 24.8 and 28.7 s with two threads
#: against 21.6 and 24.7 s with one, the same fitted values to the bit; four is a lead, not measured).
AUTO_TWO_WORKERS_CORES = 4


def fit_workers(opts: DiagnoseOptions, device: str | None, causes: int) -> int:
    """Threads fitting causes at once: ``opts.workers`` on the CPU (0: two where the process has
    :data:`AUTO_TWO_WORKERS_CORES` cores or more, else one), one on a CUDA device. Warp's current
    stream is the device's, not the thread's: while one thread's field kernels run inside XLA on XLA's
    stream (an FFI call, captured into XLA's CUDA graph), another thread's solver launches its own graph
    on that same stream and both fail (measured on an H200, jax 0.11.2, warp 1.20.1, 2026-12-17:
    "operation not permitted when stream is capturing", then an illegal memory access that ended the
    process)."""
    if str(device or "cpu").startswith("cuda"):
        return 1
    workers = opts.workers or (2 if usable_cores() >= AUTO_TWO_WORKERS_CORES else 1)
    return max(1, min(workers, causes))


def fit_causes(bundle, ctx: FitContext, causes: dict, progress=None) -> list[CauseFit]:
    """Fit every cause of ``causes`` (name -> cause) that applies to the bundle, :func:`fit_workers` at a
    time (each worker with a solver of its own: every evaluation starts from the same solver state, so
    the results do not depend on which worker fits which cause); those that do not apply, or whose
    evaluation fails, are kept as not fitted (ranked last)."""
    todo, fits = [], []
    for cause in causes.values():
        why = cause.applicable(bundle)
        if why:
            fits.append(CauseFit.not_fitted(cause, ctx.n_fit, why))
        else:
            todo.append(cause.for_measurements(ctx.meas, ctx.model))
    for drive in dict.fromkeys(c.drive for c in todo):  # every anchor before the workers share them
        ctx.model.nominal_poses(drive)
    lock = threading.Lock()

    def run(c, context):
        fit = evaluate_cause(context, c)
        with lock:
            what = (
                f"failed: {fit.failed}" if fit.failed else f"delta BIC {fit.delta_bic:10.1f}   {c.describe(fit.x)}"
            )
            _say(progress, f"  {c.name:18s} {what} ({fit.seconds:.1f} s)")
        return fit

    workers = fit_workers(ctx.opts, ctx.model.problems["commanded"].device, len(todo))
    _say(progress, f"fitting {len(todo)} causes ({workers} at a time; {len(fits)} do not apply)")
    if workers == 1:
        return fits + [run(c, ctx) for c in todo]
    contexts = [ctx] + [ctx.with_model(ctx.model.clone()) for _ in range(workers - 1)]
    free = list(contexts)

    def job(c):
        with lock:
            context = free.pop()
        try:
            return run(c, context)
        finally:
            with lock:
                free.append(context)

    with cpu_threads_shared(workers), ThreadPoolExecutor(workers) as pool:  # each fit its share of the cores
        return fits + list(pool.map(job, todo))


def diagnose(
    bundle,
    *,
    causes=None,
    options: DiagnoseOptions | None = None,
    device: str | None = None,
    progress=None,
    cache=None,
) -> Diagnosis:
    """Diagnose a loaded bundle (:func:`~warpwear.diagnose.load_bundle`) or a bundle folder.

    ``causes``: the names of the causes to fit (default: the whole registry). ``progress(line)`` hears one
    line per stage and per fitted cause. ``cache``: a :class:`~.cache.ModelCache` to take the nominal model
    from (a synthetic bundle made with the same cache shares it)."""
    from .bundle import load_bundle

    if not hasattr(bundle, "gravimetry"):
        bundle = load_bundle(bundle)
    with quiet_callbacks():
        return _diagnose(bundle, causes, options or DiagnoseOptions(), device, progress, cache)


def _diagnose(bundle, causes, opts: DiagnoseOptions, device, progress, cache) -> Diagnosis:
    t0, cpu0 = time.perf_counter(), time.process_time()
    ctx, seconds = prepare(bundle, opts, device, cache, progress)
    notes = list(getattr(ctx.model, "mode_notes", []))
    for spec, cyc in ctx.meas.gravimetry.outliers.items():
        notes.append(
            f"gravimetry: the weighing(s) of {spec} at {', '.join(f'{c:g}' for c in cyc)} cycles are outliers, left out of its wear rate"
        )
    if ctx.meas.held_out_specimen is None and ctx.meas.held_out_interval is None:
        notes.append("one wear specimen and fewer than four intervals: no measure could be held out of the fit")
    selected = CAUSES if causes is None else {k: CAUSES[k] for k in causes}
    t1 = time.perf_counter()
    c1 = time.process_time()
    fits = fit_causes(bundle, ctx, selected, progress)
    seconds["fits"] = time.perf_counter() - t1
    seconds["cpu_fits"] = time.process_time() - c1
    t2 = time.perf_counter()
    _say(progress, "deciding: the best causes re-run over the whole test")
    decision = decide(ctx, fits, notes)
    seconds["extension"] = time.perf_counter() - t2
    seconds["total"] = time.perf_counter() - t0
    seconds["cpu"] = time.process_time() - cpu0  # every thread of the process
    return _assemble(bundle, ctx, decision, seconds)


def _assemble(bundle, ctx: FitContext, dec: Decision, seconds: dict) -> Diagnosis:
    """The :class:`Diagnosis` of a decision: the comparisons of the nominal and extended models with every
    measure, the held-out chi-squares."""
    meas, model = ctx.meas, ctx.model
    nominal = model.nominal
    held_ext = None if dec.extended is None else ctx.chi2(dec.extended, "held")
    return Diagnosis(
        bundle_name=bundle.name,
        synthetic=bundle.synthetic,
        verdict=dec.verdict,
        named=dec.named[0] if dec.named else None,
        ranking=dec.ranking,
        nominal_chi2=ctx.chi,
        nominal_p=p_values(ctx.chi),
        nominal_bic=ctx.bic,
        nominal_compare=compare(nominal, meas, model, ctx.opts),
        extended_compare=None if dec.extended is None else compare(dec.extended, meas, model, ctx.opts),
        extended_chi2=dec.extended_chi2,
        extended_p=dec.extended_p,
        held_out_nominal_chi2=ctx.chi2(nominal, "held"),
        held_out_extended_chi2=held_ext,
        best=dec.best,
        nominal=nominal,
        extended=dec.extended,
        measurements=meas,
        model=model,
        seconds=seconds,
        notes=dec.notes,
        named_causes=dec.named,
        options=ctx.opts,
    )
