"""Wear and creep kernels: cross-shear from the sliding history, wear per cycle, creep of every column.

Each kernel is launched over the N nodes of the articulating surface and loops over the K increments
of the cycle; all write separate output arrays and take their model parameters as arrays, so that
``warp.jax_kernel(..., enable_backward=True)`` can differentiate them.

Units: mm, MPa, s (creep time in minutes inside the creep law, as the law is written).
"""

import warp as wp

__all__ = [
    "cross_shear",
    "wear_per_cycle",
    "wear_density",
    "creep_increment",
    "LAW_CS_CP",
    "LAW_ARCHARD",
    "LAW_CONTACT_AREA",
]

LAW_CS_CP = wp.constant(0)
LAW_ARCHARD = wp.constant(1)
LAW_CONTACT_AREA = wp.constant(2)

#: Directions tried around the principal axis before the fixed-point refinement of the maximum.
CANDIDATES = wp.constant(8)
REFINE_STEPS = wp.constant(12)


@wp.func
def tangent_basis(n: wp.vec3d) -> wp.mat33d:
    """Rows: two unit tangents (t1, t2) and the unit normal of the node."""
    a = wp.vec3d(wp.float64(1.0), wp.float64(0.0), wp.float64(0.0))
    if wp.abs(n[0]) > wp.float64(0.8):
        a = wp.vec3d(wp.float64(0.0), wp.float64(1.0), wp.float64(0.0))
    t1 = wp.normalize(wp.cross(n, a))
    t2 = wp.cross(n, t1)
    return wp.matrix_from_rows(t1, t2, n)


@wp.func
def interval_weight(pressure: wp.array2d(dtype=wp.float64), k: int, i: int, K: int) -> wp.float64:
    """Pressure over the sliding of increment k (from k-1 to k): the mean of both ends (trapezoid rule)."""
    km = k - 1
    if km < 0:
        km = K - 1
    return wp.float64(0.5) * (pressure[k, i] + pressure[km, i])


@wp.func
def work_sum(
    slip: wp.array2d(dtype=wp.vec3d),
    pressure: wp.array2d(dtype=wp.float64),
    i: int,
    K: int,
    t1: wp.vec3d,
    t2: wp.vec3d,
    e: wp.vec2d,
) -> wp.float64:
    """Sum over the cycle of |w_k . e| with w_k the frictional-work vector of increment k (in (t1, t2))."""
    s = wp.float64(0.0)
    for k in range(K):
        u = slip[k, i]
        w = interval_weight(pressure, k, i, K)
        s += wp.abs(w * (wp.dot(u, t1) * e[0] + wp.dot(u, t2) * e[1]))
    return s


