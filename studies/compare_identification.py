"""Case-by-case agreement of two runs of the identification study (another device, another install).

Pairs the case files of two ``studies/diagnose_identification.py`` output folders by name and prints,
per case, whether the seeds, verdicts and named causes are the same and the largest relative difference
of the fitted values; then the summary and the exit status 1 where a verdict or a named cause differs or
a fitted value is further apart than ``--rtol``.

    python studies/compare_identification.py docs/identification docs/identification-h100 [--rtol 1e-4]
                                             [--table]

``--table``: a Markdown table of the cases both hold, per effect: how many, and in each run how many named
what was hidden (nothing, for noise only and effects outside the registry) and how many also recovered
the magnitude within 20 %.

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


def effect_table(a: Path, b: Path) -> list[dict]:
    """Per effect, over the cases both folders hold: the cases, and per run (``a``, ``b``) those whose
    hidden effect was identified and those whose magnitude was also recovered within 20 %."""
    table: dict[str, dict] = {}
    for fb in sorted(Path(b).glob("*.json")):
        fa = Path(a) / fb.name
        if not fa.exists():
            continue
        ra, rb = json.loads(fa.read_text()), json.loads(fb.read_text())
        row = table.setdefault(str(rb["effect"]), {"effect": str(rb["effect"]), "cases": 0})
        row["cases"] += 1
        for tag, r in (("a", ra), ("b", rb)):
            row[f"identified_{tag}"] = row.get(f"identified_{tag}", 0) + bool(r["identified"])
            row[f"recovered_{tag}"] = row.get(f"recovered_{tag}", 0) + bool(r["recovered"])
    return list(table.values())


def print_table(rows: list[dict], a: Path, b: Path) -> None:
    print(
        f"| effect | cases | named: {a.name} | named: {b.name} | within 20 %: {a.name} | within 20 %: {b.name} |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['effect']} | {r['cases']} | {r['identified_a']} | {r['identified_b']} | {r['recovered_a']} "
            f"| {r['recovered_b']} |"
        )


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--rtol", type=float, default=1e-4, help="largest relative difference of a fitted value")
    ap.add_argument("--table", action="store_true", help="a Markdown table per effect of the cases both hold")
    args = ap.parse_args(argv)
    out = compare(args.a, args.b, args.rtol)
    if args.table:
        out["table"] = effect_table(args.a, args.b)
        print_table(out["table"], args.a, args.b)
        return out
    for r in out["rows"]:
        flags = " ".join(k for k in ("seed", "verdict", "named") if not r[k]) or "same seed, verdict, named"
        print(f"{r['case']:28s} {flags:28s} fitted values within {r['fitted_rel']:.1e}")
    n = len(out["rows"])
    print(f"{n} cases in both; {'all agree' if out['agree'] else 'they DIFFER'} (rtol {args.rtol:g})")
    return out


if __name__ == "__main__":
    raise SystemExit(0 if main()["agree"] else 1)
