"""Identification rates of ``warpwear diagnose``: synthetic bench tests of the built-in implant under
ISO 14243-1 force control, each with one effect hidden (every cause of the registry, plus noise only and
an effect outside the registry), diagnosed blind.

    python studies/diagnose_identification.py [--cases N] [--seed S] [--smoke]

Prints, per effect: the rate at which the diagnosis names it (noise only and the out-of-registry effect:
the rate at which it names nothing), the rate at which it also recovers the hidden magnitude within 25 %
of the effect (or 3 standard uncertainties), and the rate of a gain on the held-out measures.
--smoke: one case of three effects. Units: as warpwear.diagnose.
"""

from __future__ import annotations

import argparse
import json
import time


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=3, help="cases per effect")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--effects", nargs="*", default=None, help="effects to try (cause names, none, third-body)")
    args = ap.parse_args(argv)

    from warpwear.diagnose.causes import CAUSES
    from warpwear.diagnose.synthetic import OUT_OF_REGISTRY
    from warpwear.diagnose.trials import run_trial

    effects = [None if e.lower() == "none" else e for e in args.effects] if args.effects else None
    effects = effects or [*CAUSES, None, *OUT_OF_REGISTRY]
    cases = args.cases
    if args.smoke:
        effects, cases = ["wear-factor", None, "third-body"], 1
    table = {}
    t0 = time.perf_counter()
    for i, effect in enumerate(effects):
        rows = []
        for c in range(cases):
            try:
                r = run_trial(effect, args.seed + 1000 * i + c)
                r.pop("diagnosis")
            except Exception as err:  # noqa: BLE001 (a failed case is a result of the study, not its end)
                import traceback

                traceback.print_exc()
                r = {
                    "effect": effect,
                    "truth": {},
                    "named": None,
                    "verdict": f"error: {type(err).__name__}",
                    "identified": False,
                    "recovered": False,
                    "held_out_gain": False,
                    "seconds": float("nan"),
                }
            rows.append(r)
            print(
                f"{str(effect):18s} case {c}: named {str(r['named']):18s} verdict {r['verdict']:30s} "
                f"truth {r['truth'].get('parameters')} fitted {r.get('fitted')} "
                f"held-out gain {r['held_out_gain']} ({r['seconds']:.0f} s)",
                flush=True,
            )
        table[str(effect)] = {
            "cases": len(rows),
            "identified": sum(r["identified"] for r in rows) / len(rows),
            "recovered": sum(r["recovered"] for r in rows) / len(rows),
            "held_out_gain": sum(r["held_out_gain"] for r in rows) / len(rows),
            "rows": rows,
        }
    print(f"\n{'effect':18s} {'cases':>5s} {'identified':>10s} {'magnitude':>10s} {'held-out gain':>14s}")
    for e, t in table.items():
        print(f"{e:18s} {t['cases']:5d} {t['identified']:10.0%} {t['recovered']:10.0%} {t['held_out_gain']:14.0%}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    print(json.dumps({e: {k: v for k, v in t.items() if k != "rows"} for e, t in table.items()}))
    return table


if __name__ == "__main__":
    main()
