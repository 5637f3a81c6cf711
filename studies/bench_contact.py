"""Benchmark of one contact cycle at the default resolution (built-in implant, ISO 14243-1, 200 increments).

Prints: nodes, increments, Newton iterations per increment, and the time of

* a cold solve (the femur dropped into the dishes at every increment, all increments solved at once on
  the device; the sequential start only where that fails),
* a warm solve (the next wear step: the surface worn by 0.01 mm, started from the previous poses),
* one batched evaluation of contact forces and tangents of all increments (the kernel alone),
* the per-node fields of the cycle,

on the chosen device, and the NumPy/trimesh reference implementation of one evaluation for comparison.

    python studies/bench_contact.py [--device cuda:0] [--repeat 3] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from warpwear.build import contact_model
from warpwear.contact.cycle import solve_contact_cycle
from warpwear.contact.model import ContactParams
from warpwear.contact.solver import SolverParams, solve_cycle
from warpwear.implant import Implant
from warpwear.warp_runtime import resolve_device
from warpwear.waveforms import iso14243_1


def _timed(fn, repeat: int):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _print(out: dict) -> None:
    """The benchmark's figures, one line each [ms]."""
    device, K = out["device"], out["increments"]
    print(
        f"contact cycle benchmark on {device}: {out['nodes']} nodes, {K} increments; Newton: {out['newton_path']}"
    )
    print(
        f"  cold solve            {out['cold_solve_ms']:9.1f} ms  ({out['cold_start']} start, then "
        f"{out['cold_newton_iterations']} cyclic Newton iterations of all increments at once)"
    )
    print(
        f"  warm solve            {out['warm_solve_ms']:9.1f} ms  ({out['warm_newton_iterations']} cyclic Newton "
        "iterations, surface worn 0.01 mm)"
    )
    print(f"  warm cycle + fields   {out['warm_cycle_with_fields_ms']:9.1f} ms")
    print(f"  batched evaluation    {out['batched_evaluation_ms']:9.2f} ms  (forces + tangents, all increments)")
    print(f"  per-node fields       {out['fields_ms']:9.2f} ms")
    if "numpy_evaluation_ms_per_increment" in out:
        print(
            f"  NumPy/trimesh         {out['numpy_evaluation_ms_per_increment']:9.1f} ms per increment "
            f"({out['numpy_over_warp_evaluation']:.0f}x the batched Warp evaluation)"
        )


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--increments", type=int, default=200)
    ap.add_argument("--smoke", action="store_true", help="coarse mesh, 40 increments, one repeat")
    ap.add_argument("--no-numpy", action="store_true", help="skip the NumPy reference timing")
    ap.add_argument(
        "--cold-start", default="auto", choices=("auto", "batched", "sweep"), help="SolverParams.cold_start"
    )
    args = ap.parse_args(argv)
    device = resolve_device(args.device)
    h, K, repeat = (1.8, 40, 1) if args.smoke else (0.9, args.increments, args.repeat)
    implant = Implant.builtin(inlay_resolution_mm=h, femur_resolution_mm=min(0.5, 0.55 * h))
    bc = iso14243_1().resample(K)
    model = contact_model(implant, ContactParams(), device)
    solve_cycle(model, bc)  # compile kernels, warm caches

    sp = SolverParams(cold_start=args.cold_start)
    cold_mode = (
        args.cold_start if args.cold_start != "auto" else ("batched" if device.startswith("cuda") else "sweep")
    )

    def cold():
        model.reset()
        return solve_cycle(model, bc, sp)

    t_cold, sol = _timed(cold, repeat)
    worn = implant.inlay.displaced(np.full(implant.inlay.node_count, 0.01))

    def warm():
        model.set_inlay(worn)
        s = solve_cycle(model, bc, initial=sol.poses)
        model.set_inlay(implant.inlay)
        return s

    t_warm, sol_w = _timed(warm, repeat)
    t_eval, _ = _timed(lambda: model.evaluate(sol.poses, sol.poses_prev), repeat)
    t_fields, _ = _timed(lambda: model.fields(sol.poses, sol.poses_prev), repeat)
    t_cycle, _ = _timed(lambda: solve_contact_cycle(model, bc, initial=sol.poses), repeat)
    out = {
        "device": device,
        "nodes": implant.inlay.node_count,
        "increments": K,
        "cold_solve_ms": 1e3 * t_cold,
        "cold_newton_iterations": sol.iterations,
        "cold_start": cold_mode,
        "warm_solve_ms": 1e3 * t_warm,
        "warm_newton_iterations": sol_w.iterations,
        "batched_evaluation_ms": 1e3 * t_eval,
        "fields_ms": 1e3 * t_fields,
        "warm_cycle_with_fields_ms": 1e3 * t_cycle,
        "newton_path": model.device_newton(K, SolverParams().max_iterations).path,
    }
    if not args.no_numpy:
        from warpwear.contact.reference import contact_fields_numpy

        k = int(np.argmax(bc.axial_force_N))
        t_np, _ = _timed(
            lambda: contact_fields_numpy(
                implant.femur, implant.inlay, sol.poses[k], sol.poses_prev[k], model.params, model.time_step_s
            ),
            1,
        )
        out["numpy_evaluation_ms_per_increment"] = 1e3 * t_np
        out["numpy_over_warp_evaluation"] = t_np * K / t_eval
    _print(out)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
