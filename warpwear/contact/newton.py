"""The cyclic Newton iteration on the host: for any :class:`~warpwear.contact.model.ContactModel`, and the
NumPy twin of the device solve (``kernels/cycle_newton.py``), which tests/test_device_newton.py pins to it.

See the module docstring of :mod:`warpwear.contact.solver` for the algorithm.

Units: mm, N, N mm, rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..frame import DOF_IS_ANGLE
from .solver import SolverParams, _beyond_mask, _shift, free_dofs, residual

__all__ = ["host_cyclic_newton", "COUPLE_BELOW_N", "COUPLE_BELOW_NMM", "PATIENCE", "BACKTRACKS"]


def _cyclic_block_solve(D: np.ndarray, L: np.ndarray, r: np.ndarray, periodic: bool) -> np.ndarray:
    """Solve ``D_k x_k + L_k x_{k-1} = r_k`` for all k (``x_{-1} = x_{K-1}`` when periodic, else 0)."""
    K, n = r.shape
    a = np.linalg.solve(D, r[..., None])[..., 0]
    M = -np.linalg.solve(D, L)
    A = np.empty_like(a)
    B = np.empty_like(M)
    A[0], B[0] = a[0], M[0]
    for k in range(1, K):
        A[k] = a[k] + M[k] @ A[k - 1]
        B[k] = M[k] @ B[k - 1]
    if periodic:
        lhs = np.eye(n) - B[-1]
        try:
            x_last = np.linalg.solve(lhs, A[-1])
        except np.linalg.LinAlgError:
            x_last = np.linalg.lstsq(lhs, A[-1], rcond=1e-10)[0]
        if not np.all(np.isfinite(x_last)) or np.linalg.cond(lhs) > 1e12:
            x_last = np.linalg.lstsq(lhs, A[-1], rcond=1e-10)[0]
    else:
        x_last = np.zeros(n)
    return A + B @ x_last


#: The coupled (cyclic) Newton step is taken once every increment's residual is below these [N, N mm];
#: above, the block-diagonal step.
COUPLE_BELOW_N = 1000.0
COUPLE_BELOW_NMM = 20000.0
#: A solve that has not reached a new lowest residual for this many iterations has stalled.
PATIENCE = 12
#: Halvings of an increment's step before it keeps its pose for the iteration.
BACKTRACKS = 8


@dataclass
class _Newton:
    """State and outcome of the cyclic Newton iteration (:func:`_cyclic_newton`)."""

    poses: np.ndarray
    prev: np.ndarray
    R: np.ndarray
    D: np.ndarray
    L: np.ndarray
    ev: object
    iterations: int = 0
    converged: bool = False
    converged_at: np.ndarray | None = None
    history: list = field(default_factory=list)


def host_cyclic_newton(model, bc, params: SolverParams, poses, first_prev, progress=None) -> _Newton:
    """:func:`_cyclic_newton` on the host, for any :class:`~warpwear.contact.model.ContactModel` (and the
    NumPy twin of ``kernels/cycle_newton.py``, which tests/test_device_newton.py pins to it)."""
    free = free_dofs(bc)
    fi = np.array(free)
    K = bc.increments
    is_angle = DOF_IS_ANGLE[fi]
    tol = np.where(is_angle, params.tol_moment_Nmm, params.tol_force_N)
    couple = np.where(is_angle, COUPLE_BELOW_NMM, COUPLE_BELOW_N)
    step_cap = np.where(is_angle, np.deg2rad(params.max_step_deg), params.max_step_mm)
    reg = np.where(is_angle, 1.0, 1e-3)  # tiny stiffness so that a DOF out of contact is not singular
    weight = np.where(is_angle, 20.0, 1.0)  # mm per rad: compares rotations with translations
    damp = np.ones(K)  # per-increment stall damping (_stall_damping)
    best = np.full(K, np.inf)
    stalled = np.zeros(K, dtype=int)
    prev = _shift(poses, params.periodic, first_prev)
    R, D, L, ev = residual(model, bc, poses, prev)
    run = _Newton(poses=poses, prev=prev, R=R, D=D, L=L, ev=ev, converged_at=np.full(K, -1))
    lowest, since = np.inf, 0
    decoupled = False  # set for the rest of the solve once a coupled step is refused at every length
    for it in range(1, params.max_iterations + 1):
        r = R[:, fi]
        ok = np.all(np.abs(r) <= tol, axis=1)
        run.converged_at[(run.converged_at < 0) & ok] = it - 1
        worst = float(np.abs(r / tol).max())
        run.history.append(worst)
        if progress is not None:
            progress(it, worst)
        if ok.all():
            run.converged = True
            _final_correction(run, fi, params, first_prev)
            break
        lowest, since = (worst, 0) if worst < 0.9 * lowest else (lowest, since + 1)
        if since >= PATIENCE:
            break
        best, stalled, damp = _stall_damping(np.sum((r / tol) ** 2, axis=1), best, stalled, damp)
        Dff = D[:, fi][:, :, fi].copy()
        no_contact = ev.contact_nodes == 0
        if np.any(no_contact):
            Dff[no_contact] -= np.diag(reg)[None] * 1e3
        coupled = bool(np.all(np.abs(r) < couple)) and not decoupled
        step = _newton_step(Dff, L[:, fi][:, :, fi], r, params.periodic, coupled)
        size = np.abs(step) / step_cap
        cap = np.minimum(1.0, 1.0 / np.maximum(size.max(axis=1), 1e-300))
        lam = damp.copy()
        if coupled:
            # the coupled step is one Newton step of the whole cycle: one length for all increments
            cap, lam = np.full(K, cap.min()), np.ones(K)
        newton_norm = np.linalg.norm(step * weight, axis=1)
        ctx = (model, bc, params, free, tol, weight, first_prev)
        trial, tprev, R, D, L, ev, lam = _backtrack(ctx, poses, step, cap, lam, Dff, r, ok, newton_norm, coupled)
        # a coupled step refused at its shortest length: one increment's linearisation fails far from its
        # solution (a condyle about to touch, seen as a soft pivot about the other) and the single length
        # of the cycle would hold every increment at its pose: the block steps, each its own length, go on
        decoupled = decoupled or (coupled and not np.any(lam[~ok] > 0))
        poses, prev = trial, tprev
        run.poses, run.prev, run.R, run.D, run.L, run.ev, run.iterations = poses, prev, R, D, L, ev, it
    else:
        # the state after the last iteration's step
        ok = np.all(np.abs(R[:, fi]) <= tol, axis=1)
        run.converged_at[(run.converged_at < 0) & ok] = params.max_iterations
        run.history.append(float(np.abs(R[:, fi] / tol).max()))
        if ok.all():
            run.converged = True
            _final_correction(run, fi, params, first_prev)
    return run


def _stall_damping(merit, best, stalled, damp):
    """Per-increment damping against chattering: an increment whose merit has not reached a new low for
    three iterations halves its steps (down to 1/64) until it does; each new low doubles them back."""
    improved = merit < best
    best = np.where(improved, merit, best)
    stalled = np.where(improved, 0, stalled + 1)
    damp = np.where(
        stalled >= 3, np.maximum(0.5 * damp, 1.0 / 64.0), np.where(improved, np.minimum(1.0, 2.0 * damp), damp)
    )
    return best, np.where(stalled >= 3, 0, stalled), damp


def _backtrack(ctx, poses, step, cap, lam, Dff, r, ok, newton_norm, coupled: bool):
    """Up to BACKTRACKS halvings of the step until every increment's trial is accepted (``_refused``);
    near the solution a trial that found no decrease keeps the old poses (far from it, the shortest
    step is taken: progress matters more there than monotonicity). A trial beyond the limits of the free
    motion is refused (it would be reported as a dislocation). Returns the trial, its evaluation and the
    step lengths (0: an increment kept its pose)."""
    model, bc, params, free, tol, weight, first_prev = ctx
    fi = np.array(free)
    bad = np.zeros(len(poses), dtype=bool)
    for attempt in range(BACKTRACKS + 1):
        if attempt == BACKTRACKS and coupled:
            lam = np.where(bad, 0.0, lam)
        alpha = lam * cap
        trial = poses.copy()
        trial[:, fi] += alpha[:, None] * step
        tprev = _shift(trial, params.periodic, first_prev)
        R, D, L, ev = residual(model, bc, trial, tprev)
        corr = np.linalg.solve(Dff, -R[:, fi][..., None])[..., 0]
        bad = _refused(R[:, fi], r, corr, alpha, newton_norm, tol, weight, coupled)
        bad = (bad | _beyond_mask(trial, free, params)) & ~ok & (lam > 0)
        if coupled and bad.any():
            bad = lam > 0
        if not bad.any():
            break
        lam = np.where(bad, 0.5 * lam, lam)
    return trial, tprev, R, D, L, ev, lam


def _refused(R_new, r, corr, alpha, newton_norm, tol, weight, coupled: bool) -> np.ndarray:
    """Per increment: is the trial refused? It is kept if its merit fell or by Deuflhard's natural
    monotonicity test (the simplified Newton correction at the trial, block-diagonal tangent, shorter than
    the step); for the coupled step both are taken over the whole cycle."""
    m_new = np.sum((R_new / tol) ** 2, axis=1)
    m_old = np.sum((r / tol) ** 2, axis=1)
    c = np.sum((corr * weight) ** 2, axis=1)
    if coupled:
        good = m_new.sum() < m_old.sum() or np.sqrt(c.sum()) <= (1.0 - alpha[0] / 4.0) * np.sqrt(
            np.sum(newton_norm**2)
        )
        return np.full(len(r), not good)
    return ~((m_new < m_old) | (np.sqrt(c) <= (1.0 - alpha / 4.0) * newton_norm))


def _final_correction(run: _Newton, fi: np.ndarray, params: SolverParams, first_prev) -> None:
    """One more (coupled) Newton step from the converged poses, with the tangent of their evaluation and
    without evaluating again: the residual, now inside the tolerances and smooth, falls quadratically
    (from about 0.1 N to below 1e-4 N), which takes the solver's noise out of finite differences of the
    solution and out of the objectives of fits, at no cost. ``run.R`` and the tangent stay those of the
    last evaluation (the residual reported is an upper bound)."""
    Dff = run.D[:, fi][:, :, fi].copy()
    no_contact = run.ev.contact_nodes == 0
    if np.any(no_contact):
        Dff[no_contact] -= np.diag(np.where(DOF_IS_ANGLE[fi], 1.0, 1e-3))[None] * 1e3
    step = _newton_step(Dff, run.L[:, fi][:, :, fi], run.R[:, fi], params.periodic, True)
    cap = np.where(DOF_IS_ANGLE[fi], np.deg2rad(params.max_step_deg), params.max_step_mm)
    if np.all(np.isfinite(step)) and np.all(np.abs(step) <= 0.01 * cap):
        run.poses = run.poses.copy()
        run.poses[:, fi] += step
        run.prev = _shift(run.poses, params.periodic, first_prev)


def _newton_step(Dff, Lff, r, periodic: bool, coupled: bool) -> np.ndarray:
    """The Newton step of all increments: cyclic block-bidiagonal when ``coupled``, else block-diagonal."""
    try:
        if coupled:
            return _cyclic_block_solve(Dff, Lff if periodic else _zero_first(Lff), -r, periodic)
        return np.linalg.solve(Dff, -r[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return -r / np.maximum(np.abs(np.einsum("kii->ki", Dff)), 1e-6)


def _zero_first(L: np.ndarray) -> np.ndarray:
    out = L.copy()
    out[0] = 0.0
    return out
