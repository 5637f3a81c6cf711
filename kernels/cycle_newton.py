"""Kernels of the device-side cyclic Newton solve, part two: the block step, the recurrence over the
increments, the trust region and the backtracking, without the host (part one, the residual:
``kernels/cycle_residual.py``).

The algorithm is that of ``warpwear/contact/solver.py::_cyclic_newton`` (its NumPy twin, which the
tests pin these kernels to), for R independent runs of K increments at once: row ``r * K + k`` is
increment k of run r. Every kernel skips runs whose ``S_ACTIVE`` state (or ``evaluate`` flag) is 0, so that a
run that has converged (or stalled) keeps its state while the others go on.

The free components of a run are those whose flag in its integer data is 1; the residual and the
tangent are reduced to them by putting the identity into the rows and columns of the others (so that
every block is 6 x 6 and a fixed component gets a zero step).

The applied loads and the ISO restraint are the twins of ``warpwear/contact/loads.py`` (pinned to it by
tests/test_device_newton.py).

Units: mm, N, N mm, rad.
"""

from __future__ import annotations

import warp as wp

from .contact_funcs import mat66d, vec6d
from .contact_newton import O_COUNT
from .cycle_residual import (
    RD_LIM_R,
    RD_LIM_T,
    RI_FREE,
    RI_PERIODIC,
    S_ACTIVE,
    S_BAD,
    S_BEYOND,
    S_CONVERGED,
    S_DECOUPLED,
    S_FAR,
    S_REFUSE,
    SF_CAP,
    SF_CORR2,
    SF_MNEW,
    SF_MOLD,
    SF_NORM2,
    free_part,
    inverse66,
    reduced,
    step_cap,
    tolerance,
    weight,
)

wp.set_module_options({"enable_backward": False})


@wp.kernel
def prepare_step(
    res: wp.array2d(dtype=vec6d),
    D: wp.array2d(dtype=mat66d),
    L: wp.array2d(dtype=mat66d),
    out: wp.array2d(dtype=wp.float64),
    rd: wp.array2d(dtype=wp.float64),
    ri: wp.array2d(dtype=wp.int32),
    state: wp.array2d(dtype=wp.int32),
    final: int,
    # outputs
    best: wp.array2d(dtype=wp.float64),
    stalled: wp.array2d(dtype=wp.int32),
    damp: wp.array2d(dtype=wp.float64),
    Dinv: wp.array2d(dtype=mat66d),
    a: wp.array2d(dtype=vec6d),
    M: wp.array2d(dtype=mat66d),
):
    """Per row of the runs that go on (``final``: of the converged runs, for their final correction): the
    stall damping (an increment whose merit has not reached a new low for three iterations halves its
    steps until it does), the inverse of the reduced tangent, its block-diagonal step ``a = -D^-1 r`` and
    the recurrence matrix ``M = -D^-1 L`` (solver._cyclic_newton)."""
    r, k = wp.tid()
    go = state[r, S_ACTIVE]
    if final == 1:
        go = state[r, S_CONVERGED]
    if go == 0:
        return
    K = res.shape[1]
    row = r * K + k
    rv = free_part(res[r, k], ri[r])
    if final == 0:
        merit = wp.float64(0.0)
        for j in range(6):
            if ri[r, RI_FREE + j] == 1:
                e = rv[j] / tolerance(j, rd[r])
                merit = merit + e * e
        if merit < best[r, k]:
            best[r, k] = merit
            stalled[r, k] = 0
            damp[r, k] = wp.min(wp.float64(1.0), wp.float64(2.0) * damp[r, k])
        else:
            stalled[r, k] = stalled[r, k] + 1
            if stalled[r, k] >= 3:
                damp[r, k] = wp.max(wp.float64(0.5) * damp[r, k], wp.float64(1.0) / wp.float64(64.0))
                stalled[r, k] = 0
    no_contact = int(out[row, O_COUNT] == wp.float64(0.0))
    Di = inverse66(reduced(D[r, k], ri[r], no_contact))
    Lf = L[r, k]
    for j in range(6):
        for c in range(6):
            if ri[r, RI_FREE + j] == 0 or ri[r, RI_FREE + c] == 0:
                Lf[j, c] = wp.float64(0.0)
    if k == 0 and ri[r, RI_PERIODIC] == 0:
        Lf = mat66d()
    Dinv[r, k] = Di
    a[r, k] = -(Di * rv)
    M[r, k] = -(Di * Lf)


