"""Synthetic (virtual) bench tests: a bundle made by a model with an effect hidden in it.

:func:`make_bundle` runs the model of a test with an effect (a cause of the registry at given or random
realistic parameters, two causes at once, an effect outside the registry, measured bench motion, or
none), and writes what a knee-simulator lab would measure, with noise: the per-interval cycles of the
kinematics (each interval's motion is the mean of the model's cycles on the surfaces worn during it: a
force-controlled test's AP and IE drift as it wears) and their mean, the weighings of the wear specimens
and loaded soak controls (fluid uptake, station-to-station scatter, balance noise), and before/after
point-cloud scans of every wear specimen (scanner noise along the surface normal, the after-scan in
another pose). The manifest says ``synthetic = true``; what was hidden is returned, never written.

The data may come from another model than the one the bundle's ``config.toml`` describes (and the
diagnosis fits): ``generator`` is the configuration that makes them (another mesh, more increments:
:func:`generator_config`), with its own noise model (``noise="bench"``: a smooth periodic error of the
kinematics plus heavy-tailed noise, heavy-tailed balance and scanner noise, soak controls that take up
fluid a little differently). A bundle may also have an outlier weighing, missing intervals or a partial
after-scan.

Effects outside the registry (:data:`OUT_OF_REGISTRY`, for the "not explained" case): ``"third-body"``, a
local patch of extra wear on the anterior medial plateau (a scratch or third-body damage); ``"phase-lag"``,
kinematic traces recorded 2 to 4 % of a cycle late (the acquisition, not the physics); ``"archard-law"``,
a bench whose polyethylene wears by Archard's law (no cross-shear dependence) at 0.7 to 1.4 times the
model's rate. :data:`BENCH_MOTION` is the bench moving along its own AP and IE trajectories (not a scaled
copy of the model's), which the ``measured-kinematics`` cause should name.

Units: mm, N, s, deg; masses mg; volumes mm^3; cycles as counts.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .bundle import GravimetryTable, MeasuredCycle, TestInfo, Uncertainty, write_bundle
from .cache import test_model
from .measurements import step_weights
from .synthetic_effects import BENCH_MOTION, OUT_OF_REGISTRY, hidden_effect

__all__ = [
    "make_bundle",
    "generator_config",
    "expected_names",
    "OUT_OF_REGISTRY",
    "BENCH_MOTION",
    "WEIGH_CYCLES",
]

#: Weighings of the ISO 14243-2 schedule the paper followed: 0, 0.5 million, then every million cycles.
WEIGH_CYCLES = np.array([0.0, 0.5e6, 1e6, 2e6, 3e6, 4e6, 5e6])

#: Standard uncertainties of the measured kinematics a synthetic bundle declares (``make_bundle``'s
#: ``kinematics_uncertainty`` overrides any of them): AP [mm], IE [deg], flexion [deg], axial force [N].
_KINEMATICS_UNCERTAINTY = {"ap_mm": 0.05, "ie_deg": 0.1, "flexion_deg": 0.1, "axial_force_N": 10.0}


def _intervals(cycles: float, intervals: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Ends of the ``intervals`` equal intervals of the kinematics records over ``cycles`` and their
    mid-times from the middle of the test [million cycles] (None without intervals)."""
    ends = np.linspace(cycles / intervals, cycles, intervals) if intervals else np.zeros(0)
    starts = np.concatenate([[0.0], ends[:-1]])
    tau = ((starts + ends) / 2 - cycles / 2) / 1e6 if intervals else None
    return ends, tau


def _truth(h, dev: np.ndarray, generator, noise: str) -> dict:
    """What the bundle hides (the effect's truth), its wear rate [mm^3/Mc], deepest deviation [mm] and the
    generator's mesh, increments and noise."""
    truth = dict(h.truth)
    truth["wear_rate_mm3_per_Mc"] = float(h.pred.wear_rate_mm3_per_Mc) + h.extra_rate
    truth["max_deviation_mm"] = float(dev.max())
    truth["generator"] = {
        "inlay_resolution_mm": generator.implant.inlay_resolution_mm,
        "femur_resolution_mm": generator.implant.femur_resolution_mm,
        "increments": generator.loading.increments,
        "noise": noise,
    }
    return truth


def generator_config(config, *, inlay_resolution_mm=None, femur_resolution_mm=None, increments=None):
    """``config`` with another mesh [mm] or increment count: a model to make a bundle's data with."""
    imp, load = config.implant, config.loading
    if inlay_resolution_mm is not None or femur_resolution_mm is not None:
        imp = dataclasses.replace(
            imp,
            inlay_resolution_mm=inlay_resolution_mm or imp.inlay_resolution_mm,
            femur_resolution_mm=femur_resolution_mm or imp.femur_resolution_mm,
        )
    if increments is not None:
        load = dataclasses.replace(load, increments=int(increments))
    return config.replace(implant=imp, loading=load)


