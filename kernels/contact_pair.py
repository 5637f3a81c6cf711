"""The pieces of one (increment, node) contact pair shared by the foundation's Newton kernels
(``contact_newton``) and the finite-element inlay's (``fe_contact``): the clearance cache, the foot
point, the pair's kinematics (the derivatives of the femoral coordinates and of the femoral point's
position with the pose, the sliding since the previous increment and its regularised direction) and the
tangent terms of the normal field's turn, the friction's lever arms and direction.

Caches, per pair: ``face_cache`` keeps the femoral face found last (-1: none within the search radius)
and ``clearance`` a lower bound of the distance from the femur [mm] measured when ``odometer[k]`` (the
accumulated bound of how far any femoral point of increment k has moved [mm]) read ``odometer_at``. A
pair whose clearance exceeds the motion since is skipped: it cannot touch.

Units: mm, rad.
"""

from __future__ import annotations

import warp as wp

from .contact_funcs import FAR, FootPoint, face_corners, locate_foot, mat63d, mat66d, vec6d

wp.set_module_options({"enable_backward": False})

mat36d = wp.types.matrix(shape=(3, 6), dtype=wp.float64)


@wp.func
def _rows63(a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, a3: wp.vec3d, a4: wp.vec3d, a5: wp.vec3d) -> mat63d:
    return mat63d(
        a0[0],
        a0[1],
        a0[2],
        a1[0],
        a1[1],
        a1[2],
        a2[0],
        a2[1],
        a2[2],
        a3[0],
        a3[1],
        a3[2],
        a4[0],
        a4[1],
        a4[2],
        a5[0],
        a5[1],
        a5[2],
    )


@wp.func
def coordinate_rows(R: wp.mat33d, drot: wp.array2d(dtype=wp.mat33d), row: int, r: wp.vec3d) -> mat63d:
    """``dy/dq`` (rows: the six pose components) of the femoral coordinates ``y = R^T (x - t)`` of a
    fixed tibial point ``x``; ``r = x - t``."""
    return _rows63(
        -wp.vec3d(R[0, 0], R[0, 1], R[0, 2]),
        -wp.vec3d(R[1, 0], R[1, 1], R[1, 2]),
        -wp.vec3d(R[2, 0], R[2, 1], R[2, 2]),
        wp.transpose(drot[row, 0]) * r,
        wp.transpose(drot[row, 1]) * r,
        wp.transpose(drot[row, 2]) * r,
    )


@wp.func
def velocity_rows(drot: wp.array2d(dtype=wp.mat33d), row: int, y: wp.vec3d) -> mat63d:
    """``dx/dq`` (rows) of the tibial position ``x = t + R y`` of a fixed femoral point ``y``."""
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    return _rows63(
        wp.vec3d(one, zero, zero),
        wp.vec3d(zero, one, zero),
        wp.vec3d(zero, zero, one),
        drot[row, 0] * y,
        drot[row, 1] * y,
        drot[row, 2] * y,
    )


@wp.func
def outer6(a: vec6d, b: vec6d) -> mat66d:
    m = mat66d()
    for i in range(6):
        for j in range(6):
            m[i, j] = a[i] * b[j]
    return m


@wp.func
def normal_turn(
    A: mat63d,
    dnormal: wp.mat33d,
    n_f: wp.vec3d,
    drot: wp.array2d(dtype=wp.mat33d),
    d2rot: wp.array3d(dtype=wp.mat33d),
    row: int,
    r: wp.vec3d,
) -> mat66d:
    """d(A n)/dq: the turn of the normal field with q, ``A (dn/dy) A^T``, plus ``n . d2y/dq2`` (the lever
    arms of the rotations); ``r = x - t``."""
    n_qq = A * dnormal * wp.transpose(A)
    dG0 = drot[row, 0] * n_f
    dG1 = drot[row, 1] * n_f
    dG2 = drot[row, 2] * n_f
    for j in range(3):
        n_qq[j, 3] = n_qq[j, 3] - dG0[j]
        n_qq[3, j] = n_qq[3, j] - dG0[j]
        n_qq[j, 4] = n_qq[j, 4] - dG1[j]
        n_qq[4, j] = n_qq[4, j] - dG1[j]
        n_qq[j, 5] = n_qq[j, 5] - dG2[j]
        n_qq[5, j] = n_qq[5, j] - dG2[j]
    for a in range(3):
        for b in range(3):
            n_qq[3 + a, 3 + b] = n_qq[3 + a, 3 + b] + wp.dot(r, d2rot[row, a, b] * n_f)
    return n_qq