@wp.kernel
def recurrence(
    a: wp.array2d(dtype=vec6d),
    M: wp.array2d(dtype=mat66d),
    ri: wp.array2d(dtype=wp.int32),
    state: wp.array2d(dtype=wp.int32),
    final: int,
    # outputs
    A: wp.array2d(dtype=vec6d),
    B: wp.array2d(dtype=mat66d),
    x_last: wp.array(dtype=vec6d),
):
    """One thread per run: the cyclic block-bidiagonal solve ``D_k x_k + L_k x_(k-1) = -r_k`` by the
    recurrence ``x_k = A_k + B_k x_(K-1)`` closed by periodicity (solver._cyclic_block_solve); a run far
    from its solution (``S_FAR``) takes the block-diagonal step (``x_last`` unused)."""
    r = wp.tid()
    go = state[r, S_ACTIVE]
    if final == 1:
        go = state[r, S_CONVERGED]
    if go == 0:
        return
    K = a.shape[1]
    coupled = final == 1 or state[r, S_FAR] == 0
    if not coupled:
        return
    Ak = a[r, 0]
    Bk = M[r, 0]
    A[r, 0] = Ak
    B[r, 0] = Bk
    for k in range(1, K):
        Mk = M[r, k]
        Ak = a[r, k] + Mk * Ak
        Bk = Mk * Bk
        A[r, k] = Ak
        B[r, k] = Bk
    x = vec6d()
    if ri[r, RI_PERIODIC] == 1:
        x = inverse66(wp.identity(6, dtype=wp.float64) - Bk) * Ak
    x_last[r] = x


@wp.kernel
def trust_region(
    a: wp.array2d(dtype=vec6d),
    A: wp.array2d(dtype=vec6d),
    B: wp.array2d(dtype=mat66d),
    x_last: wp.array(dtype=vec6d),
    rd: wp.array2d(dtype=wp.float64),
    damp: wp.array2d(dtype=wp.float64),
    state: wp.array2d(dtype=wp.int32),
    # outputs
    step: wp.array2d(dtype=vec6d),
    cap: wp.array2d(dtype=wp.float64),
    norm: wp.array2d(dtype=wp.float64),
    lam: wp.array2d(dtype=wp.float64),
    bad: wp.array2d(dtype=wp.int32),
    state_f: wp.array2d(dtype=wp.float64),
):
    """Per row: the step (coupled or block-diagonal), its trust-region scale (the step of an increment is
    scaled uniformly to the cap), its weighted norm, the starting step length (the stall damping) and
    the backtracking mark (every row is tried first)."""
    r, k = wp.tid()
    if state[r, S_ACTIVE] == 0:
        return
    s = a[r, k]
    if state[r, S_FAR] == 0:
        s = A[r, k] + B[r, k] * x_last[r]
    size = wp.float64(0.0)
    n = wp.float64(0.0)
    for j in range(6):
        size = wp.max(size, wp.abs(s[j]) / step_cap(j, rd[r]))
        n = n + (s[j] * weight(j)) * (s[j] * weight(j))
    step[r, k] = s
    c = wp.min(wp.float64(1.0), wp.float64(1.0) / wp.max(size, wp.float64(1.0e-300)))
    cap[r, k] = c
    norm[r, k] = wp.sqrt(n)
    lam[r, k] = damp[r, k]
    bad[r, k] = 1
    wp.atomic_min(state_f, r, SF_CAP, c)
    wp.atomic_add(state_f, r, SF_NORM2, n)


