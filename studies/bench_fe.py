"""Benchmark of the finite-element inlay against the elastic foundation on the same device.

Times, for the built-in implant under ISO 14243-1: the FE model's set-up (mesh, assembly, factorisation,
the surface compliance condensed once), a cold contact cycle (sweep start), a warm cycle (from the
converged poses, as inside a wear step; the median of five) and the whole wear and creep run (which
builds its own model and rebuilds the compliance as the surface wears), for ``[contact] model = "ef"``
and ``"fe"``, and the FE/EF ratios of the warm cycle and of the run (goal: 10). Kernels are compiled by
a short coarse run first.

    python studies/bench_fe.py [--device cuda:0] [--cycles 5e6] [--recompute-depth MM] [--smoke]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from warpwear.build import boundary_conditions, contact_model
from warpwear.build import implant as build_implant
from warpwear.contact.cycle import solve_contact_cycle
from warpwear.fe.params import FEParams

#: warm cycles timed, the median reported: one cycle takes 0.2-0.3 s with the elastic foundation, where
#: the timings of a shared 2-core machine vary by a third from one cycle to the next
WARM_REPEATS = 5

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fe_vs_ef import configs  # noqa: E402  (the comparison's configurations, beside this script)


def _step_line(name: str, t0: float, cycles: float):
    """A progress line per wear step, flushed (a run cut short by a time limit still says how far it got)."""

    def on_step(state, cycle, cycle_wear):
        print(
            f"  {name} run: step {len(state.history)}, {state.cycles:.4g} of {cycles:g} cycles at "
            f"{time.perf_counter() - t0:.1f} s",
            flush=True,
        )

    return on_step


def main(argv: list[str] | None = None) -> dict:
    from warpwear.build import setup, wear_simulation
    from warpwear.jobs.wear import run_wear

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--cycles", type=float, default=5e6)
    ap.add_argument("--layers", type=int, default=FEParams().layers)
    ap.add_argument("--no-run", action="store_true", help="set-up and contact cycles only, no wear run")
    ap.add_argument("--recompute-depth", type=float, default=None, help="[contact.fe] recompute_depth_mm")
    ap.add_argument("--smoke", action="store_true", help="coarse meshes, 50 increments, 0.1 million cycles")
    args = ap.parse_args(argv)
    cfgs = configs(args.smoke, args.cycles, args.layers, args.device, args.recompute_depth)
    implant = build_implant(cfgs["ef"].implant)
    bc = boundary_conditions(cfgs["ef"].loading)
    out = {}
    for cfg in configs(True, 2e3, 2, args.device).values():
        run_wear(cfg)  # compile the kernels on the coarse mesh (a kernel compiles once per process)
    for name, cfg in cfgs.items():
        t0 = time.perf_counter()
        model = contact_model(implant, cfg.contact, cfg.device)
        t1 = time.perf_counter()
        cold = solve_contact_cycle(model, bc, cfg.solver)
        t2 = time.perf_counter()
        warm = []
        for _ in range(WARM_REPEATS):
            tw = time.perf_counter()
            solve_contact_cycle(model, bc, cfg.solver, initial=cold.solution.poses)
            warm.append(time.perf_counter() - tw)
        t3 = time.perf_counter()
        out[name] = {"setup_s": t1 - t0, "cold_cycle_s": t2 - t1, "warm_cycle_s": float(np.median(warm))}
        if not args.no_run:
            sim = wear_simulation(setup(cfg, implant_=implant, bc=bc))  # the run builds its own model
            res = sim.run(on_step=_step_line(name, t3, cycles=cfg.run.cycles))
            out[name]["run_s"] = time.perf_counter() - t3
            out[name]["wear_steps"] = res.summary()["wear_steps"]
            out[name]["run_compliance_builds"] = getattr(sim.model, "compliance_builds", 0)
    cycles = cfgs["ef"].run.cycles
    print(f"device {args.device}, {implant.inlay.node_count} nodes, {bc.increments} increments, {cycles:g} cycles")
    for name in ("ef", "fe"):
        print(f"  {name}: " + ", ".join(f"{k} {v:.3g}" for k, v in out[name].items()))
    out["warm_cycle_ratio_fe_over_ef"] = out["fe"]["warm_cycle_s"] / out["ef"]["warm_cycle_s"]
    print(f"  warm cycle FE / EF: {out['warm_cycle_ratio_fe_over_ef']:.1f}x")
    if not args.no_run:
        out["run_ratio_fe_over_ef"] = out["fe"]["run_s"] / out["ef"]["run_s"]
        print(f"  {cycles:g}-cycle run FE / EF: {out['run_ratio_fe_over_ef']:.1f}x (goal 10x)")
    return out


if __name__ == "__main__":
    main()
