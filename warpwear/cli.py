"""The ``warpwear`` command line (typer).

Nothing ends in a traceback: a :class:`~warpwear.errors.WarpwearError` is one line (what, where, what to
change) and its exit code; anything else is one line naming a log file that holds the traceback. Exit
codes (:data:`warpwear.errors.EXIT_CODES`): 0 finished as asked, 2 bad input (nothing computed or
written), 3 a wear run stopped early (its results up to there are written, ``status = "stopped"``), 4 a
contact solve failed, 5 an internal error (see the log), 130 interrupted (Ctrl-C or SIGTERM; a wear run's
checkpoint is kept for ``--resume``).

Units: mm, N, MPa, s, deg.
"""

from __future__ import annotations

import logging
import signal
import sys
from pathlib import Path

import typer

from .cli_guard import _guarded, _log_to_terminal, _memory_option, _out_option
from .errors import EXIT_CODES, ConfigError, RunStoppedError

EPILOG = (
    "Exit codes: 0 finished; 2 bad input (nothing written); 3 a wear run stopped early (results up to there, "
    'status "stopped" in summary.json); 4 a contact solve failed; 5 internal error (traceback in the log file '
    "named); 130 interrupted (a wear run's checkpoint is kept for --resume)."
)

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="warpwear: wear and creep of the polyethylene inlay of a knee implant (mm, N, MPa, s, deg).",
    epilog=EPILOG,
)
log = logging.getLogger("warpwear")