@wp.kernel
def coupled_length(
    state: wp.array2d(dtype=wp.int32),
    state_f: wp.array2d(dtype=wp.float64),
    # outputs
    cap: wp.array2d(dtype=wp.float64),
    lam: wp.array2d(dtype=wp.float64),
):
    """The coupled step is one Newton step of the whole cycle: one length for all increments of a run
    (the smallest trust-region scale, no stall damping)."""
    r, k = wp.tid()
    if state[r, S_ACTIVE] == 0 or state[r, S_FAR] == 1:
        return
    cap[r, k] = state_f[r, SF_CAP]
    lam[r, k] = wp.float64(1.0)


@wp.kernel
def trial_poses(
    poses: wp.array2d(dtype=vec6d),
    step: wp.array2d(dtype=vec6d),
    cap: wp.array2d(dtype=wp.float64),
    state: wp.array2d(dtype=wp.int32),
    last_attempt: int,
    # outputs
    lam: wp.array2d(dtype=wp.float64),
    bad: wp.array2d(dtype=wp.int32),
    trial: wp.array2d(dtype=vec6d),
):
    """Trial poses of the runs with rows still to backtrack; at the last attempt, near the solution (the
    coupled step), the rows that found no decrease keep their poses (step length 0)."""
    r, k = wp.tid()
    if state[r, S_ACTIVE] == 0 or state[r, S_BAD] == 0:
        return
    if last_attempt == 1 and bad[r, k] == 1 and state[r, S_FAR] == 0:
        lam[r, k] = wp.float64(0.0)
    trial[r, k] = poses[r, k] + (lam[r, k] * cap[r, k]) * step[r, k]


@wp.kernel
def mark_evaluate(
    state: wp.array2d(dtype=wp.int32),
    bad: wp.array2d(dtype=wp.int32),
    ri: wp.array2d(dtype=wp.int32),
    backtrack: int,
    # outputs
    evaluate: wp.array(dtype=wp.int32),
    row_evaluate: wp.array(dtype=wp.int32),
):
    """What to evaluate: every increment of the active runs (``backtrack`` 0), or, in a backtracking
    attempt, the increments still to backtrack and those after them (their previous pose moved; the
    others' trial and residual are what they were). ``evaluate``: per run, ``row_evaluate``: per row."""
    r, k = wp.tid()
    K = bad.shape[1]
    e = state[r, S_ACTIVE]
    if backtrack == 1:
        if state[r, S_BAD] == 0:
            e = 0
        else:
            kp = k - 1
            if k == 0:
                kp = -1
                if ri[r, RI_PERIODIC] == 1:
                    kp = K - 1
            need = bad[r, k] == 1
            if kp >= 0:
                if bad[r, kp] == 1:
                    need = True
            if not need:
                e = 0
    row_evaluate[r * K + k] = e
    if k == 0:
        run_e = state[r, S_ACTIVE]
        if backtrack == 1 and state[r, S_BAD] == 0:
            run_e = 0
        evaluate[r] = run_e


