"""Running the runs of a study: in this process (batched on one device) or on a Dask cluster, one
checkpoint file per finished run, failed runs recorded with their error.

A run is the wear prediction (:func:`warpwear.run_wear`) of the base configuration with the run's values
set. Its row of the study table holds the values, the summary figures named in ``[study] outputs``,
``status`` (``ok`` or ``failed``), ``error`` (the one-line message of a failed run) and ``seconds``.

A task of ``[runner] batch`` runs (one by default) runs them batched on its device
(:func:`warpwear_runs`, :func:`warpwear.batch.run_batch`: one solve and one field launch per wear step
for all of them; the same rows as one by one). Each finished task is written at once, atomically, to
``<checkpoint>/runs_<first index>.json``; a study started again with ``resume`` runs only the indices
that are in no file yet, so a killed study (or a lost worker) costs no finished task. On Dask a task
whose worker dies is given to another worker by the scheduler.

Units: those of the summary (mm, mm^3, MPa, cycles, s).
"""

from __future__ import annotations

import json
import logging
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

_log = logging.getLogger("warpwear.study")

__all__ = ["evaluate_runs", "warpwear_run", "warpwear_runs", "run_all", "completed_runs"]


def _peak_pressure(result) -> float:
    return float(max((h.peak_pressure_MPa for h in result.state.history), default=0.0))


def _ok_row(result, outputs: tuple[str, ...]) -> dict:
    """The row of a finished run: its summary figures named in ``outputs``."""
    row: dict = {"status": "ok", "error": ""}
    summary = result.summary()
    summary.setdefault("peak_pressure_MPa", _peak_pressure(result))
    for name in outputs:
        v = summary.get(name, np.nan)
        row[name] = float(v) if isinstance(v, (int, float, np.floating, np.integer)) else np.nan
    return row


def _failed_row(exc: BaseException, outputs: tuple[str, ...], tb: bool = True) -> dict:
    """The row of a run that stopped on ``exc``: NaN outputs, the error's class and first line."""
    row: dict = {name: np.nan for name in outputs}
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    row.update(status="failed", error=f"{type(exc).__name__}: {first}")
    if tb and not hasattr(exc, "increment") and not type(exc).__module__.startswith("warpwear"):
        row["traceback"] = traceback.format_exc(limit=5)
    return row


def warpwear_run(values: dict, base: dict, outputs: tuple[str, ...], device: str) -> dict:
    """One run of the study: the base configuration (as a dict) with ``values`` set, run to its
    ``[run] cycles``; the row of outputs. Never raises: a failure is the row's ``status`` and ``error``."""
    from ..config import Config
    from ..jobs.wear import run_wear
    from .spec import config_with

    t0 = time.perf_counter()
    try:
        cfg = config_with(Config.from_dict(base), values, where="study run")
        row = _ok_row(run_wear(cfg, device=device), outputs)
    except Exception as exc:  # a failed run is a result of the study, not the end of it
        row = _failed_row(exc, outputs)
    row["seconds"] = time.perf_counter() - t0
    return row


def warpwear_runs(chunk: list[dict], base: dict, outputs: tuple[str, ...], device: str) -> list[dict]:
    """The runs of ``chunk`` (values of each) batched on one device (:func:`warpwear.batch.run_batch`: the
    same rows as :func:`warpwear_run` run by run, to rounding); ``seconds`` of a row is the batch's time
    shared equally among its runs. Never raises: a run whose values, build or solve fail is a failed row
    and the others go on."""
    from ..batch import run_batch
    from ..config import Config
    from .spec import config_with

    t0 = time.perf_counter()
    rows: list = [None] * len(chunk)
    configs, where = [], []
    for j, values in enumerate(chunk):
        try:
            configs.append(config_with(Config.from_dict(base), values, where="study run"))
            where.append(j)
        except Exception as exc:
            rows[j] = _failed_row(exc, outputs)
    failures: list = []
    try:
        results = run_batch(configs, device=device, failures=failures) if configs else []
    except Exception as exc:  # not a run's own failure (e.g. the device): each run alone says which one fails
        _log.warning("the batched runs stopped (%s: %s); running them one by one", type(exc).__name__, exc)
        results = None
    if results is None:
        for j in where:
            rows[j] = warpwear_run(chunk[j], base, outputs, device)
        return rows
    errors = {f.index: f.error for f in failures}
    for n, (j, res) in enumerate(zip(where, results, strict=True)):
        rows[j] = _ok_row(res, outputs) if res is not None else _failed_row(errors[n], outputs, tb=False)
    share = (time.perf_counter() - t0) / max(len(where), 1)
    for j in where:
        rows[j]["seconds"] = share
    return rows


