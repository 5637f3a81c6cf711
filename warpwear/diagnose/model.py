"""The model side of a diagnosis: the nominal run of a bundle's test, what it predicts for every
measurement, and the differentiable surrogate that the causes are fitted with.

:class:`TestModel` is the nominal model of the test: the adaptive wear simulation of the commanded
loading to the test's length (its wear steps), the replay of those steps (:meth:`TestModel.rerun`) for
the nominal model and for any extension, and :meth:`TestModel.surrogate`, the change an extension makes
to a single cycle added to the nominal run (cheap enough to fit with, differentiable). A prediction holds
the kinematics of every wear step, so that a measurement interval is compared with the motion on the
surfaces worn during it (a force-controlled test's AP and IE drift by tenths of a millimetre and a degree
or two as the inlay wears).

Every evaluation starts the equilibrium solver from the same state (the drive's nominal first-cycle
solution, caches forgotten): a prediction depends on its parameters only, never on what was solved
before it, so a diagnosis is reproducible.

Units: mm, N, MPa, s, deg; volumes mm^3; wear rates mm^3 per million cycles; cycles as counts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..frame import DOF_INDEX, pose_to_kinematics
from ..wear.laws.creep import cycles_to_minutes
from .measurements import InlayGrid, Measurements, measurements_from_bundle

__all__ = ["TestModel", "Prediction", "DiagnoseOptions", "Measurements", "measurements_from_bundle"]


@dataclass(frozen=True)
class DiagnoseOptions:
    """Tolerances of the model added in quadrature to the measurement uncertainties, and thresholds.

    The model is not exact (foundation model, the surrogate of a fitted cause, the scan processing): a
    measurement is compared with the model within ``sqrt(sigma_measured^2 + tolerance^2)``. Its
    discretisation error (mesh and increments) is measured for every test instead (:mod:`.discretisation`)."""

    wear_rate_rel_tolerance: float = 0.05
    """Relative tolerance of the model's wear rate (station-to-station scatter of a simulator is 5-10 %)."""
    map_tolerance_mm: float = 0.005
    """Tolerance of the model's deviation at a node [mm]."""
    map_rel_tolerance: float = 0.08
    """Relative tolerance of the deviation at a node. Set when the maps were compared node by node, for the
    scan processing's low read of the deep nodes (3-7 %); kept with ``scan_read``, which models that read,
    because the identification study ran with it (lead: it can probably come down)."""
    scan_read: bool = True
    """Compare the model's deviation with a scanned map as the scan chain reads it (its local plane fits through
    the after-scan's points, :class:`~warpwear.diagnose.scans.ReadOperator`) instead of node by node
    (``False``). Node by node, the creep magnitude takes the plane fits' low read of the deepest nodes (3-7 %)
    for physics: in the identification study it was fitted 9-29 % of its departure from 1 low (11 of 20 within
    20 %), read as scanned within 20 % in 20 of 20 (README); on the tests' sparser scans (15,000 points) a
    creep scale of 4.61 was fitted 19-23 % of its departure low node by node in four bundles
    (``WARPWEAR_TEST_SEED=7814`` failed ``tests/test_diagnose.py`` so), 4-6 % read as scanned; one of 3.0,
    22-25 % against -1 to +4 % (``studies/creep_scan_read.py``, 2026-12-18). Off by default until then, for a
    malposition's ML offset fitted 0.52 mm against 0.76 mm read as scanned at ``WARPWEAR_TEST_SEED=91731``
    (the repeatability test); on the code of 2026-12-18 that bundle gives 0.743 mm read as scanned, 0.726 mm
    node by node. A map given as ``deviation.csv`` is compared node by node either way."""
    ap_tolerance_mm: float = 0.05
    ie_tolerance_deg: float = 0.1
    significance: float = 1e-3
    """A region departs significantly from the model when its chi-square p-value is below this divided
    by the number of regions (Bonferroni)."""
    residual_fraction: float = 0.10
    """A region an extended model leaves beyond the noise is unexplained where it keeps more than this
    fraction of the nominal model's excess chi-square there (lead: the model-form error of the coarse
    diagnosis model against the finer generator leaves about 5 %, :func:`~.decide.unexplained`)."""
    min_evidence: float = 10.0
    """A cause is named only when it lowers the BIC by at least this much (strong evidence)."""
    max_iterations: int = 15
    """L-BFGS-B iterations per cause."""
    discretisation: bool = True
    """Measure the model's discretisation error against a refined model and allow for it (modes)."""
    refinement: float = 1.5
    """The refined model of the discretisation modes: mesh sizes divided by this, increments times 2."""
    mode_prior: tuple[float, float] = (1.0, 1.0)
    """Mean and standard deviation of the amplitude of each discretisation mode in the data (1: the data
    are as far from the model as the refined model is; a converged or real test lies near 1 to 2)."""
    cache_modes: bool = True
    """Keep the measured modes on disk (:func:`~.discretisation.cached_modes`)."""
    workers: int = 0
    """Threads fitting causes at once on the CPU, each with a solver and compiled objectives of its own (the
    results do not depend on it: every fit starts from the same solver state); one on a CUDA device
    (:func:`~.engine.fit_workers` says why). 0: chosen from the process's cores (one below four cores: on
    the 2-core CPU two threads fitted the README's example in 24.8 and 28.7 s against 21.6 and 24.7 s for
    one, each thread compiling its own objectives; two from four cores, a lead not measured)."""
    pair_of_causes: bool = True
    """Where the best cause leaves a misfit, fit it together with the second (two effects at once)."""

    def __post_init__(self):
        if int(self.workers) != self.workers or self.workers < 0:
            raise ConfigError(f"diagnose workers = {self.workers!r}: give a whole number >= 1, or 0 (automatic)")


