"""The ``warpwear sensitivity`` job: gradients of wear with respect to every kinematic input and parameter.

Stages (each reports its progress with ``progress=True``):

1. with ``wear_loop`` (the default): the Warp wear run to ``run.cycles`` (the forward pass; every step's
   solution is recorded, a few MB), then the backward pass through its wear steps, one step at a time in
   reverse (:func:`warpwear.diff.wear_gradient`: memory holds one step, whatever their number). It gives
   the gradient of the wear volume after the run (n_inc of every step held fixed) and, at its first step
   (the unworn surface), that of the cycle's wear volume;
2. with ``wear_loop=False``: one reverse pass of the differentiable cycle (:mod:`warpwear.diff`), the
   gradient of the cycle's wear volume.

Gradients are with respect to every sample of every channel, every waveform-level parameter (offset,
scale, phase), the component position offsets and the model parameters, in mm^3 per unit of each
(:meth:`CycleProblem.units`: ``samples.ap`` is in mm under displacement control and in N under force
control, ``samples.ie`` in deg or N m).

Normalised sensitivities (the tornado chart): for a parameter with a non-zero value p,
``S = dW/dp * p / W`` (per cent of wear per per cent of the parameter); for an offset (p = 0), the
per cent of wear per reference change: 1 mm, 1 deg, 100 N (axial force), 10 N (AP force), 1 N m
(IE torque), 1 % of the cycle (phase).

Units: mm^3, mm, deg, N, N m, per cent of the cycle.
"""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import Config
from ..errors import ConfigError

__all__ = [
    "SensitivityResult",
    "sensitivity",
    "normalised_sensitivities",
    "write_sensitivity_results",
    "study_config",
]


def study_config(
    loading: str = "iso14243-1", *, smoke: bool = False, device: str = "cpu", dead_zones: bool = True
) -> Config:
    """The configuration of the sensitivity studies: the default run, or its coarse smoke version (inlay
    1.5 mm, femur 1.0 mm, 40 increments).

    ``dead_zones=False`` takes the free zones out of the ISO 14243-1 soft-tissue restraint (the springs
    act from the reference position on). Inside the standard's +-2.5 mm / +-6 deg free zones the tibia is
    held only by the conforming contact, whose stiffness changes by percent over hundredths of a degree:
    there a finite difference measures a secant at any step the solver's tolerance resolves, so the
    gradient checks (tests/test_diff.py, studies/gradient_check.py) verify the chain rule on the
    restrained joint, where the finite difference converges.
    """
    import dataclasses

    cfg = Config.default().replace(device=device)
    cfg = cfg.replace(loading=dataclasses.replace(cfg.loading, kind=loading))
    if smoke:
        cfg = cfg.replace(
            implant=dataclasses.replace(cfg.implant, inlay_resolution_mm=1.5, femur_resolution_mm=1.0),
            loading=dataclasses.replace(cfg.loading, increments=40),
        )
    if not dead_zones:
        free = {"ap_dead_zone_mm": 0.0, "ie_dead_zone_deg": 0.0}
        cfg = cfg.replace(loading=dataclasses.replace(cfg.loading, restraints={**cfg.loading.restraints, **free}))
    return cfg


def _reference_changes(problem) -> dict:
    """Reference change of each offset-like parameter, for the normalised sensitivities."""
    units = problem.units()["offset"]
    refs = {"mm": 1.0, "deg": 1.0, "N m": 1.0}
    return {
        ("offset", "flexion_deg"): (1.0, "deg"),
        ("offset", "axial_force_N"): (100.0, "N"),
        ("offset", "ap"): (refs.get(units["ap"], 10.0), units["ap"]),
        ("offset", "ie"): (1.0, units["ie"]),
        **{("phase_pct", ch): (1.0, "% cycle") for ch in ("flexion_deg", "axial_force_N", "ap", "ie")},
        ("position", "ap_mm"): (1.0, "mm"),
        ("position", "ml_mm"): (1.0, "mm"),
        ("position", "ie_deg"): (1.0, "deg"),
        ("position", "slope_deg"): (1.0, "deg"),
    }