def evaluate_runs(evaluate: Callable, chunk: list[tuple[int, dict]], *args) -> list[tuple[int, dict]]:
    """Evaluate a chunk of runs (index, values) with ``evaluate(values, *args)`` (one task of a runner).
    The warpwear run itself (:func:`warpwear_run`) is evaluated batched on the task's device
    (:func:`warpwear_runs`) where the chunk has more than one run."""
    if evaluate is warpwear_run and len(chunk) > 1:
        return list(zip((i for i, _ in chunk), warpwear_runs([v for _, v in chunk], *args), strict=True))
    return [(i, evaluate(values, *args)) for i, values in chunk]


def completed_runs(folder: Path) -> dict[int, dict]:
    """The rows of the runs finished so far (index -> row), read from the checkpoint folder."""
    out: dict[int, dict] = {}
    if not folder.is_dir():
        return out
    for f in sorted(folder.glob("runs_*.json")):
        try:
            for entry in json.loads(f.read_text(encoding="utf-8")):
                out[int(entry["index"])] = entry["row"]
        except (ValueError, KeyError, TypeError, OSError):
            f.unlink(missing_ok=True)  # a torn or foreign file: those runs are run again
    return out


def _save(folder: Path, results: list[tuple[int, dict]], values_of: dict) -> None:
    from ..io import write_json

    entries = [{"index": i, "values": values_of[i], "row": row} for i, row in results]
    write_json(folder / f"runs_{results[0][0]:07d}.json", entries)


def _chunks(todo: list[tuple[int, dict]], size: int) -> Iterable[list[tuple[int, dict]]]:
    for k in range(0, len(todo), size):
        yield todo[k : k + size]


def run_all(
    todo: list[tuple[int, dict]],
    evaluate: Callable,
    args: tuple,
    *,
    runner,
    checkpoint: Path,
    progress: bool = False,
) -> dict[int, dict]:
    """Run every (index, values) of ``todo``, saving each finished run in ``checkpoint``; returns the rows."""
    from tqdm import tqdm

    checkpoint.mkdir(parents=True, exist_ok=True)
    rows: dict[int, dict] = {}
    bar = tqdm(total=len(todo), unit="run", desc="study", disable=not progress)
    values_of = dict(todo)

    def done(results):
        if not results:
            return
        _save(checkpoint, results, values_of)
        rows.update(results)
        bar.update(len(results))
        bar.set_postfix(failed=sum(r["status"] != "ok" for r in rows.values()))

    try:
        if runner.kind == "local":
            for chunk in _chunks(todo, runner.batch):
                done(evaluate_runs(evaluate, chunk, *args))
        else:
            _run_dask(todo, evaluate, args, runner, done)
    finally:
        bar.close()
    return rows


def _run_dask(todo, evaluate, args, runner, done) -> None:
    try:
        from distributed import Client, as_completed

        from .dask_plugin import CpuThreads
    except ImportError as exc:  # pragma: no cover - the study extra is not installed
        from ..errors import ConfigError

        raise ConfigError(
            '[runner] kind = "dask" needs the distributed package: pip install "warpwear[study]"'
        ) from exc
    cluster = None
    if runner.scheduler:
        client = Client(runner.scheduler)
    else:
        cluster = _local_cluster(runner)
        client = Client(cluster)
        # each of the cluster's processes splits a CPU launch over its own threads only, not every core,
        # a worker started again after a crash too
        client.register_plugin(CpuThreads(runner.threads_per_worker))
    try:
        futures = [
            client.submit(evaluate_runs, evaluate, chunk, *args, pure=False)
            for chunk in _chunks(todo, runner.batch)
        ]
        for fut in as_completed(futures):
            done(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _local_cluster(runner):
    """A LocalCluster for the study: one worker per GPU with dask-cuda where the device is CUDA and it is
    installed, else ``workers`` single-threaded worker processes."""
    if str(runner.device).startswith("cuda"):
        try:
            from dask_cuda import LocalCUDACluster

            return LocalCUDACluster(threads_per_worker=runner.threads_per_worker)
        except ImportError:
            pass
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=runner.workers,
        threads_per_worker=runner.threads_per_worker,
        processes=True,
        dashboard_address=None,
    )
