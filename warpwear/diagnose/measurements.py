"""The bundle's measurements on the model's grid (increments and nodes), with their uncertainties.

* the AP and IE traces of the mean cycle and of each measurement interval at the model's increments,
  and per interval the weights of the model's wear steps in it (the model predicts an interval's
  kinematics from the surfaces worn during it: a force-controlled test's motion drifts as it wears);
* each wear specimen's gravimetric wear rate (its own, robust regression) with its standard error;
* each specimen's axial deviation map at the model's nodes (from its scans, or the bundle's one map),
  NaN where not measured (a partial scan), and how well its scans' alignment fixes its height and tilt;
* which of them are held out of the fit (the last interval and the last wear specimen).

The noise of a deviation map: the scans' processing (local surface fits averaging many points) leaves a
node's deviation noisier than the fit averages suggest but far less noisy than one scanned point: with
two or more specimens it is the spread of the specimens' maps (which measure the same test), pooled over
each of the surface's eight regions and never below 2 um; with one specimen, or a ``deviation.csv``, it is taken as ``scanner_mm * sqrt(2)`` (the difference
of two scans' points, conservative).

Units: mm, deg, N; wear rates mm^3 per million cycles; cycles as counts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

__all__ = ["InlayGrid", "Measurements", "measurements_from_bundle", "deviation_maps", "step_weights"]


@dataclass(frozen=True, eq=False)
class InlayGrid:
    """The model's inlay as the measurements see it: the assembled implant, the nodes' (x, y) [mm] and the
    articulating surface proper (the dished plateaus), where a scan's deviation is meaningful: a scan's
    surface height is unreliable within about 1.5 mm of the rim, where its normals mix the top surface
    with the side wall."""

    implant: object
    nodes_xy: np.ndarray
    areas: np.ndarray
    articulating_mask: np.ndarray

    @classmethod
    def of_implant(cls, implant) -> InlayGrid:
        inlay = implant.inlay
        mask = (np.asarray(inlay.normals[:, 2]) > 0.5) & (np.asarray(inlay.edge_distance) > 1.5)
        return cls(implant, np.asarray(inlay.points[:, :2]), np.asarray(inlay.areas), mask)

    @classmethod
    def of(cls, config) -> InlayGrid:
        from ..build import implant

        return cls.of_implant(implant(config.implant))

    @property
    def region_labels(self) -> np.ndarray:
        """The region of each node (N,): 0-3 the medial plateau's four AP bands of equal node count
        (posterior first), 4-7 the lateral plateau's, -1 off the articulating surface."""
        xy, labels = self.nodes_xy, np.full(len(self.nodes_xy), -1)
        for side, sel in ((0, xy[:, 1] > 0), (1, xy[:, 1] <= 0)):
            idx = np.flatnonzero(sel & self.articulating_mask)
            edges = np.quantile(xy[idx, 0], [0.25, 0.5, 0.75])
            labels[idx] = 4 * side + np.searchsorted(edges, xy[idx, 0])
        return labels


