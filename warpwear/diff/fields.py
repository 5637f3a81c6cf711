"""The contact of the differentiable cycle on the JAX side: the Warp field kernel launched from JAX, the
poses of a cycle from its channels, and the residual of the equilibrium.

The foot points of the nodes on the femur (faces and barycentric coordinates) come from the Warp solver
and are held constant: the kernel corrects the given projection by one Newton step of the continuous
normal projection onto the smooth (Phong) femur, so that its derivative is that of the projection itself
(exact at the converged foot point) and the penetration is measured along the blended normal field as
in the Warp solve. ``kernels/contact_fields.py::contact_fields_local`` reads the foot face of every node
from the (constant) femoral mesh, which has no adjoint, and takes the rotations of the poses per
increment, ``block`` increments per launch in a ``jax.lax.scan`` over the increments. Pairs beyond the
reach of any contact (FAR_FIELD, three quarters of a cycle's) are not projected: the kernel takes their
sliding only.

Units: mm, N, MPa; poses in mm and rad, moments in N mm.
"""

from __future__ import annotations

import functools

import numpy as np

from ..contact.loads import external_generalized_force, restraint_generalized_force
from ..frame import DOF_INDEX, DOF_IS_ANGLE, DOF_SIGN, rotation

__all__ = ["kernels", "default_block", "CycleFields"]


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


#: The arguments of ``contact_fields_local`` indexed by the node (the axis of its launch split over the
#: cores on the CPU) and which of their axes is the node's; the poses, rotations and parameters are shared
_FIELD_SLICES = {
    **dict.fromkeys(("face", "bary"), 1),
    **dict.fromkeys(("nodes", "node_normals", "node_areas", "node_thickness"), 0),
    **dict.fromkeys(("penetration", "pressure", "contact_fraction", "normal_force", "friction_force"), 1),
    **dict.fromkeys(("slip", "generalized_force"), 1),
}

#: The inputs of ``contact_fields_local`` with no adjoint: the held foot points and the femoral mesh
_FIELD_CONSTANTS = ("face", "bary", "fverts", "fnormals", "ffaces")

#: The same for the wear density of a wear law (``kernels/wear.py::wear_kernels``): its parameters shared
_WEAR_SLICES = {
    **dict.fromkeys(("pressure", "pressure_prev", "fraction", "fraction_prev", "slip", "depth"), 1),
    "cs": 0,
}


@functools.cache
def kernels(K: int, N: int, block: int, law):
    """The differentiable Warp kernels of a cycle of K increments and N nodes, called from JAX: the contact
    fields launched ``block`` increments at a time and the wear density of the wear law ``law``, their CPU
    launches split over the cores by node (:mod:`warpwear.diff.split_kernel`), and the creep increment
    (``jax_kernel``; built once per shape)."""
    import warp as wp

    from ..kernels.contact_fields import contact_fields_local
    from ..warp_runtime import init_warp
    from ..wear.laws.creep import increment_kernel
    from .split_kernel import split_jax_kernel

    init_warp()
    return {
        "fields": split_jax_kernel(
            contact_fields_local, 7, (block, N), 1, _FIELD_SLICES, nondiff=_FIELD_CONSTANTS
        ),
        "wear": split_jax_kernel(law.kernels[1], 1, (K, N), 1, _WEAR_SLICES),
        "creep": wp.jax_kernel(increment_kernel(), num_outputs=1, enable_backward=True, launch_dims=(N,)),
    }


def default_block(K: int, target: int = 20) -> int:
    """The divisor of K nearest ``target`` (increments per launch of the field kernel)."""
    divisors = [d for d in range(1, K + 1) if K % d == 0]
    return min(divisors, key=lambda d: (abs(d - target), d))


