"""How the scan chain reads a change of the surface: the linear operator from a depth field at the model's
nodes to the deviation map :func:`~.deviation.surface_height` would measure from a point-cloud scan.

A point-cloud scan's height at a node is the value at the node of the least-squares plane through the
upward-facing points within ``radius_mm`` of it (``local_fit="plane"``). That is a local average: on a
wear scar, whose depth is curved (deepest in its middle), a plane fit over 1.2 mm reads the deepest
nodes low by about ``kappa R^2 / 4`` (``kappa`` the curvature of the depth), 3-7 % of the depth on the
built-in implant under ISO 14243-1. A model compared with such a map node by node sees that shortfall as
physics (the creep magnitude, which moves the deepest nodes most, absorbs it: fitted 9-21 % low in the
identification study). The remedy is to read the model as the scanner reads the inlay:

    H = W P,    deviation read = H d,

with ``P`` (points x nodes) the linear interpolation of the node values at the scan points' (x, y) (the
model's surface is piecewise linear between its nodes), and ``W`` (nodes x points) the weights of the
plane fit at each node (the first row of the pseudo-inverse of ``[1, x_p - x, y_p - y]``), or of the
plain mean where :func:`~.deviation.surface_height` falls back to the tangent-plane mean (fewer than 4
points, a patch nearly on a line). The plane fit is linear in the points' heights, so the operator is
exact for the chain up to the clipping of a sparse one-sided patch to its tangent planes' range. A mesh
scan is read at the node itself (a vertical ray): its operator is the identity.

The operator is built from the points of the after-scan in the model's frame (the depth enters the map
through the after-scan's heights: ``before - after``) and is sparse (about 20 non-zeros per node at the
default mesh and scan density).

Units: mm.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from .deviation import plane_is_posed
from .io import ScanData, query_workers

__all__ = ["ReadOperator", "ReadOperators", "height_read_operator"]


@dataclass(frozen=True, eq=False)
class ReadOperator:
    """A sparse (N, N) operator in coordinate form: ``read[i] = sum over k with rows[k] == i of
    values[k] * depth[cols[k]]`` (:meth:`apply`, NumPy or JAX)."""

    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray
    n: int

    def apply(self, depth, xp=np):
        """The deviation the scan chain reads [mm] (N,) of a depth field ``depth`` (N,) [mm] at the nodes."""
        if xp is np:
            out = np.zeros(self.n)
            np.add.at(out, self.rows, self.values * np.asarray(depth)[self.cols])
            return out
        import jax

        return jax.ops.segment_sum(self.values * depth[self.cols], self.rows, num_segments=self.n)

    @classmethod
    def identity(cls, n: int) -> ReadOperator:
        i = np.arange(n)
        return cls(i, i, np.ones(n), n)


def _interpolation(nodes_xy: np.ndarray, xy: np.ndarray):
    """(point, node, weight) triplets of the linear interpolation of node values at the points ``xy``
    (barycentric in the Delaunay triangulation of the nodes; the nearest node outside it)."""
    tri = Delaunay(nodes_xy)
    simplex = tri.find_simplex(xy)
    inside = simplex >= 0
    T = tri.transform[simplex[inside]]
    b = np.einsum("pij,pj->pi", T[:, :2], xy[inside] - T[:, 2])
    bary = np.column_stack([b, 1.0 - b.sum(axis=1)])
    pts = np.flatnonzero(inside)
    p_rows = [np.repeat(pts, 3)]
    p_cols = [tri.simplices[simplex[inside]].ravel()]
    p_vals = [bary.ravel()]
    if (~inside).any():
        out = np.flatnonzero(~inside)
        _, nearest = cKDTree(nodes_xy).query(xy[out])
        p_rows.append(out)
        p_cols.append(nearest)
        p_vals.append(np.ones(len(out)))
    return np.concatenate(p_rows), np.concatenate(p_cols), np.concatenate(p_vals)


def _plane_weights(d: np.ndarray, radius_mm: float) -> np.ndarray:
    """Weights of the points (offsets ``d`` from them to the node, (n, 2)) in the value at the node of
    their least-squares plane, as :func:`~.deviation.surface_height` fits it, or of their mean where it
    falls back to the tangent-plane mean."""
    n = len(d)
    if n >= 4:
        A = np.column_stack([np.ones(n), -d])
        u, sv, vt = np.linalg.svd(A, full_matrices=False)
        if plane_is_posed(sv, n, radius_mm):
            return (vt.T @ np.diag(1.0 / sv) @ u.T)[0]
    return np.full(n, 1.0 / n)


def height_read_operator(
    scan: ScanData, nodes_xy: np.ndarray, *, radius_mm: float = 0.6, min_normal_z: float = 0.5
) -> ReadOperator:
    """The operator ``H`` (N, N) with ``surface_height(scan moved down by d)`` =
    ``surface_height(scan) - H d`` for a depth field ``d`` at the nodes (x, y) ``nodes_xy`` (N, 2) [mm]
    (module docstring); ``radius_mm`` and ``min_normal_z`` as :func:`~.deviation.surface_height` (a
    ``local_fit="plane"`` read). A mesh scan gives the identity."""
    xy_nodes = np.asarray(nodes_xy, dtype=np.float64)[:, :2]
    N = len(xy_nodes)
    if scan.is_mesh:
        return ReadOperator.identity(N)
    up = scan.normals[:, 2] > min_normal_z
    pts = np.asarray(scan.points[up, :2], dtype=np.float64)
    if len(pts) == 0:
        return ReadOperator(np.zeros(0, int), np.zeros(0, int), np.zeros(0), N)
    # W: nodes x points, the plane-fit weights of the points within the radius of each node
    w_rows, w_cols, w_vals = [], [], []
    for i, near in enumerate(cKDTree(pts).query_ball_point(xy_nodes, r=radius_mm, workers=query_workers())):
        if not near:
            continue
        near = np.asarray(near)
        w_rows.append(np.full(len(near), i))
        w_cols.append(near)
        w_vals.append(_plane_weights(xy_nodes[i] - pts[near], radius_mm))
    if not w_rows:
        return ReadOperator(np.zeros(0, int), np.zeros(0, int), np.zeros(0), N)
    from scipy.sparse import coo_matrix

    W = coo_matrix((np.concatenate(w_vals), (np.concatenate(w_rows), np.concatenate(w_cols))), shape=(N, len(pts)))
    p_rows, p_cols, p_vals = _interpolation(xy_nodes, pts)
    P = coo_matrix((p_vals, (p_rows, p_cols)), shape=(len(pts), N))
    H = (W.tocsr() @ P.tocsr()).tocoo()
    keep = np.abs(H.data) > 1e-12
    return ReadOperator(H.row[keep].astype(np.int64), H.col[keep].astype(np.int64), H.data[keep], N)


class ReadOperators(Mapping):
    """Specimen -> its scan chain's :class:`ReadOperator`, each made by :func:`height_read_operator` on first
    use (only a diagnosis that reads the model as scanned uses them: 0.2-0.3 s of CPU a specimen spared
    where none does) from the specimen's after-scan in the model frame, and kept; thread-safe (fits in threads
    ask at once)."""

    def __init__(self, scans: Mapping[str, ScanData], nodes_xy: np.ndarray, **options):
        self._scans, self._nodes, self._options = dict(scans), np.asarray(nodes_xy), options
        self._made: dict[str, ReadOperator] = {}
        self._lock = threading.Lock()

    def __getitem__(self, spec: str) -> ReadOperator:
        with self._lock:
            if spec not in self._made:
                self._made[spec] = height_read_operator(self._scans[spec], self._nodes, **self._options)
            return self._made[spec]

    def __iter__(self):
        return iter(self._scans)

    def __len__(self) -> int:
        return len(self._scans)

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "_lock"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
