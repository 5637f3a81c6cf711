"""Contact kernels of the Newton solve: generalised contact forces on the femur and their exact tangent.

One launch evaluates every (increment, node) pair of the cycle in parallel. Per pair it finds the foot
point on the femur (a walk over the face adjacency from the face cached at the previous iteration, with a
BVH query of the ``wp.Mesh`` within a tight search radius where the walk fails), evaluates the elastic
foundation and Coulomb friction, and adds to its increment:

* ``Q`` (6,): generalised force on the femur conjugate to the pose ``q = (t, psi, phi, theta)``
  [N, N, N, N mm, N mm, N mm];
* ``D`` (6, 6): ``dQ / dq`` at this increment; ``L`` (6, 6): ``dQ / dq_prev`` (friction couples an
  increment to the previous one through the sliding direction);
* contact statistics.

Units: mm, N, MPa, rad. The Python side (warpwear.contact.engine) owns the arrays. This module is the
forward Newton path only (no adjoint is compiled); the differentiable per-node kernel lives in
``contact_fields``.
"""

from __future__ import annotations

import warp as wp

from .contact_frames import B_POSE, B_PREV, B_ROW, B_RUN, BATCH_WIDTH, batch_pose, pose_frames  # noqa: F401
from .contact_funcs import (
    P_FRICTION,
    P_MODULUS,
    P_ONSET,
    P_SLIP,
    SurfacePoint,
    clamp_barycentric,
    face_corners,
    face_normals,
    foundation_pressure,
    grid_seed,
    surface_point,
    vec6d,
)
from .contact_pair import (
    PairFrame,
    add_tangents,
    clear_of_femur,
    direction_rows,
    friction_lever,
    keep_foot,
    normal_turn,
    outer6,
    pair_foot,
    pair_frame,
)

wp.set_module_options({"enable_backward": False})

__all__ = ["pose_frames", "contact_newton", "foot_points", "leave_out_far", "advance_odometer", "node_moved"]


#: ``contact_face`` of a pair beyond the reach of any contact (foot_points with ``fraction_reach``).
FAR_FIELD = wp.constant(-2000000000)  # below every edge code -(f + 2)
#: A pair is beyond the reach of any contact where its clearance exceeds half the side of its nodal cell
#: (the reach of the contact fraction) by this margin [mm] (``foot_points``; diff/equilibrium.py).
FAR_MARGIN_MM = wp.constant(wp.float64(1.0e-3))
#: Layout of a row of the packed output: Q (6), D (36), L (36), statistics.
O_Q = wp.constant(0)
O_D = wp.constant(6)
O_L = wp.constant(42)
O_FORCE = wp.constant(78)
O_EDGE = wp.constant(79)
O_COUNT = wp.constant(80)
O_STRAIN = wp.constant(81)
O_BVH = wp.constant(82)
OUT_WIDTH = 83


@wp.func
def add_statistics(
    out: wp.array2d(dtype=wp.float64),
    row: int,
    fn: wp.float64,
    strain: wp.float64,
    edge: wp.float64,
    edge_width: wp.float64,
):
    """Add a touching pair's normal force ``fn`` [N] to its row's total (and to the rim's where the node lies
    within ``edge_width`` of the rim, ``edge`` [mm]), count it and keep the largest ``strain`` (g / h)."""
    wp.atomic_add(out, row, O_FORCE, fn)
    wp.atomic_add(out, row, O_COUNT, wp.float64(1.0))
    wp.atomic_max(out, row, O_STRAIN, strain)
    if edge < edge_width:
        wp.atomic_add(out, row, O_EDGE, fn)


