"""Identification rates of ``warpwear diagnose`` on data it did not make.

Synthetic bench tests of the built-in implant under ISO 14243-1 force control, each with one effect hidden
(every cause of the registry at a realistic magnitude drawn per case, noise only, effects outside the
registry, measured bench motion), made by a finer model than the diagnosis fits with (inlay 1.2 mm, femur
0.67 mm, 100 increments against 1.8 mm, 1.0 mm, 50: ``trials.study_generator``) with the bench noise model,
and diagnosed blind with the whole registry.

    python studies/diagnose_identification.py [--cases N] [--null N] [--outside N] [--seed S]
                                              [--out DIR] [--smoke] [--effects ...] [--device cpu]
                                              [--jobs J] [--node-read] [--shard I/N] [--reverse]

Resumable: every case is written to ``DIR/<effect>-<case>.json`` as soon as it is diagnosed (whole or not
at all) and skipped when the study is run again; the table is made from every file in ``DIR``. Prints per
effect: the cases, the rate the diagnosis names what was hidden (nothing, for noise only and effects
outside the registry), the rate it also recovers the magnitude within 20 % of the effect, and the rate of
a gain on the held-out measures; then the goals of issue 14 (in-registry named >= 95 %, magnitude within
20 %, noise only "no significant discrepancy" >= 95 %, outside the registry never named).
The cases run case-major (case 0 of every effect, then case 1, ...), so that a study stopped early
has about as many cases of each effect. ``--jobs J`` diagnoses J cases at once in processes of their
own (each with its model cache, its causes fitted one at a time, BLAS and XLA held to one thread): the
verdicts are those of the serial study, as every case depends on its seed only. ``--shard I/N`` takes
every N-th case of the whole case-major list, starting at the I-th (0 <= I < N), so that N machines can
share a study; their folders, merged, make the table of the whole. Without fixed shards: ``--reverse`` runs
the list from its end, and a case whose file has appeared in ``DIR`` since the start (copied there from
the other machine) is skipped, so that two machines working from the two ends meet in the middle.
--smoke: one case of three effects. Units: as warpwear.diagnose.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def _effects(args):
    from warpwear.diagnose.synthetic import BENCH_MOTION, OUT_OF_REGISTRY
    from warpwear.diagnose.trials import hideable_causes

    if args.smoke:
        return [("wear-factor", 1), (None, 1), ("third-body", 1)]
    if args.effects:
        return [(None if e == "none" else e, args.cases) for e in args.effects]
    outside = [(e, max(1, -(-args.outside // len(OUT_OF_REGISTRY)))) for e in OUT_OF_REGISTRY]
    return [(c, args.cases) for c in hideable_causes()] + [(BENCH_MOTION, args.cases), (None, args.null)] + outside


def _row_json(r: dict) -> dict:
    keep = ("effect", "seed", "truth", "verdict", "named", "named_causes", "expected", "fitted", "std")
    out = {k: r.get(k) for k in keep}
    out |= {k: r[k] for k in ("identified", "recovered", "held_out_gain", "seconds")}
    return out


def _run_case(effect, seed, folder: Path, cache, generator, config, options=None) -> dict:
    from warpwear.diagnose.trials import run_trial

    try:
        r = run_trial(
            effect, seed, config=config, generator=generator, cache=cache, noise="bench", options=options
        )
        cpu = r["diagnosis"].seconds.get("cpu", float("nan"))
        row = _row_json(r) | {"cpu_s": cpu}
    except Exception as err:  # noqa: BLE001 (a failed case is a result of the study, not its end)
        row = {"effect": effect, "seed": seed, "truth": {}, "named_causes": [], "verdict": f"error: {err!r}"}
        row |= {"identified": False, "recovered": False, "held_out_gain": False, "seconds": float("nan")}
    return row


def _shard(text: str | None) -> tuple[int, int]:
    """``"I/N"`` -> (I, N), checked; None -> (0, 1), the whole study."""
    if text is None:
        return 0, 1
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise SystemExit(f"--shard {text!r}: expected I/N with integers, e.g. 0/3") from None
    if not 0 <= i < n:
        raise SystemExit(f"--shard {text!r}: I must be in 0 .. N-1")
    return i, n


def _todo(args) -> list[tuple]:
    """(effect, tag, case, seed) of every case of this shard not yet in ``args.out``, case-major."""
    effects = _effects(args)
    first, step = _shard(args.shard)
    todo, k = [], 0
    for c in range(max((n for _, n in effects), default=0)):
        for i, (effect, cases) in enumerate(effects):
            if c >= cases:
                continue
            tag = "none" if effect is None else effect
            if k % step == first and not (args.out / f"{tag}-{c:03d}.json").is_file():
                todo.append((effect, tag, c, args.seed + 1000 * i + c))
            k += 1
    return todo


class _Worker:
    """The models of one process of the study (a cache, the generator, the trial configuration)."""

    state: dict = {}

    @classmethod
    def start(cls, device, workers: int, scan_read: bool = True) -> None:
        from warpwear.diagnose.cache import ModelCache
        from warpwear.diagnose.model import DiagnoseOptions
        from warpwear.diagnose.trials import study_generator, trial_config

        cfg = trial_config()
        if device:
            cfg = cfg.replace(device=device)
        cls.state = {
            "cfg": cfg,
            "generator": study_generator(cfg),
            "cache": ModelCache(3),
            "options": DiagnoseOptions(workers=workers, scan_read=scan_read),
        }

    @classmethod
    def case(cls, effect, tag, c, seed, out: Path) -> None:
        from warpwear.io.files import write_json

        st = cls.state
        if (out / f"{tag}-{c:03d}.json").is_file():  # diagnosed meanwhile by a machine sharing the study
            return
        row = _run_case(effect, seed, out, st["cache"], st["generator"], st["cfg"], st["options"])
        write_json(out / f"{tag}-{c:03d}.json", row)
        print(
            f"{tag:20s} case {c}: named {row['named_causes']} verdict {row['verdict']} truth "
            f"{row['truth'].get('parameters')} fitted {row.get('fitted')} ({row['seconds']:.0f} s)",
            flush=True,
        )


def _one_thread() -> None:
    import os

    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[k] = "1"
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()


def _init(device, scan_read: bool) -> None:
    from warpwear.diagnose.scans.io import set_query_workers
    from warpwear.warp_runtime import set_cpu_threads

    _one_thread()
    set_query_workers(1)  # J processes share the cores (the scans' queries would each take them all)
    set_cpu_threads(1)  # and so would a split CPU launch
    _Worker.start(device, 1, scan_read)


def _parallel(todo: list, args) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    init = (args.device, args.scan_read)
    with ProcessPoolExecutor(args.jobs, mp_context=ctx, initializer=_init, initargs=init) as pool:
        futures = [pool.submit(_Worker.case, *item, args.out) for item in todo]
        for f in as_completed(futures):
            f.result()


def _table(out: Path) -> dict:
    from warpwear.diagnose.synthetic import BENCH_MOTION, OUT_OF_REGISTRY

    table: dict = {}
    for f in sorted(out.glob("*.json")):
        r = json.loads(f.read_text())
        table.setdefault(str(r["effect"]), []).append(r)
    print(f"\n{'effect':20s} {'cases':>5s} {'named':>7s} {'within 20%':>10s} {'held-out gain':>14s} {'cpu s':>6s}")
    goals = {"in registry": [], "magnitude": [], "null": [], "outside": []}
    for e, rows in table.items():
        n = len(rows)
        ident = sum(r["identified"] for r in rows) / n
        rec = sum(r["recovered"] for r in rows) / n
        gain = sum(r["held_out_gain"] for r in rows) / n
        cpu = sum(r.get("cpu_s", 0.0) for r in rows) / n
        print(f"{e:20s} {n:5d} {ident:7.0%} {rec:10.0%} {gain:14.0%} {cpu:6.0f}")
        if e == "None":
            goals["null"] += [r["verdict"] == "no significant discrepancy" for r in rows]
        elif e in OUT_OF_REGISTRY:
            goals["outside"] += [not r["named_causes"] for r in rows]
        else:
            goals["in registry"] += [r["identified"] for r in rows]
            if e != BENCH_MOTION:
                goals["magnitude"] += [r["recovered"] for r in rows]
    print()
    for name, want in (
        ("in registry", "named >= 95 %"),
        ("magnitude", "within 20 %"),
        ("null", "no significant discrepancy >= 95 %"),
        ("outside", "never named"),
    ):
        v = goals[name]
        rate = f"{sum(v) / len(v):.0%} of {len(v)}" if v else "no cases"
        print(f"{name:12s} {rate:>12s}   (goal: {want})")
    return table


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20, help="cases per effect in the registry")
    ap.add_argument("--null", type=int, default=5, help="noise-only cases")
    ap.add_argument("--outside", type=int, default=6, help="cases of effects outside the registry (in all)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", type=Path, default=Path("results/diagnose_identification"))
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument(
        "--effects", nargs="*", default=None, help="effects to try (cause names, none, third-body ...)"
    )
    ap.add_argument("--device", default=None, help="cpu or cuda:0")
    ap.add_argument("--jobs", type=int, default=1, help="cases diagnosed at once, each in a process of its own")
    ap.add_argument(
        "--node-read",
        dest="scan_read",
        action="store_false",
        help="compare the maps node by node instead of as the scan chain reads them (DiagnoseOptions.scan_read)",
    )
    ap.add_argument("--shard", default=None, help="I/N: every N-th case from the I-th (machines sharing a study)")
    ap.add_argument(
        "--reverse",
        action="store_true",
        help="from the end of the list (two machines sharing a study from its ends)",
    )
    args = ap.parse_args(argv)

    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    todo = _todo(args)[:: -1 if args.reverse else 1]
    if args.jobs > 1:
        _parallel(todo, args)
    else:
        _Worker.start(args.device, 2, args.scan_read)
        for item in todo:
            _Worker.case(*item, args.out)
    table = _table(args.out)
    print(f"({time.perf_counter() - t0:.0f} s)")
    return table


if __name__ == "__main__":
    main()
