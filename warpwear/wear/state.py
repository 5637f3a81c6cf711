"""What a wear run is given, holds and returns: its run parameters (:class:`RunParams`), one record per
wear step (:class:`StepRecord`), the evolving state that a checkpoint holds (:class:`WearState`), the
bench's wear-rate regression over the steps (:func:`wear_rate_regression`) and the finished or partial run
(:class:`WearResult`, its summary). The loop that advances them is :mod:`warpwear.wear.simulate`.

Units: mm, mm^3, mg, MPa, cycles, s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .compute import CycleWear
from .metrics import condyle_volumes, deepest_point, run_warnings

__all__ = ["RunParams", "StepRecord", "WearState", "WearResult", "wear_rate_regression"]


@dataclass(frozen=True)
class RunParams:
    """How far and in what steps to run. Validated on construction."""

    cycles: float = 5.0e6
    """Cycles to simulate (n_max)."""
    step_depth_mm: float = 0.01
    """Deepest surface change of wear or creep per wear step [mm]."""
    frequency_Hz: float | None = None
    """Test frequency for the creep time (None: the loading's frequency). The paper's bench ran at 1.1 Hz."""
    density_g_per_cm3: float = 0.935
    """Polyethylene density for the mass loss."""
    regression_start_cycles: float = 5.0e5
    """The wear rate is the slope of the wear volume regressed from here to the end (the bench's 0.5 MC)."""
    regression_interval_cycles: float = 1.0e6
    """Spacing of the regression points after the first (the bench weighs every million cycles)."""
    max_steps: int = 2000
    min_step_cycles: float = 1.0
    # warning limits (sources in warpwear/wear/metrics.py)
    pressure_warning_MPa: float = 34.0
    """Peak contact pressure above which a run is flagged: the yield-level pressure of UHMWPE [MPa]."""
    rim_band_mm: float = 2.0
    """Band along the rim (edge of the articulating surface) whose load counts as rim load [mm]."""
    rim_load_warning_fraction: float = 0.10
    """Fraction of the contact force within ``rim_band_mm`` of the rim above which a run is flagged."""
    liftoff_warning_fraction: float = 0.02
    """Share of the contact force below which a condyle is flagged as lifted off."""

    def __post_init__(self):
        if not (1.0 <= self.cycles <= 1e9):
            raise ConfigError(f"[run] cycles = {self.cycles:g} must lie in [1, 1e9]")
        if not (1e-5 <= self.step_depth_mm <= 1.0):
            raise ConfigError(f"[run] step_depth_mm = {self.step_depth_mm} must lie in [1e-5, 1] mm")
        if self.frequency_Hz is not None and not (0.01 <= self.frequency_Hz <= 100):
            raise ConfigError(f"[run] frequency_Hz = {self.frequency_Hz} must lie in [0.01, 100]")
        if not (0.5 <= self.density_g_per_cm3 <= 2.0):
            raise ConfigError(f"[run] density_g_per_cm3 = {self.density_g_per_cm3} is not a polymer density")
        if self.max_steps < 1 or self.min_step_cycles <= 0:
            raise ConfigError("[run] max_steps must be >= 1 and min_step_cycles > 0")
        if not (0.0 < self.pressure_warning_MPa <= 1000.0) or not (0.0 <= self.rim_band_mm <= 20.0):
            raise ConfigError("[run] pressure_warning_MPa must lie in (0, 1000] MPa and rim_band_mm in [0, 20] mm")
        for name in ("rim_load_warning_fraction", "liftoff_warning_fraction"):
            if not (0.0 <= getattr(self, name) <= 1.0):
                raise ConfigError(f"[run] {name} = {getattr(self, name)} must lie in [0, 1] (a fraction)")


@dataclass
class StepRecord:
    """One wear step."""

    step: int
    cycles_start: float
    cycles: float
    """n_inc, the cycles this step extrapolates over."""
    limited_by: str
    """"wear", "creep" or "end" (capped by the run's length)."""
    wear_volume_mm3: float
    """Wear volume at the end of the step."""
    creep_volume_mm3: float
    max_wear_depth_mm: float
    max_creep_mm: float
    wear_rate_mm3_per_Mc: float
    """Wear volume per million cycles of this step's cycle."""
    peak_pressure_MPa: float
    max_contact_area_mm2: float
    newton_iterations: int
    seconds: float
    # per condyle and where (warpwear/wear/metrics.py); defaults read checkpoints written before them
    wear_volume_lateral_mm3: float = float("nan")
    """Wear volume of the lateral plateau at the end of the step [mm^3]."""
    wear_volume_medial_mm3: float = float("nan")
    max_wear_x_mm: float = float("nan")
    """Position of the deepest wear, tibial frame (anterior +) [mm]."""
    max_wear_y_mm: float = float("nan")
    """Position of the deepest wear, tibial frame (left +; medial for a right knee) [mm]."""
    max_wear_condyle: str = ""
    peak_pressure_lateral_MPa: float = float("nan")
    peak_pressure_medial_MPa: float = float("nan")
    rim_load_fraction: float = float("nan")
    """Largest fraction of the contact force carried within ``[run] rim_band_mm`` of the rim."""
    min_condyle_load_fraction: float = float("nan")
    """Smallest share of the contact force carried by either condyle over the cycle."""


@dataclass
class WearState:
    """Evolving state of a run (what a checkpoint holds)."""

    cycles: float
    wear_mm: np.ndarray
    creep_mm: np.ndarray
    poses: np.ndarray | None = None
    poses_before: np.ndarray | None = None
    """Poses of the step before the last (with ``poses``, a linear predictor of the next step's poses)."""
    history: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    """(cycles, wear, creep) at the end of every step, for the time series of the maps."""
    last_start_poses: np.ndarray | None = None
    """Start poses of the last step's cycle (with the surface of ``snapshots[-2]``, that cycle is recomputed
    exactly for the results of a run resumed after its last step)."""

    @classmethod
    def initial(cls, n_nodes: int) -> WearState:
        return cls(
            cycles=0.0,
            wear_mm=np.zeros(n_nodes),
            creep_mm=np.zeros(n_nodes),
            snapshots=[(0.0, np.zeros(n_nodes), np.zeros(n_nodes))],
        )

    def save(self, path: str | Path, fingerprint: str, *, inputs: str = "") -> Path:
        """Write the checkpoint atomically (see :mod:`warpwear.wear.checkpoint`)."""
        from .checkpoint import save_checkpoint

        return save_checkpoint(self, path, fingerprint=fingerprint, inputs=inputs)

    @classmethod
    def load(cls, path: str | Path, fingerprint: str, *, inputs: str | None = None, node_count=None) -> WearState:
        """Read a checkpoint, refusing one that is damaged, edited or of another configuration."""
        from .checkpoint import load_checkpoint

        return load_checkpoint(path, fingerprint=fingerprint, inputs=inputs, node_count=node_count)


def wear_rate_regression(history: list[StepRecord], cycles_end: float, run: RunParams) -> dict:
    """Wear rate as the bench measures it: the slope of the wear volume regressed from
    ``regression_start_cycles`` (0.5 MC) over points every ``regression_interval_cycles`` to the end
    (:func:`warpwear.wear.rate.fit_wear_rate` at :func:`~warpwear.wear.rate.bench_points`).

    The wear volume is piecewise linear in the cycles within a step (the step extrapolates a constant
    rate), so it is interpolated exactly at the regression points.
    """
    from .rate import bench_points, fit_wear_rate

    n = np.array([0.0] + [h.cycles_start + h.cycles for h in history])
    v = np.array([0.0] + [h.wear_volume_mm3 for h in history])
    pts = bench_points(cycles_end, run.regression_start_cycles, run.regression_interval_cycles)
    vol = np.interp(pts, n, v)
    try:
        fit = fit_wear_rate(pts, vol)
        rate, intercept = fit.wear_rate_mm3_per_Mc, fit.intercept_mm3
    except ValueError:  # a run too short for a line: the mean rate
        rate, intercept = v[-1] / max(n[-1], 1.0) * 1e6, 0.0
    return {
        "wear_rate_mm3_per_Mc": float(rate),
        "intercept_mm3": float(intercept),
        "regression_cycles": pts.tolist(),
        "regression_volume_mm3": vol.tolist(),
    }


@dataclass
class WearResult:
    """A finished (or partial) run."""

    state: WearState
    run: RunParams
    base_inlay: object
    last_cycle: object
    """ContactCycleResult of the last step."""
    last_wear: CycleWear
    runtime_s: float
    device: str
    setup: object | None = None
    """The :class:`~warpwear.build.Setup` (configuration, implant, loading) of the job that ran it, if any."""
    status: str = "complete"
    """``"complete"`` (ran to ``run.cycles``) or ``"stopped"`` (see ``stopped_because``)."""
    stopped_because: str | None = None
    """Why a stopped run stopped: ``"max_steps"``, ``"wear-through"``, ``"lift-off"``, ``"rim"`` (the femur
    rides over the rim) or ``"non-convergence"``; ``stop_message`` says it in a sentence."""
    stop_message: str | None = None

    @property
    def areas(self) -> np.ndarray:
        return self.base_inlay.areas

    @property
    def wear_volume_mm3(self) -> float:
        return float(self.areas @ self.state.wear_mm)

    @property
    def creep_volume_mm3(self) -> float:
        return float(self.areas @ self.state.creep_mm)

    def summary(self) -> dict:
        reg = wear_rate_regression(self.state.history, self.state.cycles, self.run)
        h = self.state.history
        return self._headline(reg, h) | self._per_condyle(h)

    def _per_condyle(self, h: list) -> dict:
        """Per-condyle volumes, where the deepest wear is, peak pressure, rim load, lift-off and the
        warnings (warpwear/wear/metrics.py)."""
        base, s = self.base_inlay, self.state
        wl, wm = condyle_volumes(base.areas, s.wear_mm, base.condyle)
        cl, cm = condyle_volumes(base.areas, s.creep_mm, base.condyle)
        deep = deepest_point(base.points, s.wear_mm, base.condyle)

        def worst(key, fn=max):
            values = [getattr(r, key) for r in h if np.isfinite(getattr(r, key))]
            return float(fn(values)) if values else float("nan")

        warnings = run_warnings(h, self.run)
        return {
            "wear_volume_lateral_mm3": wl,
            "wear_volume_medial_mm3": wm,
            "creep_volume_lateral_mm3": cl,
            "creep_volume_medial_mm3": cm,
            "max_wear_depth_location_mm": [deep["x_mm"], deep["y_mm"]],
            "max_wear_depth_condyle": deep["condyle"],
            "peak_pressure_MPa": worst("peak_pressure_MPa"),
            "peak_pressure_lateral_MPa": worst("peak_pressure_lateral_MPa"),
            "peak_pressure_medial_MPa": worst("peak_pressure_medial_MPa"),
            "rim_load_fraction": worst("rim_load_fraction"),
            "rim_band_mm": float(self.run.rim_band_mm),
            "min_condyle_load_fraction": worst("min_condyle_load_fraction", min),
            "warnings": warnings,
        }

    def _headline(self, reg: dict, h: list) -> dict:
        rate = reg["wear_rate_mm3_per_Mc"]
        if self.status != "complete" and self.state.cycles <= self.run.regression_start_cycles:
            rate = None  # stopped before the bench's regression interval: no rate to report, not a wrong one
        return {
            "status": self.status,
            "stopped_because": self.stopped_because,
            "stop_message": self.stop_message,
            "cycles_requested": float(self.run.cycles),
            "wear_rate_mm3_per_Mc": rate,
            "wear_volume_mm3": self.wear_volume_mm3,
            "creep_volume_mm3": self.creep_volume_mm3,
            "mass_loss_mg": self.wear_volume_mm3 * self.run.density_g_per_cm3,
            "cycles": float(self.state.cycles),
            "wear_steps": len(h),
            "max_wear_depth_mm": float(self.state.wear_mm.max()),
            "max_creep_mm": float(self.state.creep_mm.max()),
            "max_deviation_mm": float((self.state.wear_mm + self.state.creep_mm).max()),
            "first_step_cycles": float(h[0].cycles) if h else 0.0,
            "last_step_cycles": float(h[-1].cycles) if h else 0.0,
            "steps_limited_by_creep": int(sum(r.limited_by == "creep" for r in h)),
            "runtime_s": float(self.runtime_s),
            "device": self.device,
            "regression_cycles": reg["regression_cycles"],
            # issue 9: defaults a loading reader filled in (e.g. the axial-force offset) travel to the summary
            "loading_notes": list(getattr(getattr(self.last_cycle, "bc", None), "notes", ())),
        }