@dataclass
class Prediction:
    """What the model predicts for the measurements (NumPy or JAX arrays)."""

    ap_mm: object
    """AP trace of the test's mean cycle (K,) [mm]."""
    ie_deg: object
    """IE trace of the test's mean cycle (K,) [deg]."""
    interval_factors: object | None
    """(M, 2) factors on the AP and IE traces per interval, or None (the same motion throughout)."""
    wear_rate_mm3_per_Mc: object
    """Gravimetric wear rate (regression 0.5 to 5 million cycles) [mm^3/Mc]."""
    deviation_mm: object
    """Axial deviation, wear plus creep, at the nodes at the end of the test (N,) [mm]."""
    wear_mm: object = None
    creep_mm: object = None
    volumes_mm3: object = None
    """Wear volume at the weighing times [mm^3] (re-runs only)."""
    step_ap_mm: object = None
    """AP trace of every wear step's cycle (S, K) [mm]."""
    step_ie_deg: object = None
    """IE trace of every wear step's cycle (S, K) [deg]."""

    def shifted(self, **changes) -> Prediction:
        """A copy with fields changed by the given amounts (``step_ap_mm`` etc.: added)."""
        out = dataclasses.replace(self)
        for k, v in changes.items():
            setattr(out, k, getattr(self, k) + v)
        return out


def _regression_slope(cycles, volumes, lo=0.5e6, hi=5e6):
    """Least-squares slope [mm^3/Mc] of volumes over cycles in [lo, hi], or over every weighing where the
    window holds fewer than two (works on NumPy and JAX: :func:`~warpwear.wear.rate.fit_wear_rate`)."""
    from ..wear.rate import fit_wear_rate, window_points

    c = np.asarray(cycles, float)
    if len(window_points(c, lo, hi)) < 2:
        lo, hi = 0.0, np.inf
    return fit_wear_rate(c, volumes, start_cycles=lo, end_cycles=hi).wear_rate_mm3_per_Mc


def _weights(steps) -> np.ndarray:
    """Each wear step's share of the test's cycles (S,)."""
    n = np.array([c for _, c in steps], float)
    return n / n.sum()


def simulate_test(sim, N: int, test_cycles: float, weigh_cycles) -> tuple[list, Prediction]:
    """The adaptive wear simulation ``sim`` of a test (Warp; the JAX replay of its steps, :meth:`TestModel.
    rerun`, agrees within the solver's tolerance: below a micrometre of deviation, 0.1 % of the rate):
    its wear steps ``(start, cycles)`` and its prediction of every measure, with every step's kinematics."""
    from ..wear.simulate import WearState

    state = WearState.initial(N)
    kin = []
    while state.cycles < test_cycles - 1e-9 and len(state.history) < sim.run_params.max_steps:
        state, cycle, _ = sim.step(state)
        kin.append((np.asarray(cycle.kinematics["ap_mm"]), np.asarray(cycle.kinematics["ie_deg"])))
    h = state.history
    steps = [(r.cycles_start, r.cycles) for r in h]
    w = _weights(steps)
    ends = np.array([0.0] + [r.cycles_start + r.cycles for r in h])
    v_at = np.interp(weigh_cycles, ends, np.array([0.0] + [r.wear_volume_mm3 for r in h]))
    step_ap, step_ie = np.array([k[0] for k in kin]), np.array([k[1] for k in kin])
    return steps, Prediction(
        ap_mm=w @ step_ap,
        ie_deg=w @ step_ie,
        interval_factors=None,
        wear_rate_mm3_per_Mc=float(_regression_slope(weigh_cycles, v_at)),
        deviation_mm=state.wear_mm + state.creep_mm,
        wear_mm=state.wear_mm.copy(),
        creep_mm=state.creep_mm.copy(),
        volumes_mm3=v_at,
        step_ap_mm=step_ap,
        step_ie_deg=step_ie,
    )


