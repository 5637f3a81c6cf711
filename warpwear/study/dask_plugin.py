"""The Dask worker plugin of a study's local cluster (imported only where ``distributed`` is).

Each worker process of a local cluster splits a CPU launch over its own threads (``[runner]
threads_per_worker``), not over every core of the machine. A plugin registered with the scheduler runs
its ``setup`` on every worker that joins, a worker that the nanny starts again after a crash too;
``client.run`` reached only the workers there were when it ran.
"""

from __future__ import annotations

from distributed import WorkerPlugin

__all__ = ["CpuThreads"]


class CpuThreads(WorkerPlugin):
    """Sets :func:`warpwear.warp_runtime.set_cpu_threads` to ``threads`` on every worker."""

    name = "warpwear-cpu-threads"

    def __init__(self, threads: int):
        self.threads = int(threads)

    def setup(self, worker) -> None:
        from ..warp_runtime import set_cpu_threads

        set_cpu_threads(self.threads)
