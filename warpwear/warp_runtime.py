"""One place that initialises Warp for warpwear (quiet start-up, device names) and splits a CPU launch over
the cores (:func:`launch_split`)."""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
import tempfile
import threading

__all__ = ["init_warp", "resolve_device", "launch_split", "cpu_threads", "set_cpu_threads", "cpu_threads_shared"]


@functools.cache
def init_warp() -> None:
    """Import and initialise Warp once, without the banner."""
    import warp as wp

    # warp-lang < 1.20 silences its banner with config.quiet; 1.20 replaced it by a log level. Errors
    # only: on a machine without a GPU Warp warns at every start that it found no CUDA driver, and an
    # unavailable device is reported by resolve_device with the devices there are.
    if hasattr(wp, "LOG_ERROR"):
        wp.config.log_level = wp.LOG_ERROR
    else:
        wp.config.quiet = True
    with _native_stderr_filtered(("Could not find or load the NVIDIA CUDA driver",)):
        wp.init()


@contextlib.contextmanager
def _native_stderr_filtered(expected: tuple[str, ...]):
    """Hold back what native code writes to the stderr file descriptor and pass on every line but the
    ``expected`` ones (Warp's native library prints its missing-CUDA-driver notice with fprintf, which no
    Python setting silences)."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (a notebook, a captured stream)
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
    kept = [line for line in text.splitlines(keepends=True) if not any(e in line for e in expected)]
    if kept:
        sys.stderr.write("".join(kept))


def resolve_device(device: str | None) -> str:
    """Normalise a device name (``cpu``, ``cuda``, ``cuda:0``); ``None`` means ``cpu``.

    Raises a :class:`~warpwear.errors.ConfigError` that lists the available devices when the requested
    one does not exist (for example ``cuda:0`` on a machine without a GPU).
    """
    import warp as wp

    from .errors import ConfigError

    init_warp()
    name = "cpu" if device in (None, "") else str(device)
    try:
        return str(wp.get_device(name))
    except Exception as exc:  # warp raises a plain RuntimeError for unknown devices
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ConfigError(
            f"device {name!r} is not available here (available: {available}); use --device cpu"
        ) from exc


# -- CPU launches on several threads ---------------------------------------------------------------------

#: Threads of a split CPU launch (:func:`launch_split`); ``None``: the cores this process may use.
_CPU_THREADS: int | None = None
#: A launch is split only with at least this many (row, column) threads of work: below it the hand-off to
#: the pool costs more than the second core gives (a sweep's single increment, a small mesh).
MIN_SPLIT_WORK = 20_000
_loaded: set = set()
_loaded_lock = threading.Lock()


def set_cpu_threads(n: int | None) -> None:
    """Threads of a split CPU launch (``None``: every core this process may use; 1: no split). A process
    among several on one machine sets 1 (``studies/diagnose_identification.py --jobs``)."""
    global _CPU_THREADS
    _CPU_THREADS = None if n is None else max(1, int(n))


def usable_cores() -> int:
    """The cores this process may run on (its affinity on Linux, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def cpu_threads() -> int:
    """Threads of a split CPU launch (:func:`set_cpu_threads`; default :func:`usable_cores`)."""
    if _CPU_THREADS is not None:
        return _CPU_THREADS
    return usable_cores()


@contextlib.contextmanager
def cpu_threads_shared(workers: int):
    """Within it, a split launch takes the cores shared among ``workers`` threads that launch at once
    (``cpu_threads() // workers``, at least 1); restored after. Without it, two threads fitting causes on
    a 2-core CPU would each split their launches over both cores, and the parts of one wait for the GIL
    held by the other (the diagnosis example's fits took 47.6-49.8 s with every field launch from JAX
    split, against 34.9-39.8 s whole; 2026-12-17)."""
    global _CPU_THREADS
    saved = _CPU_THREADS
    set_cpu_threads(max(1, cpu_threads() // max(1, int(workers))))
    try:
        yield
    finally:
        _CPU_THREADS = saved


@functools.cache
def _pool(n: int):
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(n, thread_name_prefix="warpwear-cpu")


def launch_split(
    kernel, dim: tuple, arguments, device, *, axis: int = 0, split: bool = True, min_work: int | None = None
) -> None:
    """Launch ``kernel`` over ``dim``: ``arguments(r0, r1)`` gives ``(inputs, outputs)`` for the indices
    ``r0:r1`` of the launch's ``axis`` (every array indexed by it sliced to them, the others whole), or a
    dict of ``wp.launch`` keywords (an adjoint launch: ``adj_inputs``, ``adj_outputs``, ``adjoint``). On the
    CPU with more than one thread (:func:`cpu_threads`) and enough work, that axis is split into contiguous
    parts launched at once from a pool of threads (a Warp CPU launch runs natively without the GIL: two
    halves of a launch took 0.50x the time of one on a 2-core machine, the same bits). The kernel must
    write only to its own entries of the sliced arrays and to entries of the whole ones that no other part
    writes: each thread is then computed as in one launch, in the same order, and the results are the same
    to the bit. The first split launch of a kernel on a device is whole (it loads the module, which
    threads must not race for). ``split=False`` launches it whole; ``min_work``: the fewest threads of a
    launch that is split (default :data:`MIN_SPLIT_WORK`)."""
    import warp as wp

    dim = tuple(int(n) for n in dim)
    rows = dim[axis]
    n = cpu_threads() if str(device) == "cpu" else 1
    least = MIN_SPLIT_WORK if min_work is None else min_work
    parts = min(n, rows) if split and math.prod(dim) >= least else 1

    def launch(r0, r1):
        given = arguments(r0, r1)
        kw = given if isinstance(given, dict) else {"inputs": given[0], "outputs": given[1]}
        shape = dim[:axis] + (r1 - r0,) + dim[axis + 1 :]
        wp.launch(kernel, dim=shape, device=device, **kw)

    if parts <= 1:
        return launch(0, rows)
    key = (kernel.key, str(device))
    with _loaded_lock:
        if key not in _loaded:
            launch(0, rows)
            _loaded.add(key)
            return
    edges = [rows * p // parts for p in range(parts + 1)]
    futures = [_pool(n).submit(launch, edges[p], edges[p + 1]) for p in range(1, parts)]
    launch(edges[0], edges[1])  # on this thread
    for f in futures:
        f.result()