def normalised_sensitivities(problem, theta, grad, value: float) -> list[dict]:
    """Rows of (group, name, unit, gradient, gradient_unit, value, normalised sensitivity, kind: "elasticity"
    [%/%] or "% per <reference change>"), largest first."""
    from ..diff.parameters import gradient_units

    rows = []
    refs = _reference_changes(problem)
    units = problem.units()
    g_units = gradient_units(units)
    for group in ("offset", "scale", "phase_pct", "position", "model"):
        for name, g in grad[group].items():
            p = float(theta[group][name])
            g = float(g)
            if (group, name) in refs:
                ref, unit = refs[(group, name)]
                s = 100.0 * g * ref / value
                kind = f"% per {ref:g} {unit}"
            elif p != 0.0:
                s = g * p / value
                kind = "elasticity"
            else:
                continue
            rows.append(
                {
                    "group": group,
                    "name": name,
                    "unit": units[group][name],
                    "gradient": g,
                    "gradient_unit": g_units[group][name],
                    "value": p,
                    "normalised": s,
                    "kind": kind,
                }
            )
    return sorted(
        rows, key=lambda r: -abs(r["normalised"] if r["kind"] != "elasticity" else 100 * r["normalised"])
    )


@dataclass
class SensitivityResult:
    """Values and gradients of the cycle wear (and of the wear after n cycles)."""

    problem: object
    theta: dict
    cycle_volume_mm3: float
    cycle_gradient: dict
    cycles: float | None = None
    wear_volume_mm3: float | None = None
    wear_gradient: dict | None = None
    seconds: dict = field(default_factory=dict)

    def table(self, which: str = "cycle") -> list[dict]:
        g = self.cycle_gradient if which == "cycle" else self.wear_gradient
        v = self.cycle_volume_mm3 if which == "cycle" else self.wear_volume_mm3
        return normalised_sensitivities(self.problem, self.theta, g, v)

    def title(self, which: str = "cycle") -> str:
        """What the table ``which`` is of, for headings: the wear of one cycle or after the run."""
        return "the wear of one cycle" if which == "cycle" else f"the wear after {self.cycles:.3g} cycles"


class _Progress:
    """Stage lines and bars on stderr (``enabled``), silent otherwise."""

    def __init__(self, enabled: bool):
        self.enabled = enabled

    @contextlib.contextmanager
    def stage(self, what: str):
        t0 = time.perf_counter()
        if self.enabled:
            print(f"sensitivity: {what} ...", file=sys.stderr, flush=True)
        yield
        if self.enabled:
            print(f"sensitivity: {what} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)

    def bar(self, total: int, desc: str):
        if not self.enabled:
            return contextlib.nullcontext(None)
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="step", file=sys.stderr)


def sensitivity(
    config: Config | None = None,
    *,
    cycles: float | None = None,
    wear_loop: bool = True,
    device: str | None = None,
    problem=None,
    progress: bool = False,
) -> SensitivityResult:
    """Gradients of the cycle wear volume (and, with ``wear_loop``, of the wear volume after ``cycles``,
    default the configuration's ``run.cycles``) with respect to every parameter of
    :meth:`CycleProblem.default_parameters`; ``progress`` reports each stage on stderr."""
    from ..diff import CycleProblem

    report = _Progress(progress)
    config = config or Config.default()
    if wear_loop and (problem.config if problem is not None else config).contact.model != "ef":
        raise ConfigError(
            '[contact] model = "fe": the gradient through the wear steps needs the creep differentiated, which '
            'the finite-element inlay\'s is not; use --cycle-only (the wear of one cycle) or model = "ef"'
        )
    with report.stage("building the differentiable cycle"):
        prob = problem or CycleProblem(config, device=device)
        theta = prob.default_parameters()
    if wear_loop:
        return _through_the_wear_steps(prob, theta, cycles, report)
    import jax

    with report.stage("cycle gradient (compiles on first use)"):
        t0 = time.perf_counter()
        val, grad = jax.value_and_grad(lambda th: prob.cycle(th)["volume_mm3"])(theta)
        out = SensitivityResult(problem=prob, theta=theta, cycle_volume_mm3=float(val), cycle_gradient=grad)
        out.seconds["cycle"] = time.perf_counter() - t0
    return out


