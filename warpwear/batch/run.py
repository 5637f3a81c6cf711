"""Many independent wear runs advancing in the same kernel launches on one device.

``run_batch(configs)`` runs every configuration's 5-million-cycle (or whatever ``[run] cycles`` says)
wear and creep prediction and returns one :class:`~warpwear.wear.simulate.WearResult` per configuration,
in order, the same as ``warpwear.jobs.wear.run_wear`` would give each alone (to rounding: the same
kernels and the same host arithmetic, tested to 1e-9). Configurations that can share a contact model
(the same femoral mesh, the same inlay node count, the same increments per cycle, contact law, search
radius and edge width, and the same device) form a batch; each batch is cut into chunks that fit the
device memory (:func:`chunk_size`).

In a batch (:class:`BatchWearSimulation`) every wear step of the runs still going is one batched step:
their surfaces are set, their cycles solved together on the device
(:class:`~warpwear.contact.device_newton.DeviceNewton`; a run whose batched solve does not converge to a
physical cycle takes the robust sequential fallback alone, through a :class:`~warpwear.contact.views.RunView`),
their per-node fields computed in one launch, and each run's wear, creep and adaptive step (n_inc)
computed by its own :class:`~warpwear.wear.simulate.WearSimulation` (``advance``). Each run keeps its own
adaptive wear steps: a run that reaches its cycles drops out; a run whose cycle cannot be solved (the
femur rides out of the dishes, no equilibrium) drops out with its error recorded, and the others go on.

Units: mm, N, MPa, s, cycles.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConvergenceError, WarpwearError

__all__ = ["run_batch", "BatchWearSimulation", "BatchFailure", "chunk_size", "bytes_per_run"]

#: Bytes per (increment, node) pair of a run on the device: caches (face, clearance, odometer), foot
#: points (face, coordinates) and the seven per-node fields.
PAIR_BYTES = 4 + 4 + 8 + 4 + 24 + 8 + 8 + 8 + 24 + 24 + 24 + 48


@dataclass
class BatchFailure:
    """A run of a batch that stopped on an error (its result is then None in :func:`run_batch`)."""

    index: int
    """Position of the configuration in the list given."""
    error: WarpwearError
    cycles: float
    """Cycles simulated when it stopped."""


def bytes_per_run(nodes: int, increments: int) -> int:
    """Device memory of one run of a batch [bytes] (the per-pair arrays; the rest is small)."""
    return PAIR_BYTES * nodes * increments


def chunk_size(nodes: int, increments: int, device: str, budget_bytes: float | None = None) -> int:
    """How many runs of ``nodes`` x ``increments`` to batch at once: half the free memory of a CUDA
    device, 2 GB on the CPU (``budget_bytes`` overrides)."""
    import warp as wp

    if budget_bytes is None:
        dev = wp.get_device(device)
        budget_bytes = 0.5 * dev.free_memory if dev.is_cuda else 2.0e9
    return max(1, int(budget_bytes // bytes_per_run(nodes, increments)))


def _femur_key(femur) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(femur.vertices).tobytes())
    h.update(np.ascontiguousarray(femur.faces).tobytes())
    return h.hexdigest()


def _group_key(s) -> tuple:
    c = s.config.contact
    return (
        _femur_key(s.implant.femur),
        s.implant.inlay.node_count,
        s.bc.increments,
        c.law,
        c.search_radius_mm,
        c.edge_width_mm,
        s.device,
    )


@dataclass
class _Run:
    """One run of a batch: its simulation, state and where it stands."""

    sim: object
    state: object
    view: object
    going: bool = True
    failure: WarpwearError | None = None
    cycle: object = None
    wear: object = None
    seconds: float = 0.0
    surface: object = field(default=None, repr=False)
    initial: object = field(default=None, repr=False)
    """Start poses of the step being solved (None: a cold start)."""


class BatchWearSimulation:
    """The adaptive wear-step loops of many setups (:class:`~warpwear.build.Setup`) that share a contact
    model (see the module docstring), advanced together."""

    def __init__(self, setups: list, *, keep_cycles: bool = False):
        self._t0 = time.perf_counter()
        from ..build import wear_simulation
        from ..contact.foundation import ElasticFoundation
        from ..contact.views import RunView
        from ..wear.simulate import WearState

        keys = {_group_key(s) for s in setups}
        if len(keys) != 1:
            raise ValueError("the setups of one batch must share femur, node count, increments and contact law")
        s0 = setups[0]
        self.setups = list(setups)
        self.device = s0.device
        self.keep_cycles = keep_cycles
        self.K = s0.bc.increments
        self.model = ElasticFoundation(s0.implant.femur, s0.implant.inlay, s0.config.contact, self.device,
                                       runs=len(setups))  # fmt: skip
        self.runs: list[_Run] = []
        for r, s in enumerate(setups):
            view = RunView(self.model, r)
            view.set_inlay(s.implant.inlay)
            view.set_params(s.config.contact)
            sim = wear_simulation(s, model=view)
            self.runs.append(_Run(sim=sim, state=WearState.initial(sim.base.node_count), view=view))

    def _going(self) -> list[int]:
        out = []
        for r, run in enumerate(self.runs):
            rp = run.sim.run_params
            run.going = run.going and run.state.cycles < rp.cycles - 1e-9
            if run.going and len(run.state.history) >= rp.max_steps:
                self._fail(r, None)  # [run] max_steps before the cycles: stopped, as WearSimulation.run
            if run.going:
                out.append(r)
        return out

    def run(self, progress=None) -> list:
        """Run every run to its cycles; returns one WearResult per setup (None for a failed run; its
        :class:`BatchFailure` is in :attr:`failures`). ``progress(step, runs_going)`` after each step."""
        self._t0 = time.perf_counter()
        step = 0
        while going := self._going():
            self._step(going)
            step += 1
            if progress is not None:
                progress(step, len(going))
        return [None if run.failure is not None else self._result(r) for r, run in enumerate(self.runs)]

    def _result(self, r: int, **stop):
        """The WearResult of run ``r`` as it stands (``stop``: its status fields, for a stopped run)."""
        from ..wear.simulate import WearResult

        run = self.runs[r]
        return WearResult(
            state=run.state,
            run=run.sim.run_params,
            base_inlay=run.sim.base,
            last_cycle=run.cycle,
            last_wear=run.wear,
            runtime_s=time.perf_counter() - self._t0,
            device=self.device,
            setup=self.setups[r],
            **stop,
        )

    @property
    def failures(self) -> list[BatchFailure]:
        return [
            BatchFailure(index=r, error=run.failure, cycles=run.state.cycles)
            for r, run in enumerate(self.runs)
            if run.failure is not None
        ]

    def _step(self, going: list[int]) -> None:
        """One wear step of the runs ``going``: surfaces, one batched solve, one batched field launch, then
        each run's wear, creep and n_inc."""
        from ..contact.device_newton import RunProblem, axial_y
        from ..contact.solver import start_poses

        t0 = time.perf_counter()
        problems: list = [None] * len(self.runs)
        for r in going:
            run = self.runs[r]
            sim = run.sim
            run.surface = sim.surface(run.state)
            run.view.set_inlay(run.surface)  # the caches stay, as in WearSimulation.step
            bc = sim.bc
            run.view.set_time_step(1.0 / (bc.frequency_Hz * bc.increments))
            initial = run.initial = sim._predict(run.state)
            # a warm start capped, as in WearSimulation.step
            params = sim.attempt_params(initial, sim.warm_cap(len(run.state.history)))
            try:
                poses = start_poses(run.view, bc, params, initial)
            except WarpwearError as err:
                self._fail(r, err)
                continue
            problems[r] = RunProblem(bc, params, poses, axial_y(bc, run.surface))
        max_it = max(self.runs[r].sim.solver.max_iterations for r in going)
        solved = self.model.device_newton(self.K, max_it).solve(problems)
        solutions = self._finish(problems, solved, t0)
        self._advance(solutions, t0)

    def _fail(self, r: int, err: WarpwearError | None) -> None:
        """Stop run ``r`` on ``err`` as :meth:`WearSimulation.run` would: a wear-through, ``max_steps``
        (``err`` None) or a contact failure after the first step is a
        :class:`~warpwear.errors.RunStoppedError` carrying the stopped result; anything else (a failure of
        the first cycle, a refused wear law) is recorded as it is."""
        from ..errors import ContactError, RunStoppedError, WearThroughError

        run = self.runs[r]
        stops = (
            err is None
            or isinstance(err, WearThroughError)
            or (isinstance(err, ContactError) and bool(run.state.history))
        )
        if stops:
            reason, message = run.sim._stop(run.state, err)
            result = self._result(r, status="stopped", stopped_because=reason, stop_message=message)
            err = RunStoppedError(message, result)
        run.failure, run.going = err, False

    def _finish(self, problems, solved, t0) -> dict:
        """The CycleSolution of every run solved (the robust fallback where needed); failures recorded."""
        from ..contact.solver import finish_cycle, solve_cycle

        out = {}
        for r, (p, dev_run) in enumerate(zip(problems, solved, strict=True)):
            if p is None:
                continue
            run = self.runs[r]
            try:
                try:
                    out[r] = finish_cycle(run.view, p.bc, p.params, dev_run, t0=t0)
                except ConvergenceError:
                    if p.params is run.sim.solver:
                        raise
                    # the warm start did not converge: a cold start of this run alone, as WearSimulation.step
                    run.view.reset()
                    out[r] = solve_cycle(run.view, p.bc, run.sim.solver)
            except WarpwearError as err:
                self._fail(r, err)
        return out

    def _advance(self, solutions: dict, t0: float) -> None:
        """Per-node fields of all solved runs in one launch, then each run's wear step."""
        from ..contact.cycle import ContactCycleResult

        if not solutions:
            return
        fields, extrema = batch_fields(self.model, solutions)
        for r, sol in solutions.items():
            run = self.runs[r]
            cycle = ContactCycleResult(
                bc=run.sim.bc,
                solution=sol,
                fields=fields[r],
                inlay=run.surface,
                runtime_s=time.perf_counter() - t0,
                device=self.device,
                increment_extrema=extrema[r],
            )
            try:
                run.state, cycle, run.wear = run.sim.advance(run.state, run.surface, cycle, t0, run.initial)
            except WarpwearError as err:  # wear-through, a wear law far out of range: this run stops
                self._fail(r, err)
                continue
            run.cycle = cycle if self.keep_cycles else None


