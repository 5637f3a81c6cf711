"""Retrieval analysis: an explant's scan against the design inlay (no before-scan, no gravimetry).

:func:`retrieval` aligns the explant scan to the design inlay with the same ICP as a bundle's scans
(:func:`~.scans.register_to_model` from any pose, then :func:`~.scans.align_scans`: the whole surface
trimmed, then the unworn intercondylar plateau with tilt and height free), maps the axial deviation
``design - explant`` at the design's articulating nodes (each scanned point's height below the design
mesh at its own (x, y), averaged within ``radius_mm`` of a node: the design is known exactly, so no
local surface fit, which reads a curved or faceted surface tens of micrometres off, is needed) (positive: the surface moved down: wear plus
creep, which a retrieval cannot tell apart), and estimates the penetration volume
``V = sum_i a_i d_i`` over the articulating nodes (the rim, 1.5 mm wide, excluded) with its standard
uncertainty:

* noise: the deviation of a node is the mean of the scan's points within ``radius_mm``; its
  noise is the scatter of the deviation over the unworn plateau's nodes, and neighbouring nodes share
  points, so ``sigma_V,noise = sigma_node sqrt(c sum a_i^2)`` with ``c`` the nodes per fit disc;
* alignment: the plateau fixes the height and tilt of the explant by a plane fit of its ``n`` points;
  their covariance ``s^2 (X^T X)^-1`` (``s`` the points' RMS residual there) propagates to the volume
  through ``g = sum_i a_i (1, x_i - x_c, y_i - y_c)``. The plateau is fitted by least squares on its
  pairs within four robust sigmas of their median (``align_scans(..., reference_trim=1,
  reference_reject_sigmas=4)``), and each node's deviation averages the points of its disc within four
  robust sigmas: under scanner noise alone that is every point, and the spikes of a scan artefact are
  left out. With the trimmed fit of a bundle's scans (90 % of the pairs kept, an inefficient estimate
  under noise) the error of the volume was 1.5x its stated uncertainty. Checked by Monte Carlo
  (``python studies/retrieval_uncertainty.py``: 30 synthetic explants, a 0.12-mm dimple 3.5 mm wide,
  20-um scanner noise, random poses; 2026-12-18): RMS error 1.84 mm^3 against a stated 2.05 (RMS z 0.89;
  77 % within one sigma, 100 % within two), mean error -0.13 mm^3. With 24 spikes 0.3 mm high spread
  around the plateau (1 % of its points; ``--explants 6 --spikes 24``; 2026-12-18): RMS error 2.29 mm^3
  against a stated 2.07, where least squares of every pair (``--reference-fit least-squares``) gave 10.3
  against 3.70 (RMS z 2.78) and the trimmed fit 3.30 against 3.71. **The plateau must be unworn**: a dimple 5 mm wide reaches 1.2 um into it,
  which tilts its fit by 3 mdeg and biases the volume by -0.90 mm^3 (-5 %; the same with noise-free scans);
  there the trimmed fit gave an RMS error of 3.17 against 2.05 (RMS z 1.55; 57 % within one sigma, 83 %
  within two). Noise-free scans in random poses leave 0.34 mm^3 of scatter (the sampling of scan and
  design), which the stated uncertainty does not hold; next to the 2 mm^3 of 20-um noise it adds under
  2 % in quadrature.

:func:`model_beside` sets it beside a model run: a ``warpwear run`` results folder (its last wear map and
``summary.json``), or a wear simulation of the configuration to the explant's cycles.

Units: mm, mm^3; cycles as counts.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Retrieval", "retrieval", "model_beside", "write_retrieval"]


@dataclass
class Retrieval:
    """The outcome of :func:`retrieval` (see the module docstring); :meth:`summary` is its JSON."""

    deviation_mm: np.ndarray
    """Axial deviation at the design's nodes (N,) [mm], NaN off the articulating surface or not scanned."""
    nodes_xy: np.ndarray
    areas_mm2: np.ndarray
    volume_mm3: float
    """Penetration volume (wear plus creep) over the scanned articulating surface [mm^3]."""
    volume_std_mm3: float
    noise_std_mm3: float
    alignment_std_mm3: float
    node_noise_mm: float
    covered_fraction: float
    """Fraction of the articulating surface's area the scan covers."""
    max_deviation_mm: float
    alignment_rms_mm: float
    model: dict = field(default_factory=dict)
    triangles: np.ndarray | None = None
    """The design inlay's triangles over ``nodes_xy`` (the map's mesh), or ``None``."""
    knee_side: str = "right"
    """The model run beside it (:func:`model_beside`), empty without one."""

    def summary(self) -> dict:
        out = {
            "penetration_volume_mm3": self.volume_mm3,
            "penetration_volume_std_mm3": self.volume_std_mm3,
            "noise_std_mm3": self.noise_std_mm3,
            "alignment_std_mm3": self.alignment_std_mm3,
            "node_noise_mm": self.node_noise_mm,
            "covered_fraction": self.covered_fraction,
            "max_deviation_mm": self.max_deviation_mm,
            "alignment_rms_mm": self.alignment_rms_mm,
        }
        if self.model:
            out["model"] = self.model
        return out