@wp.func
def foundation_tangent(
    pf: PairFrame,
    sp: SurfacePoint,
    drot: wp.array2d(dtype=wp.mat33d),
    d2rot: wp.array3d(dtype=wp.mat33d),
    drot_prev: wp.array2d(dtype=wp.mat33d),
    row: int,
    area: wp.float64,
    pp: wp.vec2d,
    mu: wp.float64,
):
    """``(dQ/dq, dQ/dq_prev)`` of a pair on the foundation (pressure and slope ``pp`` [MPa, MPa/mm] on
    ``area`` [mm^2], friction coefficient ``mu``).

    d(f_n A n)/dq: the pressure change along d phi/dq = A grad(phi), and the turn of the normal field with
    q, A (dn/dy) A^T, plus n . d2y/dq2 (the lever arms of the rotations); friction: magnitude, direction
    (current and previous pose) and moving application point."""
    p = pp[0]
    dp = pp[1]
    n_q = pf.A * sp.normal
    Vs = pf.V * pf.s
    phi_q = pf.A * sp.grad
    Dn = area * (p * normal_turn(pf.A, sp.dnormal, sp.normal, drot, d2rot, row, pf.r) - dp * outer6(n_q, phi_q))
    ds_dq, ds_dqp = direction_rows(pf, drot_prev, row)
    W = friction_lever(pf.A, pf.s, pf.y, drot, d2rot, row)
    Df = -mu * area * (p * (pf.V * ds_dq) + p * W - dp * outer6(Vs, phi_q))
    return Dn + Df, -mu * (area * p) * (pf.V * ds_dqp)


@wp.kernel
def contact_newton(
    mesh_id: wp.uint64,
    fverts: wp.array(dtype=wp.vec3d),
    fnormals: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    fadj: wp.array(dtype=wp.vec3i),
    nodes: wp.array2d(dtype=wp.vec3d),
    node_normals: wp.array2d(dtype=wp.vec3d),
    node_areas: wp.array2d(dtype=wp.float64),
    node_thickness: wp.array2d(dtype=wp.float64),
    node_edge: wp.array2d(dtype=wp.float64),
    rot: wp.array(dtype=wp.mat33d),
    trans: wp.array(dtype=wp.vec3d),
    drot: wp.array2d(dtype=wp.mat33d),
    d2rot: wp.array3d(dtype=wp.mat33d),
    rot_prev: wp.array(dtype=wp.mat33d),
    trans_prev: wp.array(dtype=wp.vec3d),
    drot_prev: wp.array2d(dtype=wp.mat33d),
    grid_origin: wp.vec3d,
    grid_cell: wp.float64,
    grid_face: wp.array3d(dtype=wp.int32),
    grid_distance: wp.array3d(dtype=wp.float32),
    batch: wp.array2d(dtype=wp.float64),
    odometer: wp.array2d(dtype=wp.float64),
    evaluate: wp.array(dtype=wp.int32),
    # parameters
    params: wp.array2d(dtype=wp.float64),
    law: int,
    search_radius: float,
    edge_width: wp.float64,
    compute_jacobian: int,
    # outputs
    face_cache: wp.array3d(dtype=wp.int32),
    clearance: wp.array3d(dtype=wp.float32),
    odometer_at: wp.array3d(dtype=wp.float64),
    out: wp.array2d(dtype=wp.float64),
):
    """Generalised contact force on the femur, its tangent, and statistics; launch over (batch, nodes).

    Batch row ``row`` evaluates increment ``batch[row, B_ROW]`` of run ``batch[row, B_RUN]`` (its inlay nodes,
    parameters and caches: the first index of the per-run arrays), so that a subset of the increments (one
    at a time, in the sequential sweep) or the increments of many independent runs can be evaluated in one
    launch; rows whose ``evaluate`` flag is 0 are skipped (their output rows are left as they are). The
    caches ``face_cache``, ``clearance``, ``odometer_at``: see ``contact_pair``; the seed grid skips pairs
    that cannot be within the search radius of the femur."""
    row, i = wp.tid()
    if evaluate[row] == 0:
        return
    k = int(batch[row, B_ROW])
    run = int(batch[row, B_RUN])
    if clear_of_femur(clearance, odometer, odometer_at, run, k, i) == 1:
        return
    x = nodes[run, i]
    y = wp.transpose(rot[row]) * (x - trans[row])
    # --- foot point: skip if far, walk from the cached (or grid) face, BVH where the walk fails --------
    seed = grid_seed(y, grid_origin, grid_cell, grid_face, grid_distance, search_radius)
    foot = pair_foot(mesh_id, y, seed, face_cache[run, k, i], search_radius, fverts, fnormals, ffaces, fadj)
    if foot.bvh == 1:
        wp.atomic_add(out, row, O_BVH, wp.float64(1.0))
    if keep_foot(foot, y, search_radius, fverts, ffaces, face_cache, clearance, run, k, i) == 0:
        return
    # --- elastic foundation ---------------------------------------------------------------------------
    corners = face_corners(foot.face, fverts, ffaces)
    sp = surface_point(y, foot.bary, foot.s, corners, face_normals(foot.face, fnormals), compute_jacobian)
    g = -sp.phi
    clearance[run, k, i] = wp.float32(sp.phi)
    if g <= wp.float64(0.0):
        return
    pp = foundation_pressure(g, node_thickness[run, i], params[run, P_MODULUS], law, params[run, P_ONSET])
    fn = node_areas[run, i] * pp[0]
    add_statistics(out, row, fn, g / node_thickness[run, i], node_edge[run, i], edge_width)
    # --- friction: the normal force acts along the normal field n (continuous across faces) -----------
    pf = pair_frame(x, row, rot, trans, drot, rot_prev, trans_prev, node_normals[run, i], params[run, P_SLIP])
    mu = params[run, P_FRICTION]
    Qn = fn * (pf.A * sp.normal) - mu * fn * (pf.V * pf.s)
    for j in range(6):
        wp.atomic_add(out, row, O_Q + j, Qn[j])
    if compute_jacobian != 0:
        Dt, Lt = foundation_tangent(pf, sp, drot, d2rot, drot_prev, row, node_areas[run, i], pp, mu)
        add_tangents(out, row, O_D, Dt, O_L, Lt)