@dataclass
class Measurements:
    """The bundle's measurements on the model's grid, with uncertainties (see the module docstring)."""

    percent: np.ndarray
    ap_mm: np.ndarray
    ie_deg: np.ndarray
    flexion_deg: np.ndarray
    axial_force_N: np.ndarray
    sigma_ap_mm: float
    sigma_ie_deg: float
    intervals_end_cycles: np.ndarray
    """End of each measurement interval [cycles] (M,), empty without intervals."""
    intervals_ap_mm: np.ndarray
    """(M, K)."""
    intervals_ie_deg: np.ndarray
    specimens: tuple[str, ...]
    wear_rate_mm3_per_Mc: np.ndarray
    """Per wear specimen."""
    wear_rate_std_mm3_per_Mc: np.ndarray
    maps: dict[str, np.ndarray] = field(default_factory=dict)
    """Specimen (or ``"bundle"`` for the bundle's single map) -> deviation at the nodes (N,), NaN where
    not measured."""
    map_sigma_mm: dict[str, np.ndarray] = field(default_factory=dict)
    """Specimen -> standard uncertainty of its deviation at every node (N,) [mm]."""
    map_planes: dict[str, tuple] = field(default_factory=dict)
    """Specimen -> (centre (2,) [mm], covariance (3, 3)) of the plane (height and tilt) its alignment leaves
    uncertain: the residuals allow for it (:mod:`.residuals`)."""
    map_reads: Mapping[str, object] = field(default_factory=dict)
    """Specimen -> how its scan chain reads a depth field at the nodes
    (:class:`~warpwear.diagnose.scans.ReadOperator`, made on first use: :class:`~.scans.ReadOperators`):
    with :attr:`~.model.DiagnoseOptions.scan_read` the model's deviation is compared as the chain reads it."""
    gravimetry: object = None
    """The :class:`~warpwear.diagnose.gravimetry.GravimetryResult`."""
    held_out_specimen: str | None = None
    held_out_interval: int | None = None
    nodes_xy: np.ndarray | None = None
    """The model's nodes (x, y) [mm] the maps are sampled at."""
    interval_weights: np.ndarray | None = None
    """(M, S): the fraction of each interval's cycles in each of the model's S wear steps."""
    intervals_flexion_deg: np.ndarray | None = None
    """(M, K) measured flexion per interval (the measured-kinematics drive)."""
    intervals_axial_force_N: np.ndarray | None = None

    @property
    def has_intervals(self) -> bool:
        return len(self.intervals_end_cycles) > 0


def resample_cycle(percent, values, K):
    """Periodic linear resampling of a measured cycle to K equal increments (percent 0 .. 100 (1 - 1/K))."""
    pct = np.asarray(percent, float)
    v = np.asarray(values, float)
    grid = np.arange(K) * 100.0 / K
    if pct[-1] < 100.0 - 1e-9:
        pct = np.append(pct, pct[0] + 100.0)
        v = np.append(v, v[0])
    return np.interp(grid, pct, v, period=100.0)


def step_weights(steps, start_cycles: float, end_cycles: float) -> np.ndarray:
    """The fraction of the cycles from ``start_cycles`` to ``end_cycles`` that falls in each wear step
    ``(start, n_inc)`` of ``steps`` (S,): the weights of the steps' cycles in the mean over that span."""
    s = np.array([a for a, _ in steps], float)
    e = s + np.array([n for _, n in steps], float)
    overlap = np.clip(np.minimum(e, end_cycles) - np.maximum(s, start_cycles), 0.0, None)
    total = overlap.sum()
    if total <= 0:  # a span past the model's steps: the nearest step's cycle
        w = np.zeros(len(s))
        w[int(np.argmin(np.abs(s - start_cycles)))] = 1.0
        return w
    return overlap / total


def _map_noise(maps: dict, scanner_mm: float, noise: dict, labels: np.ndarray) -> dict:
    """The standard uncertainty of each specimen's deviation at every node [mm] (see the module docstring):
    with two or more specimens the spread of their maps pooled over each region of the surface (the
    processing is noisier on the slopes of the lip than in the dishes), never below 2 um. A node counts
    where two or more specimens measured it, with its degrees of freedom: a region that one partial scan
    misses in part is pooled over all of it, not over the part every scan saw (on a partial scan that
    missed the posterior third of the lateral plateau, the anterior part the three scans shared had half
    the spread of the posterior corner: 9 against 20 um, ``tests/test_diagnose.py`` at
    WARPWEAR_TEST_SEED=335859134)."""
    sig = {k: np.full(len(labels), max(float(noise.get(k, 0.0)), scanner_mm * np.sqrt(2.0))) for k in maps}
    if len(maps) >= 2:
        stack = np.array(list(maps.values()))
        seen = np.isfinite(stack)
        count = seen.sum(axis=0)
        x = np.where(seen, stack, 0.0)
        # the sum of squares about each node's mean: its variance times its degrees of freedom
        ss = np.sum(np.where(seen, (x - x.sum(axis=0) / np.maximum(count, 1)) ** 2, 0.0), axis=0)
        dof = np.maximum(count - 1, 0)
        ok = dof > 0

        def pooled(sel):
            return np.sqrt(ss[sel].sum() / dof[sel].sum())

        node = np.full(len(labels), float(pooled(ok)))
        for r in np.unique(labels[labels >= 0]):
            sel = ok & (labels == r)
            if sel.sum() >= 10:
                node[labels == r] = pooled(sel)
        sig = {k: np.maximum(node, 0.002) for k in maps}
    return sig