@wp.func
def friction_lever(
    A: mat63d,
    s: wp.vec3d,
    y: wp.vec3d,
    drot: wp.array2d(dtype=wp.mat33d),
    d2rot: wp.array3d(dtype=wp.mat33d),
    row: int,
) -> mat66d:
    """The change with q of the friction's moment arms: d(V s)/dq at a fixed direction s."""
    W = mat66d()
    for a in range(3):
        ra = wp.transpose(drot[row, a]) * s
        for l in range(6):
            Al = wp.vec3d(A[l, 0], A[l, 1], A[l, 2])
            w = wp.dot(ra, Al)
            if l >= 3:
                w = w + wp.dot(s, d2rot[row, a, l - 3] * y)
            W[3 + a, l] = w
    return W


@wp.func
def sliding(x: wp.vec3d, y: wp.vec3d, Rp: wp.mat33d, tp: wp.vec3d, n_in: wp.vec3d) -> wp.vec3d:
    """Sliding [mm] of the inlay node ``x`` against the femoral point ``y`` since the previous increment
    (pose ``Rp``, ``tp``), in the plane normal to the node's normal ``n_in``."""
    delta = x - (tp + Rp * y)
    return delta - wp.dot(delta, n_in) * n_in


@wp.struct
class PairFrame:
    """The kinematics of a pair at the current pose (femoral coordinates ``y = R^T (x - t)``)."""

    r: wp.vec3d  # x - t [mm]
    y: wp.vec3d  # femoral coordinates of the node [mm]
    A: mat63d  # dy/dq
    V: mat63d  # dx/dq of the femoral point y
    n_in: wp.vec3d  # the inlay node's normal
    Rp: wp.mat33d  # rotation of the previous increment
    u: wp.vec3d  # sliding since the previous increment [mm]
    m: wp.float64  # its regularised length sqrt(|u|^2 + eps^2) [mm]
    s: wp.vec3d  # the regularised sliding direction u / m


@wp.func
def pair_frame(
    x: wp.vec3d,
    row: int,
    rot: wp.array(dtype=wp.mat33d),
    trans: wp.array(dtype=wp.vec3d),
    drot: wp.array2d(dtype=wp.mat33d),
    rot_prev: wp.array(dtype=wp.mat33d),
    trans_prev: wp.array(dtype=wp.vec3d),
    n_in: wp.vec3d,
    eps: wp.float64,
) -> PairFrame:
    """The :class:`PairFrame` of the inlay node ``x`` at batch row ``row``; ``eps``: the regularisation
    slip of the friction [mm]."""
    R = rot[row]
    pf = PairFrame()
    pf.r = x - trans[row]
    pf.y = wp.transpose(R) * pf.r
    pf.A = coordinate_rows(R, drot, row, pf.r)
    pf.V = velocity_rows(drot, row, pf.y)
    pf.n_in = n_in
    pf.Rp = rot_prev[row]
    pf.u = sliding(x, pf.y, pf.Rp, trans_prev[row], n_in)
    pf.m = wp.sqrt(wp.dot(pf.u, pf.u) + eps * eps)
    pf.s = pf.u / pf.m
    return pf


