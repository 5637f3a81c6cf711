"""Before/after scans of a wear specimen: loading, rigid alignment and the axial deviation map.

Units: mm and deg at the interface (rotations are solved in radians inside). Frames: a scan comes in
its scanner's frame; :func:`register_to_model` maps the before-scan into the model's tibial frame
(x anterior, y left, z superior); :func:`align_scans` maps the after-scan onto the before-scan;
:func:`deviation_map` then samples both at the model's articulating-surface nodes.

The pipeline of one specimen (:func:`scan_deviation` runs it):

1. :func:`load_scan` both files (meshes keep their faces; point clouds get PCA normals).
2. :func:`register_to_model`: principal-axes pre-alignment (the sign-flip candidates of the axes, best
   RMS kept), then point-to-plane ICP of the before-scan onto the model's closed inlay mesh. The size of
   the scan is checked first (:func:`~warpwear.diagnose.bundle.check_scan_matches`).
3. :func:`align_scans`: stage 1, trimmed ICP of the whole after-scan onto the whole before-scan (the
   trimming drops the worn region, whose residuals are the largest); stage 2, ICP restricted to an unworn
   reference region (default: the flat intercondylar plateau) with only (rx, ry, tz) free, since a plane
   fixes nothing else; the residual RMS there estimates the scanner noise.
4. :func:`deviation_map`: ``z_top_before - z_top_after`` at each node (positive: the surface moved down,
   wear plus creep).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from ..errors import BundleError
from .bundle import Bundle, check_scan_matches

__all__ = [
    "SCAN_SUFFIXES",
    "DOF_NAMES",
    "ScanAlignmentError",
    "ScanData",
    "ICPInfo",
    "PlateauRegion",
    "default_reference_mask",
    "Alignment",
    "Registration",
    "ScanDeviation",
    "load_scan",
    "load_bundle_scans",
    "estimate_normals",
    "icp",
    "align_scans",
    "register_to_model",
    "surface_height",
    "deviation_map",
    "scan_noise_estimate",
    "scan_deviation",
    "rotation_angle_deg",
]

#: File suffixes :func:`load_scan` reads (meshes, or PLY point clouds).
SCAN_SUFFIXES = (".ply", ".stl", ".obj")
#: The rigid degrees of freedom, in the order of ICP's ``dofs`` mask: rotations about x, y, z, translations.
DOF_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")
_NORMAL_NEIGHBOURS = 12


class ScanAlignmentError(BundleError, RuntimeError):
    """ICP did not converge, or a scan does not fit the geometry it is aligned to."""


# --------------------------------------------------------------------------------------------------
# Scan data
# --------------------------------------------------------------------------------------------------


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
    _, idx = tree.query(pts, k=k, workers=-1)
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


# --------------------------------------------------------------------------------------------------
# Rigid transforms
# --------------------------------------------------------------------------------------------------


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector [rad] (Rodrigues)."""
    theta = float(np.linalg.norm(rotvec))
    if theta < 1e-300:
        return np.eye(3)
    k = rotvec / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix [deg] (0 for the identity); e.g. of ``R_found @ R_true.T``."""
    c = (np.trace(np.asarray(rotation, dtype=np.float64)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _dof_mask(dofs: Sequence[bool] | Sequence[str] | None) -> np.ndarray:
    if dofs is None:
        return np.ones(6, dtype=bool)
    dofs = list(dofs)
    if all(isinstance(d, str) for d in dofs):
        unknown = [d for d in dofs if d not in DOF_NAMES]
        if unknown:
            raise ValueError(f"unknown dofs {unknown}; use names among {', '.join(DOF_NAMES)}")
        return np.array([n in dofs for n in DOF_NAMES])
    mask = np.asarray(dofs, dtype=bool)
    if mask.shape != (6,):
        raise ValueError(f"dofs must be 6 booleans (rx, ry, rz, tx, ty, tz) or names, got {dofs!r}")
    return mask


def _init_transform(init) -> tuple[np.ndarray, np.ndarray]:
    if init is None:
        return np.eye(3), np.zeros(3)
    if isinstance(init, np.ndarray) and init.shape == (4, 4):
        return init[:3, :3].astype(np.float64).copy(), init[:3, 3].astype(np.float64).copy()
    R, t = init
    return np.asarray(R, dtype=np.float64).copy(), np.asarray(t, dtype=np.float64).copy()


@dataclass(frozen=True)
class ICPInfo:
    """How an ICP run ended."""

    iterations: int
    rms_mm: float
    """RMS of the point-to-plane residuals of the kept (trimmed) pairs at the final pose [mm]."""
    converged: bool
    step_mm: float
    """Largest displacement of a moving point by the last update [mm]."""
    pairs: int
    """Number of pairs kept after trimming."""


def icp(
    moving_points: np.ndarray,
    fixed_points: np.ndarray,
    fixed_normals: np.ndarray,
    *,
    init=None,
    max_iterations: int = 60,
    tol: float = 1e-7,
    dofs: Sequence[bool] | Sequence[str] | None = None,
    trim: float = 0.9,
    center: np.ndarray | None = None,
    raise_on_failure: bool = True,
    fixed_tree: cKDTree | None = None,
) -> tuple[np.ndarray, np.ndarray, ICPInfo]:
    """Point-to-plane ICP: the rigid ``x -> R x + t`` [mm] that maps ``moving_points`` onto the fixed surface.

    Each iteration pairs every moving point with its nearest fixed point (``cKDTree``), keeps the
    ``trim`` fraction of pairs with the smallest point-to-plane residual ``n . (x - q)`` (trimmed ICP: a
    worn region or a part that one scan lacks drops out), and solves the small-angle linearisation
    ``r + ((x - c) x n) . w + n . d = 0`` in least squares for the rotation vector ``w`` [rad] about the
    centre ``c`` (default: the centroid of the fixed points) and the translation ``d`` [mm]; the update
    is applied as an exact rotation. It stops when no moving point moves by more than ``tol`` [mm].

    ``dofs`` (6 booleans in the order of :data:`DOF_NAMES`, or names like ``("rx", "ry", "tz")``)
    selects the degrees of freedom solved; the others are held exactly (their columns are left out of
    the least squares; no Tikhonov term is used). With every DOF free on a surface that fixes only some
    (a plane), ``lstsq`` returns the minimum-norm step, which also leaves the unfixed ones alone.
    ``init`` is ``(R, t)`` or a 4x4 matrix. Returns ``(R, t, ICPInfo)``; raises
    :class:`ScanAlignmentError` if it does not converge in ``max_iterations`` (unless ``raise_on_failure``
    is false).
    """
    mov = np.asarray(moving_points, dtype=np.float64)
    fix = np.asarray(fixed_points, dtype=np.float64)
    nrm = np.asarray(fixed_normals, dtype=np.float64)
    if mov.ndim != 2 or mov.shape[1] != 3 or fix.ndim != 2 or fix.shape[1] != 3 or nrm.shape != fix.shape:
        raise ValueError(
            f"icp needs (P, 3) moving, (Q, 3) fixed points and normals; got {mov.shape}, {fix.shape}, {nrm.shape}"
        )
    if not 0.0 < trim <= 1.0:
        raise ValueError(f"trim = {trim} must lie in (0, 1]")
    mask = _dof_mask(dofs)
    free = np.flatnonzero(mask)
    if len(mov) < 2 * len(free) or len(fix) < 3:
        raise ScanAlignmentError(f"icp: {len(mov)} moving and {len(fix)} fixed points are too few to align")
    tree = fixed_tree if fixed_tree is not None else cKDTree(fix)
    R, t = _init_transform(init)
    c = fix.mean(axis=0) if center is None else np.asarray(center, dtype=np.float64)
    keep = max(len(free) + 1, int(round(trim * len(mov))))
    converged = False
    step = math.inf
    iterations = 0
    for _ in range(max_iterations):
        iterations += 1
        x = mov @ R.T + t
        _, idx = tree.query(x, workers=-1)
        n = nrm[idx]
        r = np.einsum("ij,ij->i", x - fix[idx], n)
        sel = np.argpartition(np.abs(r), keep - 1)[:keep] if keep < len(r) else np.arange(len(r))
        xs, ns = x[sel] - c, n[sel]
        A = np.hstack([np.cross(xs, ns), ns])[:, free]
        sol, *_ = np.linalg.lstsq(A, -r[sel], rcond=None)
        xi = np.zeros(6)
        xi[free] = sol
        Rinc = _rotation(xi[:3])
        R = Rinc @ R
        t = Rinc @ (t - c) + c + xi[3:]
        reach = float(np.max(np.linalg.norm(xs, axis=1)))
        step = float(np.linalg.norm(xi[3:]) + np.linalg.norm(xi[:3]) * reach)
        if step < tol:
            converged = True
            break
    x = mov @ R.T + t
    _, idx = tree.query(x, workers=-1)
    r = np.abs(np.einsum("ij,ij->i", x - fix[idx], nrm[idx]))
    kept = np.partition(r, keep - 1)[:keep] if keep < len(r) else r
    info = ICPInfo(iterations, float(np.sqrt(np.mean(kept**2))), converged, step, int(keep))
    if not converged and raise_on_failure:
        raise ScanAlignmentError(
            f"ICP did not converge in {max_iterations} iterations (last step {step:.3g} mm, tolerance {tol:g} mm, "
            f"RMS {info.rms_mm:.3g} mm); check that the scans overlap and are in mm, or raise max_iterations"
        )
    return R, t, info


# --------------------------------------------------------------------------------------------------
# Dense reference surfaces and principal axes
# --------------------------------------------------------------------------------------------------


def _dense(points, normals, faces, spacing_mm: float, seed: int = 0):
    """Vertices plus area-uniform samples of the faces (with face normals), so that a point-to-plane pair
    exists near every moving point even on long triangles (the side walls of a model mesh)."""
    if faces is None:
        return points, normals
    tri = points[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    ok = area > 0
    face_n = np.zeros_like(cross)
    face_n[ok] = cross[ok] / (2.0 * area[ok, None])
    # orient face normals like the (outward) vertex normals of their corners
    flip = np.einsum("ij,ij->i", face_n, normals[faces].sum(axis=1)) < 0
    face_n[flip] *= -1.0
    rng = np.random.default_rng(seed)
    counts = np.floor(area / spacing_mm**2 + rng.random(len(area))).astype(np.int64)
    counts[~ok] = 0
    if counts.sum() == 0:
        return points, normals
    f = np.repeat(np.arange(len(faces)), counts)
    u, v = rng.random(len(f)), rng.random(len(f))
    outside = u + v > 1.0
    u[outside], v[outside] = 1.0 - u[outside], 1.0 - v[outside]
    p = tri[f, 0] + u[:, None] * (tri[f, 1] - tri[f, 0]) + v[:, None] * (tri[f, 2] - tri[f, 0])
    return np.vstack([points, p]), np.vstack([normals, face_n[f]])


def _moments(points, faces):
    """Centroid [mm] and principal axes (columns, largest spread first) of a surface or point cloud.

    For a mesh the moments are area-weighted over the triangles (exact: the integral of x x^T over a
    triangle is A/12 (sum of v v^T over its corners + s s^T, s the sum of the corners)), so they do not
    depend on how the scanner distributed its vertices.
    """
    if faces is None:
        c = points.mean(axis=0)
        d = points - c
        cov = d.T @ d / len(points)
    else:
        tri = points[faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        total = area.sum()
        c = (area[:, None] * tri.mean(axis=1)).sum(axis=0) / total
        d = tri - c
        s = d.sum(axis=1)
        second = np.einsum("f,fki,fkj->ij", area, d, d) + np.einsum("f,fi,fj->ij", area, s, s)
        cov = second / (12.0 * total)
    vals, vecs = np.linalg.eigh(cov)
    return c, vecs[:, ::-1], vals[::-1]


def _axis_candidates(moving_axes, fixed_axes, moving_values, fixed_values):
    """Rotations taking the moving principal axes onto the fixed ones: the proper sign flips (4), and all
    proper signed permutations (24) when two principal spreads are within 10 % (axes not well defined)."""
    values = np.concatenate([moving_values, fixed_values])
    close = False
    for v in (moving_values, fixed_values):
        close |= bool(np.any(np.abs(np.diff(v)) <= 0.1 * np.abs(v[:-1])))
    perms = [(0, 1, 2)]
    if close or not np.all(values > 0):
        import itertools

        perms = list(itertools.permutations(range(3)))
    out = []
    for perm in perms:
        P = np.eye(3)[:, list(perm)]
        for sx in (1.0, -1.0):
            for sy in (1.0, -1.0):
                for sz in (1.0, -1.0):
                    R = fixed_axes @ np.diag([sx, sy, sz]) @ P.T @ moving_axes.T
                    if np.linalg.det(R) > 0:
                        out.append(R)
    return out


def _subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    if len(points) <= max_points:
        return points
    return points[:: int(math.ceil(len(points) / max_points))]


# --------------------------------------------------------------------------------------------------
# Registration and alignment
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlateauRegion:
    """The default reference region of :func:`align_scans`: the flat intercondylar plateau of the inlay.

    In the model's tibial frame: ``|y| < y_half_width_mm``, ``x_range_mm[0] < x < x_range_mm[1]`` (the
    plateau lies posterior of the rise to the anterior lip, which starts at 8 mm on the built-in implant)
    and an upward normal, ``n_z > min_normal_z``. Unworn in an ISO test, since the condyles ride in the
    dishes. Call it as ``mask = region(points, normals)``.
    """

    y_half_width_mm: float = 6.0
    x_range_mm: tuple[float, float] = (-40.0, 6.0)
    min_normal_z: float = 0.95

    def __call__(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        p = np.asarray(points)
        n = np.asarray(normals)
        return (
            (np.abs(p[:, 1]) < self.y_half_width_mm)
            & (p[:, 0] > self.x_range_mm[0])
            & (p[:, 0] < self.x_range_mm[1])
            & (n[:, 2] > self.min_normal_z)
        )


#: The plateau of the built-in implant with the default bounds.
default_reference_mask = PlateauRegion()


@dataclass(frozen=True, eq=False)
class Alignment:
    """The rigid transform ``x -> rotation @ x + translation_mm`` [mm] that maps the after-scan onto the
    before-scan, and how well it fits."""

    rotation: np.ndarray
    """Shape (3, 3)."""
    translation_mm: np.ndarray
    """Shape (3,) [mm]."""
    stage1: ICPInfo
    """Whole-surface trimmed ICP."""
    stage2: ICPInfo
    """Reference-region ICP with (rx, ry, tz) free."""
    reference_rms_mm: float
    """RMS point-to-plane residual of every after-point of the reference region (untrimmed) at the final
    pose [mm]: the combined noise of both scans there (sqrt(2) x one scan's for equal noise)."""
    reference_points: int
    """Number of after-scan points in the reference region."""

    @property
    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous transform."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation, self.translation_mm
        return T

    def apply(self, scan: ScanData) -> ScanData:
        """The after-scan in the before-scan's frame."""
        return scan.transformed(self.rotation, self.translation_mm)


def align_scans(
    before: ScanData,
    after: ScanData,
    reference_mask_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] = default_reference_mask,
    *,
    init=None,
    trim: float = 0.9,
    max_iterations: int = 60,
    tol: float = 1e-7,
    spacing_mm: float = 0.5,
    max_points: int = 50_000,
    min_reference_points: int = 20,
) -> Alignment:
    """Align the after-scan onto the before-scan in two stages (see the module docstring).

    ``before`` must be in the model's tibial frame (:func:`register_to_model`) when the reference region
    is given in it, as the default plateau is. ``reference_mask_fn(points, normals) -> bool mask`` selects
    the unworn reference region; it is applied to the before-scan and to the after-scan as placed by stage
    1. ``init`` ((R, t) or 4x4) starts stage 1; without it, the identity and the principal-axes candidates
    are tried and the best kept, so the after-scan may come in any scanner pose. A mesh before-scan is
    densified with face samples ``spacing_mm`` [mm] apart. Raises :class:`ScanAlignmentError`.
    """
    fix_p, fix_n = _dense(before.points, before.normals, before.faces, spacing_mm)
    tree = cKDTree(fix_p)
    mov = _subsample(after.points, max_points)
    if init is None:
        c_m, ax_m, val_m = _moments(after.points, after.faces)
        c_f, ax_f, val_f = _moments(before.points, before.faces)
        candidates = [(np.eye(3), np.zeros(3))] + [
            (R, c_f - R @ c_m) for R in _axis_candidates(ax_m, ax_f, val_m, val_f)
        ]
        init, _ = _best_candidate(mov, fix_p, fix_n, tree, candidates, trim)
    R1, t1, info1 = icp(
        mov, fix_p, fix_n, init=init, max_iterations=max_iterations, tol=tol, trim=trim, fixed_tree=tree
    )
    placed = after.transformed(R1, t1)
    ref_fixed = np.asarray(reference_mask_fn(fix_p, fix_n), dtype=bool)
    ref_moving = np.asarray(reference_mask_fn(placed.points, placed.normals), dtype=bool)
    if ref_fixed.sum() < min_reference_points or ref_moving.sum() < min_reference_points:
        raise ScanAlignmentError(
            f"the reference region holds {int(ref_fixed.sum())} before-scan and {int(ref_moving.sum())} "
            "after-scan "
            f"points, fewer than {min_reference_points}: is the before-scan registered to the model "
            "(register_to_model), and does the region fit this implant?"
        )
    ref_p, ref_n = fix_p[ref_fixed], fix_n[ref_fixed]
    ref_tree = cKDTree(ref_p)
    R2, t2, info2 = icp(
        placed.points[ref_moving],
        ref_p,
        ref_n,
        dofs=("rx", "ry", "tz"),
        trim=trim,
        max_iterations=max_iterations,
        tol=tol,
        center=ref_p.mean(axis=0),
        fixed_tree=ref_tree,
    )
    R, t = R2 @ R1, R2 @ t1 + t2
    final = placed.points[ref_moving] @ R2.T + t2
    _, idx = ref_tree.query(final, workers=-1)
    res = np.einsum("ij,ij->i", final - ref_p[idx], ref_n[idx])
    return Alignment(
        rotation=R,
        translation_mm=t,
        stage1=info1,
        stage2=info2,
        reference_rms_mm=float(np.sqrt(np.mean(res**2))),
        reference_points=int(ref_moving.sum()),
    )