@wp.kernel
def cross_shear(
    slip: wp.array2d(dtype=wp.vec3d),
    pressure: wp.array2d(dtype=wp.float64),
    normals: wp.array(dtype=wp.vec3d),
    # outputs
    cs: wp.array(dtype=wp.float64),
    principal: wp.array(dtype=wp.vec3d),
    work_parallel: wp.array(dtype=wp.float64),
    work_perpendicular: wp.array(dtype=wp.float64),
):
    """Cross-shear ratio of every node from its sliding history (Kang et al. 2008).

    The frictional work of increment k is ``w_k ~ p_k u_k`` (the factor mu A is common to all increments
    of a node and cancels). For a direction ``e`` in the tangent plane, ``W_par(e) = sum_k |w_k . e|``;
    the principal molecular orientation ``e*`` maximises it and ``CS = W_perp / (W_par + W_perp)`` at
    ``e*``, with ``W_perp`` the sum along the perpendicular direction. CS is 0 for a reciprocating
    line, 0.5 for a circle and ``2ab / (a + b)^2`` for an a x b rectangle. Zero without sliding.

    The maximum is found exactly: ``W_par(e) = max over sign patterns s of (sum_k s_k w_k) . e``, so
    ``e <- normalize(sum_k sign(w_k . e) w_k)`` never decreases it and stops at a maximum; it starts from
    the best of eight directions around the principal axis of ``sum_k w_k w_k^T``.
    """
    i = wp.tid()
    K = slip.shape[0]
    B = tangent_basis(normals[i])
    t1 = wp.vec3d(B[0, 0], B[0, 1], B[0, 2])
    t2 = wp.vec3d(B[1, 0], B[1, 1], B[1, 2])
    m00 = wp.float64(0.0)
    m01 = wp.float64(0.0)
    m11 = wp.float64(0.0)
    for k in range(K):
        u = slip[k, i]
        w = interval_weight(pressure, k, i, K)
        a = w * wp.dot(u, t1)
        b = w * wp.dot(u, t2)
        m00 += a * a
        m01 += a * b
        m11 += b * b
    zero = wp.float64(0.0)
    if m00 + m11 <= wp.float64(1.0e-300):
        cs[i] = zero
        principal[i] = wp.vec3d()
        work_parallel[i] = zero
        work_perpendicular[i] = zero
        return
    theta0 = wp.float64(0.5) * wp.atan2(wp.float64(2.0) * m01, m00 - m11)
    best = wp.vec2d(wp.cos(theta0), wp.sin(theta0))
    best_w = work_sum(slip, pressure, i, K, t1, t2, best)
    for j in range(1, CANDIDATES):
        th = theta0 + wp.float64(j) * wp.float64(3.141592653589793) / wp.float64(CANDIDATES)
        e = wp.vec2d(wp.cos(th), wp.sin(th))
        f = work_sum(slip, pressure, i, K, t1, t2, e)
        if f > best_w:
            best_w = f
            best = e
    # fixed point: e <- normalize(sum_k sign(w_k . e) w_k)
    for _it in range(REFINE_STEPS):
        acc = wp.vec2d()
        for k in range(K):
            u = slip[k, i]
            w = interval_weight(pressure, k, i, K)
            wv = wp.vec2d(w * wp.dot(u, t1), w * wp.dot(u, t2))
            if wp.dot(wv, best) >= zero:
                acc = acc + wv
            else:
                acc = acc - wv
        nrm = wp.length(acc)
        if nrm <= wp.float64(1.0e-300):
            break
        e_new = acc / nrm
        f_new = work_sum(slip, pressure, i, K, t1, t2, e_new)
        if f_new <= best_w * (wp.float64(1.0) + wp.float64(1.0e-14)):
            if f_new > best_w:
                best = e_new
                best_w = f_new
            break
        best = e_new
        best_w = f_new
    perp = wp.vec2d(-best[1], best[0])
    w_perp = work_sum(slip, pressure, i, K, t1, t2, perp)
    cs[i] = w_perp / (best_w + w_perp)
    principal[i] = best[0] * t1 + best[1] * t2
    work_parallel[i] = best_w
    work_perpendicular[i] = w_perp


@wp.func
def wear_factor_times_pressure(
    cs: wp.float64, p: wp.float64, params: wp.array(dtype=wp.float64), law: int
) -> wp.float64:
    """``k(CS, p) * p`` [mm/m] (wear depth per metre of sliding) of the pressure-driven laws.

    ``law`` 0, the paper's k(CS, CP): ``params = (scale, c0, c1, c2, exponent, p_s)``,
    ``k p = scale (c0 + c1 (1 - exp(-c2 CS))) f(p)`` with ``f(p) = p^a``, ``a = 1 + exponent = 0.351``
    (computed in this form, there is no singularity at p = 0). ``p^a`` has an infinite slope at p = 0,
    which makes the wear of a node that is just entering contact infinitely sensitive to its pressure;
    below ``p_s`` (default 1 MPa, ``WearParams.cs_cp_pressure_floor_MPa``) the wear factor is held at its
    value at ``p_s``: ``f = p_s^(a - 1) p`` (continuous at ``p_s``, linear to 0). ``law`` 1, Archard:
    ``params[0] = k``.
    """
    zero = wp.float64(0.0)
    if p <= zero:
        return zero
    if law == LAW_ARCHARD:
        return params[0] * p
    a = wp.float64(1.0) + params[4]
    ps = params[5]
    f = wp.float64(0.0)
    if p >= ps:
        f = wp.pow(p, a)
    else:
        # the wear factor held at its value at p_s: k p = k(p_s) p
        f = wp.pow(ps, a - wp.float64(1.0)) * p
    return params[0] * (params[1] + params[2] * (wp.float64(1.0) - wp.exp(-params[3] * cs))) * f


