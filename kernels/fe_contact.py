"""Contact kernels of the finite-element inlay: per (increment, node) pair, the geometry of the rigid femur
that the inlay's complementarity problem needs, and the tangent at given nodal forces.

The nodal normal forces of an increment come from a complementarity problem solved on the host
(``warpwear.fe.lcp``), not from a foundation law, so a pair's contribution is split in two launches:

* ``fe_pair_terms``: the rigid penetration ``g`` of the node into the smooth femur (along its continuous
  normal field, the foot point found as ``contact_newton`` finds it, with the same caches), its gradient
  ``phi_q = -dg/dq``, the generalised force on the femur per unit normal force at the node ``b`` (normal
  force and regularised Coulomb friction, as ``contact_newton``), the femoral normal (tibial frame) and
  the sliding of the node since the previous increment (every node: the fields need it);
* ``fe_pair_tangent``: with the forces ``f``, ``sum_i f_i db_i/dq`` and ``sum_i f_i db_i/dq_prev`` at fixed
  forces (the turn of the normal field, the lever arms and the friction direction, the terms of
  ``contact_newton`` without the foundation's pressure slope), added per increment.

Units: mm, N, rad. Launch over (rows, nodes); one run (the first index of the per-run arrays).
"""

from __future__ import annotations

import warp as wp

from .contact_frames import B_ROW, B_RUN
from .contact_funcs import (
    P_FRICTION,
    P_SLIP,
    face_corners,
    face_normals,
    grid_seed,
    surface_point,
    vec6d,
    walk_to_foot,
)
from .contact_pair import (
    add_tangents,
    clear_of_femur,
    direction_rows,
    friction_lever,
    keep_foot,
    normal_turn,
    pair_foot,
    pair_frame,
    sliding,
)

wp.set_module_options({"enable_backward": False})

__all__ = ["fe_pair_terms", "fe_pair_tangent", "NO_CONTACT"]

#: Penetration written for a pair that cannot touch [mm].
NO_CONTACT = -1.0e30


@wp.kernel
def fe_pair_terms(
    mesh_id: wp.uint64,
    fverts: wp.array(dtype=wp.vec3d),
    fnormals: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    fadj: wp.array(dtype=wp.vec3i),
    nodes: wp.array2d(dtype=wp.vec3d),
    node_normals: wp.array2d(dtype=wp.vec3d),
    rot: wp.array(dtype=wp.mat33d),
    trans: wp.array(dtype=wp.vec3d),
    drot: wp.array2d(dtype=wp.mat33d),
    rot_prev: wp.array(dtype=wp.mat33d),
    trans_prev: wp.array(dtype=wp.vec3d),
    grid_origin: wp.vec3d,
    grid_cell: wp.float64,
    grid_face: wp.array3d(dtype=wp.int32),
    grid_distance: wp.array3d(dtype=wp.float32),
    batch: wp.array2d(dtype=wp.float64),
    odometer: wp.array2d(dtype=wp.float64),
    # parameters
    params: wp.array2d(dtype=wp.float64),
    search_radius: float,
    # outputs
    face_cache: wp.array3d(dtype=wp.int32),
    clearance: wp.array3d(dtype=wp.float32),
    odometer_at: wp.array3d(dtype=wp.float64),
    g_out: wp.array2d(dtype=wp.float64),
    phi_q_out: wp.array2d(dtype=vec6d),
    b_out: wp.array2d(dtype=vec6d),
    normal_out: wp.array2d(dtype=wp.vec3d),
    slip_out: wp.array2d(dtype=wp.vec3d),
    bvh_out: wp.array(dtype=wp.float64),
):
    """Per pair: ``g`` [mm] (``NO_CONTACT`` where the node cannot touch; the caller fills it so before the
    launch), ``phi_q``, ``b`` [N per N, N mm per N], the outward femoral normal (tibial frame) and the
    sliding [mm]. The clearance caches skip pairs as in ``contact_newton`` (``contact_pair``)."""
    row, i = wp.tid()
    k = int(batch[row, B_ROW])
    run = int(batch[row, B_RUN])
    x = nodes[run, i]
    y = wp.transpose(rot[row]) * (x - trans[row])
    slip_out[row, i] = sliding(x, y, rot_prev[row], trans_prev[row], node_normals[run, i])
    if clear_of_femur(clearance, odometer, odometer_at, run, k, i) == 1:
        return
    seed = grid_seed(y, grid_origin, grid_cell, grid_face, grid_distance, search_radius)
    foot = pair_foot(mesh_id, y, seed, face_cache[run, k, i], search_radius, fverts, fnormals, ffaces, fadj)
    if foot.bvh == 1:
        wp.atomic_add(bvh_out, row, wp.float64(1.0))
    if keep_foot(foot, y, search_radius, fverts, ffaces, face_cache, clearance, run, k, i) == 0:
        return
    corners = face_corners(foot.face, fverts, ffaces)
    sp = surface_point(y, foot.bary, foot.s, corners, face_normals(foot.face, fnormals), 1)
    # a node within reach stays a pair of the contact problem whatever its gap: the deformed inlay can
    # bring it into contact, so its clearance is not cached beyond the onset
    clearance[run, k, i] = wp.float32(wp.min(sp.phi, wp.float64(0.0)))
    pf = pair_frame(x, row, rot, trans, drot, rot_prev, trans_prev, node_normals[run, i], params[run, P_SLIP])
    g_out[row, i] = -sp.phi
    phi_q_out[row, i] = pf.A * sp.grad
    b_out[row, i] = pf.A * sp.normal - params[run, P_FRICTION] * (pf.V * pf.s)
    normal_out[row, i] = rot[row] * sp.normal