@wp.kernel
def foot_points(
    mesh_id: wp.uint64,
    fverts: wp.array(dtype=wp.vec3d),
    fnormals: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    fadj: wp.array(dtype=wp.vec3i),
    nodes: wp.array2d(dtype=wp.vec3d),
    rot: wp.array(dtype=wp.mat33d),
    trans: wp.array(dtype=wp.vec3d),
    grid_origin: wp.vec3d,
    grid_cell: wp.float64,
    grid_face: wp.array3d(dtype=wp.int32),
    grid_distance: wp.array3d(dtype=wp.float32),
    batch: wp.array2d(dtype=wp.float64),
    odometer: wp.array2d(dtype=wp.float64),
    node_areas: wp.array2d(dtype=wp.float64),
    evaluate: wp.array(dtype=wp.int32),
    # parameters
    search_radius: float,
    fraction_reach: int,
    # outputs
    face_cache: wp.array3d(dtype=wp.int32),
    clearance: wp.array3d(dtype=wp.float32),
    odometer_at: wp.array3d(dtype=wp.float64),
    bary_out: wp.array3d(dtype=wp.vec3d),
    contact_face: wp.array3d(dtype=wp.int32),
):
    """Foot face and normal projection of every (batch row, node) pair (rows as in :func:`contact_newton`):
    a walk from the cached face, a BVH query within ``search_radius`` where it fails. ``contact_face``: the
    face holding the projection, ``-(face + 2)`` where the closest feature is an edge or a vertex of
    ``face`` (no contact possible, see contact_funcs), -1 where no face lies within the search radius;
    ``bary``: the converged normal projection (the field kernels hold the faces and correct it by one
    Newton step: exact first derivatives). With ``fraction_reach`` 1, a pair provably farther from the
    femur than contact reaches (its clearance less the motion since exceeds half the side of its nodal
    cell: no contact fraction, no pressure) gets FAR_FIELD and its gap bound in ``bary[0]`` instead. A
    projected pair's clearance and odometer reading are cached as :func:`contact_newton` caches them, so
    that the next evaluations skip it where it cannot touch.
    """
    row, i = wp.tid()
    if evaluate[row] == 0:
        return
    k = int(batch[row, B_ROW])
    run = int(batch[row, B_RUN])
    gap = wp.float64(clearance[run, k, i]) - (odometer[run, k] - odometer_at[run, k, i])
    if fraction_reach == 1 and gap > wp.float64(0.5) * wp.sqrt(node_areas[run, i]) + FAR_MARGIN_MM:
        bary_out[run, k, i] = wp.vec3d(gap, wp.float64(0.0), wp.float64(0.0))
        contact_face[run, k, i] = FAR_FIELD
        return
    if face_cache[run, k, i] < 0:
        # a pair that the Newton kernel found farther than the search radius and that cannot have come
        # within half of it since: no foot point needed (its contact-area fraction is zero)
        moved = odometer[run, k] - odometer_at[run, k, i]
        if wp.float64(clearance[run, k, i]) - moved > wp.float64(0.5) * wp.float64(search_radius):
            bary_out[run, k, i] = wp.vec3d()
            contact_face[run, k, i] = -1
            return
    y = wp.transpose(rot[row]) * (nodes[run, i] - trans[row])
    seed = grid_seed(y, grid_origin, grid_cell, grid_face, grid_distance, search_radius)
    foot = pair_foot(mesh_id, y, seed, face_cache[run, k, i], search_radius, fverts, fnormals, ffaces, fadj)
    # the pair's clearance, measured as the Newton kernel measures it, refreshes the caches of both
    odometer_at[run, k, i] = odometer[run, k]
    f = foot.face
    if keep_foot(foot, y, search_radius, fverts, ffaces, face_cache, clearance, run, k, i) == 1:
        sp = surface_point(y, foot.bary, foot.s, face_corners(f, fverts, ffaces), face_normals(f, fnormals), 0)
        clearance[run, k, i] = wp.float32(sp.phi)
        # the converged normal projection, unclamped (within the walk tolerance of the face)
        bary_out[run, k, i] = foot.bary
        contact_face[run, k, i] = f
    elif foot.found == -1:
        bary_out[run, k, i] = wp.vec3d()
        contact_face[run, k, i] = -1
    else:
        # an edge or a vertex is closest: outside a convex femur, no contact; encoded as -(f + 2) so that
        # the field kernel still measures the (positive) clearance for the contact-area fraction
        bary_out[run, k, i] = clamp_barycentric(foot.bary)
        contact_face[run, k, i] = -(f + 2)


