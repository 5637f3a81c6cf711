"""Square blocks of the surface flexibility kept per increment for its contact problems.

The contact problem of an increment is solved on the band of nodes near contact (``warpwear.fe.lcp``),
which moves by a few nodes from one Newton iteration or wear step to the next; a gather of its block from
a kept block of a few hundred nodes costs about a tenth of one from the whole inlay's dense flexibility
(168 MB at the default mesh). The blocks hold the compliance, not a solution: they stay valid until the
compliance is recomputed (a new :class:`FlexibilityBlocks`).

Units: mm/N.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

__all__ = ["FlexibilityBlocks"]

#: At most this many bytes of blocks together (a few MB per increment at the default mesh).
BLOCK_BYTES = 1 << 30
#: A block grows to hold new nodes and those it held up to this many times the nodes asked for.
BLOCK_GROWTH = 1.5


def _square(block: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``block[np.ix_(index, index)]``, gathered as whole rows and then columns (2-3x faster)."""
    return block.take(index, axis=0).take(index, axis=1)


class FlexibilityBlocks:
    """``S[nodes][:, nodes]`` per increment from ``gather(rows, cols)`` (the whole flexibility's), served from
    the block that increment gathered last where it holds every node asked for. Safe for threads that
    each ask for their own increments (``FiniteElementInlay._solve_rows``)."""

    def __init__(self, gather: Callable[[np.ndarray, np.ndarray], np.ndarray], node_count: int):
        self._gather = gather
        self._n = node_count
        self._blocks: dict[int, tuple] = {}  # increment -> (nodes, position of every node or -1, block)
        self._bytes = 0
        self._lock = threading.Lock()

    def __call__(self, k: int, nodes: np.ndarray) -> np.ndarray:
        """``S[nodes][:, nodes]`` [mm/N] for increment ``k`` (a copy)."""
        kept = self._blocks.get(k)
        if kept is not None:
            pos = kept[1][nodes]
            if np.all(pos >= 0):
                return _square(kept[2], pos)
            union = np.union1d(kept[0], nodes)
            held = union if len(union) <= BLOCK_GROWTH * len(nodes) else np.sort(nodes)
        else:
            held = np.sort(nodes)
        block = self._gather(held, held)
        with self._lock:
            old = self._blocks.pop(k, None)
            self._bytes -= 0 if old is None else old[2].nbytes
            keep = self._bytes + block.nbytes <= BLOCK_BYTES
            if keep:
                pos = np.full(self._n, -1, dtype=np.int64)
                pos[held] = np.arange(len(held))
                self._blocks[k] = (held, pos, block)
                self._bytes += block.nbytes
        return _square(block, pos[nodes]) if keep else self._gather(nodes, nodes)

    @property
    def nbytes(self) -> int:
        """Bytes of the blocks kept."""
        return self._bytes
