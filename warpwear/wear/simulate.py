"""The wear and creep prediction: adaptive wear steps over millions of cycles.

Each wear step solves one cycle of contact mechanics on the current (worn and crept) surface, computes
the per-node cross-shear, wear depth per cycle and cycle-mean pressure, and extrapolates over
``n_inc`` cycles, chosen so that the larger of wear and creep moves the surface by exactly
``step_depth_mm`` (0.01 mm, the paper's choice) at its deepest node; the surface and the thickness are
updated and the next step starts, until ``cycles`` (5 million by default). Creep is cumulative in time
(time hardening): a step adds the difference between the creep law at the end and at the start of the
step under the current load.

State: cycles, wear depth and creep depth per node (mm, along the original surface normals), the last
poses (warm start of the next step) and the step history. It is checkpointed after every step and a
killed run resumes to the same result.

Units: mm, mm^3, mg, MPa, cycles, s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ContactError, ConvergenceError, RunStoppedError, WearThroughError
from .compute import CycleWear, creep_between, creep_cycles_to_depth, cycle_wear
from .laws import CreepParams, WearParams, cycles_to_minutes
from .metrics import step_metrics, warning_kinds
from .state import RunParams, StepRecord, WearResult, WearState, wear_rate_regression

_log = logging.getLogger("warpwear.wear")
#: Newton iterations a warm-started wear step may take before it restarts cold (warm steps take 1 to 5).
_WARM_ITERATIONS = 8
#: The same for the second step, started from the first step's poses alone (no change over a step to move
#: them on by): 2 to 11 iterations, measured on the built-in implant under ISO 14243-1 and -3, level walking,
#: the bench example and the Grand Challenge implant (0.1-1.2 s against 0.5-2.2 s for a cold start, 2-core
#: CPU, elastic foundation; 4 iterations, 6.6 s against 12.0 s, with the finite-element inlay)
_FIRST_WARM_ITERATIONS = 16

__all__ = ["RunParams", "StepRecord", "WearState", "WearResult", "WearSimulation", "wear_rate_regression"]

#: Deepest wear of one cycle [mm] above which the wear law's coefficients are refused as wrong (by a unit or
#: orders of magnitude): the reference paper's steps wear 0.01 mm over 1e3 to 7e5 cycles, the built-in
#: implant under ISO 14243-1 about 8e-8 mm per cycle at its deepest node, so 1e-5 mm is over a hundred times
#: the wear of an ordinary bench test (a wear factor typed per mm instead of per m is a thousand times).
MAX_WEAR_PER_CYCLE_MM = 1e-5
_WEAR_KEYS = {"cs-cp": "cs_cp_scale", "archard": "archard_k_mm3_per_Nm", "contact-area": "contact_area_c0, c1"}


class WearSimulation:
    """The adaptive wear-step loop of one configuration (implant, loading, models, run length)."""

    def __init__(
        self,
        implant,
        bc,
        *,
        contact,
        solver,
        wear: WearParams = WearParams(),
        creep: CreepParams = CreepParams(),
        run: RunParams = RunParams(),
        device: str = "cpu",
        fingerprint: str = "",
        model=None,
    ):
        """``model``: the contact model to solve the cycles with (default: built from the implant; the
        batched runs of :mod:`warpwear.batch` pass a view of their shared model)."""
        from ..build import contact_model

        self.implant = implant
        self.bc = bc
        self.contact = contact
        self.solver = solver
        self.wear = wear
        self.creep = creep
        self.run_params = run
        self.device = device
        self.base = implant.inlay
        self.model = contact_model(implant, contact, device) if model is None else model
        self.frequency_Hz = float(run.frequency_Hz or bc.frequency_Hz)
        self.fingerprint = (
            fingerprint or hashlib.sha1(repr((contact, solver, wear, creep, run)).encode()).hexdigest()
        )

    def surface(self, state: WearState):
        """The current articulating surface: the original one displaced by wear and creep."""
        return self.base.displaced(state.wear_mm + state.creep_mm)

    @staticmethod
    def _predict(state: WearState) -> np.ndarray | None:
        """Start poses of the next step: the last poses moved on by the change over the last step (every
        step moves the surface by about the same depth, so the poses change by about the same amount); after
        the first step, its poses (:data:`_FIRST_WARM_ITERATIONS`); ``None`` (a cold start) before it."""
        if state.poses is None:
            return None
        if state.poses_before is None:
            return state.poses
        return state.poses + (state.poses - state.poses_before)

    def step(self, state: WearState) -> tuple[WearState, object, CycleWear]:
        """Run one wear step; returns the new state, the contact cycle and its wear."""
        t0 = time.perf_counter()
        surface = self.surface(state)
        # the caches stay: set_inlay adds the surface's largest move to the odometers, so the clearances of
        # the last step skip only pairs that cannot touch (a pair's forces do not depend on them; a fresh
        # model, as in a resumed run, evaluates every pair once and finds the same)
        self.model.set_inlay(surface)
        initial = self._predict(state)
        return self.advance(state, surface, self._solve(initial, self.warm_cap(len(state.history))), t0, initial)

    @staticmethod
    def warm_cap(steps_done: int) -> int:
        """The most Newton iterations of the warm start of the step after ``steps_done`` steps
        (:meth:`attempt_params`; the second step starts from the first step's poses alone)."""
        return _FIRST_WARM_ITERATIONS if steps_done == 1 else _WARM_ITERATIONS

    def _solve(self, initial: np.ndarray | None, cap: int):
        """The contact cycle of a wear step on the model's current surface from the start poses ``initial``
        (None: a cold start): a warm start capped (:meth:`attempt_params`), then a cold start where it does
        not converge."""
        from ..contact.cycle import solve_contact_cycle

        try:
            return solve_contact_cycle(self.model, self.bc, self.attempt_params(initial, cap), initial=initial)
        except ConvergenceError:
            if initial is None:
                raise
            # the cyclic Newton from the last step's poses can stall where a free degree of freedom is
            # near-singular (light load, friction); the configured cold start does not
            self.model.reset()
            return solve_contact_cycle(self.model, self.bc, self.solver)

    def attempt_params(self, initial: np.ndarray | None, cap: int):
        """The solver settings of a wear step's first solve: the configured ones for a cold start; for a
        warm start (``initial`` poses) at most ``cap`` Newton iterations (:meth:`warm_cap`), since a warm
        start converges in a few iterations (the surface moved by 0.01 mm) or not at all, and a cold start
        follows (:meth:`step`; the batched runs of :mod:`warpwear.batch` do the same)."""
        if initial is None:
            return self.solver
        return dataclasses.replace(self.solver, max_iterations=min(cap, self.solver.max_iterations))

    def advance(
        self, state: WearState, surface, cycle, t0: float, initial: np.ndarray | None = None
    ) -> tuple[WearState, object, CycleWear]:
        """The rest of a wear step once its contact ``cycle`` is solved on ``surface`` from the start poses
        ``initial`` (None: cold): the cycle's wear and creep, n_inc, the new state (shared by :meth:`step`
        and the batched runs of :mod:`warpwear.batch`)."""
        cw = cycle_wear(cycle.fields, surface, self.wear, self.device)
        dmax = float(cw.depth_per_cycle_mm.max())
        self._check_wear_per_cycle(state, dmax)
        creep_load, creep_thickness, creep_params = self._creep_inputs(cycle, surface, cw)
        n_inc, limited = self._step_cycles(state, dmax, creep_load, creep_thickness, creep_params)
        t_start = cycles_to_minutes(state.cycles, self.frequency_Hz)
        t_end = cycles_to_minutes(state.cycles + n_inc, self.frequency_Hz)
        dcreep = creep_between(
            creep_load,
            creep_thickness,
            t_start,
            t_end,
            creep_params,
            self.contact.poisson_ratio,
            self.device,
        )
        wear = state.wear_mm + cw.depth_per_cycle_mm * n_inc
        creep = state.creep_mm + dcreep
        self._check_wear_through(state, wear, creep, n_inc, dmax)
        rec = self._record(state, cycle, cw, wear, creep, n_inc, limited, t0)
        new = WearState(
            cycles=state.cycles + n_inc,
            wear_mm=wear,
            creep_mm=creep,
            poses=cycle.solution.poses.copy(),
            poses_before=state.poses,
            history=[*state.history, rec],
            snapshots=[*state.snapshots, (state.cycles + n_inc, wear.copy(), creep.copy())],
            last_start_poses=None if initial is None else np.array(initial, copy=True),
        )
        return new, cycle, cw

    def _check_wear_per_cycle(self, state: WearState, dmax: float) -> None:
        """Refuse a wear law whose coefficients wear more than :data:`MAX_WEAR_PER_CYCLE_MM` in one cycle
        (``dmax``, the deepest node's wear of this step's cycle [mm])."""
        if dmax > MAX_WEAR_PER_CYCLE_MM:
            raise ConfigError(
                f"[wear] one cycle wears {dmax:.3g} mm at the deepest node (wear step {len(state.history) + 1}); a "
                f"bench test wears about 1e-8 to 1e-7 mm per cycle and warpwear refuses more than "
                f"{MAX_WEAR_PER_CYCLE_MM:g} mm: the coefficients of the {self.wear.law} law are orders of magnitude too large, check "
                f"[wear] {_WEAR_KEYS[self.wear.law]} and their unit (mm^3/(N m))"
            )

    def _creep_inputs(self, cycle, surface, cw: CycleWear) -> tuple[np.ndarray, np.ndarray, CreepParams]:
        """(load, thickness, parameters) of the creep law per node for this step's cycle."""
        # creep load per node: the column under the cycle-mean pressure (elastic foundation), or the
        # finite-element inlay's creep depth coefficient from its whole stress field (stress factor 1)
        if hasattr(self.model, "creep_depth_coefficient"):
            creep_load = self.model.creep_depth_coefficient(cycle.fields)
            return creep_load, np.ones_like(creep_load), dataclasses.replace(self.creep, stress_factor=1.0)
        return cw.mean_pressure_MPa, surface.thickness, self.creep

    def _step_cycles(self, state: WearState, dmax: float, creep_load, creep_thickness, creep_params):
        """(n_inc, limited_by) of this step: the cycles after which the deepest wear (``dmax`` per cycle
        [mm]) or creep reaches ``step_depth_mm``, whole cycles, capped by the cycles that remain."""
        rp = self.run_params
        remaining = rp.cycles - state.cycles
        n_wear = rp.step_depth_mm / dmax if dmax > 0 else np.inf
        n_creep = creep_cycles_to_depth(
            creep_load,
            creep_thickness,
            state.cycles,
            rp.step_depth_mm,
            self.frequency_Hz,
            creep_params,
            self.contact.poisson_ratio,
        )
        n_inc = min(n_wear, n_creep)
        limited = "wear" if n_wear <= n_creep else "creep"
        if n_inc >= remaining:
            n_inc, limited = remaining, "end"
        n_inc = max(float(np.floor(n_inc)) if limited != "end" else n_inc, min(rp.min_step_cycles, remaining))
        return n_inc, limited

    def _record(self, state: WearState, cycle, cw: CycleWear, wear, creep, n_inc, limited, t0) -> StepRecord:
        """The :class:`StepRecord` of this step (wear and creep depths at its end [mm]); each warning kind
        is logged once, at the step that first crosses its limit."""
        rp = self.run_params
        areas = self.base.areas
        rec = StepRecord(
            step=len(state.history) + 1,
            cycles_start=state.cycles,
            cycles=float(n_inc),
            limited_by=limited,
            wear_volume_mm3=float(areas @ wear),
            creep_volume_mm3=float(areas @ creep),
            max_wear_depth_mm=float(wear.max()),
            max_creep_mm=float(creep.max()),
            wear_rate_mm3_per_Mc=float(areas @ cw.depth_per_cycle_mm * 1e6),
            peak_pressure_MPa=float(cycle.peak_pressure_MPa.max()),
            max_contact_area_mm2=float(cycle.contact_area_mm2.max()),
            newton_iterations=int(cycle.solution.iterations),
            seconds=time.perf_counter() - t0,
            **step_metrics(cycle, self.base, wear, rp.rim_band_mm),
        )
        before = warning_kinds(state.history, rp)
        for kind, text in warning_kinds([*state.history, rec], rp).items():
            if kind not in before:
                _log.warning("wear step %d: %s", rec.step, text)
        return rec

    def _check_wear_through(self, state: WearState, wear: np.ndarray, creep: np.ndarray, n_inc, dmax) -> None:
        """Raise :class:`~warpwear.errors.WearThroughError` where this step's wear and creep would reach the
        local polyethylene thickness: the surface model (a foundation over the remaining thickness) ends
        there, and a later cycle on it would fail as a Newton non-convergence far from the cause."""
        thickness = self.base.thickness
        before = state.wear_mm + state.creep_mm
        after = wear + creep
        through = after >= thickness
        if not np.any(through):
            return
        # the step extrapolates at a constant rate: the cycle at which each node reaches its thickness
        frac = np.where(through, (thickness - before) / np.maximum(after - before, 1e-300), np.inf)
        i = int(np.argmin(frac))
        n_through = state.cycles + max(float(frac[i]), 0.0) * float(n_inc)
        x, y = self.base.points[i, :2]
        msg = (
            f"wear-through: after about {n_through:,.0f} cycles the wear and creep at node {i} "
            f"(x {x:.1f} mm, y {y:.1f} mm) reach the local polyethylene thickness {thickness[i]:.2f} mm "
            f"(wear step {len(state.history) + 1}, from {state.cycles:,.0f} cycles)"
        )
        if dmax > self.run_params.step_depth_mm:
            msg += (
                f"; one cycle wears {dmax:.3g} mm at the deepest node, more than a whole wear step "
                f"({self.run_params.step_depth_mm} mm; a bench test wears about 1e-8 to 1e-7 mm per cycle): the "
                f"wear law's coefficients are far too large, check [wear] (law {self.wear.law}) and their unit, "
                "mm^3/(N m)"
            )
        raise WearThroughError(msg, cycles=n_through, node=i)

    def last_cycle(self, state: WearState) -> tuple[object, CycleWear]:
        """The contact cycle and wear of the last step of ``state``, recomputed exactly: on the surface that
        step started from (``snapshots[-2]``) and from its start poses, as :meth:`step` solved it."""
        if state.history:
            _, wear, creep = state.snapshots[-2]
            surface, initial = self.base.displaced(wear + creep), state.last_start_poses
        else:
            surface, initial = self.surface(state), state.poses
        self.model.set_inlay(surface)
        self.model.reset()
        cycle = self._solve(initial, self.warm_cap(len(state.history) - 1))
        return cycle, cycle_wear(cycle.fields, surface, self.wear, self.device)

    def _stop(self, state: WearState, exc: Exception | None) -> tuple[str, str]:
        """(reason, sentence) of a run that stops at ``state`` before its cycles."""
        rp = self.run_params
        where = f"{state.cycles:,.0f} of {rp.cycles:,.0f} cycles"
        if exc is None:
            return "max_steps", (
                f"max_steps: [run] max_steps = {rp.max_steps} wear steps reached at {where}: raise [run] max_steps "
                "(or step_depth_mm) and run again with --resume to continue from here"
            )
        if isinstance(exc, WearThroughError):
            return "wear-through", str(exc)
        reason = {"ContactLostError": "lift-off", "DislocationError": "rim", "ConvergenceError": "non-convergence"}
        kind = reason.get(type(exc).__name__, "contact")
        return kind, (
            f"{kind}: the contact cycle of wear step {len(state.history) + 1} (on the surface worn to {where}) "
            f"failed: {exc}. The results are those of the {len(state.history)} steps before"
        )

    def run(
        self,
        state: WearState | None = None,
        *,
        checkpoint: str | Path | None = None,
        progress: bool = False,
        inputs: str = "",
        partial_ok: bool = False,
        on_step=None,
    ) -> WearResult:
        """Run to ``run.cycles``; with ``checkpoint`` the state is saved after every step (and read from
        there by the caller to resume; ``inputs`` is the digest of the inputs it is tied to).
        ``on_step(state, cycle, cycle_wear)`` is called after every step with the new state and the contact
        cycle and wear it solved (e.g. to record the solutions for the adjoint through the steps,
        :class:`warpwear.diff.WearRecord`).

        A run that cannot reach ``run.cycles`` stops at its last good step: ``[run] max_steps`` reached,
        wear-through, or a contact cycle that fails after the first step (lift-off, rim, Newton). With
        ``partial_ok`` the result says so (``status = "stopped"``, ``stopped_because``, ``stop_message``);
        otherwise :class:`~warpwear.errors.RunStoppedError` carries it. A failure of the first cycle is
        raised as it is: nothing was computed."""
        t0 = time.perf_counter()
        rp = self.run_params
        state = state or WearState.initial(self.base.node_count)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=rp.cycles, initial=state.cycles, unit="cycle", unit_scale=True, desc="wear steps")
        cycle = cw = None
        stop = None
        try:
            while state.cycles < rp.cycles - 1e-9:
                if len(state.history) >= rp.max_steps:
                    stop = self._stop(state, None)
                    break
                try:
                    state, cycle, cw = self.step(state)
                except (WearThroughError, ContactError) as exc:
                    if not state.history and not isinstance(exc, WearThroughError):
                        raise
                    stop = self._stop(state, exc)
                    break
                if on_step is not None:
                    on_step(state, cycle, cw)
                if checkpoint is not None:
                    state.save(checkpoint, self.fingerprint, inputs=inputs)
                if bar is not None:
                    rec = state.history[-1]
                    bar.update(rec.cycles)
                    bar.set_postfix(step=rec.step, limited=rec.limited_by, wear=f"{rec.wear_volume_mm3:.2f}mm3")
        finally:
            if bar is not None:
                bar.close()
        if cycle is None:  # resumed after the last step, or stopped in the step after a resume
            cycle, cw = self.last_cycle(state)
        result = WearResult(
            state=state,
            run=rp,
            base_inlay=self.base,
            last_cycle=cycle,
            last_wear=cw,
            runtime_s=time.perf_counter() - t0,
            device=self.device,
            status="stopped" if stop else "complete",
            stopped_because=stop[0] if stop else None,
            stop_message=stop[1] if stop else None,
        )
        if stop and not partial_ok:
            raise RunStoppedError(stop[1], result)
        return result
