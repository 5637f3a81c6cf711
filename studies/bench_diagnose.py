"""Benchmark of ``warpwear diagnose``: wall time, CPU time, peak memory and the seconds of each stage.

Diagnoses the README's example bundle (``examples/iso14243-1-bench``: the whole registry, ten causes) in
this process as the CLI does, with a progress line per stage, from a cold process cache (the
discretisation modes are measured, not read from disk, unless ``--cached-modes``), and prints the wall
time, the CPU time of the process (every thread: the wall time of an idle machine where other work shares
the cores), the peak resident memory (``getrusage`` ``ru_maxrss``), the seconds of each stage
(``diagnosis.seconds``), the verdict and the fitted values (the same on every device within the
tolerances of the README). Targets of issue 14: 60 s on a 2-core CPU, 10 s on one H100.

``--smoke``: a bundle made here by the coarse trial model itself (no finer generator, so no discretisation
modes to measure) with a raised wear factor, diagnosed with two causes: the whole path in a test's time.

    python studies/bench_diagnose.py [--device cuda:0] [--workers N] [--cached-modes] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "iso14243-1-bench"


def _smoke_bundle(folder: Path, cache) -> tuple[Path, list[str]]:
    import numpy as np

    from warpwear.diagnose.synthetic import make_bundle
    from warpwear.diagnose.trials import trial_config

    path, _ = make_bundle(
        folder / "bundle",
        trial_config(),
        effect="wear-factor",
        parameters=[1.6],
        rng=np.random.default_rng(1),
        cache=cache,
    )
    return path, ["wear-factor", "fluid-uptake"]


def main(argv: list[str] | None = None, *, cache=None) -> dict:
    """Run the benchmark (arguments as the command line's); ``cache``: a
    :class:`~warpwear.diagnose.cache.ModelCache` the smoke bundle is made and diagnosed with (a test's,
    shared with its other diagnoses; default: a cold process, as the figures are measured)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="cpu or cuda:0 (default: the bundle config's)")
    ap.add_argument("--workers", type=int, default=None, help="causes fitted at once (default: the option's)")
    ap.add_argument("--cached-modes", action="store_true", help="read the discretisation modes from disk")
    ap.add_argument("--smoke", action="store_true", help="a coarse bundle made here, two causes")
    args = ap.parse_args(argv)
    import dataclasses

    from warpwear.diagnose import DiagnoseOptions, diagnose
    from warpwear.diagnose.engine import fit_workers

    opts = DiagnoseOptions(cache_modes=args.cached_modes, discretisation=not args.smoke)
    if args.workers:
        opts = dataclasses.replace(opts, workers=args.workers)
    with tempfile.TemporaryDirectory() as tmp:
        bundle, causes = (EXAMPLE, None) if not args.smoke else _smoke_bundle(Path(tmp), cache)
        t0, c0 = time.perf_counter(), time.process_time()
        d = diagnose(bundle, causes=causes, options=opts, device=args.device, progress=print, cache=cache)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out = {
        "bundle": "smoke" if args.smoke else str(EXAMPLE.name),
        "device": args.device or "config",
        "workers": fit_workers(opts, args.device, 1 << 30),  # those used: one on a CUDA device
        "wall_s": wall,
        "cpu_s": cpu,
        "peak_rss_MB": peak_mb,
        "stages_s": {k: round(v, 2) for k, v in d.seconds.items()},
        "verdict": d.verdict,
        "named": list(d.named_causes),
        "fitted": None if d.best is None else d.best.summary()["parameters"],
    }
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