def expected_names(effect) -> tuple[str, ...]:
    """The causes a diagnosis should name for a hidden effect (none for noise only or an effect outside
    the registry)."""
    if effect is None or effect in OUT_OF_REGISTRY:
        return ()
    if effect == BENCH_MOTION:
        return ("measured-kinematics",)
    return tuple(effect) if isinstance(effect, tuple | list) else (effect,)


def _seen_mesh(implant):
    mesh = implant.inlay_mesh
    return mesh.submesh([np.flatnonzero(mesh.face_normals[:, 2] > -0.5)], append=True)


def _rotation(rotvec):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


def _unit_noise(rng, size, noise: str):
    """Standard noise: Gaussian, or (``"bench"``) Student's t with 5 degrees of freedom scaled to unit
    variance (heavy tails: the occasional bad sample of a real instrument)."""
    if noise == "bench":
        return rng.standard_t(5, size) / np.sqrt(5.0 / 3.0)
    return rng.normal(0.0, 1.0, size)


def _scan(seen, nodes_xy, deviation, rng, noise_mm, n_points, pose=None, noise="white", crop=None):
    import trimesh
    from scipy.interpolate import LinearNDInterpolator

    from .scans import ScanData

    pts, face = trimesh.sample.sample_surface(seen, n_points, seed=int(rng.integers(1 << 31)))
    pts = np.array(pts)
    normals = seen.face_normals[face]
    if deviation is not None:
        up = normals[:, 2] > 0.3
        f = LinearNDInterpolator(nodes_xy, deviation, fill_value=0.0)
        pts[up, 2] -= f(pts[up, 0], pts[up, 1])
    pts += noise_mm * _unit_noise(rng, len(pts), noise)[:, None] * normals
    if crop is not None:  # a partial scan: the scanner missed a region (model frame)
        pts = pts[~crop(pts)]
    if pose is not None:
        pts = pts @ pose[0].T + pose[1]
    return ScanData.from_points(pts)


def explant_scan(grid, rng, *, depth_mm=0.12, noise_mm=0.02, width_mm=5.0, spikes=0, spike_mm=0.3, points=40_000):
    """A synthetic explant for the retrieval: a point-cloud scan of the design inlay of ``grid`` (an
    :class:`~.measurements.InlayGrid`) with a Gaussian dimple ``depth_mm`` deep (standard deviation
    ``width_mm``) in the left dish, scanner noise ``noise_mm`` along the normal, and ``spikes`` points of
    the plateau, spread around it, raised by ``spike_mm`` (a scan artefact), in a random pose (3 deg and
    2 mm standard deviations); returns the scan and the dimple's depth at the nodes (N,) [mm]. With the
    same ``rng`` the scans with and without spikes differ only by the spikes."""
    from .scans import ScanData, default_reference_mask

    xy = grid.nodes_xy
    dev = depth_mm * np.exp(-(xy[:, 0] ** 2 + (xy[:, 1] - 20.0) ** 2) / (2 * width_mm**2))
    pose = (_rotation(rng.normal(0, np.radians(3.0), 3)), rng.normal(0, 2.0, 3))
    if not spikes:
        return _scan(_seen_mesh(grid.implant), xy, dev, rng, noise_mm, points, pose=pose), dev
    clean = _scan(_seen_mesh(grid.implant), xy, dev, rng, noise_mm, points)
    pts = clean.points.copy()
    on = np.flatnonzero(np.asarray(default_reference_mask(pts, clean.normals), dtype=bool))
    pts[_spread_choice(pts[on, :2], on, spikes, rng), 2] += spike_mm
    return ScanData.from_points(pts @ pose[0].T + pose[1]), dev


def _spread_choice(xy, index, k, rng):
    """``k`` entries of ``index`` spread around the plateau: its points ``xy`` (M, 2) [mm] ordered by their
    angle about their centroid, cut into ``k`` equal runs, and one point drawn from each run. A plain random
    draw clusters: then where the cluster falls, more than how many spikes there are, sets how far a
    least-squares fit of the plateau tilts (24 spikes moved its volume by 1.8 to 7 stated standard
    deviations over 31 seeds; spread, by 3.5 to 5.3 over 60), so the artefact is alike on every seed."""
    d = xy - xy.mean(axis=0)
    order = index[np.argsort(np.arctan2(d[:, 1], d[:, 0]), kind="stable")]
    runs = np.array_split(order, k)
    return np.array([run[rng.integers(len(run))] for run in runs])


