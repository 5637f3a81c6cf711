"""Monte Carlo check of the retrieval's stated uncertainty: is the penetration volume's error as large as
its standard uncertainty says?

Synthetic explants of the built-in inlay (the trial configuration of the diagnosis; the generator is
:func:`warpwear.diagnose.synthetic.explant_scan`): a Gaussian wear dimple
(``--depth`` mm deep, ``--width`` mm wide, in the left dish), scanner noise ``--noise`` mm on every point of a
40,000-point cloud, in a random scanner pose (rotations of 3 deg, translations of 2 mm, standard
deviations), each aligned and mapped by :func:`warpwear.diagnose.retrieval.retrieval`. Per explant the
error of the volume against the dimple's (on the nodes mapped) and ``z = error / stated std``; printed:
the RMS error, the mean stated std, the RMS and spread of ``z`` and the coverage of the one- and two-sigma
intervals (a stated uncertainty that holds: RMS z near 1, coverage near 68 % and 95 %). The explants are
drawn by the project's own scan generator (white noise along the normal): a check of the propagation of
that noise, not of a real scanner's. The retrieval takes the intercondylar plateau as unworn; the run
prints how deep the dimple reaches into it (at the default width, 3.5 mm, 0.01 um; at 5 mm, 1.2 um, which
tilts the plateau's fit and biases the volume by -5 %: the figures are in warpwear/diagnose/retrieval.py).

    python studies/retrieval_uncertainty.py [--explants 30] [--seed 1000] [--width 3.5] [--spikes 0]
        [--reference-fit robust|least-squares|trimmed] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def main(argv: list[str] | None = None) -> dict:
    from warpwear.diagnose.measurements import InlayGrid
    from warpwear.diagnose.retrieval import plateau_nodes, retrieval
    from warpwear.diagnose.synthetic import explant_scan
    from warpwear.diagnose.trials import trial_config

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--explants", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1000, help="explant k is drawn with seed + k")
    ap.add_argument("--depth", type=float, default=0.12, help="dimple depth [mm]")
    ap.add_argument("--noise", type=float, default=0.02, help="scanner noise [mm]")
    ap.add_argument("--width", type=float, default=3.5, help="dimple width (standard deviation) [mm]")
    ap.add_argument("--spikes", type=int, default=0, help="plateau points raised 0.3 mm (a scan artefact)")
    ap.add_argument("--reference-fit", default="robust", help="robust, least-squares or trimmed")
    ap.add_argument("--smoke", action="store_true", help="three explants")
    args = ap.parse_args(argv)
    n = 3 if args.smoke else args.explants
    cfg = trial_config()
    grid = InlayGrid.of(cfg)
    rows = []
    t0 = time.perf_counter()
    for k in range(n):
        rng = np.random.default_rng(args.seed + k)
        scan, dev = explant_scan(
            grid, rng, depth_mm=args.depth, noise_mm=args.noise, width_mm=args.width, spikes=args.spikes
        )
        r = retrieval(scan, cfg, reference_fit=args.reference_fit)
        ok = np.isfinite(r.deviation_mm)
        err = r.volume_mm3 - float(np.sum(grid.areas[ok] * dev[ok]))
        rows.append((err, r.volume_std_mm3, r.noise_std_mm3, r.alignment_std_mm3))
        print(
            f"explant {k}: error {err:+.3f} mm^3, stated {r.volume_std_mm3:.3f} (noise {r.noise_std_mm3:.3f}, "
            f"alignment {r.alignment_std_mm3:.3f}), z {err / r.volume_std_mm3:+.2f}",
            flush=True,
        )
    a = np.array(rows)
    z = a[:, 0] / a[:, 1]
    plateau = plateau_nodes(grid)
    out = {
        "explants": n,
        # the retrieval assumes an unworn reference: how far the dimple's tail reaches into it
        "dimple_on_the_plateau_max_um": float(1e3 * dev[plateau].max()),
        "seconds": time.perf_counter() - t0,
        "mean_error_mm3": float(a[:, 0].mean()),
        "rms_error_mm3": float(np.sqrt(np.mean(a[:, 0] ** 2))),
        "mean_stated_std_mm3": float(a[:, 1].mean()),
        "rms_z": float(np.sqrt(np.mean(z**2))),
        "std_z": float(z.std(ddof=1)) if n > 1 else math.nan,
        "within_1_sigma": float(np.mean(np.abs(z) < 1.0)),
        "within_2_sigma": float(np.mean(np.abs(z) < 2.0)),
    }
    print(
        f"{n} explants: RMS error {out['rms_error_mm3']:.3f} mm^3 (mean {out['mean_error_mm3']:+.3f}) against a "
        f"stated {out['mean_stated_std_mm3']:.3f}; RMS z {out['rms_z']:.2f}; within 1 sigma "
        f"{100 * out['within_1_sigma']:.0f} %, within 2 sigma {100 * out['within_2_sigma']:.0f} %; the dimple "
        f"reaches {out['dimple_on_the_plateau_max_um']:.2f} um into the plateau"
    )
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