def _compile_in_background(adjoint):
    """Compile the step VJP in a thread (XLA compiles while the Warp wear run computes: on two or more cores
    the compilation costs no time); where that fails it is compiled on first use instead."""
    import threading

    def work():
        with contextlib.suppress(Exception):
            adjoint.compile()

    thread = threading.Thread(target=work, name="compile the wear-step adjoint", daemon=True)
    thread.start()
    return thread


def _through_the_wear_steps(prob, theta, cycles, report: _Progress) -> SensitivityResult:
    from ..build import wear_simulation
    from ..diff import StepAdjoint, WearRecord, wear_gradient
    from ..diff.fields import kernels
    from ..io.figures import import_pyplot_in_background

    sim = wear_simulation(prob.setup, cycles=cycles)
    record = WearRecord(sim.frequency_Hz, model=sim.model)
    kernels(prob.K, prob.N, prob.block, prob.wear.spec)  # Warp modules built here, not in the thread
    adjoint = StepAdjoint(prob, theta, sim.frequency_Hz)
    compiling = _compile_in_background(adjoint)
    with report.stage(f"forward wear run to {sim.run_params.cycles:.3g} cycles"):
        t0 = time.perf_counter()
        res = sim.run(progress=report.enabled, on_step=record.on_step)
        t_run = time.perf_counter() - t0
    compiling.join()
    record.model = None  # its foot points are kept: the model goes with the run
    cycles, volume = float(res.state.cycles), float(res.wear_volume_mm3)
    del res, sim  # the run's last cycle and its contact model: the backward pass needs only the record
    steps = len(record.steps)
    import_pyplot_in_background()  # for the figures at the end: the backward pass runs in XLA and Warp
    with report.stage(f"backward pass through the {steps} wear steps"), report.bar(steps, "backward") as bar:
        t0 = time.perf_counter()
        laps = []

        def done(k):
            laps.append(time.perf_counter())
            if bar is not None:
                bar.update(1)

        g = wear_gradient(prob, theta, record, adjoint=adjoint, progress=done)
        t_back = time.perf_counter() - t0
    out = SensitivityResult(
        problem=prob,
        theta=theta,
        cycle_volume_mm3=g["cycle_volume_mm3"],
        cycle_gradient=g["cycle_gradient"],
        cycles=cycles,
        wear_volume_mm3=volume,
        wear_gradient=g["wear_gradient"],
    )
    out.seconds |= {
        "cycle": laps[-1] - laps[-2] if len(laps) > 1 else t_back,
        "wear_run": t_run,
        "wear_backward": t_back,
        "wear_loop": t_run + t_back,
        "wear_steps": steps,
    }
    return out


def figure_time_resolved(result: SensitivityResult):
    """dW/d(sample) of each channel over the cycle (one panel per channel)."""
    from ..io import figure_cycle_2x2

    prob = result.problem
    pct = np.asarray(prob.bc0.percent)
    units = prob.units()["samples"]
    titles = {"flexion_deg": "flexion", "axial_force_N": "axial force", "ap": "AP", "ie": "IE"}
    panels = []
    for ch in ("flexion_deg", "ap", "ie", "axial_force_N"):
        series = [{"label": "cycle wear", "values": np.asarray(result.cycle_gradient["samples"][ch]) * 1e6}]
        if result.wear_gradient is not None:
            series.append(
                {
                    "label": f"wear after {result.cycles:.2g} cycles (/1e6)",
                    "values": np.asarray(result.wear_gradient["samples"][ch]),
                    "style": "--",
                }
            )
        panels.append(
            {
                "title": f"sensitivity to {titles[ch]}",
                "ylabel": f"mm^3 per 1e6 cycles per {units[ch]}",
                "series": series,
            }
        )
    return figure_cycle_2x2(pct, panels)


