"""The axial deviation map of a specimen: the height of each scan's upper surface at the model's nodes,
before minus after, and the whole pipeline of one specimen (:func:`scan_deviation`).

Units: mm.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..bundle import check_scan_matches
from .align import Alignment, Registration, align_scans, default_reference_mask, register_to_model
from .io import ScanData, query_workers

__all__ = ["surface_height", "deviation_map", "scan_noise_estimate", "ScanDeviation", "scan_deviation"]


def _face_normals(scan: ScanData) -> np.ndarray:
    """Unit face normals of a mesh scan, each oriented like the (outward) vertex normals of its corners."""
    tri = scan.points[scan.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    flip = np.einsum("ij,ij->i", n, scan.normals[scan.faces].sum(axis=1)) < 0
    n[flip] *= -1.0
    return n


def plane_is_posed(singular_values, n: int, radius_mm: float) -> bool:
    """Whether a patch of ``n`` points within ``radius_mm`` fixes a plane (the smallest singular value of
    its design ``[1, dx, dy]`` is not that of a patch nearly on a line): the plane fit of
    :func:`surface_height`, and its read operator (:mod:`.read`), use the plane only then."""
    return bool(singular_values[-1] > 0.05 * radius_mm * math.sqrt(n))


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
    for i, near in enumerate(tree.query_ball_point(xy, r=radius_mm, workers=query_workers())):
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
            if rank == 3 and plane_is_posed(sv, len(p), radius_mm):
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