@wp.func
def measured_far(f: int, gap: wp.float64, area: wp.float64) -> int:
    """1 where a projected pair (face ``f`` >= 0) has a measured clearance ``gap`` [mm] beyond the reach of
    its contact fraction: half its cell's side (``area`` [mm^2]), the foot kernel's margin and float32
    rounding added."""
    reach = wp.float64(0.5) * wp.sqrt(area) + FAR_MARGIN_MM + wp.float64(1.0e-6) * wp.abs(gap)
    if f >= 0 and gap > reach:
        return 1
    return 0


@wp.kernel
def leave_out_far(
    face: wp.array2d(dtype=wp.int32),
    bary: wp.array2d(dtype=wp.vec3d),
    clearance: wp.array3d(dtype=wp.float32),
    node_areas: wp.array2d(dtype=wp.float64),
    run: int,
    first: int,
    # outputs
    face_out: wp.array2d(dtype=wp.int32),
    bary_out: wp.array2d(dtype=wp.vec3d),
):
    """The foot points of :func:`foot_points` (``fraction_reach``, one run's (increments, nodes)) for the
    differentiable field kernel, launch over (increments, nodes). Pairs beyond any contact are FAR_FIELD
    (not projected: the field kernel and its adjoint take their sliding only): those the foot kernel bounds
    so, and the projected ones whose gap measured there (``clearance``) exceeds the reach of their contact
    fraction (:func:`measured_far`), which carry no load in a neighbourhood of these poses (their gap in
    ``bary[0]``). A pair that is so at the increment before as well (cyclically) carries no load over the
    interval, where its sliding enters nothing (the wear and the cross-shear weigh it by the pressure at
    either end): it is left out altogether (-1, no face), like a pair beyond the search radius. The launch
    covers the increments from ``first`` on (a part of a split launch)."""
    k, i = wp.tid()
    k = k + first
    kp = (k + face.shape[0] - 1) % face.shape[0]
    f = face[k, i]
    gap = wp.float64(clearance[run, k, i])
    measured = measured_far(f, gap, node_areas[run, i])
    fp = face[kp, i]
    far_before = measured_far(fp, wp.float64(clearance[run, kp, i]), node_areas[run, i]) == 1 or fp == FAR_FIELD
    if (measured == 1 or f == FAR_FIELD) and far_before:
        face_out[k, i] = -1
        bary_out[k, i] = wp.vec3d()
    elif measured == 1:
        face_out[k, i] = FAR_FIELD
        bary_out[k, i] = wp.vec3d(gap, wp.float64(0.0), wp.float64(0.0))
    else:
        face_out[k, i] = f
        bary_out[k, i] = bary[k, i]