def _trace_noise(rng, K, sigma, noise):
    """Noise of a measured mean-cycle trace: white, or (``"bench"``) a smooth periodic error of 0.6 sigma
    RMS (three harmonics: a calibration or filtering error) plus 0.8 sigma of heavy-tailed noise."""
    if noise != "bench":
        return rng.normal(0.0, sigma, K)
    t = np.arange(K) / K
    smooth = sum(rng.normal() * np.cos(2 * np.pi * h * t + rng.uniform(0, 2 * np.pi)) for h in (1, 2, 3))
    smooth *= 0.6 * sigma / max(float(np.sqrt(np.mean(smooth**2))), 1e-12)
    return smooth + 0.8 * sigma * _unit_noise(rng, K, noise)


def _kinematics(model, pred, rng, kin_unc, ends, noise, lag_pct=0.0):
    """The measured per-interval cycles and the test's mean cycle (their cycle-weighted mean)."""
    K = model.K
    percent = np.arange(K) * 100.0 / K
    bc = model.problem("commanded").bc0
    steps_ap, steps_ie = np.asarray(pred.step_ap_mm), np.asarray(pred.step_ie_deg)
    factors = None if pred.interval_factors is None else np.asarray(pred.interval_factors)

    def late(v):  # traces recorded lag_pct of a cycle late
        return np.interp(percent - lag_pct, percent, v, period=100.0) if lag_pct else v

    def cycle(ap, ie):
        ch = {
            "flexion_deg": np.asarray(bc.flexion_deg) + _trace_noise(rng, K, kin_unc["flexion_deg"], noise),
            "axial_force_N": np.asarray(bc.axial_force_N) + _trace_noise(rng, K, kin_unc["axial_force_N"], noise),
            "ap_mm": late(ap) + _trace_noise(rng, K, kin_unc["ap_mm"], noise),
            "ie_deg": late(ie) + _trace_noise(rng, K, kin_unc["ie_deg"], noise),
        }
        return MeasuredCycle(percent, ch)

    inter = []
    starts = np.concatenate([[0.0], ends[:-1]])
    for j, (s, e) in enumerate(zip(starts, ends, strict=True)):
        w = step_weights(model.steps, s, e)
        fa, fi = (1.0, 1.0) if factors is None else (float(factors[j, 0]), float(factors[j, 1]))
        inter.append((float(e), cycle(fa * (w @ steps_ap), fi * (w @ steps_ie))))
    if not inter:
        return cycle(np.asarray(pred.ap_mm), np.asarray(pred.ie_deg)), []
    length = np.diff(np.concatenate([[0.0], ends]))
    mean = {
        ch: sum(n * c.channels[ch] for n, (_, c) in zip(length, inter, strict=True)) / length.sum()
        for ch in inter[0][1].channels
    }
    return MeasuredCycle(percent, mean), inter


def _weighings(model, vol, bias, rng, specimens, soak_controls, rho, balance_mg, station_scatter, noise, outlier):
    """The weighings of the wear specimens and loaded soak controls: fluid uptake, station-to-station
    scatter of the wear, balance noise [mg]; ``outlier`` = (specimen, weighing index, mg) adds a bad one."""
    t = model.weigh_cycles
    uptake = 3.0 * (1.0 - np.exp(-t / 1.5e6))  # [mg], saturating fluid uptake
    wear_names = tuple(f"W{i + 1}" for i in range(specimens))
    soak_names = tuple(f"S{i + 1}" for i in range(soak_controls))
    masses = {}
    for w in wear_names:
        m0 = rng.uniform(14000, 16000)
        scale = 1.0 + rng.normal(0, station_scatter)
        bal = balance_mg * _unit_noise(rng, len(t), noise)
        masses[w] = m0 - rho * vol * scale + uptake - rho * bias * t / 1e6 + bal
        masses[w][0] = m0 + rng.normal(0, balance_mg)
    for s in soak_names:
        m0 = rng.uniform(14000, 16000)
        own = 1.0 + (rng.normal(0, 0.05) if noise == "bench" else 0.0)  # each control takes up its own share
        masses[s] = m0 + own * uptake + balance_mg * _unit_noise(rng, len(t), noise)
    if outlier is not None:
        spec, i, mg = outlier
        masses[spec][i] += mg
    return GravimetryTable(t, masses, wear_names, soak_names)


