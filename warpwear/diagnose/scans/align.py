"""Alignment of scans: the before-scan onto the model's inlay (:func:`register_to_model`) and the
after-scan onto the before-scan (:func:`align_scans`: whole surface, then an unworn reference region).

Units: mm; frames as in :mod:`warpwear.diagnose.scans`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..bundle import check_scan_matches
from .icp import (
    ICPInfo,
    _axis_candidates,
    _best_candidate,
    _dense,
    _moments,
    _subsample,
    icp,
    point_to_plane,
    robust_inliers,
)
from .io import ScanAlignmentError, ScanData

__all__ = [
    "reference_plane_covariance",
    "PlateauRegion",
    "default_reference_mask",
    "Alignment",
    "align_scans",
    "Registration",
    "register_to_model",
]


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
    reference_trim: float | None = None,
    reference_reject_sigmas: float | None = None,
) -> Alignment:
    """Align the after-scan onto the before-scan in two stages (see the module docstring).

    ``before`` must be in the model's tibial frame (:func:`register_to_model`) when the reference region
    is given in it, as the default plateau is. ``reference_mask_fn(points, normals) -> bool mask`` selects
    the unworn reference region; it is applied to the before-scan and to the after-scan as placed by stage
    1. ``init`` ((R, t) or 4x4) starts stage 1; without it, the identity and the principal-axes candidates
    are tried and the best kept, so the after-scan may come in any scanner pose. A mesh before-scan is
    densified with face samples ``spacing_mm`` [mm] apart. ``trim``: the fraction of the closest pairs each
    ICP iteration keeps (stage 1: the worn region's pairs are the farthest); ``reference_trim`` that of
    stage 2 (default ``trim``). On an unworn reference with scanner noise alone, the trimmed fit (least
    trimmed squares) is an inefficient estimate of the height and tilt: it scattered 1.5x as far as the
    independent-points covariance of :func:`reference_plane_covariance` says. ``reference_trim=1`` with
    ``reference_reject_sigmas`` (the retrieval's choice: 1 and 4; the figures are in its module docstring)
    fits every pair but those beyond that many robust standard deviations (``icp``'s ``reject_sigmas``):
    the least-squares fit under noise alone, without the spikes of a scan artefact; the reference RMS is
    then that of the pairs kept. Raises :class:`ScanAlignmentError`.
    """
    fix_p, fix_n = _dense(before.points, before.normals, before.faces, spacing_mm)
    tree = cKDTree(fix_p)
    mov = _subsample(after.points, max_points)
    if init is None:
        c_m, ax_m, val_m = _moments(after.points, after.faces)
        c_f, ax_f, val_f = _moments(before.points, before.faces)
        axes = _axis_candidates(ax_m, ax_f, val_m, val_f)
        candidates = [(np.eye(3), np.zeros(3))] + [(R, c_f - R @ c_m) for R in axes]
        init, _ = _best_candidate(mov, fix_p, fix_n, tree, candidates, trim)
    R1, t1, info1 = icp(
        mov, fix_p, fix_n, init=init, max_iterations=max_iterations, tol=tol, trim=trim, fixed_tree=tree
    )
    placed = after.transformed(R1, t1)
    ref_fixed = np.asarray(reference_mask_fn(fix_p, fix_n), dtype=bool)
    ref_moving = np.asarray(reference_mask_fn(placed.points, placed.normals), dtype=bool)
    if ref_fixed.sum() < min_reference_points or ref_moving.sum() < min_reference_points:
        raise ScanAlignmentError(
            f"the reference region holds {int(ref_fixed.sum())} before-scan and {int(ref_moving.sum())} after-scan "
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
        trim=trim if reference_trim is None else reference_trim,
        reject_sigmas=reference_reject_sigmas,
        max_iterations=max_iterations,
        tol=tol,
        center=ref_p.mean(axis=0),
        fixed_tree=ref_tree,
    )
    R, t = R2 @ R1, R2 @ t1 + t2
    _, res = point_to_plane(placed.points[ref_moving] @ R2.T + t2, ref_p, ref_n, ref_tree)
    if reference_reject_sigmas is not None:
        res = res[robust_inliers(res, reference_reject_sigmas)]
    return Alignment(
        rotation=R,
        translation_mm=t,
        stage1=info1,
        stage2=info2,
        reference_rms_mm=float(np.sqrt(np.mean(res**2))),
        reference_points=int(ref_moving.sum()),
    )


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
    full_rms = float(np.sqrt(np.mean(point_to_plane(x, fix_p, fix_n, tree)[1] ** 2)))
    if info.rms_mm > max_rms_mm:
        raise ScanAlignmentError(
            f"{scan.source or 'scan'}: registered to the model with an RMS of {info.rms_mm:.3g} mm (> "
            f"{max_rms_mm:g} "
            "mm): the scan does not match the model's inlay (another implant or size, or a partial scan)"
        )
    return Registration(R, t, info, full_rms, rms, scan.transformed(R, t))


def reference_plane_covariance(points: np.ndarray, rms_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """How well the reference region fixes an aligned scan's height and tilt: the centroid (x, y) [mm] of
    the reference points (P, 3) and the covariance (3, 3) of the plane ``dz = a + b (x - x_c) + c (y - y_c)``
    [mm, mm/mm] their point-to-plane fit leaves, ``rms_mm^2 (X^T X)^-1`` (independent points). A narrow
    plateau fixes the height well and the tilt across it poorly: over the width of the inlay, micrometres."""
    c = np.asarray(points, float)[:, :2].mean(axis=0)
    X = np.column_stack([np.ones(len(points)), np.asarray(points, float)[:, :2] - c])
    return c, rms_mm**2 * np.linalg.inv(X.T @ X)
