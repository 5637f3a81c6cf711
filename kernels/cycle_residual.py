"""Kernels of the device-side cyclic Newton solve, part one: the residual of every increment of many runs
(contact + applied loads + ISO restraint), its tangent reduced to the free components, and each run's
convergence status (per-run state: ``S_*``, ``SF_*``).

The applied loads and the restraint are the twins of ``warpwear/contact/loads.py`` (pinned to it by
tests/test_device_newton.py). Row ``r * K + k`` of the contact kernels' packed rows is increment k of
run r. The free components of a run are those whose flag in its integer data is 1; the tangent is
reduced to them by putting the identity into the rows and columns of the others (so that every block is
6 x 6 and a fixed component gets a zero step).

Units: mm, N, N mm, rad.
"""

from __future__ import annotations

import warp as wp

from .contact_funcs import mat66d, vec6d
from .contact_newton import B_POSE, B_PREV, B_ROW, B_RUN, O_D, O_L, O_Q

wp.set_module_options({"enable_backward": False})

# per-run real data [N, mm, rad, N/mm, N m/deg]
RD_AX_X = wp.constant(0)  # AP position of the axial-force line [mm]
RD_AX_Y = wp.constant(1)  # ML position of the axial-force line [mm]
RD_AP_KA = wp.constant(2)  # AP restraint stiffness, anterior [N/mm]
RD_AP_KP = wp.constant(3)  # AP restraint stiffness, posterior [N/mm]
RD_AP_DZ = wp.constant(4)  # AP dead zone [mm]
RD_AP_SM = wp.constant(5)  # AP dead-zone rounding [mm]
RD_IE_K = wp.constant(6)  # IE restraint stiffness [N m/deg]
RD_IE_DZ = wp.constant(7)  # IE dead zone [deg]
RD_IE_SM = wp.constant(8)  # IE dead-zone rounding [deg]
RD_TOL_F = wp.constant(9)  # force tolerance [N]
RD_TOL_M = wp.constant(10)  # moment tolerance [N mm]
RD_CAP_T = wp.constant(11)  # trust region, translation [mm]
RD_CAP_R = wp.constant(12)  # trust region, rotation [rad]
RD_LIM_T = wp.constant(13)  # limit of a free translation [mm]
RD_LIM_R = wp.constant(14)  # limit of a free rotation [rad]
RD_WIDTH = 15
# per-run integer data
RI_FREE = wp.constant(0)  # 6 flags: component j is solved for
RI_AP_FORCE = wp.constant(6)  # AP in force control (restraint on)
RI_IE_FORCE = wp.constant(7)  # IE in force control (restraint on)
RI_PERIODIC = wp.constant(8)
RI_MAX_IT = wp.constant(9)  # this run's Newton iteration cap (a warm wear step takes fewer than a cold one)
RI_WIDTH = 10
# per-increment loads: axial force [N], AP and ML force [N], IE and VV torque [N m] (0 unless force control)
LD_AXIAL = wp.constant(0)
LD_AP = wp.constant(1)
LD_ML = wp.constant(2)
LD_IE = wp.constant(3)
LD_VV = wp.constant(4)
LD_WIDTH = 5
# per-run state (int): see warpwear/contact/device_newton.py
S_ACTIVE = wp.constant(0)
S_CONVERGED = wp.constant(1)
S_ITER = wp.constant(2)
S_SINCE = wp.constant(3)
S_FAR = wp.constant(4)
S_NOTOK = wp.constant(5)
S_BAD = wp.constant(6)
S_EVAL = wp.constant(7)
S_BEYOND = wp.constant(8)
S_REFUSE = wp.constant(9)
S_DECOUPLED = wp.constant(10)  # a coupled step was refused at every length: block steps for the rest of the solve
S_WIDTH = 11
# per-run state (real)
SF_WORST = wp.constant(0)
SF_LOWEST = wp.constant(1)
SF_CAP = wp.constant(2)  # the coupled step's trust-region scale (the smallest over the increments)
SF_NORM2 = wp.constant(3)  # squared weighted norm of the coupled step
SF_MNEW = wp.constant(4)  # merit at the trial
SF_MOLD = wp.constant(5)  # merit at the current poses
SF_CORR2 = wp.constant(6)  # squared weighted norm of the simplified correction at the trial
SF_WIDTH = 7

#: The coupled step is taken once every residual is below these [N, N mm] (solver.COUPLE_BELOW_*).
COUPLE_N = wp.constant(wp.float64(1000.0))
COUPLE_NMM = wp.constant(wp.float64(20000.0))
#: A run whose worst residual has not fallen below 0.9 of its lowest for this many iterations has stalled.
PATIENCE = wp.constant(12)


