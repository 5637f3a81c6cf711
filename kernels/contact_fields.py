"""Differentiable per-node contact fields: pressure, penetration, sliding and forces of every node.

A pure function of its inputs that writes separate output arrays, so that Warp can differentiate it
(``warp.jax_kernel(..., enable_backward=True)`` calls it from JAX). The foot points (the femoral face whose
normal field carries the node and the converged normal projection onto it, from
``contact_newton.foot_points``) are inputs: the face is held constant and the projection is corrected by
one Newton step (``contact_funcs.surface_point_local``), which leaves its value unchanged and gives its
exact first derivatives; the penetration and the normal are those of the smooth (Phong) femoral surface
along its continuous normal field (see ``contact_funcs``).

Two kernels share one body (:func:`node_fields`): ``contact_fields`` is the Warp path, for many independent
runs at once (a run axis first); ``contact_fields_local`` is the JAX path, one run, with the rotations of
the poses given per increment. Both read each node's foot face from the femoral mesh; the femur is
constant, and the JAX path launches the adjoint of ``contact_fields_local`` with no adjoint arrays for
the mesh (NULL: Warp then neither zeroes nor accumulates adjoints of the whole femoral mesh).

Units: mm, N, MPa, rad. Launch over (increments, nodes). The first argument has the launch's shape,
which is how ``warp.jax_kernel`` infers the shape of the outputs.
"""

import warp as wp

from .contact_funcs import (
    P_FRICTION,
    P_MODULUS,
    P_ONSET,
    P_SLIP,
    face_corners,
    face_normals,
    foundation_pressure,
    pose_rotation,
    surface_point_local,
    tangential,
    vec6d,
)
from .contact_newton import FAR_FIELD

__all__ = ["contact_fields", "contact_fields_local", "increment_extrema"]


@wp.func
def generalized(q: vec6d, r: wp.vec3d, total: wp.vec3d) -> vec6d:
    """Generalised force on the femur of ``total`` acting at lever arm ``r`` from its origin: ``F . v_j``
    with ``v_j`` the velocity of the femoral point per unit ``q_j`` (angular velocities of psi about the
    tibial z, phi about the floating x, theta about the femoral y)."""
    zero = wp.float64(0.0)
    cz = wp.cos(q[3])
    sz = wp.sin(q[3])
    cx = wp.cos(q[4])
    sx = wp.sin(q[4])
    moment = wp.cross(r, total)
    return vec6d(
        total[0],
        total[1],
        total[2],
        wp.dot(moment, wp.vec3d(zero, zero, wp.float64(1.0))),
        wp.dot(moment, wp.vec3d(cz, sz, zero)),
        wp.dot(moment, wp.vec3d(-sz * cx, cz * cx, sx)),
    )


@wp.func
def far_slip(q: vec6d, qp: vec6d, R: wp.mat33d, Rp: wp.mat33d, x: wp.vec3d, n: wp.vec3d) -> wp.vec3d:
    """Sliding [mm] of the femoral material point now at node ``x`` (normal ``n``) since the previous
    increment (pose ``qp``; ``R``, ``Rp`` the poses' rotations), tangential to the inlay: what
    :func:`node_fields` computes, without a foot point."""
    y = wp.transpose(R) * (x - wp.vec3d(q[0], q[1], q[2]))
    xp = wp.vec3d(qp[0], qp[1], qp[2]) + Rp * y
    return tangential(x - xp, n)


@wp.func
def far_pair(f: int, b: wp.vec3d, q: vec6d, qp: vec6d, R: wp.mat33d, Rp: wp.mat33d, x: wp.vec3d, n: wp.vec3d):
    """The gap [mm] and sliding [mm] of a pair with no projection: FAR_FIELD (beyond any contact; ``b[0]``, its
    foot coordinates, holds a lower bound of the gap) its sliding (:func:`far_slip`), -1 (no femoral
    face in reach) a gap of 1e3 mm and none."""
    gap = wp.float64(1.0e3)
    u = wp.vec3d()
    if f == FAR_FIELD:
        gap = b[0]
        u = far_slip(q, qp, R, Rp, x, n)
    return gap, u