def _best_candidate(mov, fix_p, fix_n, tree, candidates, trim, iterations: int = 25, max_points: int = 4000):
    """Refine each candidate (R, t) by a short ICP of at most ``max_points`` moving points; return the best
    and the trimmed RMS [mm] each reached."""
    best, best_rms, rms = None, math.inf, []
    mov = _subsample(mov, max_points)
    for R0, t0 in candidates:
        R, t, info = icp(
            mov,
            fix_p,
            fix_n,
            init=(R0, t0),
            max_iterations=iterations,
            tol=1e-5,
            trim=trim,
            raise_on_failure=False,
            fixed_tree=tree,
        )
        rms.append(info.rms_mm)
        if info.rms_mm < best_rms:
            best, best_rms = (R, t), info.rms_mm
    return best, tuple(rms)


@dataclass(frozen=True, eq=False)
class Registration:
    """The rigid transform ``x -> rotation @ x + translation_mm`` [mm] from a scan's frame to the model's."""

    rotation: np.ndarray
    translation_mm: np.ndarray
    info: ICPInfo
    rms_mm: float
    """Untrimmed RMS point-to-plane distance of the scan to the model surface at the final pose [mm]."""
    candidate_rms_mm: tuple[float, ...]
    """Trimmed RMS reached from each principal-axes candidate [mm] (the best was refined)."""
    scan: ScanData
    """The scan in the model's tibial frame."""

    @property
    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation, self.translation_mm
        return T