DEG = wp.constant(wp.float64(57.29577951308232))


@wp.func
def inverse66(A: mat66d) -> mat66d:
    """Inverse of a 6 x 6 matrix by Gauss-Jordan elimination with partial pivoting."""
    M = A
    X = wp.identity(6, dtype=wp.float64)
    for c in range(6):
        p = c
        best = wp.abs(M[c, c])
        for r in range(c + 1, 6):
            if wp.abs(M[r, c]) > best:
                best = wp.abs(M[r, c])
                p = r
        if p != c:
            for j in range(6):
                t = M[c, j]
                M[c, j] = M[p, j]
                M[p, j] = t
                t2 = X[c, j]
                X[c, j] = X[p, j]
                X[p, j] = t2
        piv = M[c, c]
        if wp.abs(piv) < wp.float64(1.0e-300):
            piv = wp.float64(1.0e-300)
        inv = wp.float64(1.0) / piv
        for j in range(6):
            M[c, j] = M[c, j] * inv
            X[c, j] = X[c, j] * inv
        for r in range(6):
            if r != c:
                f = M[r, c]
                for j in range(6):
                    M[r, j] = M[r, j] - f * M[c, j]
                    X[r, j] = X[r, j] - f * X[c, j]
    return X


@wp.func
def smooth_ramp(x: wp.float64, width: wp.float64) -> wp.vec2d:
    """``max(x, 0)`` rounded over ``|x| < width / 2``, and its slope (waveforms.base.smooth_ramp)."""
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    if width <= zero:
        if x > zero:
            return wp.vec2d(x, one)
        return wp.vec2d(zero, zero)
    h = wp.float64(0.5) * width
    if x <= -h:
        return wp.vec2d(zero, zero)
    if x >= h:
        return wp.vec2d(x, one)
    return wp.vec2d((x + h) * (x + h) / (wp.float64(2.0) * width), (x + h) / width)


@wp.func
def applied_force(q: vec6d, ld: wp.array(dtype=wp.float64), rd: wp.array(dtype=wp.float64)) -> vec6d:
    """Generalised force on the femur of the loads applied to the tibia (loads.external_generalized_force)."""
    F = ld[LD_AXIAL]
    rx = rd[RD_AX_X] - q[0]
    ry = rd[RD_AX_Y] - q[1]
    cz = wp.cos(q[3])
    sz = wp.sin(q[3])
    cx = wp.cos(q[4])
    sx = wp.sin(q[4])
    k3 = wp.float64(1.0e3)
    ie = ld[LD_IE]
    vv = ld[LD_VV]
    return vec6d(
        -ld[LD_AP],
        -ld[LD_ML],
        -F,
        -k3 * ie,
        -F * (cz * ry - sz * rx) - k3 * vv * cz,
        F * cx * (sz * ry + cz * rx) + k3 * vv * sz * cx - k3 * ie * sx,
    )


@wp.func
def applied_tangent(q: vec6d, ld: wp.array(dtype=wp.float64), rd: wp.array(dtype=wp.float64)) -> mat66d:
    """d(applied_force)/dq."""
    F = ld[LD_AXIAL]
    rx = rd[RD_AX_X] - q[0]
    ry = rd[RD_AX_Y] - q[1]
    cz = wp.cos(q[3])
    sz = wp.sin(q[3])
    cx = wp.cos(q[4])
    sx = wp.sin(q[4])
    t_ie = -wp.float64(1.0e3) * ld[LD_IE]
    t_vv = -wp.float64(1.0e3) * ld[LD_VV]
    J = mat66d()
    J[4, 0] = -F * sz
    J[4, 1] = F * cz
    J[4, 3] = F * (sz * ry + cz * rx) - t_vv * sz
    J[5, 0] = -F * cx * cz
    J[5, 1] = -F * cx * sz
    J[5, 3] = F * cx * (cz * ry - sz * rx) - t_vv * cz * cx
    J[5, 4] = -F * sx * (sz * ry + cz * rx) + t_vv * sz * sx + t_ie * cx
    return J