_HEIGHT = {"radius_mm": 1.2}
"""The surface-height read of the diagnosis' scan chain (:func:`~warpwear.diagnose.scans.surface_height`)."""


def _specimen_maps(model, before, after, query_threads: int):
    """One specimen's deviation map at the model's nodes (NaN off the articulating surface), its noise, its
    alignment's plane covariance and its after-scan in the model frame (from which its chain's read operator
    is made where it is used)."""
    from .scans import default_reference_mask, load_scan, reference_plane_covariance, scan_deviation
    from .scans.io import thread_query_workers

    with thread_query_workers(query_threads):
        after_scan = load_scan(after)
        # the whole-inlay stage is a coarse alignment (the worn surface pulls on it); the plateau stage
        # sets the axial reference: a step below 1e-4 mm (a twohundredth of the scanner noise) is converged
        d = scan_deviation(
            load_scan(before),
            after_scan,
            model.implant.inlay_mesh.copy(),  # a mesh of its own: trimesh fills its caches lazily
            model.nodes_xy,
            registration_options={"tol": 1e-4, "max_iterations": 200},
            alignment_options={"tol": 1e-4, "max_iterations": 200},
            height_options=_HEIGHT,
        )
        placed = d.alignment.apply(after_scan)
        ref = placed.points[np.asarray(default_reference_mask(placed.points, placed.normals), dtype=bool)]
        plane = reference_plane_covariance(ref, d.alignment.reference_rms_mm)
    return np.where(model.articulating_mask, d.deviation_mm, np.nan), float(d.noise_mm), plane, placed


def _scan_maps(bundle, model) -> tuple[dict, dict, dict, dict]:
    """Every specimen's :func:`_specimen_maps`, the specimens aligned side by side where the machine has
    the cores (:func:`~.scans.io.scan_threads`; each specimen's result is the same either way)."""
    from concurrent.futures import ThreadPoolExecutor

    from .scans import ReadOperators
    from .scans.io import scan_threads

    at_once, query_threads = scan_threads(len(bundle.scans))
    with ThreadPoolExecutor(at_once) as pool:
        jobs = {s: pool.submit(_specimen_maps, model, b, a, query_threads) for s, (b, a) in bundle.scans.items()}
        done = {s: job.result() for s, job in jobs.items()}
    maps, noise, planes, placed = ({s: r[i] for s, r in done.items()} for i in range(4))
    return maps, noise, planes, ReadOperators(placed, model.nodes_xy, **_HEIGHT)


def deviation_maps(bundle, model) -> tuple[dict, dict, dict, dict]:
    """The bundle's deviation maps at the model's nodes, their noise [mm] and, for scanned specimens, how
    well their alignment fixes the maps' height and tilt (:func:`~.scans.reference_plane_covariance`) and
    how their scan chain reads a depth field (:func:`~.scans.height_read_operator`)."""
    if bundle.scans:
        maps, noise, planes, reads = _scan_maps(bundle, model)
        sig = _map_noise(maps, bundle.uncertainty.scanner_mm, noise, model.region_labels)
        return maps, sig, planes, reads
    if bundle.deviation_map is not None:
        from scipy.interpolate import griddata

        dm = bundle.deviation_map
        v = griddata(np.column_stack([dm.x_mm, dm.y_mm]), dm.deviation_mm, model.nodes_xy, method="linear")
        maps = {"bundle": np.where(model.articulating_mask, v, np.nan)}
        return maps, {"bundle": np.full(len(v), bundle.uncertainty.scanner_mm * np.sqrt(2.0))}, {}, {}
    return {}, {}, {}, {}