@wp.kernel
def fe_pair_tangent(
    fverts: wp.array(dtype=wp.vec3d),
    fnormals: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    fadj: wp.array(dtype=wp.vec3i),
    nodes: wp.array2d(dtype=wp.vec3d),
    node_normals: wp.array2d(dtype=wp.vec3d),
    rot: wp.array(dtype=wp.mat33d),
    trans: wp.array(dtype=wp.vec3d),
    drot: wp.array2d(dtype=wp.mat33d),
    d2rot: wp.array3d(dtype=wp.mat33d),
    rot_prev: wp.array(dtype=wp.mat33d),
    trans_prev: wp.array(dtype=wp.vec3d),
    drot_prev: wp.array2d(dtype=wp.mat33d),
    batch: wp.array2d(dtype=wp.float64),
    face_cache: wp.array3d(dtype=wp.int32),
    force: wp.array2d(dtype=wp.float64),
    # parameters
    params: wp.array2d(dtype=wp.float64),
    # outputs
    tangent: wp.array2d(dtype=wp.float64),
):
    """``tangent[row]`` += ``f_i db_i/dq`` (36, row-major) and ``f_i db_i/dq_prev`` (36) at the nodal
    forces ``force`` [N], from the foot faces ``fe_pair_terms`` cached."""
    row, i = wp.tid()
    fn = force[row, i]
    if fn <= wp.float64(0.0):
        return
    k = int(batch[row, B_ROW])
    run = int(batch[row, B_RUN])
    x = nodes[run, i]
    y = wp.transpose(rot[row]) * (x - trans[row])
    # the walk from the cached face settles at once (the same pose found it)
    foot = walk_to_foot(y, face_cache[run, k, i], fverts, fnormals, ffaces, fadj)
    if foot.found != 1:
        return
    corners = face_corners(foot.face, fverts, ffaces)
    sp = surface_point(y, foot.bary, foot.s, corners, face_normals(foot.face, fnormals), 1)
    pf = pair_frame(x, row, rot, trans, drot, rot_prev, trans_prev, node_normals[run, i], params[run, P_SLIP])
    mu = params[run, P_FRICTION]
    ds_dq, ds_dqp = direction_rows(pf, drot_prev, row)
    Dt = fn * (normal_turn(pf.A, sp.dnormal, sp.normal, drot, d2rot, row, pf.r))
    Dt = Dt - mu * fn * (pf.V * ds_dq + friction_lever(pf.A, pf.s, pf.y, drot, d2rot, row))
    add_tangents(tangent, row, 0, Dt, 36, -mu * fn * (pf.V * ds_dqp))
