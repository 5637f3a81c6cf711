"""How the map comparison biases a fitted creep scale: creep-magnitude hidden at one scale in synthetic bench
tests (the tests' sparse scans, 15,000 points, and their causes: the hidden one among three others drawn
per seed), diagnosed with the model's map read as the scan chain reads it and node by node.

    python studies/creep_scan_read.py [--scale 4.606] [--seeds 100 101 102 103] [--points 15000] [--smoke]

Prints per seed and read: the fitted scale, its stated uncertainty, the error of the departure from a
scale of 1 (the tests' bound: 20 %) and the named causes; then the median error of each read. On the
2-core CPU (2026-12-18): at 4.606 (seeds 100-103) node by node -19 to -23 %, read as scanned -4 to -6 %;
at 3.0 (seeds 300, 301) -25 and -22 % against -1 and +4 %; at 5.0 (seeds 200, 201) -12 and -16 % against
+2 and -1 %.
Units: the creep scale is dimensionless.
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=4.606, help="hidden creep scale (realistic: 3 to 5)")
    ap.add_argument("--seeds", type=int, nargs="*", default=[100, 101, 102, 103])
    ap.add_argument("--points", type=int, default=15_000, help="points of every scan")
    ap.add_argument("--smoke", action="store_true", help="one seed, read as scanned only")
    args = ap.parse_args(argv)

    from warpwear.diagnose.cache import ModelCache
    from warpwear.diagnose.model import DiagnoseOptions
    from warpwear.diagnose.trials import hideable_causes, run_trial, study_generator

    cache, gen = ModelCache(3), study_generator()
    reads = {"scanned": True} if args.smoke else {"scanned": True, "node": False}
    seeds = args.seeds[:1] if args.smoke else args.seeds
    errors = {k: [] for k in reads}
    others = [c for c in hideable_causes() if c != "creep-magnitude"]
    print(f"creep scale {args.scale} hidden; scans of {args.points} points")
    for seed in seeds:
        causes = ["creep-magnitude", *np.random.default_rng(seed).choice(others, size=3, replace=False)]
        for label, scan_read in reads.items():
            row = run_trial(
                "creep-magnitude",
                seed,
                generator=gen,
                cache=cache,
                noise="bench",
                scan_points=args.points,
                causes=causes,
                parameters=[args.scale],
                options=DiagnoseOptions(scan_read=scan_read),
            )
            fitted = row.get("fitted", {}).get("creep_scale", float("nan"))
            err = (fitted - args.scale) / (args.scale - 1.0)
            errors[label].append(err)
            std = row.get("std", {}).get("creep_scale", float("nan"))
            print(
                f"seed {seed} read {label:8s} fitted {fitted:.3f} +- {std:.3f}  departure {100 * err:+.1f} %  "
                f"named {row['named_causes']}",
                flush=True,
            )
    for label, e in errors.items():
        print(f"{label}: median error of the departure {100 * np.median(e):+.1f} % over {len(e)} bundles")


if __name__ == "__main__":
    main()
