"""Elastic-foundation sphere on a flat layer: errors of force and contact radius against the closed form.

Prints, per node spacing, the force and contact radius of the Warp contact kernels and their relative
errors against the closed-form solution (warpwear.validation.sphere), and the observed order of
convergence fitted over the spacings (theory: 2).

    python studies/sphere_validation.py [--law nonlinear] [--smoke]
"""

from __future__ import annotations

import argparse

import numpy as np

from warpwear.validation import sphere


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="linear", choices=["linear", "nonlinear"])
    ap.add_argument("--radius", type=float, default=20.0, help="sphere radius [mm]")
    ap.add_argument("--penetration", type=float, default=0.1, help="penetration [mm]")
    ap.add_argument("--thickness", type=float, default=8.0, help="layer thickness [mm]")
    ap.add_argument("--smoke", action="store_true", help="three coarse spacings")
    args = ap.parse_args(argv)
    spacings = np.array([0.8, 0.4, 0.2] if args.smoke else [0.8, 0.4, 0.2, 0.1, 0.05])
    femur = sphere.sphere_femur(args.radius, 6)
    rows = [
        sphere.evaluate(
            h,
            radius_mm=args.radius,
            penetration_mm=args.penetration,
            thickness_mm=args.thickness,
            law=args.law,
            femur=femur,
        )
        for h in spacings
    ]
    print(
        f"sphere R={args.radius} mm, penetration {args.penetration} mm, layer {args.thickness} mm, {args.law} law"
    )
    print(f"  exact force {rows[0].force_exact_N:.4f} N, exact contact radius {rows[0].radius_exact_mm:.5f} mm")
    print(f"{'spacing mm':>10} {'force N':>10} {'error':>9} {'radius mm':>10} {'error':>9}")
    for r in rows:
        print(
            f"{r.spacing_mm:10.3f} {r.force_N:10.4f} {100 * r.force_error:8.4f}% {r.radius_mm:10.5f} "
            f"{100 * r.radius_error:8.4f}%"
        )
    fe = np.array([r.force_error for r in rows])
    re = np.array([r.radius_error for r in rows])
    order_f = float(np.polyfit(np.log(spacings), np.log(fe), 1)[0])
    order_r = float(np.polyfit(np.log(spacings), np.log(re), 1)[0])
    print(f"observed order: force {order_f:.2f}, radius {order_r:.2f} (theory 2)")
    return {
        "spacing_mm": spacings.tolist(),
        "force_error": fe.tolist(),
        "radius_error": re.tolist(),
        "order_force": order_f,
        "order_radius": order_r,
    }


if __name__ == "__main__":
    main()