@wp.func
def rotations(q: vec6d, qp: vec6d):
    """The rotations of a pose and of the previous one."""
    return pose_rotation(q[3], q[4], q[5]), pose_rotation(qp[3], qp[4], qp[5])


@wp.func
def write_far(
    k: int,
    i: int,
    gap: wp.float64,
    u: wp.vec3d,
    penetration: wp.array2d(dtype=wp.float64),
    pressure: wp.array2d(dtype=wp.float64),
    contact_fraction: wp.array2d(dtype=wp.float64),
    normal_force: wp.array2d(dtype=wp.vec3d),
    friction_force: wp.array2d(dtype=wp.vec3d),
    slip: wp.array2d(dtype=wp.vec3d),
    generalized_force: wp.array2d(dtype=vec6d),
):
    """Outputs of a node beyond the reach of any contact: no load, its sliding ``u`` (:func:`far_slip`: it
    needs no foot point) and the lower bound ``gap`` of the gap as penetration (each written once). A node
    with no femoral face in reach is written with a gap of 1e3 mm and no sliding."""
    penetration[k, i] = -gap
    pressure[k, i] = wp.float64(0.0)
    contact_fraction[k, i] = wp.float64(0.0)
    normal_force[k, i] = wp.vec3d()
    friction_force[k, i] = wp.vec3d()
    slip[k, i] = u
    generalized_force[k, i] = vec6d()


@wp.func
def node_fields(
    k: int,
    i: int,
    bary: wp.vec3d,
    corners: wp.mat33d,
    cnormals: wp.mat33d,
    edge: bool,
    q: vec6d,
    qp: vec6d,
    R: wp.mat33d,
    Rp: wp.mat33d,
    nodes: wp.array(dtype=wp.vec3d),
    node_normals: wp.array(dtype=wp.vec3d),
    node_areas: wp.array(dtype=wp.float64),
    node_thickness: wp.array(dtype=wp.float64),
    params: wp.array(dtype=wp.float64),
    law: int,
    penetration: wp.array2d(dtype=wp.float64),
    pressure: wp.array2d(dtype=wp.float64),
    contact_fraction: wp.array2d(dtype=wp.float64),
    normal_force: wp.array2d(dtype=wp.vec3d),
    friction_force: wp.array2d(dtype=wp.vec3d),
    slip: wp.array2d(dtype=wp.vec3d),
    generalized_force: wp.array2d(dtype=vec6d),
):
    """The fields of node ``i`` at increment ``k`` against the femoral face of ``corners`` and corner normals
    ``cnormals`` (rows) where its normal projection is ``bary`` (``edge``: the closest feature is an edge
    or a vertex at the clamped ``bary``, the node is outside the femur) at pose ``q`` after ``qp`` (``R``,
    ``Rp`` their rotations); see :func:`contact_fields`."""
    zero = wp.float64(0.0)
    t = wp.vec3d(q[0], q[1], q[2])
    tp = wp.vec3d(qp[0], qp[1], qp[2])
    x = nodes[i]
    y = wp.transpose(R) * (x - t)
    sp = surface_point_local(y, bary, corners, cnormals)
    g = -sp.phi
    if edge:
        g = -wp.length(y - (bary[0] * corners[0] + bary[1] * corners[1] + bary[2] * corners[2]))
    h = node_thickness[i]
    pp = foundation_pressure(g, h, params[P_MODULUS], law, params[P_ONSET])
    p = pp[0]
    area = node_areas[i]
    n_in = node_normals[i]
    normal_w = R * sp.normal  # outward normal field of the femur at the contact, tibial frame
    # fraction of the nodal cell in contact: the penetration changes across the cell at the rate of its
    # tangential gradient; a square cell of side sqrt(A) is cut by the straight contact edge
    tg = tangential(normal_w, n_in)
    grad_t = wp.sqrt(wp.dot(tg, tg) + wp.float64(1.0e-300))  # safe at 0: the adjoint of |v| is v / |v|
    cell = wp.sqrt(area)
    frac = wp.float64(0.0)
    if grad_t * cell > wp.float64(1.0e-12):
        frac = wp.clamp(wp.float64(0.5) + g / (grad_t * cell), zero, wp.float64(1.0))
    elif g > zero:
        frac = wp.float64(1.0)
    # sliding of the femoral material point now at x since the previous increment
    u = tangential(x - (tp + Rp * y), n_in)
    if p <= zero and frac <= zero:
        # clear of the femur: no load (an early exit, which also keeps the adjoint of these nodes cheap)
        write_far(
            k, i, -g, u, penetration, pressure, contact_fraction, normal_force, friction_force, slip,
            generalized_force,
        )  # fmt: skip
        return
    eps = params[P_SLIP]
    m = wp.sqrt(wp.dot(u, u) + eps * eps)
    fn_on_femur = -(area * p) * normal_w
    ff_on_femur = -(params[P_FRICTION] * area * p / m) * u
    total = fn_on_femur + ff_on_femur
    gen = generalized(q, x - t, total)
    penetration[k, i] = g
    pressure[k, i] = p
    contact_fraction[k, i] = frac
    normal_force[k, i] = -fn_on_femur
    friction_force[k, i] = -ff_on_femur
    slip[k, i] = u
    generalized_force[k, i] = gen