def _nodes_per_disc(xy: np.ndarray, areas: np.ndarray, radius_mm: float) -> float:
    return max(1.0, math.pi * radius_mm**2 / float(np.median(areas)))


def _alignment_std(points: np.ndarray, rms_mm: float, xy: np.ndarray, areas: np.ndarray) -> float:
    """Standard uncertainty of the volume [mm^3] from the plane fit of the reference points (height and
    tilt)."""
    from .scans import reference_plane_covariance

    c, cov = reference_plane_covariance(points, rms_mm)
    g = np.array([areas.sum(), *(areas[:, None] * (xy - c)).sum(axis=0)])
    return float(np.sqrt(g @ cov @ g))


def _deviation(design, placed, nodes_xy, radius_mm: float) -> np.ndarray:
    """``design - explant`` [mm] at the nodes: every upward-facing explant point's height below the design
    mesh at its own (x, y) (exact: no local surface fit of a curved or faceted surface), averaged over the
    points within ``radius_mm`` of the node and within four robust sigmas of their median; NaN where none."""
    from scipy.spatial import cKDTree

    from .scans import surface_height
    from .scans.icp import robust_inliers

    up = placed.normals[:, 2] > 0.5
    pts = placed.points[up]
    depth = surface_height(design, pts[:, :2]) - pts[:, 2]
    ok = np.isfinite(depth)
    pts, depth = pts[ok], depth[ok]
    out = np.full(len(nodes_xy), np.nan)
    for i, near in enumerate(cKDTree(pts[:, :2]).query_ball_point(nodes_xy, r=radius_mm, workers=-1)):
        if near:
            d = depth[near]
            # the points within four robust sigmas of the disc's median: a scan artefact's spikes left out,
            # nearly every point of scanner noise kept
            out[i] = float(np.mean(d[robust_inliers(d, 4.0)] if len(d) >= 5 else d))
    return out


def plateau_nodes(grid, reference_mask_fn=None) -> np.ndarray:
    """The nodes (N,) bool of ``grid`` (an :class:`~.measurements.InlayGrid`) in the unworn reference region
    (default: :func:`~.scans.default_reference_mask`), taken as upward-facing at height 0."""
    from .scans import default_reference_mask

    xy = grid.nodes_xy
    up = np.tile([0.0, 0.0, 1.0], (len(xy), 1))
    mask = (reference_mask_fn or default_reference_mask)(np.column_stack([xy, np.zeros(len(xy))]), up)
    return np.asarray(mask, dtype=bool)


#: How the plateau fixes the explant's height and tilt (``retrieval(..., reference_fit=)``): the options
#: of :func:`~.scans.align_scans`'s stage 2. "robust" is the default (module docstring); the others are
#: there to compare with (``studies/retrieval_uncertainty.py --reference-fit``).
REFERENCE_FITS = {
    "robust": {"reference_trim": 1.0, "reference_reject_sigmas": 4.0},
    "least-squares": {"reference_trim": 1.0},
    "trimmed": {},  # 90 % of the pairs kept, as a bundle's scans are aligned
}


def retrieval(
    scan, config, *, radius_mm: float = 1.2, reference_mask_fn=None, reference_fit: str = "robust"
) -> Retrieval:
    """Align an explant scan (a path or a :class:`~.scans.ScanData`, mm, any pose) to the design inlay of
    ``config`` (a :class:`~warpwear.config.Config`) and estimate its penetration volume (see the module
    docstring); ``reference_fit``: a key of :data:`REFERENCE_FITS`. Raises
    :class:`~warpwear.errors.BundleError` for a scan of another implant or one ICP cannot align."""
    from .measurements import InlayGrid
    from .scans import ScanData, align_scans, default_reference_mask, load_scan, register_to_model

    if reference_fit not in REFERENCE_FITS:
        raise ValueError(f"reference_fit = {reference_fit!r}: one of {', '.join(REFERENCE_FITS)}")
    ref_fn = reference_mask_fn or default_reference_mask
    explant = scan if isinstance(scan, ScanData) else load_scan(scan)
    grid = InlayGrid.of(config)
    mesh = grid.implant.inlay_mesh
    design = ScanData.from_mesh(mesh, source="design inlay")
    reg = register_to_model(explant, mesh, tol=1e-4, max_iterations=200)
    ali = align_scans(design, reg.scan, ref_fn, tol=1e-4, max_iterations=200, **REFERENCE_FITS[reference_fit])
    placed = ali.apply(reg.scan)
    dev = _deviation(design, placed, grid.nodes_xy, radius_mm)
    dev = np.where(grid.articulating_mask, dev, np.nan)
    ok = np.isfinite(dev)
    a = grid.areas
    volume = float(np.sum(a[ok] * dev[ok]))
    # the noise of a node's deviation: its scatter over the unworn plateau's nodes
    plateau = ok & plateau_nodes(grid, ref_fn)
    node_noise = float(np.std(dev[plateau], ddof=1)) if plateau.sum() > 2 else float(ali.reference_rms_mm)
    c = _nodes_per_disc(grid.nodes_xy, a, radius_mm)
    noise_std = node_noise * math.sqrt(c * float(np.sum(a[ok] ** 2)))
    ref_pts = placed.points[np.asarray(ref_fn(placed.points, placed.normals), dtype=bool)]
    align_std = _alignment_std(ref_pts, ali.reference_rms_mm, grid.nodes_xy[ok], a[ok])
    art = grid.articulating_mask
    return Retrieval(
        deviation_mm=dev,
        nodes_xy=grid.nodes_xy,
        areas_mm2=a,
        volume_mm3=volume,
        volume_std_mm3=math.hypot(noise_std, align_std),
        noise_std_mm3=noise_std,
        alignment_std_mm3=align_std,
        node_noise_mm=node_noise,
        covered_fraction=float(a[ok].sum() / a[art].sum()),
        max_deviation_mm=float(np.nanmax(dev)),
        alignment_rms_mm=float(ali.reference_rms_mm),
        triangles=np.asarray(grid.implant.inlay.triangles),
        knee_side=grid.implant.inlay.knee_side,
    )


