"""Quasi-static equilibrium of every increment of a cycle, solved together by Newton's method.

Unknowns: the force-controlled degrees of freedom of the femoral pose at every increment (always the
axial position and, when free, the varus-valgus rotation; in force control also AP and IE; ML where
chosen). The prescribed ones come from the waveforms. The residual of increment ``k`` is the sum of the
generalised forces on the femur: contact (normal + friction), applied loads and restraints::

    R_k(q_k, q_{k-1}) = Q_contact + Q_applied + Q_restraint = 0

Friction couples an increment to the previous one (the sliding direction), so the Jacobian is block
bidiagonal, and cyclic for a periodic cycle (increment 0 follows increment K-1). Near the solution each
Newton step solves that system exactly by block elimination (a linear recurrence over the increments
closed by the periodicity condition); far from it (any increment's residual above ``COUPLE_BELOW_N``
or ``COUPLE_BELOW_NMM``) the step is the block-diagonal one (block Jacobi: friction's coupling is weak, and
an increment far from its equilibrium would otherwise spoil the steps of all the others). The coupled
step has one length for the whole cycle; where it is refused at every length, the solve takes block
steps for the rest of the way: with every residual below those thresholds one increment can still be
far from its solution in shape (at a swing increment that one condyle carries, the axial and
varus-valgus tangent is nearly singular, a pivot about that condyle, and the step swings the other
condyle deep into the inlay), and the one length would hold every increment at its pose until the solve
stalled. Per increment, the step is limited to a trust region and backtracked until the residual
decreases.

Starts. A warm start (``initial``, e.g. the previous wear step's poses) is polished directly. A cold
start (``SolverParams.cold_start``) drops the femur into light contact at every increment at once and
solves them together (on a GPU), or steps through the cycle with the sequential start of
:mod:`warpwear.contact.sweep` (each increment from the last, with continuation between increments: on
the CPU, where it takes fewer evaluations). Where a start does not converge to a stable cycle, the cycle
is solved again from the sequential start, then polished: a solve fails only where the femur really
leaves the dishes or no equilibrium exists, never because of the start.

Tolerances (stated, overridable): every force residual below ``tol_force_N`` and every moment residual
below ``tol_moment_Nmm``, at every increment.

Units: mm, N, N mm, rad inside.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, ContactLostError, ConvergenceError, DislocationError
from ..frame import DOF_INDEX, DOF_IS_ANGLE
from .loads import external_generalized_force, restraint_generalized_force
from .model import ContactModel

__all__ = [
    "SolverParams",
    "CycleSolution",
    "free_dofs",
    "prescribed_poses",
    "solve_cycle",
    "start_poses",
    "finish_cycle",
    "residual",
]


@dataclass(frozen=True)
class SolverParams:
    """Newton-solver settings [N, N mm, mm, deg]. Validated on construction."""

    tol_force_N: float = 0.1
    """Largest acceptable force residual at any increment [N]."""
    tol_moment_Nmm: float = 2.0
    """Largest acceptable moment residual at any increment [N mm]."""
    max_iterations: int = 80
    max_step_mm: float = 2.0
    """Trust region of one Newton step in translation [mm]."""
    max_step_deg: float = 3.0
    """Trust region of one Newton step in rotation [deg]."""
    initial_penetration_mm: float = 0.03
    """Penetration of the femur at the start of a cold solve [mm]."""
    periodic: bool = True
    """Close the cycle: the first increment's friction uses the last increment's pose."""
    edge_load_limit: float = 0.5
    """Largest fraction of the contact force that the edge band of the inlay may carry before the femur
    is taken to ride over the rim (dislocation)."""
    max_free_translation_mm: float = 15.0
    """A free AP/ML translation beyond this is reported as dislocation [mm]."""
    max_free_rotation_deg: float = 30.0
    """A free IE/VV rotation beyond this is reported as dislocation [deg]."""
    sweep_start: bool = True
    """Where the batched start (or the warm start) does not converge, solve again from the sequential
    start of :mod:`warpwear.contact.sweep` (each increment from the previous one's equilibrium, with
    continuation between increments). False: report the failure of the batched start instead."""
    cold_start: str = "auto"
    """How a cold solve starts: ``"batched"`` (the femur dropped into the dishes at every increment, all
    increments solved at once: what a GPU does fastest), ``"sweep"`` (the sequential start, one increment
    at a time: fewer evaluations of the contact, what a CPU does fastest) or ``"auto"`` (batched on a CUDA
    device, sweep on the CPU). Both end at the same cycle within the tolerances."""

    def __post_init__(self):
        for name in (
            "tol_force_N",
            "tol_moment_Nmm",
            "max_step_mm",
            "max_step_deg",
            "initial_penetration_mm",
            "max_free_translation_mm",
            "max_free_rotation_deg",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"[solver] {name} = {v} must be a positive number")
        if not (1 <= self.max_iterations <= 10000):
            raise ConfigError("[solver] max_iterations must lie in [1, 10000]")
        if not (0 < self.edge_load_limit <= 1):
            raise ConfigError("[solver] edge_load_limit must lie in (0, 1]")
        if self.cold_start not in ("auto", "batched", "sweep"):
            raise ConfigError(f'[solver] cold_start = "{self.cold_start}": use "auto", "batched" or "sweep"')


@dataclass
class CycleSolution:
    """Converged poses of one cycle and how the solve went."""

    poses: np.ndarray
    """Femoral poses (K, 6) [mm, rad]."""
    poses_prev: np.ndarray
    """Pose of the previous increment of each increment (K, 6) (the cycle is closed when periodic)."""
    free: tuple[int, ...]
    """Indices of the solved pose components."""
    residual: np.ndarray
    """Final residual of the free components (K, n_free) [N, N mm]."""
    iterations: int
    """Newton iterations of the whole cycle."""
    increment_iterations: np.ndarray
    """Iteration at which each increment first met the tolerances (K,)."""
    normal_force_N: np.ndarray
    edge_force_N: np.ndarray
    contact_nodes: np.ndarray
    runtime_s: float
    history: list = field(default_factory=list)

    @property
    def max_force_residual_N(self) -> float:
        cols = [j for j, d in enumerate(self.free) if not DOF_IS_ANGLE[d]]
        return float(np.abs(self.residual[:, cols]).max()) if cols else 0.0

    @property
    def max_moment_residual_Nmm(self) -> float:
        cols = [j for j, d in enumerate(self.free) if DOF_IS_ANGLE[d]]
        return float(np.abs(self.residual[:, cols]).max()) if cols else 0.0


def free_dofs(bc) -> tuple[int, ...]:
    """Pose components solved for: axial always; ap, ml, ie, vv where their mode is force control."""
    free = [DOF_INDEX["axial"]]
    for dof in ("ap", "ml", "ie", "vv"):
        if bc.modes[dof] == "force":
            free.append(DOF_INDEX[dof])
    return tuple(sorted(free))


def prescribed_poses(bc) -> np.ndarray:
    """Poses (K, 6) with the prescribed components set from the waveforms and the free ones at zero."""
    from ..frame import kinematics_to_pose

    K = bc.increments
    kin = np.zeros((K, 6))
    kin[:, DOF_INDEX["flexion"]] = bc.flexion_deg
    for dof in ("ap", "ml", "ie", "vv"):
        if bc.modes[dof] == "displacement":
            kin[:, DOF_INDEX[dof]] = bc.targets[dof]
    return kinematics_to_pose(kin)


def _applied(bc) -> dict:
    return {
        dof: np.asarray(bc.targets[dof], dtype=np.float64)
        for dof in ("ap", "ml", "ie", "vv")
        if bc.modes[dof] == "force"
    }


def residual(
    model: ContactModel,
    bc,
    poses: np.ndarray,
    poses_prev: np.ndarray,
    *,
    jacobian: bool = True,
    rows: np.ndarray | None = None,
):
    """Total generalised force on the femur at the increments ``rows`` (default: all), its tangents and
    the contact statistics; ``poses`` and ``poses_prev`` hold one row per evaluated increment.

    Returns ``(R (B,6), D (B,6,6) or None, L (B,6,6) or None, evaluation)``.
    """
    ev = model.evaluate(poses, poses_prev, jacobian=jacobian, rows=rows, cycle_increments=bc.increments)
    axial_xy = (bc.axial_force_ap_offset_mm, _ml_offset_y(bc, model))
    sel = slice(None) if rows is None else np.asarray(rows)
    axial = np.asarray(bc.axial_force_N)[sel]
    applied = {dof: v[sel] for dof, v in _applied(bc).items()}
    if jacobian:
        Qe, Je = external_generalized_force(poses, axial, applied, axial_point_xy=axial_xy)
        Qr, Jr = restraint_generalized_force(poses, bc.restraints, bc.modes)
        return ev.Q + Qe + Qr, ev.D + Je + Jr, ev.L, ev
    Qe = external_generalized_force(poses, axial, applied, axial_point_xy=axial_xy, jacobian=False)
    Qr = restraint_generalized_force(poses, bc.restraints, bc.modes, jacobian=False)
    return ev.Q + Qe + Qr, None, None, ev


def _ml_offset_y(bc, model) -> float:
    """y of the axial-force line: the medial offset points to +y for a right knee, -y for a left one."""
    side = getattr(model.inlay, "knee_side", "right")
    return bc.axial_force_ml_offset_mm if side == "right" else -bc.axial_force_ml_offset_mm


def _shift(poses: np.ndarray, periodic: bool, first_prev: np.ndarray | None) -> np.ndarray:
    prev = np.roll(poses, 1, axis=0)
    if not periodic:
        prev[0] = poses[0] if first_prev is None else first_prev
    return prev


def _cyclic_newton(model, bc, params: SolverParams, poses, first_prev, progress=None):
    """Newton's method on the free components of all increments together, from ``poses`` (see the module
    docstring); stops at convergence, after ``max_iterations`` or when it stalls (``PATIENCE``). On the
    device (:mod:`warpwear.contact.device_newton`) where the model offers it, else on the host."""
    if hasattr(model, "device_newton") and getattr(model, "runs", 1) == 1:
        from .device_newton import RunProblem, axial_y

        dn = model.device_newton(bc.increments, params.max_iterations)
        run = dn.solve([RunProblem(bc, params, np.asarray(poses, float), axial_y(bc, model.inlay), first_prev)])[0]
        if progress is not None:
            for it, worst in enumerate(run.history, start=1):
                progress(it, worst)
        return run
    from .newton import host_cyclic_newton

    return host_cyclic_newton(model, bc, params, poses, first_prev, progress)


def solve_cycle(
    model: ContactModel,
    bc,
    params: SolverParams = SolverParams(),
    *,
    initial: np.ndarray | None = None,
    first_prev: np.ndarray | None = None,
    progress=None,
) -> CycleSolution:
    """Solve the quasi-static equilibrium of every increment of ``bc`` (a BoundaryConditions).

    ``initial`` (K, 6) warm-starts the free components (e.g. the previous wear step's solution); without
    it the femur starts in light contact at the neutral AP/IE position of every increment. Where that
    start does not converge, the robust sequential start follows (``params.sweep_start``). Raises
    :class:`~warpwear.errors.ContactLostError`, :class:`~warpwear.errors.DislocationError` or
    :class:`~warpwear.errors.ConvergenceError` naming the increment, its percent of the cycle and the
    likely cause.
    """
    t0 = time.perf_counter()
    model.set_time_step(1.0 / (bc.frequency_Hz * bc.increments))
    run = _cyclic_newton(
        model, bc, params, start_poses(model, bc, params, initial, first_prev), first_prev, progress
    )
    return finish_cycle(model, bc, params, run, first_prev=first_prev, t0=t0, progress=progress)


def start_poses(model, bc, params: SolverParams, initial: np.ndarray | None, first_prev=None) -> np.ndarray:
    """The start of the cyclic Newton solve: the prescribed poses with the free components of ``initial``
    (K, 6), or, without it, the cold start of ``params.cold_start``: the femur dropped into light contact
    at every increment, or the sequential start (:func:`warpwear.contact.sweep.sweep_start`)."""
    from .sweep import lift_and_drop, sweep_start

    fi = np.array(free_dofs(bc))
    base = prescribed_poses(bc)
    if initial is None:
        mode = params.cold_start
        if mode == "auto":
            mode = "sweep" if str(getattr(model, "device", "cpu")).startswith("cpu") else "batched"
        if mode == "sweep":
            return sweep_start(model, bc, params, first_prev)
        return lift_and_drop(model, base, params.initial_penetration_mm)
    initial = np.asarray(initial, dtype=np.float64)
    if initial.shape != (bc.increments, 6):
        raise ValueError(f"initial poses must have shape ({bc.increments}, 6), got {initial.shape}")
    poses = base.copy()
    poses[:, fi] = initial[:, fi]
    return poses


def finish_cycle(
    model, bc, params: SolverParams, run, *, first_prev=None, t0=None, progress=None
) -> CycleSolution:
    """The :class:`CycleSolution` of a cyclic Newton ``run`` (host or device): where it did not converge to
    a physical cycle, the cycle solved again from the sequential start (``params.sweep_start``); the
    errors of a cycle that cannot be solved, or rides out of the dishes, raised."""
    from .sweep import sweep_start

    t0 = time.perf_counter() if t0 is None else t0
    fi = np.array(free_dofs(bc))
    if run.converged and not _physical(bc, run, params):
        # an equilibrium past a fold or over the rim, reached from a start far from the cycle's own path:
        # the sequential start says whether the cycle really gets there
        run.converged = not params.sweep_start
    if not run.converged and params.sweep_start:
        model.reset()  # the face caches of a failed start can mislead the walks
        run = _cyclic_newton(model, bc, params, sweep_start(model, bc, params, first_prev), first_prev, progress)
    if not run.converged:
        _raise_not_converged(bc, run.poses, run.R[:, fi], run.ev, free_dofs(bc), params, run.iterations)
    _check_dislocation(bc, run.poses, run.ev, free_dofs(bc), params)
    return CycleSolution(
        poses=run.poses,
        poses_prev=run.prev,
        free=free_dofs(bc),
        residual=run.R[:, fi],
        iterations=run.iterations,
        increment_iterations=run.converged_at,
        normal_force_N=run.ev.normal_force_N,
        edge_force_N=run.ev.edge_force_N,
        contact_nodes=run.ev.contact_nodes,
        runtime_s=time.perf_counter() - t0,
        history=run.history,
    )


def _where(bc, k: int) -> str:
    return f"increment {k} ({bc.percent[k]:.1f} % of the cycle)"


_LIMITS = (
    ("ap", "max_free_translation_mm", "mm"),
    ("ml", "max_free_translation_mm", "mm"),
    ("ie", "max_free_rotation_deg", "deg"),
    ("vv", "max_free_rotation_deg", "deg"),
)


def _physical(bc, run, params: SolverParams) -> bool:
    """Is a converged cycle one the femur can be in: stable at every increment, within the limits of the
    free motion and not riding on the rim?"""
    free = free_dofs(bc)
    if beyond_limits(run.poses, free, params) is not None or unstable_increments(run.D, free).any():
        return False
    ev = run.ev
    return bool(np.all(ev.edge_force_N <= params.edge_load_limit * np.maximum(ev.normal_force_N, 1e-12)))


def unstable_increments(D: np.ndarray, free) -> np.ndarray:
    """Per increment: is the equilibrium unstable? The tangent of the free components ``dR/dq`` of a stable
    equilibrium has eigenvalues with negative real parts only (every small motion meets a restoring
    force); one with a positive real part is a saddle, past a fold of the equilibrium path, where the
    femur would snap to another position (subluxation)."""
    fi = np.array(free)
    J = D[:, fi][:, :, fi]
    lam = np.linalg.eigvals(J)
    return lam.real.max(axis=1) > 1e-8 * np.abs(lam).max(axis=1)


def _beyond_mask(poses: np.ndarray, free, params: SolverParams) -> np.ndarray:
    """Per increment: does a free AP/ML/IE/VV motion exceed its limit?"""
    from ..frame import pose_to_kinematics

    kin = pose_to_kinematics(poses)
    out = np.zeros(len(poses), dtype=bool)
    for dof, name, _ in _LIMITS:
        j = DOF_INDEX[dof]
        if j in free:
            out |= np.abs(kin[:, j]) > getattr(params, name)
    return out


def beyond_limits(poses: np.ndarray, free, params: SolverParams):
    """The first free motion beyond its limit as ``(dof, value, limit, unit)`` (None if there is none)."""
    from ..frame import pose_to_kinematics

    kin = pose_to_kinematics(poses)
    for dof, name, unit in _LIMITS:
        j, limit = DOF_INDEX[dof], getattr(params, name)
        if j in free and np.any(np.abs(kin[:, j]) > limit):
            return dof, float(kin[int(np.argmax(np.abs(kin[:, j]) > limit)), j]), limit, unit
    return None


def _check_dislocation(bc, poses, ev, free, params: SolverParams) -> None:
    """Raise DislocationError if the femur rides over the rim or runs away in a free DOF."""
    out = beyond_limits(poses, free, params)
    if out is not None:
        dof, value, limit, unit = out
        k = int(np.argmax(_beyond_mask(poses, free, params)))
        raise DislocationError(
            f"{_where(bc, k)}: the free {dof.upper()} motion reached {value:.1f} {unit} "
            f"(limit {limit:g} {unit}): the femur rides out of the dishes. Likely cause: the applied "
            f"{dof.upper()} load exceeds what the conformity and the restraint can hold; reduce the load, "
            "stiffen the restraint or use displacement control",
            increment=k,
            percent=float(bc.percent[k]),
        )
    frac = ev.edge_force_N / np.maximum(ev.normal_force_N, 1e-12)
    bad = frac > params.edge_load_limit
    if np.any(bad):
        k = int(np.argmax(bad))
        raise DislocationError(
            f"{_where(bc, k)}: {100 * frac[k]:.0f} % of the contact force is carried by the rim of the inlay "
            f"(limit {100 * params.edge_load_limit:.0f} %): the femur rides over the edge (dislocation). Likely "
            "cause: the prescribed AP/IE motion exceeds what the dishes allow; reduce its amplitude, use force "
            "control, or check the component positions",
            increment=k,
            percent=float(bc.percent[k]),
        )


def _raise_not_converged(bc, poses, r, ev, free, params, iterations) -> None:
    tol = np.where(DOF_IS_ANGLE[np.array(free)], params.tol_moment_Nmm, params.tol_force_N)
    worst = np.abs(r / tol).max(axis=1)
    k = int(np.argmax(worst))
    where = _where(bc, k)
    if ev.contact_nodes[k] == 0:
        raise ContactLostError(
            f"{where}: the femur lost contact with the inlay (no node in contact after {iterations} Newton "
            "iterations). Likely cause: the applied load lifts the femur off (check the sign and units of "
            "the axial force) or the prescribed kinematics pull the components apart",
            increment=k,
            percent=float(bc.percent[k]),
        )
    _check_dislocation(bc, poses, ev, free, params)
    names = {DOF_INDEX[d]: d for d in ("ap", "ml", "axial", "ie", "vv")}
    parts = ", ".join(f"{names[d]} {r[k, j]:.3g} {'N mm' if DOF_IS_ANGLE[d] else 'N'}" for j, d in enumerate(free))
    raise ConvergenceError(
        f"{where}: Newton's method did not converge in {iterations} iterations (residuals: {parts}; tolerances "
        f"{params.tol_force_N} N and {params.tol_moment_Nmm} N mm). Likely cause: a near-singular equilibrium "
        "(contact on a single node or an edge, friction-locked motion); try more increments, a smaller "
        "max_step, or raise max_iterations",
        increment=k,
        percent=float(bc.percent[k]),
    )


def replace(params: SolverParams, **changes) -> SolverParams:
    return dataclasses.replace(params, **changes)