@wp.kernel(enable_backward=False)
def contact_fields(
    face: wp.array3d(dtype=wp.int32),
    bary: wp.array3d(dtype=wp.vec3d),
    poses: wp.array2d(dtype=vec6d),
    poses_prev: wp.array2d(dtype=vec6d),
    fverts: wp.array(dtype=wp.vec3d),
    fnormals: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    nodes: wp.array2d(dtype=wp.vec3d),
    node_normals: wp.array2d(dtype=wp.vec3d),
    node_areas: wp.array2d(dtype=wp.float64),
    node_thickness: wp.array2d(dtype=wp.float64),
    evaluate: wp.array(dtype=wp.int32),
    # parameters
    params: wp.array2d(dtype=wp.float64),
    law: int,
    # outputs
    penetration: wp.array3d(dtype=wp.float64),
    pressure: wp.array3d(dtype=wp.float64),
    contact_fraction: wp.array3d(dtype=wp.float64),
    normal_force: wp.array3d(dtype=wp.vec3d),
    friction_force: wp.array3d(dtype=wp.vec3d),
    slip: wp.array3d(dtype=wp.vec3d),
    generalized_force: wp.array3d(dtype=vec6d),
):
    """Per (run, increment, node): penetration g [mm] (negative: gap), pressure [MPa], contact fraction of
    the nodal area [-], normal and friction force on the inlay [N] (tibial frame), sliding of the femur
    since the previous increment [mm] (tangential), generalised force on the femur [N, N mm]. Launch over
    (runs, increments, nodes), skipping runs whose ``evaluate`` flag is 0. ``face`` -1: none in reach;
    ``-(f + 2)``: an edge or vertex of f is closest; FAR_FIELD: beyond any contact (``bary[0]``: a lower
    bound of the gap [mm], reported as the penetration)."""
    run, k, i = wp.tid()
    if evaluate[run] == 0:
        return
    f = face[run, k, i]
    q = poses[run, k]
    qp = poses_prev[run, k]
    if f == FAR_FIELD or f == -1:  # beyond any contact (its sliding only), or no face in reach (nothing)
        R0 = wp.identity(3, dtype=wp.float64)
        Rp0 = R0
        if f == FAR_FIELD:
            R0, Rp0 = rotations(q, qp)
        gap, u = far_pair(f, bary[run, k, i], q, qp, R0, Rp0, nodes[run, i], node_normals[run, i])
        write_far(
            k, i, gap, u, penetration[run], pressure[run], contact_fraction[run], normal_force[run],
            friction_force[run], slip[run], generalized_force[run],
        )  # fmt: skip
        return
    edge = f <= -2
    if edge:
        f = -f - 2
    R, Rp = rotations(q, qp)
    node_fields(
        k,
        i,
        bary[run, k, i],
        face_corners(f, fverts, ffaces),
        face_normals(f, fnormals),
        edge,
        q,
        qp,
        R,
        Rp,
        nodes[run],
        node_normals[run],
        node_areas[run],
        node_thickness[run],
        params[run],
        law,
        penetration[run],
        pressure[run],
        contact_fraction[run],
        normal_force[run],
        friction_force[run],
        slip[run],
        generalized_force[run],
    )