def register_to_model(
    scan: ScanData,
    model_inlay_mesh: trimesh.Trimesh,
    *,
    trim: float = 0.9,
    max_iterations: int = 60,
    tol: float = 1e-7,
    spacing_mm: float = 0.5,
    max_points: int = 50_000,
    max_rms_mm: float = 0.5,
    check_size: bool = True,
) -> Registration:
    """Register a (before-)scan [mm] onto the model's closed inlay mesh (tibial frame: x anterior, y left,
    z superior), from any scanner pose.

    The scan's size is first checked against the mesh's (dx, dy) extent (:func:`check_scan_matches`,
    with ``check_size``). Pre-alignment: the scan's principal axes and centroid are put on the model's
    (area-weighted moments for meshes); each proper sign-flip of the axes (four; 24 signed permutations
    where two spreads are within 10 %) is refined by a short ICP and the lowest RMS wins; a full
    point-to-plane ICP then polishes it against the model surface densified ``spacing_mm`` [mm] apart.
    An inlay symmetric about its sagittal plane cannot tell medial from lateral by shape; nor can a scan
    of the top surface alone always be pre-aligned (its centroid lies above the closed mesh's).
    Raises :class:`ScanAlignmentError` if the final RMS exceeds ``max_rms_mm``.
    """
    model = ScanData.from_mesh(model_inlay_mesh, source="model inlay mesh")
    if check_size:
        check_scan_matches(scan.points, np.ptp(model.points, axis=0)[:2], where=scan.source or "scan")
    fix_p, fix_n = _dense(model.points, model.normals, model.faces, spacing_mm)
    tree = cKDTree(fix_p)
    mov = _subsample(scan.points, max_points)
    c_m, ax_m, val_m = _moments(scan.points, scan.faces)
    c_f, ax_f, val_f = _moments(model.points, model.faces)
    candidates = [(R, c_f - R @ c_m) for R in _axis_candidates(ax_m, ax_f, val_m, val_f)]
    best, rms = _best_candidate(mov, fix_p, fix_n, tree, candidates, trim)
    R, t, info = icp(
        mov, fix_p, fix_n, init=best, max_iterations=max_iterations, tol=tol, trim=trim, fixed_tree=tree
    )
    x = scan.points @ R.T + t
    _, idx = tree.query(x, workers=-1)
    full_rms = float(np.sqrt(np.mean(np.einsum("ij,ij->i", x - fix_p[idx], fix_n[idx]) ** 2)))
    if info.rms_mm > max_rms_mm:
        raise ScanAlignmentError(
            f"{scan.source or 'scan'}: registered to the model with an RMS of {info.rms_mm:.3g} mm (> "
            f"{max_rms_mm:g} "
            "mm): the scan does not match the model's inlay (another implant or size, or a partial scan)"
        )
    return Registration(R, t, info, full_rms, rms, scan.transformed(R, t))