def _print_version(value: bool) -> None:
    if value:
        from . import __version__

        typer.echo(f"warpwear {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """warpwear: wear and creep of the polyethylene inlay of a knee implant (mm, N, MPa, s, deg)."""
    _log_to_terminal()  # issue 9: the placement found and the defaults used are printed


@app.command(epilog=EPILOG)
@_guarded
def contact(
    config: Path | None = typer.Argument(None, help="TOML configuration; default: built-in implant, ISO 14243-1."),
    out: str = _out_option(
        "results/contact", "Results folder (an existing one is kept as <folder>.previous-<time>)."
    ),
    device: str | None = typer.Option(None, "--device", help="cpu or cuda:0 (default: the configuration's)."),
    max_memory_GB: float | None = _memory_option(),
    *,
    ctx: dict,
) -> None:
    """One gait cycle of contact mechanics: kinematics, loads, pressure and contact area."""
    from .config import load_config
    from .io.guard import check_output_folder
    from .jobs.contact import run_contact

    check_output_folder(out)
    ctx["config_path"] = config
    cfg = ctx["config"] = load_config(config)
    typer.echo(
        f"contact cycle: {cfg.loading.kind}, {cfg.loading.increments} increments, "
        f"{'built-in implant' if cfg.implant.kind == 'builtin' else cfg.implant.inlay_file}"
    )
    result = run_contact(cfg, out_dir=out, device=device, max_memory_GB=max_memory_GB)
    s = result.summary()
    typer.echo(f"  nodes {s['nodes']}, Newton iterations {s['newton_iterations']}, device {s['device']}")
    typer.echo(f"  peak pressure        {s['peak_pressure_MPa']:8.2f} MPa")
    typer.echo(f"  max contact area     {s['max_contact_area_mm2']:8.1f} mm^2")
    typer.echo(f"  AP range             {s['ap_range_mm']:8.2f} mm")
    typer.echo(f"  IE range             {s['ie_range_deg']:8.2f} deg")
    typer.echo(f"  max force residual   {s['max_force_residual_N']:8.3g} N")
    typer.echo(f"  run time             {s['runtime_s']:8.2f} s")
    typer.echo(f"results in {out}")


@app.command(epilog=EPILOG)
@_guarded
def run(
    config: Path | None = typer.Argument(
        None, help="TOML configuration; default: built-in implant, ISO 14243-1, 5 million cycles."
    ),
    out: str = _out_option(
        "results/run",
        "Results folder (an existing one is kept as <folder>.previous-<time>); the running state is "
        "checkpointed beside it (<folder>.checkpoint.npz) and the folder locked (<folder>.lock).",
    ),
    device: str | None = typer.Option(None, "--device", help="cpu or cuda:0 (default: the configuration's)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run from its checkpoint."),
    restart: bool = typer.Option(
        False, "--restart", help="Discard the checkpoint of an interrupted run in --out and start again."
    ),
    cycles: float | None = typer.Option(None, "--cycles", help="Override \\[run] cycles."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    max_memory_GB: float | None = _memory_option(),
    *,
    ctx: dict,
) -> None:
    """Wear and creep prediction over millions of cycles (adaptive wear steps)."""
    import dataclasses

    from .config import load_config
    from .io.guard import check_output_folder
    from .jobs.wear import checkpoint_path, run_wear

    check_output_folder(out)
    ctx["config_path"] = config
    cfg = ctx["config"] = load_config(config)
    if cycles is not None:
        cfg = cfg.replace(run=dataclasses.replace(cfg.run, cycles=float(cycles)))
    again = f"warpwear run {config or ''} --out {out} --resume".replace("  ", " ")
    ctx["on_interrupt"] = f"the last wear step is kept in {checkpoint_path(out)}: continue with `{again}`"
    ctx["on_failure"] = f"a checkpoint in {checkpoint_path(out)}, if any, continues with `{again}`"
    typer.echo(
        f"wear run: {cfg.loading.kind}, {cfg.run.cycles:.3g} cycles, wear law {cfg.wear.law}, "
        f"{'built-in implant' if cfg.implant.kind == 'builtin' else cfg.implant.inlay_file}"
    )
    stopped = None
    try:
        result = run_wear(
            cfg,
            out_dir=out,
            device=device,
            resume=resume,
            restart=restart,
            progress=not quiet,
            max_memory_GB=max_memory_GB,
            bounds="refuse",  # a run that would fail days later is refused now, with the reason
        )
    except RunStoppedError as exc:
        stopped, result = exc, exc.result
    s = result.summary()
    rate = s["wear_rate_mm3_per_Mc"]
    reg = s["regression_cycles"]
    rate_text = f"{rate:8.3f} mm^3 per million cycles" if rate is not None else "     n/a (stopped before 0.5 Mc)"
    typer.echo(f"  wear rate            {rate_text} (regressed {reg[0] / 1e6:.3g}-{reg[-1] / 1e6:.3g} Mc)")
    typer.echo(f"  wear volume          {s['wear_volume_mm3']:8.3f} mm^3 after {s['cycles']:.4g} cycles")
    typer.echo(f"  mass loss            {s['mass_loss_mg']:8.3f} mg")
    typer.echo(f"  creep volume         {s['creep_volume_mm3']:8.3f} mm^3")
    typer.echo(f"  max wear / creep     {s['max_wear_depth_mm']:8.4f} / {s['max_creep_mm']:.4f} mm")
    typer.echo(f"  wear steps           {s['wear_steps']:8d} ({s['steps_limited_by_creep']} limited by creep)")
    typer.echo(f"  run time             {s['runtime_s']:8.2f} s on {s['device']}")
    typer.echo(f"results in {out} (status {s['status']})")
    if stopped is not None:
        typer.secho(
            f"stopped early at {s['cycles']:,.0f} of {s['cycles_requested']:,.0f} cycles ({s['stopped_because']}; "
            f"why: above and in {Path(out) / 'summary.json'}, stop_message)",
            fg=typer.colors.RED,
            err=True,
        )
        raise typer.Exit(code=EXIT_CODES["stopped early"])


@app.command(epilog=EPILOG)
@_guarded
def sensitivity(
    config: Path | None = typer.Argument(None, help="TOML configuration; default: built-in implant, ISO 14243-1."),
    out: str = _out_option("results/sensitivity", "Results folder."),
    device: str | None = typer.Option(None, "--device", help="cpu or cuda:0 (default: the configuration's)."),
    cycles: float | None = typer.Option(
        None, "--cycles", help="Cycles of the wear-loop gradient (default: \\[run] cycles)."
    ),
    wear_loop: bool = typer.Option(
        True,
        "--wear-loop/--cycle-only",
        help="Also differentiate the wear after the run's cycles (n_inc of every wear step held fixed).",
    ),
    *,
    ctx: dict,
) -> None:
    """Gradients of the cycle wear (and of the wear after millions of cycles) w.r.t. every input."""
    from .config import load_config
    from .io.guard import check_output_folder
    from .jobs.sensitivity import sensitivity as run_sensitivity
    from .jobs.sensitivity import write_sensitivity_results

    check_output_folder(out)
    ctx["config_path"] = config
    cfg = ctx["config"] = load_config(config)
    typer.echo(f"sensitivity: {cfg.loading.kind}, {cfg.loading.increments} increments, wear law {cfg.wear.law}")
    result = run_sensitivity(cfg, cycles=cycles, wear_loop=wear_loop, device=device, progress=True)
    write_sensitivity_results(result, out)
    typer.echo(
        f"  cycle wear volume {result.cycle_volume_mm3 * 1e6:.4f} mm^3 per million cycles "
        f"(value and gradient in {result.seconds['cycle']:.1f} s)"
    )
    which = "cycle"
    if result.wear_gradient is not None:
        which = "wear"
        typer.echo(
            f"  wear volume after {result.cycles:.3g} cycles {result.wear_volume_mm3:.3f} mm^3 "
            f"({result.seconds['wear_steps']} wear steps, {result.seconds['wear_loop']:.1f} s)"
        )
    typer.echo(f"  largest normalised sensitivities of {result.title(which)}:")
    for row in result.table(which)[:10]:
        val = 100 * row["normalised"] if row["kind"] == "elasticity" else row["normalised"]
        unit = "% per %" if row["kind"] == "elasticity" else row["kind"]
        typer.echo(f"    {row['group'] + '.' + row['name']:28s} {val:+9.3f} {unit}")
    typer.echo(f"results in {out}")


@app.command(epilog=EPILOG)
@_guarded
def diagnose(
    bundle: Path = typer.Argument(..., help="Measured-data bundle folder (manifest.toml; see the README)."),
    out: Path | None = typer.Option(None, "--out", help="Report folder (default: results/diagnose-<bundle>)."),
    device: str | None = typer.Option(None, "--device", help="cpu or cuda:0 (default: the bundle config's)."),
    cause: list[str] | None = typer.Option(None, "--cause", help="Fit only these causes (repeatable)."),
    scan_read: bool = typer.Option(
        True,
        "--scan-read/--node-read",
        help="Compare the deviation maps as the scan chain reads them (its plane fits), or node by node.",
    ),
    workers: int = typer.Option(
        0, "--workers", min=0, help="Causes fitted at once on the CPU (0: one below four cores, else two)."
    ),
    *,
    ctx: dict,
) -> None:
    """What the model gets wrong on a bench test, the likely cause, and the gain from fixing it."""
    from .diagnose import DiagnoseOptions, load_bundle
    from .diagnose.causes import CAUSES
    from .diagnose.engine import diagnose as run_diagnose
    from .diagnose.report import write_report
    from .io.guard import check_output_folder

    target = check_output_folder(
        out if out is not None else Path("results") / f"diagnose-{Path(bundle).resolve().name}"
    )
    ctx["config_path"] = Path(bundle) / "config.toml"
    b = load_bundle(bundle)
    if cause:
        unknown = [c for c in cause if c not in CAUSES]
        if unknown:
            raise ConfigError(f"--cause {', '.join(unknown)}: unknown; the registry has {', '.join(CAUSES)}")
    typer.echo(
        f"diagnose: {b.name}{' (synthetic)' if b.synthetic else ''}, {b.test.cycles:.3g} cycles, "
        f"{len(b.test.wear_specimens)} wear specimens"
    )

    opts = DiagnoseOptions(scan_read=scan_read, workers=workers)
    d = run_diagnose(b, causes=cause or None, options=opts, device=device, progress=typer.echo)
    folder = write_report(d, target)
    typer.echo(
        f"verdict: {d.verdict}"
        + (f": {' and '.join(d.named_causes)} ({d.best.cause.describe(d.best.x, d.best.std)})" if d.named else "")
    )
    typer.echo(f"  {d.seconds['total']:.1f} s")
    for m, (a, e) in d.held_out_gain().items():
        typer.echo(f"  held-out {m}: chi2 {a:.1f} -> {e:.1f}")
    typer.echo(f"report in {folder / 'report.md'}")


# ---- retrieval (diagnose engineer; issue 9 item 5) ------------------------------------------------


@app.command(epilog=EPILOG)
@_guarded
def retrieval(
    scan: Path = typer.Argument(..., help="Explant scan (PLY/STL/OBJ mesh or PLY point cloud, mm, any pose)."),
    config: Path | None = typer.Option(None, "--config", help="TOML configuration of the design implant."),
    out: str = _out_option("results/retrieval", "Results folder."),
    run: Path | None = typer.Option(None, "--run", help="A `warpwear run` results folder to set beside it."),
    cycles: float | None = typer.Option(None, "--cycles", help="Or: run the model to these cycles beside it."),
    *,
    ctx: dict,
) -> None:
    """An explant scan against the design inlay: deviation map and penetration (wear + creep) volume."""
    from .config import load_config
    from .diagnose.retrieval import model_beside, write_retrieval
    from .diagnose.retrieval import retrieval as run_retrieval
    from .io.guard import check_output_folder

    target = check_output_folder(out)
    ctx["config_path"] = config
    cfg = ctx["config"] = load_config(config)
    typer.echo(f"retrieval: {scan} against the design inlay of {config or 'the built-in implant'}")
    r = run_retrieval(scan, cfg)
    if run is not None or cycles is not None:
        model_beside(r, run=run, config=cfg, cycles=cycles)
    folder = write_retrieval(r, target)
    typer.echo(
        f"  penetration volume   {r.volume_mm3:8.2f} +- {r.volume_std_mm3:.2f} mm^3 (wear + creep; "
        f"{r.covered_fraction:.0%} of the articulating surface scanned)"
    )
    typer.echo(f"  max deviation        {r.max_deviation_mm:8.3f} mm")
    if r.model:
        m = r.model
        typer.echo(
            f"  model                {m['penetration_volume_mm3']:8.2f} mm^3 after {m['cycles']:.3g} cycles "
            f"(wear {m['wear_volume_mm3']:.2f}, creep {m['creep_volume_mm3']:.2f}); retrieval / model "
            f"{m['ratio_retrieval_to_model']:.2f}"
        )
    typer.echo(f"results in {folder}")


# ---- end of retrieval -----------------------------------------------------------------------------


# --- compare (outputs) --------------------------------------------------------------------------------


@app.command(epilog=EPILOG)
@_guarded
def compare(
    runs: list[Path] = typer.Argument(
        ..., help="Two or more results folders of `warpwear run` (or all of `warpwear contact`); the first is A."
    ),
    out: str = _out_option("results/compare", "Comparison folder."),
    *,
    ctx: dict,
) -> None:
    """Results folders side by side: summary tables, kinematic ranges, maps and B - A difference maps."""
    from .io.guard import check_output_folder
    from .jobs.compare import compare_runs

    check_output_folder(out)
    c = compare_runs(runs, out_dir=out)
    typer.echo(f"compare: {len(c.runs)} {c.runs[0].kind} folders against {c.names[0]}")
    for m in c.maps:
        for name, d, note in zip(c.names[1:], m.differences, m.notes, strict=True):
            typer.echo(f"  {m.name:18s} {name} - {c.names[0]}: max |difference| {abs(d).max():.4g} ({note})")
    typer.echo(f"results in {out}")


# --- end compare ---------------------------------------------------------------------------------------


# --- study (issue 13) ---------------------------------------------------------------------------------
@app.command(epilog=EPILOG)
@_guarded
def study(
    spec: Path = typer.Argument(..., help="Study file (TOML; see warpwear.study.spec)."),
    out: str | None = typer.Option(None, "--out", help="Results folder (default: results/study-<file name>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted study from its finished runs."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    *,
    ctx: dict,
) -> None:
    """Many wear runs with varied inputs: distributions, tables and global sensitivity indices."""
    from .io.guard import check_output_folder
    from .jobs.study import run_study
    from .study import load_study

    folder = check_output_folder(out if out is not None else Path("results") / f"study-{spec.stem}")
    sp = load_study(spec)
    typer.echo(
        f"study: {sp.name}: {len(sp.parameters)} inputs, design {sp.design}, {sp.runner.kind} runner "
        f"on {sp.runner.device}"
    )
    ctx["on_interrupt"] = (
        f"the finished runs are kept: continue with `warpwear study {spec} --out {folder} --resume`"
    )
    result = run_study(sp, out_dir=folder, resume=resume, progress=not quiet)
    st = result.statistics
    typer.echo(f"  runs                 {st['runs']:8d} ({st['failed']} failed)")
    for name in sp.outputs:
        if name in st:
            typer.echo(f"  {name:28s} mean {st[name]['mean']:10.4g}  std {st[name]['std']:10.4g}")
    typer.echo(f"results in {folder}")


# --- warpwear implant (issue 9: real implants) -----------------------------------------------------------


@app.command(epilog=EPILOG)
@_guarded
def implant(
    config: Path | None = typer.Argument(None, help="TOML configuration; default: the built-in implant."),
    out: str = _out_option("results/implant", "Folder for implant.png, implant.vtu, ..."),
    *,
    ctx: dict,
) -> None:
    """Check an implant and draw it as warpwear sees it (frame axes, plateaus, dish minima, seated femur
    at 0/30/60 deg flexion, thickness map) into a PNG and a VTU, and print what was found."""
    from .config import load_config
    from .io.guard import check_output_folder
    from .jobs.implant_check import check_implant, write_implant_check

    check_output_folder(out)
    ctx["config_path"] = config
    cfg = ctx["config"] = load_config(config)
    typer.echo(f"implant check: {'built-in implant' if cfg.implant.kind == 'builtin' else cfg.implant.inlay_file}")
    check = check_implant(cfg)
    folder = write_implant_check(check, out)
    for line in check.findings:
        typer.echo(f"  {line}")
    for line in check.warnings:
        typer.secho(f"  WARNING: {line}", fg=typer.colors.YELLOW)
    typer.echo(f"drawing in {folder / 'implant.png'} and {folder / 'implant.vtu'}")


# --- end of warpwear implant ----------------------------------------------------------------------------


def _sigterm(signum, frame):  # a batch system's SIGTERM ends a run like Ctrl-C: checkpoint kept, message
    raise KeyboardInterrupt("SIGTERM")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``warpwear`` script; returns normally on success (usable from Python) and raises
    :class:`SystemExit` with the exit code (:data:`~warpwear.errors.EXIT_CODES`) on failure."""
    _log_to_terminal()
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not the main thread
        pass
    try:
        app(args=argv if argv is not None else sys.argv[1:], prog_name="warpwear")
    except SystemExit as exc:  # typer's standalone mode always exits; only failures should
        if exc.code not in (0, None):
            raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    main()