def _kinematics(poses):
    """AP [mm] and IE [deg] of the tibia from the solver's poses (K, 6) [mm, rad] (NumPy or JAX)."""
    import jax.numpy as jnp

    return -poses[:, DOF_INDEX["ap"]], -jnp.rad2deg(poses[:, DOF_INDEX["ie"]])


class TestModel:
    """The nominal model of a bundle's test and its extensions (see the module docstring)."""

    __test__ = False

    def __init__(
        self, config, *, test_cycles: float, weigh_cycles, frequency_Hz: float, device: str | None = None
    ):
        from ..build import implant as build_implant
        from ..build import wear_simulation
        from ..diff import CycleProblem

        if config.contact.model != "ef":
            raise ConfigError(
                f'[contact] model = "{config.contact.model}": warpwear diagnose fits through the wear steps, whose '
                'creep is differentiated on the elastic foundation only; diagnose with model = "ef"'
            )
        self.config = config
        self.device = device
        self.implant = build_implant(config.implant)
        self.problems = {"commanded": CycleProblem(config, implant=self.implant, device=device)}
        nominal = self.problems["commanded"]
        self.K, self.N = nominal.K, nominal.N
        self.frequency_Hz = float(frequency_Hz)
        self.test_cycles = float(test_cycles)
        self.weigh_cycles = np.asarray(weigh_cycles, float)
        grid = InlayGrid.of_implant(self.implant)
        self.nodes_xy, self.areas, self.articulating_mask = grid.nodes_xy, grid.areas, grid.articulating_mask
        self.region_labels = grid.region_labels
        sim = wear_simulation(nominal.setup, cycles=self.test_cycles, frequency_Hz=self.frequency_Hz)
        self.steps, self.nominal = simulate_test(sim, self.N, self.test_cycles, self.weigh_cycles)
        self.step_weights = _weights(self.steps)
        self.theta0 = {"commanded": nominal.default_parameters()}
        self._baseline: dict[str, dict] = {}
        self._modes = None

    # ------------------------------------------------------------------------------------------

    def problem(self, drive: str):
        """The differentiable cycle of a drive: ``"commanded"`` or ``"bench"`` (AP and IE in displacement
        control along the nominal model's first-cycle trajectories; their samples may be replaced, e.g. by
        measured traces)."""
        if drive not in self.problems:
            if drive != "bench":
                raise ValueError(f"unknown drive {drive!r}")
            from ..diff import CycleProblem

            nominal = self.problems["commanded"]
            kin = pose_to_kinematics(self.nominal_poses("commanded"))
            bc0 = nominal.bc0
            modes = dict(bc0.modes)
            targets = dict(bc0.targets)
            modes["ap"], modes["ie"] = "displacement", "displacement"
            targets["ap"] = kin[:, DOF_INDEX["ap"]].copy()
            targets["ie"] = kin[:, DOF_INDEX["ie"]].copy()
            bc = dataclasses.replace(bc0, modes=modes, targets=targets, name=bc0.name + " (bench drive)")
            self.problems[drive] = CycleProblem(self.config, implant=self.implant, device=nominal.device, bc=bc)
            self.theta0[drive] = self.problems[drive].default_parameters()
        return self.problems[drive]

    def begin_evaluation(self, drive: str, warm_start=None, *, cold: bool = False):
        """Start the solver of a drive with every cache forgotten from ``warm_start`` (poses (K, 6) [mm, rad]:
        a fit's own previous solution) or its nominal first-cycle solution, or from a cold start (the
        solver's own sweep) with ``cold``, so that the next evaluation depends on its parameters and that
        start only."""
        prob = self.problem(drive)
        prob.reset()
        if not cold:
            prob.warm_start = self.nominal_poses(drive) if warm_start is None else warm_start

    def last_solution(self, drive: str):
        """The poses the drive's last solve converged to [mm, rad] (a fit's warm start for its next point)."""
        poses = self.problem(drive).warm_start
        return None if poses is None else poses.copy()

    def rerun(
        self, drive: str, theta, *, bias_mm3_per_Mc: float = 0.0, interval_factors=None, step_thetas=None
    ) -> Prediction:
        """The wear-step loop of the test (the nominal run's steps, n_inc held) for ``theta``: every
        prediction exactly as the extended model makes it (no surrogate). ``step_thetas`` (one per wear
        step) replaces ``theta`` step by step (a motion that changes over the test)."""
        prob = self.problem(drive)
        self.begin_evaluation(drive)
        wear = np.zeros(self.N)
        creep = np.zeros(self.N)
        ends, vols, kin = [0.0], [0.0], []
        for s, (start, n_inc) in enumerate(self.steps):
            th = theta if step_thetas is None else step_thetas[s]
            out = self._step_cycle(drive, th, wear + creep, first=s == 0)
            t0 = cycles_to_minutes(start, self.frequency_Hz)
            t1 = cycles_to_minutes(start + n_inc, self.frequency_Hz)
            dc = np.asarray(prob.creep_increment(th, out["mean_pressure_MPa"], out["thickness_mm"], t0, t1))
            wear = wear + np.asarray(out["depth_mm"]) * n_inc
            creep = creep + dc
            ends.append(start + n_inc)
            vols.append(float(wear @ self.areas))
            kin.append([np.asarray(a) for a in _kinematics(np.asarray(out["poses"]))])
        v_at = np.interp(self.weigh_cycles, ends, vols)
        rate = float(_regression_slope(self.weigh_cycles, v_at)) + float(bias_mm3_per_Mc)
        step_ap = np.array([k[0] for k in kin])
        step_ie = np.array([k[1] for k in kin])
        return Prediction(
            ap_mm=self.step_weights @ step_ap,
            ie_deg=self.step_weights @ step_ie,
            interval_factors=None if interval_factors is None else np.asarray(interval_factors),
            wear_rate_mm3_per_Mc=rate,
            deviation_mm=wear + creep,
            wear_mm=wear,
            creep_mm=creep,
            volumes_mm3=v_at,
            step_ap_mm=step_ap,
            step_ie_deg=step_ie,
        )

    def _step_cycle(self, drive: str, th, depth, *, first: bool) -> dict:
        """One wear step's cycle of a re-run; the first retried from a cold start where the nominal solution
        as its start fails (a motion far from the drive's nominal one)."""
        from .fit import is_model_failure

        prob = self.problem(drive)
        try:
            return prob.cycle(th, surface_depth=depth)
        except Exception as err:  # noqa: BLE001 (re-raised unless the first step's solve refused its start)
            if not (first and is_model_failure(err)):
                raise
        self.begin_evaluation(drive, cold=True)
        return prob.cycle(th, surface_depth=depth)

    def fresh(self) -> TestModel:
        """Forget the solver's warm starts and cached foot points of every drive (a cached model shared by
        several diagnoses starts each one in the same state)."""
        for prob in self.problems.values():
            prob.reset()
        return self

    def nominal_poses(self, drive: str):
        """The solution of the first cycle of a drive at its nominal parameters (a warm start) [mm, rad]."""
        return self._base(drive)["poses"].copy()

    def _base(self, drive: str) -> dict:
        """First-cycle quantities of a drive at its nominal parameters (the surrogate's anchor), solved
        from a cold start."""
        if drive not in self._baseline:
            prob = self.problem(drive)
            th = self.theta0[drive]
            prob.reset()
            out = prob.cycle(th)
            T = cycles_to_minutes(self.test_cycles, self.frequency_Hz)
            c = prob.creep_increment(th, out["mean_pressure_MPa"], out["thickness_mm"], 0.0, T)
            poses = np.asarray(out["poses"]).copy()
            self._baseline[drive] = {
                "volume": float(out["volume_mm3"]),
                "depth": np.asarray(out["depth_mm"]),
                "creep": np.asarray(c),
                "poses": poses,
            }
        return self._baseline[drive]

    def drift(self, drive: str) -> tuple[np.ndarray, np.ndarray]:
        """How a drive's AP [mm] and IE [deg] traces change from the first wear step to each later one
        (S, K): the nominal model's drift where the drive leaves a degree of freedom force-controlled, none
        where it prescribes it."""
        modes = self.problem(drive).bc0.modes
        out = []
        for dof, name in (("ap", "step_ap_mm"), ("ie", "step_ie_deg")):
            s = np.asarray(getattr(self.nominal, name))
            out.append(np.zeros_like(s) if modes.get(dof) == "displacement" else s - s[0])
        return out[0], out[1]

    def first_cycle(self, cause, x):
        """The first cycle of ``cause`` at parameters ``x`` (JAX, differentiable, through the solver from the
        state at hand: call :meth:`begin_evaluation` first): ``(poses (K, 6), wear volume of the cycle, its
        wear depth (N,), the creep over the test under its mean pressure (N,))`` [mm, rad, mm^3]."""
        return self.first_cycle_of(cause.drive, cause.theta(self.theta0[cause.drive], x))

    def first_cycle_of(self, drive: str, th):
        """:meth:`first_cycle` of a drive's parameter pytree ``th`` (traceable: compiled by the fits)."""
        prob = self.problem(drive)
        out = prob.cycle(th)
        T = cycles_to_minutes(self.test_cycles, self.frequency_Hz)
        c = prob.creep_increment(th, out["mean_pressure_MPa"], out["thickness_mm"], 0.0, T)
        return out["poses"], out["volume_mm3"], out["depth_mm"], c

    def from_first_cycle(self, drive: str, cycle, bias_mm3_per_Mc=0.0) -> Prediction:
        """The surrogate's prediction from a drive's first cycle (:meth:`first_cycle`): its change to the first
        cycle added to the nominal run (pure JAX arithmetic: compiled once per drive by the fits)."""
        import jax.numpy as jnp

        poses, volume, depth, creep_c = cycle
        base = self._base(drive)
        nom = self.nominal
        v_end = float(np.asarray(nom.wear_mm) @ self.areas)
        rate = nom.wear_rate_mm3_per_Mc * volume / base["volume"] + bias_mm3_per_Mc
        wear = jnp.asarray(nom.wear_mm) + (depth - base["depth"]) * (v_end / base["volume"])
        creep = jnp.asarray(nom.creep_mm) + (creep_c - base["creep"])
        ap, ie = _kinematics(poses)
        d_ap, d_ie = self.drift(drive)
        step_ap = ap[None, :] + jnp.asarray(d_ap)
        step_ie = ie[None, :] + jnp.asarray(d_ie)
        w = jnp.asarray(self.step_weights)
        return Prediction(
            ap_mm=w @ step_ap,
            ie_deg=w @ step_ie,
            interval_factors=None,
            wear_rate_mm3_per_Mc=rate,
            deviation_mm=wear + creep,
            wear_mm=wear,
            creep_mm=creep,
            step_ap_mm=step_ap,
            step_ie_deg=step_ie,
        )

    def surrogate(self, cause, x) -> Prediction:
        """The prediction of ``cause`` at parameters ``x`` (JAX, differentiable): the change the cause makes
        to the first cycle (its kinematics, wear of a cycle, wear map and creep over the test under the
        cycle's mean pressure) added to the nominal run; the kinematics of later wear steps drift as the
        nominal model's do. Exact for the first cycle's kinematics and for causes that scale the wear; first
        order in the change of the contact for the others."""
        self._base(cause.drive)
        self.begin_evaluation(cause.drive)
        cycle = self.first_cycle(cause, x)
        return self.from_first_cycle(cause.drive, cycle, cause.gravimetry_bias_mm3_per_Mc(x))

    def modes(self, opts: DiagnoseOptions):
        """The discretisation modes of this model (:func:`~.discretisation.discretisation_modes`; measured
        once per model), or an empty list where ``opts.discretisation`` is off."""
        if not opts.discretisation:
            return []
        if self._modes is None:
            from .discretisation import cached_modes, discretisation_modes

            measure = cached_modes if opts.cache_modes else discretisation_modes
            self._modes = measure(self, refinement=opts.refinement)
        return self._modes

    def clone(self) -> TestModel:
        """A model sharing this one's nominal run and anchors but with solvers of its own (a worker thread's:
        a solver's state must not be shared between threads)."""
        from ..diff import CycleProblem

        other = object.__new__(TestModel)
        other.__dict__.update(self.__dict__)
        other.problems = {
            d: CycleProblem(self.config, implant=self.implant, device=p.device, bc=p.bc0)
            for d, p in self.problems.items()
        }
        return other