# --------------------------------------------------------------------------------------------------
# Deviation map
# --------------------------------------------------------------------------------------------------


def _face_normals(scan: ScanData) -> np.ndarray:
    """Unit face normals of a mesh scan, each oriented like the (outward) vertex normals of its corners."""
    tri = scan.points[scan.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    flip = np.einsum("ij,ij->i", n, scan.normals[scan.faces].sum(axis=1)) < 0
    n[flip] *= -1.0
    return n


def surface_height(
    scan: ScanData,
    nodes_xy: np.ndarray,
    *,
    radius_mm: float = 0.6,
    min_normal_z: float = 0.5,
    local_fit: str = "plane",
) -> np.ndarray:
    """Height of the upper surface of ``scan`` above each (x, y) [mm], shape (N,); NaN where not covered.

    A mesh: a vertical ray cast downward from above the scan (trimesh's ray engine) onto its upward-facing
    triangles (outward normal ``n_z > min_normal_z``), highest hit. A point cloud: the upward-facing
    points (``n_z > min_normal_z``) within ``radius_mm`` in xy of the node; with ``local_fit="mean"``
    their mean z; with ``"tangent"`` the mean of their tangent planes at the node,
    ``z_i - (n_x dx_i + n_y dy_i) / n_z`` (``d_i`` from the point to the node, ``n`` its normal), which
    is not biased on a slope by where the scanner's points happen to fall (30 deg of slope and 0.6 mm
    would bias the plain mean by up to 0.1 mm), even for a one-sided or sparse patch; with ``"plane"``
    (the default) the value at the node of their least-squares plane ``z = a + b dx + c dy``, which
    needs no normals, clipped to the range of the tangent-plane values (so that a sparse patch on one side
    of the node cannot extrapolate), and the tangent-plane mean where fewer than 4 points or a patch
    nearly on a line.
    """
    if local_fit not in ("plane", "mean", "tangent"):
        raise ValueError(f"local_fit must be 'plane', 'tangent' or 'mean', got {local_fit!r}")
    xy = np.asarray(nodes_xy, dtype=np.float64)[:, :2]
    z = np.full(len(xy), np.nan)
    if scan.is_mesh:
        # only triangles that face up count: a ray that slips past the rim must not report the base
        faces = scan.faces[_face_normals(scan)[:, 2] > min_normal_z]
        if len(faces) == 0:
            return z
        mesh = trimesh.Trimesh(scan.points, faces, process=False)
        top = float(scan.points[:, 2].max()) + 1.0
        origins = np.column_stack([xy, np.full(len(xy), top)])
        directions = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        loc, ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=True)
        if len(ray):
            best = np.full(len(xy), -np.inf)
            np.maximum.at(best, ray, loc[:, 2])
            hit = np.isfinite(best)
            z[hit] = best[hit]
        return z
    up = scan.normals[:, 2] > min_normal_z
    if not up.any():
        return z
    pts = scan.points[up]
    nrm = scan.normals[up]
    # the slope of each point's tangent plane, dz/dx and dz/dy (bounded: n_z > min_normal_z > 0)
    grad = -nrm[:, :2] / nrm[:, 2:3]
    tree = cKDTree(pts[:, :2])
    for i, near in enumerate(tree.query_ball_point(xy, r=radius_mm, workers=-1)):
        if not near:
            continue
        p = pts[near]
        if local_fit == "mean":
            z[i] = p[:, 2].mean()
            continue
        d = xy[i] - p[:, :2]  # from each point to the node
        tangent = p[:, 2] + np.einsum("ij,ij->i", grad[near], d)
        z[i] = tangent.mean()
        if local_fit == "plane" and len(p) >= 4:
            A = np.column_stack([np.ones(len(p)), -d])
            beta, _, rank, sv = np.linalg.lstsq(A, p[:, 2], rcond=None)
            # a patch nearly on a line would extrapolate across it; a sparse patch on one side of the
            # node is held within the tangent planes' values
            if rank == 3 and sv[-1] > 0.05 * radius_mm * math.sqrt(len(p)):
                z[i] = min(max(beta[0], tangent.min()), tangent.max())
    return z