@wp.kernel
def backtrack_test(
    res: wp.array2d(dtype=vec6d),
    res_trial: wp.array2d(dtype=vec6d),
    trial: wp.array2d(dtype=vec6d),
    Dinv: wp.array2d(dtype=mat66d),
    ok: wp.array2d(dtype=wp.int32),
    cap: wp.array2d(dtype=wp.float64),
    norm: wp.array2d(dtype=wp.float64),
    rd: wp.array2d(dtype=wp.float64),
    ri: wp.array2d(dtype=wp.int32),
    evaluate: wp.array(dtype=wp.int32),
    # outputs
    lam: wp.array2d(dtype=wp.float64),
    bad: wp.array2d(dtype=wp.int32),
    bad_count: wp.array(dtype=wp.int32),
    state: wp.array2d(dtype=wp.int32),
    state_f: wp.array2d(dtype=wp.float64),
):
    """Accept a row's trial if its merit fell or it passes Deuflhard's natural monotonicity test (the
    simplified Newton correction at the trial, with the old tangent, shorter than the step), and it
    stays within the limits of the free motion; otherwise halve its step. Counts the rows to retry
    (solver._refused). For a coupled step the merits and norms are summed over the run instead and
    ``coupled_decision`` decides for all its increments."""
    r, k = wp.tid()
    if evaluate[r] == 0:
        return
    rn = free_part(res_trial[r, k], ri[r])
    ro = free_part(res[r, k], ri[r])
    corr = Dinv[r, k] * rn
    m_new = wp.float64(0.0)
    m_old = wp.float64(0.0)
    c = wp.float64(0.0)
    for j in range(6):
        if ri[r, RI_FREE + j] == 1:
            t = tolerance(j, rd[r])
            m_new = m_new + (rn[j] / t) * (rn[j] / t)
            m_old = m_old + (ro[j] / t) * (ro[j] / t)
            c = c + (corr[j] * weight(j)) * (corr[j] * weight(j))
    alpha = lam[r, k] * cap[r, k]
    good = m_new < m_old or wp.sqrt(c) <= (wp.float64(1.0) - alpha / wp.float64(4.0)) * norm[r, k]
    if state[r, S_FAR] == 0:
        wp.atomic_add(state_f, r, SF_MNEW, m_new)
        wp.atomic_add(state_f, r, SF_MOLD, m_old)
        wp.atomic_add(state_f, r, SF_CORR2, c)
    q = trial[r, k]
    beyond = False
    lt = rd[r, RD_LIM_T]
    lr = rd[r, RD_LIM_R]
    if (ri[r, RI_FREE + 0] == 1 and wp.abs(q[0]) > lt) or (ri[r, RI_FREE + 1] == 1 and wp.abs(q[1]) > lt):
        beyond = True
    if (ri[r, RI_FREE + 3] == 1 and wp.abs(q[3]) > lr) or (ri[r, RI_FREE + 4] == 1 and wp.abs(q[4]) > lr):
        beyond = True
    if state[r, S_FAR] == 0:
        if beyond and ok[r, k] == 0 and lam[r, k] > wp.float64(0.0):
            state[r, S_BEYOND] = 1
        return
    if (good and not beyond) or ok[r, k] == 1 or lam[r, k] == wp.float64(0.0):
        bad[r, k] = 0
        return
    bad[r, k] = 1
    lam[r, k] = wp.float64(0.5) * lam[r, k]
    wp.atomic_add(bad_count, r, 1)


@wp.kernel
def coupled_decision(
    lam: wp.array2d(dtype=wp.float64),
    evaluate: wp.array(dtype=wp.int32),
    # outputs
    state: wp.array2d(dtype=wp.int32),
    state_f: wp.array2d(dtype=wp.float64),
):
    """Per run taking a coupled step: refuse the trial of all increments unless the merit of the cycle
    fell or the monotonicity test holds for the cycle, and no increment left the limits."""
    r = wp.tid()
    if evaluate[r] == 0 or state[r, S_FAR] == 1:
        return
    alpha = lam[r, 0] * state_f[r, SF_CAP]
    good = state_f[r, SF_MNEW] < state_f[r, SF_MOLD] or wp.sqrt(state_f[r, SF_CORR2]) <= (
        wp.float64(1.0) - alpha / wp.float64(4.0)
    ) * wp.sqrt(state_f[r, SF_NORM2])
    state[r, S_REFUSE] = 0
    if state[r, S_BEYOND] == 1 or not good:
        state[r, S_REFUSE] = 1
    state[r, S_BEYOND] = 0
    state_f[r, SF_MNEW] = wp.float64(0.0)
    state_f[r, SF_MOLD] = wp.float64(0.0)
    state_f[r, SF_CORR2] = wp.float64(0.0)


@wp.kernel
def coupled_apply(
    evaluate: wp.array(dtype=wp.int32),
    state: wp.array2d(dtype=wp.int32),
    # outputs
    lam: wp.array2d(dtype=wp.float64),
    bad: wp.array2d(dtype=wp.int32),
    bad_count: wp.array(dtype=wp.int32),
):
    """A refused coupled trial halves the step of every increment of the run; an accepted one ends the
    backtracking of the run."""
    r, k = wp.tid()
    if evaluate[r] == 0 or state[r, S_FAR] == 1:
        return
    if state[r, S_REFUSE] == 1 and lam[r, k] > wp.float64(0.0):
        bad[r, k] = 1
        lam[r, k] = wp.float64(0.5) * lam[r, k]
        wp.atomic_add(bad_count, r, 1)
    else:
        bad[r, k] = 0


