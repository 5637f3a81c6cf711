"""The finite-element inlay and the elastic foundation side by side on the built-in implant.

Under ISO 14243-1 force control, on the same meshes: one contact cycle (peak pressure, largest contact
area, AP and IE ranges, medial load share) and the wear and creep run (wear rate, wear and creep volume,
deepest creep, wear steps, run time), ``[contact] model = "ef"`` against ``"fe"``.

    python studies/fe_vs_ef.py [--smoke] [--device cuda:0] [--cycles 5e6] [--layers 4] [--recompute-depth MM]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from warpwear.build import boundary_conditions, contact_model
from warpwear.build import implant as build_implant
from warpwear.config import Config
from warpwear.contact.cycle import solve_contact_cycle
from warpwear.fe.params import FEParams

CYCLE_KEYS = ("peak_pressure_MPa", "max_contact_area_mm2", "ap_range_mm", "ie_range_deg")
WEAR_KEYS = (
    "wear_rate_mm3_per_Mc",
    "wear_volume_mm3",
    "creep_volume_mm3",
    "max_wear_depth_mm",
    "max_creep_mm",
    "wear_steps",
)


def configs(
    smoke: bool, cycles: float, layers: int, device: str, recompute_depth_mm: float | None = None
) -> dict[str, Config]:
    """The elastic-foundation and finite-element configurations of the comparison (``recompute_depth_mm``:
    that of ``[contact.fe]``, default its default)."""
    cfg = Config.default().replace(device=device)
    cfg = cfg.replace(run=dataclasses.replace(cfg.run, cycles=cycles))
    if smoke:
        cfg = cfg.replace(
            implant=dataclasses.replace(cfg.implant, inlay_resolution_mm=1.8, femur_resolution_mm=1.0),
            loading=dataclasses.replace(cfg.loading, increments=50),
            run=dataclasses.replace(cfg.run, cycles=min(cycles, 1e5)),
        )
    fe = FEParams(layers=3 if smoke else layers)
    if recompute_depth_mm is not None:
        fe = fe.replace(recompute_depth_mm=recompute_depth_mm)
    fe = cfg.contact.replace(model="fe", fe=fe)
    return {"ef": cfg, "fe": cfg.replace(contact=fe)}


def compare(cfgs: dict[str, Config], wear: bool = True) -> dict:
    from warpwear.jobs.wear import run_wear

    implant = build_implant(cfgs["ef"].implant)
    bc = boundary_conditions(cfgs["ef"].loading)
    out = {}
    for name, cfg in cfgs.items():
        t0 = time.perf_counter()
        model = contact_model(implant, cfg.contact, cfg.device)
        build = time.perf_counter() - t0
        cyc = solve_contact_cycle(model, bc, cfg.solver)
        s = cyc.summary()
        row = {k: s[k] for k in CYCLE_KEYS}
        row["medial_share"] = s["medial_load_share_at_peak_axial"]
        row["model_build_s"] = build
        row["cycle_s"] = time.perf_counter() - t0 - build
        if wear:
            t1 = time.perf_counter()
            res = run_wear(cfg)
            w = res.summary()
            row.update({k: w[k] for k in WEAR_KEYS})
            row["wear_run_s"] = time.perf_counter() - t1
        out[name] = row
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="coarse meshes, 50 increments, 0.1 million cycles")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--cycles", type=float, default=5e6)
    ap.add_argument("--layers", type=int, default=FEParams().layers, help="prism layers of the FE inlay")
    ap.add_argument("--no-wear", action="store_true", help="the contact cycle only")
    ap.add_argument("--recompute-depth", type=float, default=None, help="[contact.fe] recompute_depth_mm")
    args = ap.parse_args(argv)
    cfgs = configs(args.smoke, args.cycles, args.layers, args.device, args.recompute_depth)
    out = compare(cfgs, wear=not args.no_wear)
    keys = [k for k in out["ef"] if k in out["fe"]]
    print(f"built-in implant, ISO 14243-1, {cfgs['ef'].loading.increments} increments, device {args.device}")
    print(f"{'':28s} {'EF':>12s} {'FE':>12s} {'FE/EF':>8s}")
    for k in keys:
        a, b = out["ef"][k], out["fe"][k]
        ratio = b / a if a else float("nan")
        print(f"{k:28s} {a:12.4g} {b:12.4g} {ratio:8.3f}")
    return out


if __name__ == "__main__":
    main()