@wp.func
def direction_rows(pf: PairFrame, drot_prev: wp.array2d(dtype=wp.mat33d), row: int):
    """``(ds/dq, ds/dq_prev)`` (3, 6) of the friction direction: through the current pose (the femoral
    point moves) and through the previous one."""
    Mds = (wp.identity(3, dtype=wp.float64) - wp.outer(pf.s, pf.s)) / pf.m
    P = wp.identity(3, dtype=wp.float64) - wp.outer(pf.n_in, pf.n_in)
    ds_dq = Mds * (-(P * pf.Rp)) * wp.transpose(pf.A)
    ds_dqp = Mds * (-P) * wp.transpose(velocity_rows(drot_prev, row, pf.y))
    return ds_dq, ds_dqp


@wp.func
def clear_of_femur(
    clearance: wp.array3d(dtype=wp.float32),
    odometer: wp.array2d(dtype=wp.float64),
    odometer_at: wp.array3d(dtype=wp.float64),
    run: int,
    k: int,
    i: int,
) -> int:
    """1 where the pair's cached clearance exceeds how far its increment has moved since (it cannot
    touch: skip it); otherwise 0, and the odometer reading of this evaluation is recorded."""
    moved = odometer[run, k] - odometer_at[run, k, i]
    if wp.float64(clearance[run, k, i]) - moved > wp.float64(1.0e-3):
        return 1
    odometer_at[run, k, i] = odometer[run, k]
    return 0


@wp.func
def pair_foot(
    mesh_id: wp.uint64,
    y: wp.vec3d,
    seed: int,
    cached: int,
    search_radius: float,
    fverts: wp.array(dtype=wp.vec3d),
    fnormals: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    fadj: wp.array(dtype=wp.vec3i),
) -> FootPoint:
    """The foot point of ``y``: none (``found = -1``) where the seed grid says the femur is far
    (``seed == FAR``), else a walk from the ``cached`` face (or the ``seed`` where none), a BVH query
    within ``search_radius`` where the walk fails (``locate_foot``)."""
    if seed == FAR:
        none = FootPoint()
        none.face = -1
        none.found = -1
        none.bvh = 0
        return none
    start = cached
    if start < 0:
        start = seed
    return locate_foot(mesh_id, y, start, search_radius, fverts, fnormals, ffaces, fadj)


@wp.func
def keep_foot(
    foot: FootPoint,
    y: wp.vec3d,
    search_radius: float,
    fverts: wp.array(dtype=wp.vec3d),
    ffaces: wp.array(dtype=wp.vec3i),
    face_cache: wp.array3d(dtype=wp.int32),
    clearance: wp.array3d(dtype=wp.float32),
    run: int,
    k: int,
    i: int,
) -> int:
    """Cache the pair's foot face; 1 where ``y`` projects inside it (the pair may touch), else 0 with the
    clearance of a pair that cannot: the search radius where no face lies within it, the distance from
    the closest edge or vertex where that is the closest feature (outside a convex femur)."""
    if foot.found == -1:
        face_cache[run, k, i] = -1
        clearance[run, k, i] = wp.float32(search_radius)
        return 0
    face_cache[run, k, i] = foot.face
    if foot.found != 1:
        corners = face_corners(foot.face, fverts, ffaces)
        b = foot.bary
        clearance[run, k, i] = wp.float32(
            wp.length(y - (b[0] * corners[0] + b[1] * corners[1] + b[2] * corners[2]))
        )
        return 0
    return 1


@wp.func
def add_tangents(out: wp.array2d(dtype=wp.float64), row: int, at_D: int, D: mat66d, at_L: int, L: mat66d):
    """Add ``D`` and ``L`` (row-major) to ``out[row]`` at the offsets ``at_D`` and ``at_L``."""
    for j in range(6):
        for l in range(6):
            wp.atomic_add(out, row, at_D + 6 * j + l, D[j, l])
            wp.atomic_add(out, row, at_L + 6 * j + l, L[j, l])