def figure_tornado(rows: list[dict], title: str):
    from ..io.figures import _pyplot

    plt = _pyplot()
    rows = rows[:16][::-1]
    vals = [r["normalised"] * (100 if r["kind"] == "elasticity" else 1) for r in rows]
    labels = [f"{r['group']}.{r['name']} ({'%/%' if r['kind'] == 'elasticity' else r['kind']})" for r in rows]
    fig, ax = plt.subplots(figsize=(8.0, 0.35 * len(rows) + 1.2))
    ax.barh(range(len(rows)), vals, color=["tab:red" if v > 0 else "tab:blue" for v in vals])
    ax.set_yticks(range(len(rows)), labels, fontsize=8)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("change of wear [%] (per % of the parameter, or per reference change)")
    ax.set_title(title)
    ax.grid(True, axis="x", alpha=0.4)
    fig.tight_layout()
    return fig


def _tree_to_lists(tree):
    if isinstance(tree, dict):
        return {k: _tree_to_lists(v) for k, v in tree.items()}
    a = np.asarray(tree)
    return a.tolist() if a.ndim else float(a)


def table_columns(rows: list[dict]) -> dict:
    """The columns of a normalised-sensitivity table (CSV), units in the names or beside the values."""
    keys = ("group", "name", "unit", "value", "gradient", "gradient_unit", "normalised", "kind")
    heads = {"value": "value", "gradient": "gradient_mm3_per_unit", "normalised": "normalised_percent"}
    cols = {heads.get(k, k): [r[k] for r in rows] for k in keys}
    cols["normalised_percent"] = [
        100 * r["normalised"] if r["kind"] == "elasticity" else r["normalised"] for r in rows
    ]
    cols["kind"] = ["% per %" if r["kind"] == "elasticity" else r["kind"] for r in rows]
    return cols


def time_resolved_columns(result: SensitivityResult) -> dict:
    """Per increment: the percent of the cycle and dW/d(sample) of each channel [mm^3 per its unit]."""
    units = result.problem.units()["samples"]
    cols = {"percent_cycle": np.asarray(result.problem.bc0.percent, dtype=float)}
    for which, g in (("cycle", result.cycle_gradient), ("wear", result.wear_gradient)):
        if g is None:
            continue
        for ch, u in units.items():
            cols[f"d_{which}_wear_d_{ch}_mm3_per_{u.replace(' ', '')}"] = np.asarray(g["samples"][ch], dtype=float)
    return cols


def write_sensitivity_results(result: SensitivityResult, out_dir: str | Path) -> Path:
    """sensitivity.json (values, gradients with their units, normalised tables), the tables as CSV
    (``cycle_sensitivities.csv``, ``wear_sensitivities.csv``, ``time_resolved.csv``), time_resolved.png,
    tornado.png."""
    from ..diff.parameters import gradient_units
    from ..io import result_folder, save_figure, write_csv, write_json
    from ..provenance import Provenance
    from .results.common import summary_with_provenance, write_config

    out = Path(out_dir)
    config = result.problem.config
    provenance = Provenance.of_config(config, result.problem.device)
    units = result.problem.units()
    with result_folder(out) as tmp:
        write_config(tmp, out, config, provenance)
        data = {
            "cycle_volume_mm3": result.cycle_volume_mm3,
            "parameter_units": units,
            "gradient_units": gradient_units(units),
            "cycle_gradient": _tree_to_lists(result.cycle_gradient),
            "cycle_table": result.table("cycle"),
            "seconds": result.seconds,
        }
        write_csv(tmp / "cycle_sensitivities.csv", table_columns(data["cycle_table"]), float_format="%.9g")
        if result.wear_gradient is not None:
            data |= {
                "cycles": result.cycles,
                "wear_volume_mm3": result.wear_volume_mm3,
                "wear_gradient": _tree_to_lists(result.wear_gradient),
                "wear_table": result.table("wear"),
            }
            write_csv(tmp / "wear_sensitivities.csv", table_columns(data["wear_table"]), float_format="%.9g")
        write_csv(tmp / "time_resolved.csv", time_resolved_columns(result), float_format="%.9g")
        write_json(tmp / "sensitivity.json", summary_with_provenance(data, provenance, out))
        save_figure(figure_time_resolved(result), tmp / "time_resolved.png")
        which = "wear" if result.wear_gradient is not None else "cycle"
        save_figure(
            figure_tornado(result.table(which), f"normalised sensitivities of {result.title(which)}"),
            tmp / "tornado.png",
        )
    return out