def _balance_rate_std(grav) -> float:
    """Standard error of one specimen's wear-rate slope from the balance alone [mm^3/Mc]."""
    c = np.asarray(grav.cycles, float)
    lo, hi = grav.pooled_fit.window_cycles
    sel = (c >= lo) & (c <= hi)
    x = c[sel] / 1e6
    s = float(np.max(grav.volume_balance_std_mm3[sel])) if sel.any() else 0.0
    sxx = float(np.sum((x - x.mean()) ** 2)) if sel.sum() > 1 else np.inf
    return s / np.sqrt(sxx) if sxx > 0 else 0.0


def _intervals(bundle, K):
    """The per-interval traces resampled to K increments: ends (M,) and a dict of (M, K) arrays."""
    names = ("ap_mm", "ie_deg", "flexion_deg", "axial_force_N")
    ends, rows = [], {n: [] for n in names}
    for end, cyc in bundle.kinematics_intervals:
        ends.append(end)
        for n in names:
            rows[n].append(resample_cycle(cyc.percent, cyc[n], K))
    M = len(ends)
    return np.asarray(ends, float), {n: np.asarray(v, float).reshape(M, K) for n, v in rows.items()}


def measurements_from_bundle(bundle, model, maps=None) -> Measurements:
    """Read every measure of the bundle onto the model's grid (increments and nodes). ``maps``: the result
    of :func:`deviation_maps` where it was computed already (it is the slow part: scan alignment)."""
    from .gravimetry import process_bundle_gravimetry

    K = model.K
    kin = bundle.kinematics
    unc = bundle.uncertainty.kinematics
    ends, inter = _intervals(bundle, K)
    grav = process_bundle_gravimetry(bundle)
    specs = tuple(grav.wear_specimens)
    rates = np.array([grav.specimen_fits[s].wear_rate_mm3_per_Mc for s in specs])
    rstd = np.array([grav.specimen_fits[s].wear_rate_std_mm3_per_Mc for s in specs])
    # the regression's standard error estimated from a handful of points is itself uncertain: never trust
    # it below what the balance alone gives
    rstd = np.maximum(rstd, _balance_rate_std(grav))
    maps, sig, planes, reads = maps if maps is not None else deviation_maps(bundle, model)
    starts = np.concatenate([[0.0], ends[:-1]])
    weights = np.array([step_weights(model.steps, s, e) for s, e in zip(starts, ends, strict=True)])
    return Measurements(
        percent=np.arange(K) * 100.0 / K,
        ap_mm=resample_cycle(kin.percent, kin["ap_mm"], K),
        ie_deg=resample_cycle(kin.percent, kin["ie_deg"], K),
        flexion_deg=resample_cycle(kin.percent, kin["flexion_deg"], K),
        axial_force_N=resample_cycle(kin.percent, kin["axial_force_N"], K),
        sigma_ap_mm=float(unc["ap_mm"]),
        sigma_ie_deg=float(unc["ie_deg"]),
        intervals_end_cycles=ends,
        intervals_ap_mm=inter["ap_mm"],
        intervals_ie_deg=inter["ie_deg"],
        specimens=specs,
        wear_rate_mm3_per_Mc=rates,
        wear_rate_std_mm3_per_Mc=rstd,
        maps=maps,
        map_sigma_mm=sig,
        gravimetry=grav,
        held_out_specimen=specs[-1] if len(specs) >= 2 else None,
        held_out_interval=len(ends) - 1 if len(ends) >= 4 else None,
        map_planes=planes,
        map_reads=reads,
        nodes_xy=np.asarray(model.nodes_xy),
        interval_weights=weights.reshape(len(ends), len(model.steps)),
        intervals_flexion_deg=inter["flexion_deg"],
        intervals_axial_force_N=inter["axial_force_N"],
    )