def batch_fields(model, solutions: dict) -> tuple[dict, dict]:
    """Per-node contact fields (:class:`~warpwear.contact.model.ContactFields`, views of the batch's device
    arrays) and per-increment contact area and peak pressure of every solved run of ``model``, computed
    in one launch of the foot-point, field and reduction kernels."""
    import warp as wp

    from ..contact.foundation import FIELD_NAMES
    from ..contact.model import ContactFields
    from ..kernels import contact_newton as kn
    from ..kernels.contact_fields import increment_extrema
    from ..kernels.contact_funcs import vec6d

    R, K, d = model.runs, model._K, model.device
    poses = np.zeros((R, K, 6))
    prev = np.zeros((R, K, 6))
    evaluate = np.zeros(R, dtype=np.int32)
    for r, sol in solutions.items():
        poses[r], prev[r], evaluate[r] = sol.poses, sol.poses_prev, 1
    buf = model._rows(R * K)
    host = buf["host"]
    host[:, kn.B_POSE : kn.B_POSE + 6] = poses.reshape(-1, 6)
    host[:, kn.B_PREV : kn.B_PREV + 6] = poses.reshape(-1, 6)
    host[:, kn.B_ROW] = np.tile(np.arange(K), R)
    host[:, kn.B_RUN] = np.repeat(np.arange(R), K)
    buf["batch"].assign(host)
    ev = wp.array(evaluate, dtype=wp.int32, device=d)
    model.launch_foot_points(buf, wp.array(np.repeat(evaluate, K), dtype=wp.int32, device=d), fraction_reach=True)
    outs = model.launch_fields(wp.array(poses, dtype=vec6d, device=d), wp.array(prev, dtype=vec6d, device=d), ev)
    area = wp.zeros((R, K), dtype=wp.float64, device=d)
    peak = wp.zeros((R, K), dtype=wp.float64, device=d)
    N = outs[0].shape[2]
    wp.launch(
        increment_extrema,
        dim=(R, K, N),
        inputs=[outs[1], outs[2], model._node_arrays["areas"], ev],
        outputs=[area, peak],
        device=d,
    )
    out = model.field_buffers(K)
    area_h, peak_h = area.numpy(), peak.numpy()
    fields, extrema = {}, {}
    for r in solutions:
        arrays = {n: o[r] for n, o in zip(FIELD_NAMES, outs, strict=True)}
        fields[r] = ContactFields(**arrays, face=out["contact_face"][r], bary=out["bary"][r])
        extrema[r] = {"contact_area_mm2": area_h[r].copy(), "peak_pressure_MPa": peak_h[r].copy()}
    return fields, extrema


