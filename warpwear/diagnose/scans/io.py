"""Scan files: a scanned surface (:class:`ScanData`, points with outward normals and the triangles of
a mesh), reading PLY/STL/OBJ meshes and point clouds, and the normals of a point cloud.

Units: mm.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from ...errors import BundleError
from ..bundle import Bundle, check_scan_matches

#: Threads of every nearest-neighbour query of the scans (scipy's ``cKDTree`` ``workers``; each query
#: point's answer is the same for any number): -1, every core. A process among several on one machine sets
#: it with :func:`set_query_workers` (``studies/diagnose_identification.py --jobs`` sets 1).
_QUERY_WORKERS = -1
_THREAD = threading.local()  # a thread's own share (:func:`thread_query_workers`)


def set_query_workers(n: int) -> None:
    """Threads of the scans' nearest-neighbour queries (-1: every core)."""
    global _QUERY_WORKERS
    _QUERY_WORKERS = int(n)


def query_workers() -> int:
    """Threads of the scans' nearest-neighbour queries: this thread's share where
    :func:`thread_query_workers` set one, else :func:`set_query_workers`' number."""
    return getattr(_THREAD, "workers", _QUERY_WORKERS)


@contextmanager
def thread_query_workers(n: int):
    """Within the block, this thread's queries take ``n`` threads (scans aligned side by side share the
    cores); the answers are the same for any number."""
    before = getattr(_THREAD, "workers", None)
    _THREAD.workers = int(n)
    try:
        yield
    finally:
        if before is None:
            del _THREAD.workers
        else:
            _THREAD.workers = before


def scan_threads(specimens: int) -> tuple[int, int]:
    """(specimens aligned at once, query threads of each): every core shared among the specimens, one at a
    time where the queries were held to one thread (a process among several on the machine)."""
    from ...warp_runtime import usable_cores

    cores = usable_cores()
    if _QUERY_WORKERS == 1 or specimens <= 1 or cores <= 1:
        return 1, _QUERY_WORKERS
    at_once = min(specimens, cores)
    return at_once, max(1, cores // at_once)


__all__ = ["SCAN_SUFFIXES", "ScanAlignmentError", "ScanData", "estimate_normals", "load_scan", "load_bundle_scans"]

#: File suffixes :func:`load_scan` reads (meshes, or PLY point clouds).
SCAN_SUFFIXES = (".ply", ".stl", ".obj")
_NORMAL_NEIGHBOURS = 12


class ScanAlignmentError(BundleError, RuntimeError):
    """ICP did not converge, or a scan does not fit the geometry it is aligned to."""


@dataclass(frozen=True, eq=False)
class ScanData:
    """A scanned surface: points with outward unit normals, and the triangles if it is a mesh."""

    points: np.ndarray
    """Points [mm], shape (P, 3)."""
    normals: np.ndarray
    """Outward unit normals, shape (P, 3): vertex normals of a mesh, else PCA of 12 neighbours."""
    faces: np.ndarray | None = None
    """Triangles, shape (F, 3) indices into ``points``; ``None`` for a point cloud."""
    source: str = ""
    """File it was read from (for messages)."""

    @property
    def is_mesh(self) -> bool:
        return self.faces is not None

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh | tuple[np.ndarray, np.ndarray], *, source: str = "") -> ScanData:
        """From a triangle mesh (or ``(vertices, faces)``) [mm]; vertex normals oriented outward."""
        if not isinstance(mesh, trimesh.Trimesh):
            vertices, faces = mesh
            mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
        mesh = mesh.copy()
        mesh.remove_unreferenced_vertices()
        points = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        _check_points(points, source)
        normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        if mesh.is_watertight and mesh.is_winding_consistent:
            flip = mesh.volume < 0
        else:  # an open scan: a consistently wound surface faces away from its centroid on the whole
            flip = np.sum(np.einsum("ij,ij->i", normals, points - points.mean(axis=0))) < 0
        return cls(points=points, normals=-normals if flip else normals, faces=faces, source=source)

    @classmethod
    def from_points(
        cls, points: np.ndarray, *, source: str = "", neighbours: int = _NORMAL_NEIGHBOURS
    ) -> ScanData:
        """From a point cloud [mm]; normals by :func:`estimate_normals`."""
        points = np.asarray(points, dtype=np.float64)
        _check_points(points, source)
        return cls(points=points, normals=estimate_normals(points, neighbours=neighbours), source=source)

    def transformed(self, rotation: np.ndarray, translation_mm: np.ndarray) -> ScanData:
        """The scan moved by ``x -> rotation @ x + translation_mm`` [mm]."""
        R = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation_mm, dtype=np.float64)
        return ScanData(self.points @ R.T + t, self.normals @ R.T, self.faces, self.source)

    def to_trimesh(self) -> trimesh.Trimesh | trimesh.PointCloud:
        """A trimesh object of the scan (a mesh, or a point cloud)."""
        if self.faces is None:
            return trimesh.PointCloud(self.points)
        return trimesh.Trimesh(self.points, self.faces, process=False)


def _check_points(points: np.ndarray, where: str) -> None:
    where = where or "scan"
    if points.ndim != 2 or points.shape[1] != 3:
        raise BundleError(f"{where}: points must have shape (P, 3), got {points.shape}")
    if len(points) < _NORMAL_NEIGHBOURS + 1:
        raise BundleError(f"{where}: only {len(points)} points; a scan needs many more")
    if not np.all(np.isfinite(points)):
        raise BundleError(f"{where}: the scan has NaN or infinite coordinates")


