"""The wear after many cycles and its gradient, through the adaptive wear-step loop.

The forward pass is the Warp wear simulation (:class:`~warpwear.wear.simulate.WearSimulation`), which
chooses the cycles ``n_inc`` of every step. A wear step (:func:`wear_step`, written once here) solves the
cycle on the surface sunk by the wear and creep so far, adds ``depth_per_cycle * n_inc`` and the creep
increment between the step's start and end times. **The step lengths n_inc are held fixed in the
backward pass** (they are constants): the gradient is that of the wear after the given sequence of steps,
which is what an infinitesimal change of an input does to the wear as long as it does not move the step
boundaries (the step length is chosen to make one step's deepest change equal 0.01 mm, a rule that is
itself only piecewise smooth).

Two ways through the steps, both with memory that does not grow with their number:

* :func:`replay_wear`: the steps again in JAX, a differentiable function of ``theta`` (``jax.grad`` of
  it works); each step is a ``jax.checkpoint``, rematerialised in the backward pass from the solution its
  forward pass kept (no second solve);
* :func:`wear_gradient`: the explicit adjoint of the Warp wear run's own steps (:class:`WearRecord`, what
  the run solved), one step at a time in reverse: per step the cycle is linearised at the run's
  solution and its VJP taken, the cotangent of the surface carried to the step before. No replay of the
  forward pass; the sensitivity job uses it.

Units: mm, mm^3, cycles, minutes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..wear.laws import cycles_to_minutes

__all__ = ["wear_step", "replay_wear", "wear_after_cycles", "WearRecord", "wear_gradient"]


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def wear_step(problem, theta, wear, creep, start: float, n_inc: float, frequency_Hz: float, *, step=None):
    """One wear step from the wear and creep depths (N,) [mm] at ``start`` cycles over ``n_inc`` cycles:
    ``(wear, creep, cycle)`` after it, ``cycle`` the output of :meth:`CycleProblem.cycle` on the surface at
    the step's start. ``n_inc`` enters as a constant; ``step`` tags the cycle's solution (a replay)."""
    jax = _jax()
    out = problem.cycle(theta, surface_depth=wear + creep, replay_step=step)
    n = jax.lax.stop_gradient(jax.numpy.asarray(n_inc, dtype=float))
    t0 = cycles_to_minutes(start, frequency_Hz)
    t1 = cycles_to_minutes(start + n_inc, frequency_Hz)
    dc = problem.creep_increment(theta, out["mean_pressure_MPa"], out["thickness_mm"], t0, t1)
    return wear + out["depth_mm"] * n, creep + dc, out


def replay_wear(problem, theta, steps, frequency_Hz: float, *, checkpoint: bool = True) -> dict:
    """Wear and creep after the steps ``steps`` (a list of (cycles_start, n_inc)), differentiably.

    Returns ``wear_volume_mm3``, ``creep_volume_mm3``, the depth maps ``wear_mm``, ``creep_mm`` (N,) [mm],
    ``step_end_cycles`` (S,) and ``step_wear_volume_mm3`` (S,) [mm^3] (the wear volume after each step),
    and ``first_cycle`` (the :meth:`CycleProblem.cycle` output of the first step). With ``checkpoint``,
    every step is a ``jax.checkpoint``: under ``jax.grad`` its intermediate values are recomputed in the
    backward pass (from the solution kept by step) instead of held for all steps at once.
    """
    jax = _jax()
    jnp = jax.numpy
    problem.equilibrium.forget_replay()
    areas = problem.areas_mm2
    wear = jnp.zeros(problem.N)
    creep = jnp.zeros(problem.N)
    first, vols = None, []
    for s, (start, n_inc) in enumerate(steps):

        def one(th, w, c, s=s, start=start, n_inc=n_inc):
            return wear_step(problem, th, w, c, start, n_inc, frequency_Hz, step=s)

        wear, creep, out = (jax.checkpoint(one) if checkpoint else one)(theta, wear, creep)
        first = out if first is None else first
        vols.append(wear @ areas)
    return {
        "wear_volume_mm3": wear @ areas,
        "creep_volume_mm3": creep @ areas,
        "wear_mm": wear,
        "creep_mm": creep,
        "step_end_cycles": np.array([start + n for start, n in steps], dtype=float),
        "step_wear_volume_mm3": jnp.stack(vols) if vols else jnp.zeros(0),
        "first_cycle": first,
    }


def wear_after_cycles(problem, theta=None, *, cycles: float | None = None):
    """Run the Warp wear simulation of ``problem.config`` to ``cycles`` (default: the configuration's),
    then return ``(steps, result, value_and_grad, theta)`` where ``value_and_grad(theta)`` gives the wear
    volume after those steps (:func:`replay_wear`) and its gradient with respect to every parameter (n_inc
    held fixed)."""
    from ..build import wear_simulation

    jax = _jax()
    sim = wear_simulation(problem.setup, cycles=cycles)
    result = sim.run()
    steps = [(h.cycles_start, h.cycles) for h in result.state.history]
    freq = sim.frequency_Hz

    def value(th):
        return replay_wear(problem, th, steps, freq)["wear_volume_mm3"]

    theta = problem.default_parameters() if theta is None else theta
    return steps, result, jax.value_and_grad(value), theta


@dataclass
class WearRecord:
    """What a Warp wear run solved, step by step: enough to linearise every step again (a few MB a step)."""

    frequency_Hz: float
    model: object = None
    """The run's contact model: given, the foot points of the field kernel at each step's solution are
    kept too (:meth:`~warpwear.contact.foundation.ElasticFoundation.field_foot_points` with ``reuse``: those
    the run computed for its fields), and the adjoint does not compute them again."""
    steps: list = field(default_factory=list)
    """Per step: (cycles_start, n_inc, wear_mm (N,), creep_mm (N,) at its start, poses (K, 6) [mm, rad]).
    No tangent: the solver's is that of its last evaluation, one Newton correction before its solution;
    the adjoint evaluates it at the poses (:meth:`Equilibrium.assume`)."""
    feet: list = field(default_factory=list)
    """Per step (with ``model``): the field kernel's foot points, packed (:class:`FootPoints`)."""
    principal: list = field(default_factory=list)
    """Per step: the principal molecular orientation (N, 3) the run's cross-shear kernel found for its
    cycle (:attr:`~warpwear.wear.compute.CycleWear.principal_direction`), which the adjoint takes instead
    of launching that kernel again on the same fields."""
    _wear: np.ndarray | None = None
    _creep: np.ndarray | None = None

    def on_step(self, state, cycle, cw) -> None:
        """The ``on_step`` hook of :meth:`WearSimulation.run`: keep the step that made ``state``."""
        rec = state.history[-1]
        n = len(state.wear_mm)
        wear0 = self._wear if self._wear is not None else np.zeros(n)
        creep0 = self._creep if self._creep is not None else np.zeros(n)
        poses = cycle.solution.poses.copy()
        self.steps.append((rec.cycles_start, rec.cycles, wear0, creep0, poses))
        if self.model is not None and hasattr(self.model, "field_foot_points"):
            self.feet.append(FootPoints.pack(*self.model.field_foot_points(poses, reuse=True)))
        self.principal.append(np.array(cw.principal_direction, dtype=float))
        self._wear, self._creep = state.wear_mm.copy(), state.creep_mm.copy()

    def foot_points(self, s: int):
        """The field kernel's foot points (face (K, N), bary (K, N, 3)) of step ``s``, or ``None``."""
        return self.feet[s].unpack() if s < len(self.feet) else None

    def principal_direction(self, s: int) -> np.ndarray | None:
        """The principal molecular orientation (N, 3) of step ``s``'s cycle, or ``None``."""
        return self.principal[s] if s < len(self.principal) else None


@dataclass(frozen=True)
class FootPoints:
    """Foot points of the field kernel without the pairs left out (face -1: three quarters of a cycle's),
    which weigh 28 bytes each unpacked (7 MB a step kept against 26 MB at 200 increments x 4583 nodes)."""

    shape: tuple
    index: np.ndarray
    """Flat indices (int32) of the pairs kept."""
    face: np.ndarray
    bary: np.ndarray

    @classmethod
    def pack(cls, face: np.ndarray, bary: np.ndarray) -> FootPoints:
        index = np.flatnonzero(face.ravel() != -1).astype(np.int32)
        return cls(face.shape, index, face.ravel()[index], bary.reshape(-1, 3)[index])

    def unpack(self) -> tuple[np.ndarray, np.ndarray]:
        face = np.full(int(np.prod(self.shape)), -1, dtype=np.int32)
        bary = np.zeros((face.size, 3))
        face[self.index], bary[self.index] = self.face, self.bary
        return face.reshape(self.shape), bary.reshape(*self.shape, 3)


class StepAdjoint:
    """The VJP of one wear step of a problem, compiled once (``jax.jit``): ``adjoint(theta, wear, creep,
    start, n_inc, step, g_wear, g_creep, g_volume) -> (wear after, cycle volume, d_theta, d_wear, d_creep)``
    for the cotangents of the wear and creep after the step and of the cycle's volume. :meth:`compile`
    compiles it ahead of time (the sensitivity job does so while the forward wear run runs)."""

    def __init__(self, problem, theta, frequency_Hz: float):
        jax = _jax()
        jnp = jax.numpy

        def vjp_of_step(theta, wear, creep, start, n_inc, tag, g_wear, g_creep, g_volume):
            def step(th, w, c):
                w1, c1, cyc = wear_step(problem, th, w, c, start, n_inc, frequency_Hz, step=tag)
                return w1, c1, cyc["volume_mm3"]

            (w1, _, volume), vjp = jax.vjp(step, theta, wear, creep)
            return (w1, volume, *vjp((g_wear, g_creep, g_volume)))

        self._jit = jax.jit(vjp_of_step)
        self._compiled = None
        z = jnp.zeros(problem.N)
        self._example = (theta, z, z, *(_scalar(0.0),) * 3, z, z, _scalar(0.0))

    def compile(self) -> None:
        """Trace and compile now (no solve runs: the Warp callbacks run only when it is called)."""
        self._compiled = self._jit.lower(*self._example).compile()

    def __call__(self, theta, wear, creep, start, n_inc, step, g_wear, g_creep, g_volume):
        jnp = _jax().numpy
        args = (theta, jnp.asarray(wear), jnp.asarray(creep), *map(_scalar, (start, n_inc, step)))
        return (self._compiled or self._jit)(*args, g_wear, g_creep, _scalar(g_volume))


def _scalar(x):
    """A float64 JAX scalar (not weakly typed, so that every call matches the compiled signature)."""
    return _jax().numpy.asarray(np.float64(x))


def wear_gradient(
    problem, theta, record: WearRecord, *, adjoint: StepAdjoint | None = None, progress=None
) -> dict:
    """Gradients, by the explicit adjoint of the recorded wear steps, of the wear volume after them
    (``wear_gradient``, n_inc held fixed) and of the wear volume of the first cycle (``cycle_gradient``,
    the unworn surface), with the first cycle's volume ``cycle_volume_mm3`` [mm^3] and the wear volume of
    the JAX steps ``wear_volume_mm3`` [mm^3] (the run's to the solver's tolerance). Every step is
    linearised at the run's solution (:meth:`Equilibrium.assume`: no solve) and released before the step
    before it, so memory holds one step. ``adjoint``: the compiled step VJP (:class:`StepAdjoint`, made
    here if not given); ``progress(k)`` is called after each step."""
    jax = _jax()
    jnp = jax.numpy
    adjoint = adjoint or StepAdjoint(problem, theta, record.frequency_Hz)
    eq = problem.equilibrium
    eq.forget_replay()
    g_theta = jax.tree_util.tree_map(jnp.zeros_like, theta)
    g_wear, g_creep = problem.areas_mm2, jnp.zeros(problem.N)
    out = {}
    S = len(record.steps)
    for s in reversed(range(S)):
        start, n_inc, wear0, creep0, poses = record.steps[s]
        eq.assume(s, poses, foot_points=record.foot_points(s), principal=record.principal_direction(s))
        args = (theta, wear0, creep0, start, n_inc, s)
        w1, volume, d_theta, g_wear, g_creep = adjoint(*args, g_wear, g_creep, 0.0)
        g_theta = jax.tree_util.tree_map(jnp.add, g_theta, d_theta)
        if s == S - 1:
            out["wear_volume_mm3"] = float(w1 @ problem.areas_mm2)
        if s == 0:  # the same linearisation, the cotangent of the first cycle's volume
            zero = jnp.zeros(problem.N)
            out["cycle_gradient"] = adjoint(*args, zero, zero, 1.0)[2]
            out["cycle_volume_mm3"] = float(volume)
        if progress is not None:
            progress(S - s)
    eq.forget_replay()
    return {**out, "wear_gradient": g_theta}