@wp.kernel
def advance_odometer(
    batch: wp.array2d(dtype=wp.float64),
    reach: wp.array2d(dtype=wp.float64),
    evaluate: wp.array(dtype=wp.int32),
    # outputs
    last_pose: wp.array2d(dtype=vec6d),
    odometer: wp.array2d(dtype=wp.float64),
):
    """Add to the odometer of each row's (run, increment) a bound of how far any femoral point over the
    inlay moved since its last evaluation [mm]. With ``R = Rz(psi) Rx(phi) Ry(theta)`` and a node at x,
    the femur-frame point ``R^T (x - t)`` moves by at most ``|dt|`` with the translation, ``|d psi|`` times
    the horizontal distance of x - t from the axis (at most ``reach[run, 1] + |t_xy|``) with the IE turn,
    and ``(|d phi| + |d theta|)`` times ``|x - t|`` (at most ``reach[run, 0] + |t|``) with the others (t
    of the new pose; ``reach``: the largest distance of an inlay node of the run from the origin and from
    its vertical axis, mm); the first evaluation adds nothing. Rows whose ``evaluate`` flag is 0 are
    skipped."""
    row = wp.tid()
    if evaluate[row] == 0:
        return
    k = int(batch[row, B_ROW])
    run = int(batch[row, B_RUN])
    q = batch_pose(batch, row, B_POSE)
    last = last_pose[run, k]
    t = wp.vec3d(q[0], q[1], q[2])
    if last[0] == last[0]:  # not NaN: evaluated before
        dt = wp.vec3d(q[0] - last[0], q[1] - last[1], q[2] - last[2])
        lever_xy = reach[run, 1] + wp.sqrt(q[0] * q[0] + q[1] * q[1])
        lever = reach[run, 0] + wp.length(t)
        turn = lever_xy * wp.abs(q[3] - last[3]) + lever * (wp.abs(q[4] - last[4]) + wp.abs(q[5] - last[5]))
        odometer[run, k] = odometer[run, k] + wp.length(dt) + turn
    last_pose[run, k] = q


@wp.kernel
def node_moved(
    moved: wp.array(dtype=wp.float64),
    run: int,
    # outputs
    odometer_at: wp.array3d(dtype=wp.float64),
):
    """Take the displacement ``moved[i]`` [mm] of inlay node i (a new surface of ``run``) off the odometer
    reading of its pair at every increment k, so that the motion since the pair's clearance was measured
    includes it (the node can have come that much closer to the femur); launch over (increments, nodes)."""
    k, i = wp.tid()
    odometer_at[run, k, i] = odometer_at[run, k, i] - moved[i]