@wp.kernel
def contact_fields_local(
    face: wp.array2d(dtype=wp.int32),
    bary: wp.array2d(dtype=wp.vec3d),
    fverts: wp.array(dtype=wp.vec3d),
    fnormals: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    rot: wp.array(dtype=wp.mat33d),
    rot_prev: wp.array(dtype=wp.mat33d),
    poses: wp.array(dtype=vec6d),
    poses_prev: wp.array(dtype=vec6d),
    nodes: wp.array(dtype=wp.vec3d),
    node_normals: wp.array(dtype=wp.vec3d),
    node_areas: wp.array(dtype=wp.float64),
    node_thickness: wp.array(dtype=wp.float64),
    # parameters
    params: wp.array(dtype=wp.float64),
    law: int,
    # outputs
    penetration: wp.array2d(dtype=wp.float64),
    pressure: wp.array2d(dtype=wp.float64),
    contact_fraction: wp.array2d(dtype=wp.float64),
    normal_force: wp.array2d(dtype=wp.vec3d),
    friction_force: wp.array2d(dtype=wp.vec3d),
    slip: wp.array2d(dtype=wp.vec3d),
    generalized_force: wp.array2d(dtype=vec6d),
):
    """:func:`contact_fields` of one run (launch over (increments, nodes)), with the rotations of the poses
    given per increment (``rot``, ``rot_prev``: from the poses, by the caller, so that neither they nor
    their adjoints are computed again for every node). The femoral mesh (``fverts`` [mm], ``fnormals``
    corner normals face by face, ``ffaces``) is constant: launch its adjoint with NULL adjoint arrays for
    it (and for the held foot points ``face``, ``bary``)."""
    k, i = wp.tid()
    f = face[k, i]
    if f == FAR_FIELD or f == -1:  # beyond any contact (``bary[0]``: a lower bound of the gap), or no face
        gap, u = far_pair(f, bary[k, i], poses[k], poses_prev[k], rot[k], rot_prev[k], nodes[i], node_normals[i])
        write_far(
            k, i, gap, u, penetration, pressure, contact_fraction, normal_force, friction_force, slip,
            generalized_force,
        )  # fmt: skip
        return
    edge = f <= -2
    if edge:
        f = -f - 2
    node_fields(
        k,
        i,
        bary[k, i],
        face_corners(f, fverts, ffaces),
        face_normals(f, fnormals),
        edge,
        poses[k],
        poses_prev[k],
        rot[k],
        rot_prev[k],
        nodes,
        node_normals,
        node_areas,
        node_thickness,
        params,
        law,
        penetration,
        pressure,
        contact_fraction,
        normal_force,
        friction_force,
        slip,
        generalized_force,
    )


@wp.kernel(enable_backward=False)
def increment_extrema(
    pressure: wp.array3d(dtype=wp.float64),
    contact_fraction: wp.array3d(dtype=wp.float64),
    node_areas: wp.array2d(dtype=wp.float64),
    evaluate: wp.array(dtype=wp.int32),
    # outputs
    contact_area: wp.array2d(dtype=wp.float64),
    peak_pressure: wp.array2d(dtype=wp.float64),
):
    """Contact area [mm^2] and largest nodal pressure [MPa] of every (run, increment), reduced on the device
    from the per-node fields (launch over (runs, increments, nodes); both outputs zeroed beforehand)."""
    run, k, i = wp.tid()
    if evaluate[run] == 0:
        return
    wp.atomic_add(contact_area, run, k, contact_fraction[run, k, i] * node_areas[run, i])
    wp.atomic_max(peak_pressure, run, k, pressure[run, k, i])
