"""Benchmark of the main job: a 5-million-cycle wear and creep prediction of the built-in implant.

Prints the wear steps, the cycles solved (one contact cycle per wear step), the run time on the chosen
device (5 Mc), the warm wear step (median of the steps after the first), the cold contact cycle, and,
side by side in the same process, the time of a plain NumPy/trimesh implementation of one
cycle of the same model (warpwear.contact.reference: trimesh closest points, NumPy foundation and friction,
Newton with a finite-difference Jacobian, increment by increment) against warpwear's cycle, and their
ratio. The NumPy cycle is timed on a few increments and scaled to the whole cycle (one NumPy cycle of
200 increments takes tens of minutes); ``--numpy-increments 200`` times all of it.

    python studies/bench_wear.py [--device cuda:0] [--cycles 5e6] [--numpy-increments 6] [--smoke]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from warpwear.build import contact_model
from warpwear.config import Config
from warpwear.contact.cycle import solve_contact_cycle
from warpwear.contact.reference import solve_cycle_numpy
from warpwear.jobs.wear import run_wear


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--cycles", type=float, default=5e6)
    ap.add_argument(
        "--numpy-increments", type=int, default=4, help="consecutive increments of the NumPy cycle to time"
    )
    ap.add_argument("--smoke", action="store_true", help="coarse mesh, 50 increments, 0.5 million cycles")
    args = ap.parse_args(argv)
    cfg = Config.default().replace(device=args.device)
    cfg = cfg.replace(run=dataclasses.replace(cfg.run, cycles=args.cycles))
    if args.smoke:
        cfg = cfg.replace(
            implant=dataclasses.replace(cfg.implant, inlay_resolution_mm=1.8, femur_resolution_mm=1.0),
            loading=dataclasses.replace(cfg.loading, increments=50),
            run=dataclasses.replace(cfg.run, cycles=min(args.cycles, 5e5)),
        )
    # compile and warm the kernels on a short run first: the timed run is the steady state
    run_wear(cfg.replace(run=dataclasses.replace(cfg.run, cycles=2e4)))
    t0 = time.perf_counter()
    result = run_wear(cfg)
    total = time.perf_counter() - t0
    s = result.summary()
    implant = result.setup.implant
    bc = result.setup.bc
    # one contact cycle from a cold start (the femur dropped into the dishes at every increment) on a
    # model already built and used once (its device solve's buffers and CUDA graph exist), and NumPy
    model = contact_model(implant, cfg.contact, result.device)
    solve_contact_cycle(model, bc, cfg.solver)
    model.reset()
    cold0 = time.perf_counter()
    cyc = solve_contact_cycle(model, bc, cfg.solver)
    warp_cycle_cold = time.perf_counter() - cold0
    steps = [h.seconds for h in result.state.history]
    n_np = max(1, min(args.numpy_increments, bc.increments))
    k0 = int(np.argmax(bc.axial_force_N))  # consecutive increments around the peak load
    ks = (np.arange(k0, k0 + n_np) % bc.increments).astype(int)
    t1 = time.perf_counter()
    np_poses = solve_cycle_numpy(
        implant.femur,
        implant.inlay,
        bc,
        cfg.contact,
        increments=ks,
        first_guess=cyc.solution.poses[(k0 - 1) % bc.increments],
    )
    numpy_per_increment = (time.perf_counter() - t1) / n_np
    numpy_cycle = numpy_per_increment * bc.increments
    out = {
        "device": result.device,
        "nodes": implant.inlay.node_count,
        "increments": bc.increments,
        "cycles": s["cycles"],
        "wear_steps": s["wear_steps"],
        "cycles_solved": s["wear_steps"],
        "run_time_s": total,
        "wear_rate_mm3_per_Mc": s["wear_rate_mm3_per_Mc"],
        "warp_cycle_cold_s": warp_cycle_cold,
        "warp_cycle_per_wear_step_s": float(np.mean(steps)),
        "wear_loop_s": float(np.sum(steps)),  # the wear steps alone (no setup, no last-cycle re-run)
        # the first two wear steps start cold (the pose predictor needs two steps), the others warm
        "warm_wear_step_s": float(np.median(steps[2:])) if len(steps) > 2 else float(steps[-1]),
        "first_wear_step_s": float(steps[0]),
        "numpy_cycle_s_estimated": numpy_cycle,
        "numpy_increments_timed": n_np,
        "numpy_over_warp_cycle": numpy_cycle / warp_cycle_cold,
        "numpy_vs_warp_pose_difference_mm": float(np.abs(np_poses[:, :3] - cyc.solution.poses[ks, :3]).max()),
    }
    _report(out, s, total, n_np, numpy_cycle, cyc)
    print(json.dumps(out))
    return out


def _report(out: dict, s: dict, total: float, n_np: int, numpy_cycle: float, cyc) -> None:
    warp_cycle_cold = out["warp_cycle_cold_s"]
    print(f"wear benchmark on {out['device']}: {out['nodes']} nodes, {out['increments']} increments per cycle")
    print(
        f"  {s['cycles']:.3g} cycles in {out['wear_steps']} wear steps ({out['cycles_solved']} cycles solved): "
        f"{total:.2f} s (the wear steps alone {out['wear_loop_s']:.2f} s), wear rate {s['wear_rate_mm3_per_Mc']:.3f} mm^3/Mc"
    )
    print(
        f"  warm wear step (contact cycle + wear + creep, median of steps 3..): {out['warm_wear_step_s'] * 1e3:.1f} ms; "
        f"first (cold) step {out['first_wear_step_s'] * 1e3:.0f} ms; mean {out['warp_cycle_per_wear_step_s'] * 1e3:.1f} ms"
    )
    print(
        f"  cold cycle (contact cycle + fields from a cold start, {cyc.solution.iterations} Newton iterations): "
        f"{warp_cycle_cold * 1e3:.1f} ms"
    )
    print(
        f"  one contact cycle from a cold start: warpwear {warp_cycle_cold:.3f} s, NumPy/trimesh "
        f"{numpy_cycle:.1f} s (timed on {n_np} increments) -> {out['numpy_over_warp_cycle']:.0f}x; the two solutions "
        f"differ by {out['numpy_vs_warp_pose_difference_mm']:.1e} mm"
    )


if __name__ == "__main__":
    main()