@wp.kernel
def count_bad(
    bad: wp.array2d(dtype=wp.int32), bad_count: wp.array(dtype=wp.int32), state: wp.array2d(dtype=wp.int32)
):
    """The runs' flags of rows still to backtrack, from the counts of ``backtrack_test``."""
    r = wp.tid()
    state[r, S_BAD] = 0
    if bad_count[r] > 0 and state[r, S_ACTIVE] == 1:
        state[r, S_BAD] = 1
    bad_count[r] = 0


@wp.kernel
def refused_coupled(
    state: wp.array2d(dtype=wp.int32),
    ok: wp.array2d(dtype=wp.int32),
    lam: wp.array2d(dtype=wp.float64),
):
    """After the backtracking: a run whose coupled step was refused at every length (a row not yet within
    its tolerances kept its pose: step length 0) takes block steps for the rest of its solve
    (``S_DECOUPLED``; newton.host_cyclic_newton)."""
    r, k = wp.tid()
    if state[r, S_ACTIVE] == 0 or state[r, S_FAR] == 1:
        return
    if ok[r, k] == 0 and lam[r, k] == wp.float64(0.0):
        state[r, S_DECOUPLED] = 1


@wp.kernel
def accept(
    state: wp.array2d(dtype=wp.int32),
    trial: wp.array2d(dtype=vec6d),
    res_t: wp.array2d(dtype=vec6d),
    D_t: wp.array2d(dtype=mat66d),
    L_t: wp.array2d(dtype=mat66d),
    # outputs
    poses: wp.array2d(dtype=vec6d),
    res: wp.array2d(dtype=vec6d),
    D: wp.array2d(dtype=mat66d),
    L: wp.array2d(dtype=mat66d),
):
    """The trial state becomes the state of the runs that go on."""
    r, k = wp.tid()
    if state[r, S_ACTIVE] == 0:
        return
    poses[r, k] = trial[r, k]
    res[r, k] = res_t[r, k]
    D[r, k] = D_t[r, k]
    L[r, k] = L_t[r, k]


@wp.kernel
def final_correction(
    A: wp.array2d(dtype=vec6d),
    B: wp.array2d(dtype=mat66d),
    x_last: wp.array(dtype=vec6d),
    rd: wp.array2d(dtype=wp.float64),
    state: wp.array2d(dtype=wp.int32),
    small: wp.array(dtype=wp.int32),
    # outputs
    poses: wp.array2d(dtype=vec6d),
):
    """One more coupled Newton step from the converged poses with the tangent of their evaluation, where
    every increment's step is below 1 % of its trust region (solver._final_correction); ``small`` holds
    per run whether that is so (1, from ``correction_small``)."""
    r, k = wp.tid()
    if state[r, S_CONVERGED] == 0 or small[r] == 0:
        return
    poses[r, k] = poses[r, k] + A[r, k] + B[r, k] * x_last[r]


@wp.kernel
def correction_small(
    A: wp.array2d(dtype=vec6d),
    B: wp.array2d(dtype=mat66d),
    x_last: wp.array(dtype=vec6d),
    rd: wp.array2d(dtype=wp.float64),
    state: wp.array2d(dtype=wp.int32),
    # outputs
    small: wp.array(dtype=wp.int32),
):
    """Per run (set to 1 beforehand): 0 if any increment's final correction exceeds 1 % of its trust region
    or is not finite."""
    r, k = wp.tid()
    if state[r, S_CONVERGED] == 0:
        return
    s = A[r, k] + B[r, k] * x_last[r]
    for j in range(6):
        if not (wp.abs(s[j]) <= wp.float64(0.01) * step_cap(j, rd[r])):
            small[r] = 0