def _partial(pts):
    """The region a partial scan misses: the posterior third of the lateral plateau."""
    return (pts[:, 1] < -8.0) & (pts[:, 0] < -8.0)


def _scans(model, dev, rng, wear_names, scanner_mm, scan_points, noise, partial):
    """Before/after point-cloud scans of every wear specimen, the after-scan in another pose."""
    seen = _seen_mesh(model.implant)
    scans = {}
    for i, w in enumerate(wear_names):
        before = _scan(seen, model.nodes_xy, None, rng, scanner_mm, scan_points, noise=noise)
        R = _rotation(rng.normal(0, np.radians(2.0), 3))
        tr = rng.normal(0, 1.0, 3)
        crop = _partial if partial and i == 0 else None
        after = _scan(seen, model.nodes_xy, dev, rng, scanner_mm, scan_points, (R, tr), noise, crop)
        scans[w] = (before, after)
    return scans


def make_bundle(
    path,
    config,
    *,
    effect=None,
    parameters=None,
    rng: np.random.Generator | None = None,
    generator=None,
    noise: str = "white",
    specimens: int = 3,
    soak_controls: int = 2,
    cycles: float = 5e6,
    frequency_Hz: float = 1.0,
    density_g_per_cm3: float = 0.935,
    balance_mg: float = 0.1,
    scanner_mm: float = 0.02,
    station_scatter: float = 0.03,
    kinematics_uncertainty: dict | None = None,
    intervals: int = 5,
    missing_intervals=(),
    outlier=None,
    partial_scan: bool = False,
    scan_points: int = 30_000,
    name: str = "synthetic bench test",
    description: str = "",
    device: str | None = None,
    cache=None,
) -> tuple[Path, dict]:
    """Write a synthetic bundle to ``path``; return ``(path, truth)`` (see the module docstring).

    ``effect``: a cause name (:data:`~warpwear.diagnose.causes.CAUSES`), a pair of them, one of
    :data:`OUT_OF_REGISTRY`, :data:`BENCH_MOTION`, or None (noise only). ``parameters``: the cause's
    parameters (a pair: a pair of lists; default: drawn by its ``random_effect``). ``generator``: the
    configuration that makes the data (default ``config``, which the bundle's ``config.toml`` holds).
    ``missing_intervals``: indices of the ``intervals`` left out of the bundle; ``outlier``: (wear
    specimen, weighing index, mg); ``partial_scan``: the first specimen's after-scan misses the posterior
    lateral plateau. ``cache``: a :class:`~.cache.ModelCache` the models are taken from (and left in).
    """
    if noise not in ("white", "bench"):
        raise ValueError(f"noise = {noise!r}: use 'white' or 'bench'")
    rng = rng or np.random.default_rng()
    kin_unc = {**_KINEMATICS_UNCERTAINTY, **(kinematics_uncertainty or {})}
    weigh = WEIGH_CYCLES[WEIGH_CYCLES <= cycles]
    kw = {"cycles": cycles, "weigh_cycles": weigh, "frequency_Hz": frequency_Hz, "device": device, "cache": cache}
    model = test_model(generator or config, **kw).fresh()
    ends, tau = _intervals(cycles, intervals)
    h = hidden_effect(model, effect, parameters, rng, tau, cycles, kw)
    mean, inter = _kinematics(h.model, h.pred, rng, kin_unc, ends, noise, h.lag_pct)
    inter = [c for j, c in enumerate(inter) if j not in set(missing_intervals)]
    grav = _weighings(
        h.model,
        np.asarray(h.pred.volumes_mm3) + h.extra_rate * h.model.weigh_cycles / 1e6,
        h.bias,
        rng,
        specimens,
        soak_controls,
        density_g_per_cm3,
        balance_mg,
        station_scatter,
        noise,
        outlier,
    )
    dev = np.asarray(h.pred.deviation_mm) + h.extra_map
    scans = _scans(h.model, dev, rng, grav.wear_specimens, scanner_mm, scan_points, noise, partial_scan)
    truth = _truth(h, dev, generator or config, noise)
    out = write_bundle(
        path,
        name=name,
        synthetic=True,
        description=description or "a virtual bench test made by warpwear.diagnose.synthetic",
        test=TestInfo(frequency_Hz, density_g_per_cm3, cycles, grav.wear_specimens, grav.soak_controls),
        config=config,
        kinematics=mean,
        gravimetry=grav,
        kinematics_intervals=inter,
        scans=scans,
        uncertainty=Uncertainty(balance_mg=balance_mg, scanner_mm=scanner_mm, kinematics=kin_unc),
        keep_previous=False,
    )
    return out, truth
