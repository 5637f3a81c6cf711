"""Case-by-case agreement of two runs of the identification study (another device, another install).

Pairs the case files of two ``studies/diagnose_identification.py`` output folders by name and prints,
per case, whether the seeds, verdicts and named causes are the same and the largest relative difference
of the fitted values; then the summary and the exit status 1 where a verdict or a named cause differs or
a fitted value is further apart than ``--rtol``.

    python studies/compare_identification.py docs/identification docs/identification-h100 [--rtol 1e-4]

``docs/identification-h100/``: the first shard (``--shard 0/30``) run on an H100 (2026-12-17).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def compare(a: Path, b: Path, rtol: float = 1e-4) -> dict:
    """Rows (case, same seed, same verdict, same named causes, largest relative difference of the fitted
    values) of the cases both folders hold, and whether they all agree within ``rtol``."""
    rows = []
    for fb in sorted(Path(b).glob("*.json")):
        fa = Path(a) / fb.name
        if not fa.exists():
            continue
        ra, rb = json.loads(fa.read_text()), json.loads(fb.read_text())
        xa, xb = ra.get("fitted") or {}, rb.get("fitted") or {}
        diffs = [abs(xb[k] - xa[k]) / max(abs(xa[k]), 1e-12) for k in xa if k in xb]
        rows.append(
            {
                "case": fb.stem,
                "seed": ra["seed"] == rb["seed"],
                "verdict": ra["verdict"] == rb["verdict"],
                "named": ra["named_causes"] == rb["named_causes"],
                "fitted_rel": max(diffs, default=0.0),
                "same_parameters": set(xa) == set(xb),
            }
        )
    ok = all(r["seed"] and r["verdict"] and r["named"] and r["same_parameters"] for r in rows)
    ok = ok and all(r["fitted_rel"] <= rtol for r in rows)
    return {"rows": rows, "agree": ok and bool(rows)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-4, help="largest relative difference of a fitted value")
    args = ap.parse_args(argv)
    out = compare(args.a, args.b, args.rtol)
    for r in out["rows"]:
        flags = " ".join(k for k in ("seed", "verdict", "named") if not r[k]) or "same seed, verdict, named"
        print(f"{r['case']:28s} {flags:28s} fitted values within {r['fitted_rel']:.1e}")
    n = len(out["rows"])
    print(f"{n} cases in both; {'all agree' if out['agree'] else 'they DIFFER'} (rtol {args.rtol:g})")
    return out


if __name__ == "__main__":
    raise SystemExit(0 if main()["agree"] else 1)