@wp.func
def restraint(q: vec6d, rd: wp.array(dtype=wp.float64), ri: wp.array(dtype=wp.int32)) -> wp.vec4d:
    """ISO restraint as (Q_ap, dQ_ap/dq_ap, Q_ie, dQ_ie/dq_ie) (loads.restraint_generalized_force)."""
    out = wp.vec4d()
    if ri[RI_AP_FORCE] == 1:
        u = -q[0]
        a = smooth_ramp(u - rd[RD_AP_DZ], rd[RD_AP_SM])
        p = smooth_ramp(-u - rd[RD_AP_DZ], rd[RD_AP_SM])
        out[0] = rd[RD_AP_KA] * a[0] - rd[RD_AP_KP] * p[0]
        out[1] = -rd[RD_AP_KA] * a[1] - rd[RD_AP_KP] * p[1]
    if ri[RI_IE_FORCE] == 1:
        phi = -q[3] * DEG
        a = smooth_ramp(phi - rd[RD_IE_DZ], rd[RD_IE_SM])
        p = smooth_ramp(-phi - rd[RD_IE_DZ], rd[RD_IE_SM])
        out[2] = -wp.float64(1.0e3) * rd[RD_IE_K] * (p[0] - a[0])
        out[3] = -wp.float64(1.0e3) * rd[RD_IE_K] * (a[1] + p[1]) * DEG
    return out


@wp.func
def tolerance(j: int, rd: wp.array(dtype=wp.float64)) -> wp.float64:
    if j >= 3:
        return rd[RD_TOL_M]
    return rd[RD_TOL_F]


@wp.func
def step_cap(j: int, rd: wp.array(dtype=wp.float64)) -> wp.float64:
    if j >= 3:
        return rd[RD_CAP_R]
    return rd[RD_CAP_T]


@wp.func
def weight(j: int) -> wp.float64:
    """mm per rad: compares rotations with translations in the step norms."""
    if j >= 3:
        return wp.float64(20.0)
    return wp.float64(1.0)


@wp.kernel
def pack_rows(
    poses: wp.array2d(dtype=vec6d),
    first_prev: wp.array(dtype=vec6d),
    ri: wp.array2d(dtype=wp.int32),
    evaluate: wp.array(dtype=wp.int32),
    # outputs
    batch: wp.array2d(dtype=wp.float64),
):
    """The contact kernels' packed row of every (run, increment) to evaluate (its flag in ``evaluate``, one
    per row): pose, previous pose (the cycle closed when periodic), increment and run."""
    r, k = wp.tid()
    if evaluate[r * poses.shape[1] + k] == 0:
        return
    K = poses.shape[1]
    row = r * K + k
    q = poses[r, k]
    qp = first_prev[r]
    if k > 0:
        qp = poses[r, k - 1]
    elif ri[r, RI_PERIODIC] == 1:
        qp = poses[r, K - 1]
    elif qp[0] != qp[0]:
        qp = q  # no previous pose given: the first increment does not slide
    for j in range(6):
        batch[row, B_POSE + j] = q[j]
        batch[row, B_PREV + j] = qp[j]
    batch[row, B_ROW] = wp.float64(k)
    batch[row, B_RUN] = wp.float64(r)


@wp.kernel
def zero_rows(evaluate: wp.array(dtype=wp.int32), out: wp.array2d(dtype=wp.float64)):
    """Zero the output rows to be evaluated (the contact kernel accumulates into them)."""
    row, j = wp.tid()
    if evaluate[row] == 0:
        return
    out[row, j] = wp.float64(0.0)


@wp.kernel
def assemble(
    out: wp.array2d(dtype=wp.float64),
    poses: wp.array2d(dtype=vec6d),
    loads: wp.array3d(dtype=wp.float64),
    rd: wp.array2d(dtype=wp.float64),
    ri: wp.array2d(dtype=wp.int32),
    evaluate: wp.array(dtype=wp.int32),
    # outputs
    res: wp.array2d(dtype=vec6d),
    D: wp.array2d(dtype=mat66d),
    L: wp.array2d(dtype=mat66d),
):
    """Total generalised force on the femur (contact + applied loads + restraint) and its tangents
    ``dR_k/dq_k``, ``dR_k/dq_(k-1)`` of every increment evaluated (flags per row; solver.residual)."""
    r, k = wp.tid()
    K = poses.shape[1]
    row = r * K + k
    if evaluate[row] == 0:
        return
    q = poses[r, k]
    Q = vec6d()
    Dk = mat66d()
    Lk = mat66d()
    for a in range(6):
        Q[a] = out[row, O_Q + a]
        for b in range(6):
            Dk[a, b] = out[row, O_D + 6 * a + b]
            Lk[a, b] = out[row, O_L + 6 * a + b]
    Q = Q + applied_force(q, loads[r, k], rd[r])
    Dk = Dk + applied_tangent(q, loads[r, k], rd[r])
    rs = restraint(q, rd[r], ri[r])
    Q[0] = Q[0] + rs[0]
    Dk[0, 0] = Dk[0, 0] + rs[1]
    Q[3] = Q[3] + rs[2]
    Dk[3, 3] = Dk[3, 3] + rs[3]
    res[r, k] = Q
    D[r, k] = Dk
    L[r, k] = Lk