@wp.kernel
def wear_per_cycle(
    slip: wp.array2d(dtype=wp.vec3d),
    pressure: wp.array2d(dtype=wp.float64),
    contact_fraction: wp.array2d(dtype=wp.float64),
    cs: wp.array(dtype=wp.float64),
    # parameters
    params: wp.array(dtype=wp.float64),
    law: int,
    # outputs
    depth: wp.array(dtype=wp.float64),
    sliding: wp.array(dtype=wp.float64),
    mean_pressure: wp.array(dtype=wp.float64),
):
    """Wear depth of one cycle [mm], sliding distance under load [mm] and cycle-mean pressure [MPa].

    Pressure-driven laws: ``depth = sum_k kp(CS, p_k) |u_k| 1e-3`` (sliding in m), with ``kp`` taken as
    the mean of both ends of the increment (trapezoid rule: second order in the increment).
    Contact-area law (after Abdelgaied et al. 2011): the wear volume is ``C(CS) x area x sliding``, so
    the depth is ``sum_k C(CS) f_k |u_k|`` with ``f`` the fraction of the node's area in contact and
    ``C(CS) = params[0] + params[1] (1 - exp(-params[2] CS))`` (dimensionless).
    """
    i = wp.tid()
    K = slip.shape[0]
    d = wp.float64(0.0)
    s = wp.float64(0.0)
    pm = wp.float64(0.0)
    c = cs[i]
    for k in range(K):
        km = k - 1
        if km < 0:
            km = K - 1
        u = wp.length(slip[k, i])
        pm += pressure[k, i]
        if law == LAW_CONTACT_AREA:
            coeff = params[0] + params[1] * (wp.float64(1.0) - wp.exp(-params[2] * c))
            f = wp.float64(0.5) * (contact_fraction[k, i] + contact_fraction[km, i])
            d += coeff * f * u
            s += f * u
        else:
            kp = wp.float64(0.5) * (
                wear_factor_times_pressure(c, pressure[k, i], params, law)
                + wear_factor_times_pressure(c, pressure[km, i], params, law)
            )
            d += kp * u * wp.float64(1.0e-3)
            if pressure[k, i] + pressure[km, i] > wp.float64(0.0):
                s += u
    depth[i] = d
    sliding[i] = s
    mean_pressure[i] = pm / wp.float64(K)


@wp.func
def creep_strain(t_min: wp.float64, params: wp.array(dtype=wp.float64)) -> wp.float64:
    """Creep strain per unit stress ratio: ``max(0, a + b (log10(t) - 4))`` (t in minutes).

    The law of the reference paper turns negative below about 0.047 min; creep is zero before that
    (the law starts from zero, continuously, at that time)."""
    if t_min <= wp.float64(0.0):
        return wp.float64(0.0)
    v = params[0] + params[1] * (wp.log(t_min) / wp.log(wp.float64(10.0)) - wp.float64(4.0))
    return wp.max(v, wp.float64(0.0))


@wp.kernel
def creep_increment(
    mean_pressure: wp.array(dtype=wp.float64),
    thickness: wp.array(dtype=wp.float64),
    times_min: wp.array(dtype=wp.float64),
    # parameters
    params: wp.array(dtype=wp.float64),
    # outputs
    increment: wp.array(dtype=wp.float64),
):
    """Creep of each node's polyethylene column between two times [mm] (time hardening).

    ``params = (a, b, reference_stress_MPa, retained_fraction, stress_factor)``; the column under node i
    carries the cycle-mean pressure ``p_i`` as a static load; its von Mises stress is
    ``stress_factor * p_i``; the strain added from ``times_min[0]`` to ``times_min[1]`` is
    ``(eps(t1) - eps(t0)) * sigma / reference_stress * retained_fraction`` and the surface sinks by that
    strain times the column's thickness.
    """
    i = wp.tid()
    sigma = params[4] * mean_pressure[i]
    de = creep_strain(times_min[1], params) - creep_strain(times_min[0], params)
    increment[i] = de * sigma / params[2] * params[3] * thickness[i]


@wp.kernel
def wear_density(
    pressure: wp.array2d(dtype=wp.float64),
    pressure_prev: wp.array2d(dtype=wp.float64),
    fraction: wp.array2d(dtype=wp.float64),
    fraction_prev: wp.array2d(dtype=wp.float64),
    slip: wp.array2d(dtype=wp.vec3d),
    cs: wp.array(dtype=wp.float64),
    # parameters
    params: wp.array(dtype=wp.float64),
    law: int,
    # outputs
    depth: wp.array2d(dtype=wp.float64),
):
    """Wear depth [mm] of every (increment, node) pair: the summand of ``wear_per_cycle``.

    ``pressure_prev`` / ``fraction_prev`` hold the previous increment's values (the cycle rolled by one),
    so that the kernel has no loop and Warp differentiates it (called from JAX, which sums over the
    increments). Same laws and trapezoid rule as ``wear_per_cycle``.
    """
    k, i = wp.tid()
    u = wp.length(slip[k, i])
    c = cs[i]
    if law == LAW_CONTACT_AREA:
        coeff = params[0] + params[1] * (wp.float64(1.0) - wp.exp(-params[2] * c))
        depth[k, i] = coeff * wp.float64(0.5) * (fraction[k, i] + fraction_prev[k, i]) * u
    else:
        kp = wp.float64(0.5) * (
            wear_factor_times_pressure(c, pressure[k, i], params, law)
            + wear_factor_times_pressure(c, pressure_prev[k, i], params, law)
        )
        depth[k, i] = kp * u * wp.float64(1.0e-3)
