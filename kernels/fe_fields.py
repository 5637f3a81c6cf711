"""Differentiable per-node terms of the finite-element inlay's contact, for the JAX cycle.

The finite-element inlay's nodal forces come from a complementarity problem over all the nodes of an
increment (``warpwear.fe.lcp``), not from a law per node, so its differentiable fields are split: this
kernel gives what is local to a node, as a pure function of its inputs that Warp differentiates
(``warp.jax_kernel(..., enable_backward=True)``), and the forces come from the contact problem with its
own adjoint (``warpwear.diff.fe_fields``). Per (increment, node), with the foot face given by its corners
and corner normals and the converged projection held constant (``contact_funcs.surface_point_local``, as
``contact_fields_local`` does):

* the rigid penetration ``g`` [mm] of the node into the smooth femur along its continuous normal field
  (negative: a gap; at an edge or vertex of the femur, minus the distance to it), as ``fe_pair_terms``;
* the generalised force on the femur per unit normal force at the node ``b`` [N/N, N mm/N]: the normal
  force and the regularised Coulomb friction along the sliding, as ``fe_pair_terms``;
* the outward femoral normal (tibial frame) and the sliding of the node since the previous increment [mm].

A pair beyond the reach of any contact (FAR_FIELD: ``bary[0]`` a lower bound of its gap) or with no face
in reach (-1: a gap of 1e3 mm) gets that gap, no load direction and its sliding only.

Units: mm, N, rad. Launch over (increments, nodes).
"""

import warp as wp

from .contact_fields import far_pair, generalized
from .contact_funcs import P_FRICTION, P_SLIP, surface_point_local, tangential, vec6d
from .contact_newton import FAR_FIELD

__all__ = ["fe_fields_local"]


@wp.kernel
def fe_fields_local(
    face: wp.array2d(dtype=wp.int32),
    bary: wp.array2d(dtype=wp.vec3d),
    corners: wp.array2d(dtype=wp.mat33d),
    corner_normals: wp.array2d(dtype=wp.mat33d),
    rot: wp.array(dtype=wp.mat33d),
    rot_prev: wp.array(dtype=wp.mat33d),
    poses: wp.array(dtype=vec6d),
    poses_prev: wp.array(dtype=vec6d),
    nodes: wp.array(dtype=wp.vec3d),
    node_normals: wp.array(dtype=wp.vec3d),
    # parameters
    params: wp.array(dtype=wp.float64),
    # outputs
    penetration: wp.array2d(dtype=wp.float64),
    unit_force: wp.array2d(dtype=vec6d),
    femur_normal: wp.array2d(dtype=wp.vec3d),
    slip: wp.array2d(dtype=wp.vec3d),
):
    """Per (increment, node): ``penetration`` [mm], ``unit_force`` ``b`` (generalised force on the femur per
    N of normal force at the node), ``femur_normal`` (tibial frame) and ``slip`` [mm] (see the module
    docstring). ``rot``, ``rot_prev``: the rotations of the poses, per increment."""
    k, i = wp.tid()
    f = face[k, i]
    q = poses[k]
    qp = poses_prev[k]
    x = nodes[i]
    n_in = node_normals[i]
    if f == FAR_FIELD or f == -1:
        gap, u = far_pair(f, bary[k, i], q, qp, rot[k], rot_prev[k], x, n_in)
        penetration[k, i] = -gap
        unit_force[k, i] = vec6d()
        femur_normal[k, i] = wp.vec3d()
        slip[k, i] = u
        return
    R = rot[k]
    t = wp.vec3d(q[0], q[1], q[2])
    y = wp.transpose(R) * (x - t)
    c = corners[k, i]
    b0 = bary[k, i]
    sp = surface_point_local(y, b0, c, corner_normals[k, i])
    g = -sp.phi
    if f <= -2:  # outside the femur, its closest feature an edge or a vertex at the clamped projection
        g = -wp.length(y - (b0[0] * c[0] + b0[1] * c[1] + b0[2] * c[2]))
    normal_w = R * sp.normal
    u = tangential(x - (wp.vec3d(qp[0], qp[1], qp[2]) + rot_prev[k] * y), n_in)
    eps = params[P_SLIP]
    m = wp.sqrt(wp.dot(u, u) + eps * eps)
    # a unit normal force on the inlay along the femoral normal, and the friction it carries
    penetration[k, i] = g
    unit_force[k, i] = generalized(q, x - t, -normal_w - (params[P_FRICTION] / m) * u)
    femur_normal[k, i] = normal_w
    slip[k, i] = u