def deviation_map(before: ScanData, after_aligned: ScanData, nodes_xy: np.ndarray, **kwargs) -> np.ndarray:
    """Axial deviation ``z_top_before - z_top_after`` [mm] at each node (x, y), shape (N,).

    Positive where the articulating surface moved down (wear plus creep). Both scans must be in the same
    frame (the model's, for the model's nodes): ``after_aligned = alignment.apply(after)``. NaN where
    either scan does not cover the node. Keyword arguments go to :func:`surface_height`.
    """
    return surface_height(before, nodes_xy, **kwargs) - surface_height(after_aligned, nodes_xy, **kwargs)


def scan_noise_estimate(alignment: Alignment, *, per_scan: bool = False) -> float:
    """Scanner noise [mm] estimated from the residual RMS on the reference region after alignment.

    The residual combines both scans' noise; ``per_scan`` divides by sqrt(2) (equal noise in both).
    """
    rms = alignment.reference_rms_mm
    return rms / math.sqrt(2.0) if per_scan else rms


@dataclass(frozen=True, eq=False)
class ScanDeviation:
    """The deviation map of one specimen and how it was obtained."""

    deviation_mm: np.ndarray
    """``z_top_before - z_top_after`` at each node [mm], shape (N,); NaN where not covered."""
    registration: Registration
    """Before-scan -> model frame."""
    alignment: Alignment
    """After-scan -> before-scan (in the model frame)."""
    noise_mm: float
    """:func:`scan_noise_estimate` of the alignment [mm]."""


def scan_deviation(
    before: ScanData,
    after: ScanData,
    model_inlay_mesh: trimesh.Trimesh,
    nodes_xy: np.ndarray,
    *,
    reference_mask_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] = default_reference_mask,
    registration_options: Mapping | None = None,
    alignment_options: Mapping | None = None,
    height_options: Mapping | None = None,
) -> ScanDeviation:
    """The whole scan pipeline of one specimen (see the module docstring): register the before-scan to the
    model, align the after-scan onto it, sample the deviation [mm] at ``nodes_xy`` (N, 2) [mm]."""
    reg = register_to_model(before, model_inlay_mesh, **dict(registration_options or {}))
    check_scan_matches(
        after.points, np.ptp(np.asarray(model_inlay_mesh.vertices), axis=0)[:2], where=after.source or "after-scan"
    )
    ali = align_scans(reg.scan, after, reference_mask_fn, **dict(alignment_options or {}))
    dev = deviation_map(reg.scan, ali.apply(after), nodes_xy, **dict(height_options or {}))
    return ScanDeviation(dev, reg, ali, scan_noise_estimate(ali))