def _last_run_map(run: Path):
    """The last wear map of a ``warpwear run`` results folder: node (x, y) [mm] and wear + creep [mm]."""
    import meshio

    from ..errors import BundleError

    files = sorted(run.glob("wear_*.vtu"))
    if not files:
        raise BundleError(f"{run}: no wear_NNNN.vtu maps; give the results folder of a `warpwear run`")
    m = meshio.read(files[-1])
    pd = m.point_data
    return np.asarray(m.points)[:, :2], np.asarray(pd["wear_mm"]) + np.asarray(pd["creep_mm"])


def model_beside(result: Retrieval, *, run=None, config=None, cycles: float | None = None) -> dict:
    """Set a retrieval beside a model: a ``warpwear run`` folder ``run``, or the wear simulation of
    ``config`` to ``cycles``. Adds to ``result.model`` (and returns) the model's wear and creep volumes
    [mm^3], its penetration volume over the same nodes, their ratio to the retrieval's and the RMS
    difference and correlation of the maps."""
    from scipy.interpolate import griddata

    if run is not None:
        run = Path(run)
        s = json.loads((run / "summary.json").read_text())
        xy, dev = _last_run_map(run)
        wear_v, creep_v, n = s["wear_volume_mm3"], s["creep_volume_mm3"], s["cycles"]
        source = str(run)
    else:
        from ..build import setup, wear_simulation

        s = setup(config)
        res = wear_simulation(s, cycles=cycles).run()
        xy, dev = np.asarray(s.implant.inlay.points[:, :2]), res.state.wear_mm + res.state.creep_mm
        wear_v, creep_v, n = res.wear_volume_mm3, res.creep_volume_mm3, float(res.state.cycles)
        source = f"wear simulation of the configuration to {cycles:g} cycles"
    model_map = griddata(xy, dev, result.nodes_xy, method="linear")
    ok = np.isfinite(result.deviation_mm) & np.isfinite(model_map)
    a = result.areas_mm2
    pen = float(np.sum(a[ok] * model_map[ok]))
    d, m = result.deviation_mm[ok], model_map[ok]
    result.model = {
        "source": source,
        "cycles": float(n),
        "wear_volume_mm3": float(wear_v),
        "creep_volume_mm3": float(creep_v),
        "penetration_volume_mm3": pen,
        "ratio_retrieval_to_model": result.volume_mm3 / pen if pen else float("nan"),
        "map_rms_difference_mm": float(np.sqrt(np.mean((d - m) ** 2))),
        "map_correlation": float(np.corrcoef(d, m)[0, 1]) if np.std(m) > 0 and np.std(d) > 0 else float("nan"),
    }
    return result.model


def write_retrieval(result: Retrieval, out) -> Path:
    """Write ``retrieval.json`` and ``retrieval.png`` (the deviation map) to ``out``, whole or not at all."""
    from ..io import save_figure
    from ..io.files import result_folder, write_json
    from ..io.maps import figure_surface_map

    with result_folder(out) as tmp:
        write_json(tmp / "retrieval.json", result.summary())
        fig = figure_surface_map(
            result.nodes_xy,
            result.triangles,
            result.deviation_mm,
            title=f"explant - design: {result.volume_mm3:.1f} +- {result.volume_std_mm3:.1f} mm^3",
            label="axial deviation, wear + creep [mm]",
            side=result.knee_side,
        )
        save_figure(fig, tmp / "retrieval.png")
    return Path(out)