def _run_alone(setups: list, alone: list[int], results: list, failures: list | None) -> None:
    """The runs that share no batched model, one after the other (their errors as for a batch's runs)."""
    from ..build import wear_simulation

    for i in alone:
        try:
            results[i] = wear_simulation(setups[i]).run()
        except WarpwearError as err:
            if failures is None:
                raise
            failures.append(BatchFailure(index=i, error=err, cycles=0.0))


def run_batch(configs: list, *, device: str | None = None, chunk: int | None = None, keep_cycles: bool = False,
              progress=None, failures: list | None = None) -> list:  # fmt: skip
    """Run the wear prediction of every configuration (:class:`~warpwear.config.Config`) batched on one
    device; returns one :class:`~warpwear.wear.simulate.WearResult` per configuration, in order (None
    for a run that failed; pass a list as ``failures`` to receive the :class:`BatchFailure` s; without it a
    configuration that cannot be built raises its error).

    ``device`` overrides the configurations' device; ``chunk`` caps the runs per batch (default: what
    fits the device memory, :func:`chunk_size`); ``keep_cycles`` keeps each run's last contact cycle
    (its per-node fields stay on the device: memory grows with the runs); ``progress(done, total)``
    after each chunk. Results equal those of ``warpwear.jobs.wear.run_wear`` on each configuration."""
    from ..build import setup

    setups: list = []
    for i, c in enumerate(configs):
        try:
            setups.append(setup(c, device=device))
        except WarpwearError as err:  # with failures=: a run that cannot be built is one failed run
            if failures is None:
                raise
            setups.append(None)
            failures.append(BatchFailure(index=i, error=err, cycles=0.0))
    groups: dict[tuple, list[int]] = {}
    alone: list[int] = []
    for i, s in enumerate(setups):
        if s is not None and s.config.contact.model != "ef":
            alone.append(i)  # a compliance model (the finite-element inlay) is solved on the host, alone
        elif s is not None:
            groups.setdefault(_group_key(s), []).append(i)
    results: list = [None] * len(setups)
    _run_alone(setups, alone, results, failures)
    done = len(setups) - sum(len(m) for m in groups.values())
    for members in groups.values():
        s0 = setups[members[0]]
        size = chunk or chunk_size(s0.implant.inlay.node_count, s0.bc.increments, s0.device)
        for start in range(0, len(members), size):
            idx = members[start : start + size]
            sim = BatchWearSimulation([setups[i] for i in idx], keep_cycles=keep_cycles)
            for i, res in zip(idx, sim.run(), strict=True):
                results[i] = res
            if failures is not None:
                failures.extend(
                    BatchFailure(index=idx[f.index], error=f.error, cycles=f.cycles) for f in sim.failures
                )
            done += len(idx)
            if progress is not None:
                progress(done, len(setups))
    return results