def estimate_normals(points: np.ndarray, *, neighbours: int = _NORMAL_NEIGHBOURS) -> np.ndarray:
    """Unit normals of a point cloud [mm] (P, 3): PCA of the ``neighbours`` nearest points, oriented outward.

    Orientation: the point farthest from the centroid gets the normal pointing away from the centroid
    (certain there), and the sign is propagated along the minimum spanning tree of the neighbour graph
    weighted by ``1 - |n_i . n_j|`` (Hoppe et al. 1992), so that concave regions (the dishes), where a
    plain "away from the centroid" rule fails, stay consistent with the rest. Each connected part of the
    graph is seeded separately.
    """
    pts = np.asarray(points, dtype=np.float64)
    k = min(neighbours, len(pts))
    tree = cKDTree(pts)
    _, idx = tree.query(pts, k=k, workers=query_workers())
    normals = np.empty_like(pts)
    for s in range(0, len(pts), 100_000):  # chunks bound the (chunk, k, 3) neighbourhood arrays
        nb = pts[idx[s : s + 100_000]]
        c = nb - nb.mean(axis=1, keepdims=True)
        _, vecs = np.linalg.eigh(np.einsum("pki,pkj->pij", c, c))
        normals[s : s + 100_000] = vecs[:, :, 0]
    # propagation of the sign along the Riemannian graph
    rows = np.repeat(np.arange(len(pts)), k - 1)
    cols = idx[:, 1:].ravel()
    dots = np.einsum("ij,ij->i", normals[rows], normals[cols])
    weights = 1.0 - np.abs(dots) + 1e-6  # strictly positive: a zero would drop the edge
    graph = coo_matrix((weights, (rows, cols)), shape=(len(pts), len(pts))).tocsr()
    graph = graph.maximum(graph.T)
    mst = minimum_spanning_tree(graph)
    n_parts, labels = connected_components(mst, directed=False)
    centroid = pts.mean(axis=0)
    dist = np.linalg.norm(pts - centroid, axis=1)
    sign = np.zeros(len(pts))
    for part in range(n_parts):
        members = np.flatnonzero(labels == part)
        seed = int(members[np.argmax(dist[members])])
        order, pred = breadth_first_order(mst, seed, directed=False, return_predecessors=True)
        sign[seed] = 1.0 if normals[seed] @ (pts[seed] - centroid) >= 0 else -1.0
        rel = np.sign(np.einsum("ij,ij->i", normals[order[1:]], normals[pred[order[1:]]]))
        rel[rel == 0] = 1.0
        # sign[child] = sign[parent] * rel: parents come first in breadth-first order
        sign_list = sign.tolist()
        pred_list = pred.tolist()
        for child, r in zip(order[1:].tolist(), rel.tolist(), strict=True):
            sign_list[child] = sign_list[pred_list[child]] * r
        sign = np.asarray(sign_list)
    return normals * sign[:, None]


def load_scan(path: str | os.PathLike, *, expected_extent_mm: Sequence[float] | None = None) -> ScanData:
    """Read a scan [mm]: a PLY/STL/OBJ mesh, or a PLY point cloud (no faces).

    With ``expected_extent_mm`` (the inlay's (dx, dy) [mm]) the scan's size is checked by
    :func:`~warpwear.diagnose.bundle.check_scan_matches`. Raises :class:`~warpwear.errors.BundleError` for
    a missing, unreadable or empty file.
    """
    path = Path(path)
    if not path.is_file():
        raise BundleError(f"scan file {path} does not exist; check the path in the manifest [files.scans]")
    if path.suffix.lower() not in SCAN_SUFFIXES:
        raise BundleError(f"{path}: unsupported scan format {path.suffix!r}; use {', '.join(SCAN_SUFFIXES)}")
    try:
        geometry = trimesh.load(path, process=True)
    except Exception as exc:  # trimesh raises many kinds for a corrupt file
        raise BundleError(
            f"{path}: cannot read the scan ({type(exc).__name__}: {exc}); expected a PLY, STL or OBJ mesh or a "
            "PLY point cloud"
        ) from None
    if isinstance(geometry, trimesh.Scene):
        parts = list(geometry.geometry.values())
        meshes = [g for g in parts if isinstance(g, trimesh.Trimesh)]
        clouds = [g for g in parts if isinstance(g, trimesh.PointCloud)]
        if meshes:
            geometry = trimesh.util.concatenate(meshes)
        elif clouds:
            geometry = trimesh.PointCloud(np.vstack([c.vertices for c in clouds]))
        else:
            geometry = None
    if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces) > 0:
        scan = ScanData.from_mesh(geometry, source=str(path))
    elif isinstance(geometry, (trimesh.Trimesh, trimesh.PointCloud)) and len(geometry.vertices) > 0:
        scan = ScanData.from_points(np.asarray(geometry.vertices), source=str(path))
    else:
        raise BundleError(f"{path}: the file holds no mesh or points; expected a scan of the inlay")
    if expected_extent_mm is not None:
        check_scan_matches(scan.points, expected_extent_mm, where=str(path))
    return scan


def load_bundle_scans(
    bundle: Bundle, *, expected_extent_mm: Sequence[float] | None = None
) -> dict[str, tuple[ScanData, ScanData]]:
    """Read every (before, after) scan pair of a bundle; with ``expected_extent_mm`` [mm] check their size."""
    return {
        spec: (
            load_scan(before, expected_extent_mm=expected_extent_mm),
            load_scan(after, expected_extent_mm=expected_extent_mm),
        )
        for spec, (before, after) in bundle.scans.items()
    }