class CycleFields:
    """Poses, contact fields and residual of the cycle of one loading on one femur, in JAX."""

    #: whether :meth:`solved` solves anything on the host (a callback the backward pass must not repeat):
    #: not here, so that the equilibrium's backward pass traces the VJPs of its outputs and of its residual
    #: apart (their forward launches dead code) instead of keeping one linearisation
    solves_on_host = False

    def __init__(self, bc, femur, knee_side: str, contact, free, block: int, wear_law):
        jnp = _jax().numpy
        self.bc = bc
        self.K = bc.increments
        self.free = free
        self.block = block
        self.side = 1.0 if knee_side == "right" else -1.0
        self.contact_law = contact.law_id
        self.wear_law = wear_law
        #: rematerialise the field kernel block by block in the backward pass: less memory; no more launches
        #: here (the split kernel's adjoint needs only the inputs), one more forward launch per block and VJP
        #: for the finite-element twin's ``warp.jax_kernel``
        self.remat = True
        #: the femoral mesh: vertices [mm], corner normals face by face (3 rows per face), faces
        self.femur_mesh = (
            jnp.asarray(femur.vertices),
            jnp.asarray(femur.corner_normals.reshape(-1, 3)),
            jnp.asarray(femur.faces.astype(np.int32)),
        )

    def prescribed(self, ch):
        """Poses (K, 6) [mm, rad] with the prescribed components from the channels and the free ones 0."""
        jnp = _jax().numpy
        bc = self.bc
        cols = [jnp.zeros(self.K) for _ in range(6)]
        cols[DOF_INDEX["flexion"]] = DOF_SIGN[DOF_INDEX["flexion"]] * jnp.deg2rad(ch["flexion_deg"])
        for dof in ("ap", "ie"):
            if bc.modes[dof] == "displacement":
                j = DOF_INDEX[dof]
                v = jnp.deg2rad(ch[dof]) if DOF_IS_ANGLE[j] else ch[dof]
                cols[j] = DOF_SIGN[j] * v
        for dof in ("ml", "vv"):
            if bc.modes[dof] == "displacement":
                j = DOF_INDEX[dof]
                v = np.asarray(bc.targets[dof], float)
                cols[j] = jnp.asarray(DOF_SIGN[j] * (np.deg2rad(v) if DOF_IS_ANGLE[j] else v))
        return jnp.stack(cols, -1)

    def loads(self, ch) -> dict:
        """The applied loads of the force-controlled DOFs [N, N m]."""
        jnp = _jax().numpy
        bc = self.bc
        out = {dof: ch[dof] for dof in ("ap", "ie") if bc.modes[dof] == "force"}
        for dof in ("ml", "vv"):
            if bc.modes[dof] == "force":
                out[dof] = jnp.asarray(np.asarray(bc.targets[dof], float))
        return out

    def fields(self, poses, prev, geometry, cparams, face, bary):
        """Per-node contact fields of every increment: (pressure, fraction, slip, generalised force), each
        (K, N, ...). ``geometry`` = (nodes, normals, areas, thickness)."""
        jax = _jax()
        jnp = jax.numpy
        B = self.block
        N = geometry[0].shape[0]
        k = kernels(self.K, N, B, self.wear_law)["fields"]
        fverts, fnormals, ffaces = self.femur_mesh
        nodes, normals, areas, thickness = geometry

        def one(_, xs):
            f, b, q, qp = xs
            o = k(
                f,
                b,
                fverts,
                fnormals,
                ffaces,
                rotation(q, xp=jnp),  # once per increment, not per node (nor its adjoint)
                rotation(qp, xp=jnp),
                q,
                qp,
                nodes,
                normals,
                areas,
                thickness,
                cparams,
                self.contact_law,
            )
            return None, (o[1], o[2], o[5], o[6])

        blocks = lambda a: a.reshape(self.K // B, B, *a.shape[1:])  # noqa: E731
        # each block is a checkpoint: its VJP keeps only the block's inputs (the field kernel's adjoint needs
        # no output of its forward launch: split_kernel), not every kernel output of the whole cycle (about
        # 0.4 GB at the default mesh and 200 increments)
        body = jax.checkpoint(one) if self.remat else one
        _, outs = jax.lax.scan(body, None, tuple(blocks(a) for a in (face, bary, poses, prev)))
        return tuple(o.reshape(self.K, *o.shape[2:]) for o in outs)

    def solved(self, free_values, inputs, face, bary):
        """The poses whose free components are ``free_values`` (K, n_free), their contact fields and the
        residual of the free components [N, N mm] (contact + applied loads + restraints):
        ``((poses, pressure, fraction, slip), residual)``. ``inputs`` = (channels, geometry, contact
        array, ...)."""
        jnp = _jax().numpy
        ch, geometry, cparams = inputs[:3]
        bc = self.bc
        q = self.prescribed(ch).at[:, self.free].set(free_values)
        p, frac, slip, gen = self.fields(q, jnp.roll(q, 1, axis=0), geometry, cparams, face, bary)
        axial_xy = (bc.axial_force_ap_offset_mm, self.side * ch["axial_ml_mm"])
        Qe = external_generalized_force(
            q, ch["axial_force_N"], self.loads(ch), axial_point_xy=axial_xy, xp=jnp, jacobian=False
        )
        Qr = restraint_generalized_force(q, bc.restraints, bc.modes, xp=jnp, jacobian=False)
        return (q, p, frac, slip), (gen.sum(axis=1) + Qe + Qr)[:, self.free]
