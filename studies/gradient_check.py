"""Gradient check: the JAX gradient of a cycle's wear volume against central finite differences at two
steps, for every parameter class, under a chosen wear law.

    python studies/gradient_check.py [--law cs-cp|archard|contact-area] [--smoke] [--dead-zones none|iso]
                                     [--model ef|fe] [--inlay-mm H] [--increments K]
                                     [--step-factor S] [--tolerance-factor T] [--only PATH ...]

Prints, per parameter, the gradient, the central differences at h and h/4, their relative differences
to the gradient and the normalised sensitivity dW/dp * p / W. Where the two differences disagree with
each other the wear is not smooth at the scale of h (see tests/test_diff.py for the known cases:
cross-shear under k(CS, CP) for the ML position and friction; the IE torque inside the dead zone; and
tests/test_fe_gradient.py for the finite-element inlay, ``--model fe``, whose forces bend sharply as a node
enters contact, so that its weak sensitivities need small steps, ``--step-factor 0.01``, and a tight
solver, ``--tolerance-factor 0.001``). Every difference starts from the solution at the base point.
Units: mm, N, MPa, deg; volume in mm^3 per cycle.
"""

from __future__ import annotations

import argparse
import dataclasses

CASES = [
    (("offset", "flexion_deg"), 0.1),
    (("offset", "axial_force_N"), 20.0),
    (("offset", "ap"), 5.0),
    (("offset", "ie"), 0.3),
    (("scale", "flexion_deg"), 0.01),
    (("scale", "axial_force_N"), 0.01),
    (("scale", "ap"), 0.02),
    (("scale", "ie"), 0.02),
    (("phase_pct", "flexion_deg"), 0.2),
    (("phase_pct", "ap"), 0.2),
    (("phase_pct", "ie"), 0.2),
    (("position", "ml_mm"), 0.1),
    (("position", "ap_mm"), 0.1),
    (("position", "ie_deg"), 0.2),
    (("position", "slope_deg"), 0.2),
    (("model", "friction"), 0.004),
    (("model", "modulus_MPa"), 10.0),
    (("model", "wear_scale"), 0.01),
]


def _arguments(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="cs-cp", choices=["cs-cp", "archard", "contact-area"])
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="coarse mesh, 40 increments, four parameters smooth at that mesh (flexion and axial scale, flexion phase, wear scale; on the 1.5 mm mesh the position leaves move by 3-15 %% between steps of 0.1 to 0.0125 mm/deg)",
    )
    ap.add_argument(
        "--dead-zones",
        default="none",
        choices=["none", "iso"],
        help="the ISO 14243-1 restraint's free zones: none (springs act from the reference position on; "
        "default, where finite differences converge) or iso (+-2.5 mm, +-6 deg)",
    )
    ap.add_argument("--model", default="ef", choices=["ef", "fe"], help="[contact] model")
    ap.add_argument("--inlay-mm", type=float, default=None, help="inlay mesh resolution [mm]")
    ap.add_argument("--increments", type=int, default=None, help="increments per cycle")
    ap.add_argument("--step-factor", type=float, default=1.0, help="multiplies every step h")
    ap.add_argument(
        "--tolerance-factor", type=float, default=1.0, help="multiplies the solver's force and moment tolerances"
    )
    ap.add_argument("--only", nargs="*", default=None, help="parameters to check (group/name)")
    return ap.parse_args(argv)


def _config(args):
    from warpwear.jobs.sensitivity import study_config

    cfg = study_config(smoke=args.smoke, dead_zones=args.dead_zones == "iso")
    cfg = cfg.replace(
        wear=dataclasses.replace(cfg.wear, law=args.law), contact=cfg.contact.replace(model=args.model)
    )
    if args.inlay_mm:
        cfg = cfg.replace(implant=dataclasses.replace(cfg.implant, inlay_resolution_mm=args.inlay_mm))
    if args.increments:
        cfg = cfg.replace(loading=dataclasses.replace(cfg.loading, increments=args.increments))
    sp, t = cfg.solver, args.tolerance_factor
    return cfg.replace(
        solver=dataclasses.replace(sp, tol_force_N=sp.tol_force_N * t, tol_moment_Nmm=sp.tol_moment_Nmm * t)
    )


def _cases(args):
    smoke = {"scale/flexion_deg", "scale/axial_force_N", "phase_pct/flexion_deg", "model/wear_scale"}
    if args.only:
        return [c for c in CASES if "/".join(c[0]) in args.only]
    return [c for c in CASES if "/".join(c[0]) in smoke] if args.smoke else CASES


def main(argv=None) -> list[dict]:
    args = _arguments(argv)
    import jax

    from warpwear.diff import CycleProblem

    prob = CycleProblem(_config(args))
    theta = prob.default_parameters()
    value, grad = jax.value_and_grad(lambda t: prob.cycle(t)["volume_mm3"])(theta)
    value = float(value)
    base = prob.warm_start.copy()

    def f(t):
        prob.warm_start = base.copy()  # every difference from the base point's solution
        return prob.cycle(t)["volume_mm3"]

    print(f"law {args.law}, model {args.model}: wear of a cycle {value:.6e} mm^3")

    def moved(path, x):
        t = jax.tree_util.tree_map(lambda a: a, theta)
        t[path[0]][path[1]] = x
        return t

    rows = []
    for path, h0 in _cases(args):
        if path[1] not in theta[path[0]]:
            continue
        h = h0 * args.step_factor
        x0 = theta[path[0]][path[1]]
        ad = float(grad[path[0]][path[1]])
        fds = [(float(f(moved(path, x0 + s))) - float(f(moved(path, x0 - s)))) / (2 * s) for s in (h, h / 4)]
        rel = [abs(ad - d) / abs(d) if d else float("inf") for d in fds]
        el = ad * (float(x0) if float(x0) else 1.0) / value
        keys = ("gradient", "fd_h", "fd_h4", "rel_h", "rel_h4", "normalised")
        rows.append({"parameter": "/".join(path), "h": h} | dict(zip(keys, (ad, *fds, *rel, el), strict=True)))
        print(
            f"{path[0]:10s} {path[1]:14s} grad {ad: .4e}  fd(h={h:g}) {fds[0]: .4e} ({rel[0]:.3f})  "
            f"fd(h/4) {fds[1]: .4e} ({rel[1]:.3f})  dW/dp p/W {el: .3g}",
            flush=True,
        )
    return rows


if __name__ == "__main__":
    main()