@wp.func
def reduced(Dk: mat66d, ri: wp.array(dtype=wp.int32), no_contact: int) -> mat66d:
    """The tangent reduced to the free components: identity rows and columns for the fixed ones; a
    small stiffness on the free ones where the femur is out of contact (so that the step is defined)."""
    M = Dk
    for j in range(6):
        if ri[RI_FREE + j] == 0:
            for c in range(6):
                M[j, c] = wp.float64(0.0)
                M[c, j] = wp.float64(0.0)
            M[j, j] = wp.float64(1.0)
        elif no_contact == 1:
            reg = wp.float64(1.0e-3)
            if j >= 3:
                reg = wp.float64(1.0)
            M[j, j] = M[j, j] - reg * wp.float64(1.0e3)
    return M


@wp.func
def free_part(v: vec6d, ri: wp.array(dtype=wp.int32)) -> vec6d:
    out = vec6d()
    for j in range(6):
        if ri[RI_FREE + j] == 1:
            out[j] = v[j]
    return out


@wp.kernel
def status(
    res: wp.array2d(dtype=vec6d),
    rd: wp.array2d(dtype=wp.float64),
    ri: wp.array2d(dtype=wp.int32),
    state: wp.array2d(dtype=wp.int32),
    # outputs
    ok: wp.array2d(dtype=wp.int32),
    converged_at: wp.array2d(dtype=wp.int32),
    state_f: wp.array2d(dtype=wp.float64),
):
    """Per row: are the free residuals within the tolerances; per run: the worst residual over its
    tolerance, the count of rows not yet within them and whether the run takes block steps (a residual
    too large for the coupled step, or ``S_DECOUPLED``; atomics into the run's state, reset by
    ``run_reset``)."""
    r, k = wp.tid()
    if state[r, S_ACTIVE] == 0:
        return
    q = res[r, k]
    worst = wp.float64(0.0)
    far = int(0)
    for j in range(6):
        if ri[r, RI_FREE + j] == 1:
            worst = wp.max(worst, wp.abs(q[j]) / tolerance(j, rd[r]))
            limit = COUPLE_N
            if j >= 3:
                limit = COUPLE_NMM
            if wp.abs(q[j]) >= limit:
                far = 1
    if worst <= wp.float64(1.0):
        ok[r, k] = 1
        if converged_at[r, k] < 0:
            converged_at[r, k] = state[r, S_ITER]
    else:
        ok[r, k] = 0
    wp.atomic_max(state_f, r, SF_WORST, worst)
    if worst > wp.float64(1.0):
        wp.atomic_add(state, r, S_NOTOK, 1)
    if far == 1 or state[r, S_DECOUPLED] == 1:
        wp.atomic_max(state, r, S_FAR, 1)


@wp.kernel
def run_reset(state: wp.array2d(dtype=wp.int32), state_f: wp.array2d(dtype=wp.float64)):
    """Reset the per-run reductions before ``status``."""
    r = wp.tid()
    state[r, S_NOTOK] = 0
    state[r, S_FAR] = 0
    state_f[r, SF_WORST] = wp.float64(0.0)
    state_f[r, SF_CAP] = wp.float64(1.0)
    state_f[r, SF_NORM2] = wp.float64(0.0)


@wp.kernel
def run_control(
    max_iterations: int,
    ri: wp.array2d(dtype=wp.int32),
    # outputs
    state: wp.array2d(dtype=wp.int32),
    state_f: wp.array2d(dtype=wp.float64),
    history: wp.array2d(dtype=wp.float64),
    any_active: wp.array(dtype=wp.int32),
):
    """Per run, after ``status``: record the worst residual, stop a run that has converged, stalled
    (``PATIENCE``) or used its iterations (``max_iterations``, or the run's own ``RI_MAX_IT`` where that
    is smaller), and count the runs that go on (``any_active``)."""
    r = wp.tid()
    if state[r, S_ACTIVE] == 0:
        return
    it = state[r, S_ITER]
    worst = state_f[r, SF_WORST]
    if it < history.shape[1]:
        history[r, it] = worst
    if state[r, S_NOTOK] == 0:
        state[r, S_CONVERGED] = 1
        state[r, S_ACTIVE] = 0
        return
    if worst < wp.float64(0.9) * state_f[r, SF_LOWEST]:
        state_f[r, SF_LOWEST] = worst
        state[r, S_SINCE] = 0
    else:
        state[r, S_SINCE] = state[r, S_SINCE] + 1
    if state[r, S_SINCE] >= PATIENCE or it >= max_iterations or it >= ri[r, RI_MAX_IT]:
        state[r, S_ACTIVE] = 0
        return
    state[r, S_ITER] = it + 1
    wp.atomic_add(any_active, 0, 1)
