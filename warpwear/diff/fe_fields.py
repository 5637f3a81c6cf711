"""The contact fields of the finite-element inlay in the differentiable cycle.

:class:`FECycleFields` is :class:`~warpwear.diff.fields.CycleFields` with the finite-element inlay's
forces (``warpwear.fe.contact``) in place of the foundation law, so that ``CycleProblem`` with
``[contact] model = "fe"`` differentiates one cycle's wear as it does the elastic foundation's:

1. per (increment, node), the Warp kernel ``kernels/fe_fields.py::fe_fields_local`` (differentiated by
   Warp, held foot points as ``contact_fields_local``) gives the rigid penetration ``g``, the generalised
   force on the femur per unit normal force ``b``, the femoral normal and the sliding;
2. per increment, the complementarity problem of the inlay (``warpwear.fe.lcp``) turns ``g`` into the
   nodal forces ``f`` and the deflections ``u = S f`` of the nodes near the femur, on the host, through a
   ``jax.custom_vjp``: on the nodes in contact ``A`` the problem is the smooth ``(D_A^-1 + S_AA) df_A =
   dg_A`` (``D``: the slope of the rounded onset), so the adjoint is
   ``g_bar_A = (D_A^-1 + S_AA)^-1 (f_bar_A + S_{A,near} u_bar)`` with the forward solve's factorisation
   (``ContactSolution.solve_tangent``), zero elsewhere. The forces scale with the modulus at fixed ``g``
   (``S ~ 1/E`` and the interface flexibility is a fixed fraction of ``S``), the deflections not at all;
3. in JAX, as the Warp path's ``FiniteElementInlay.fields``: pressure ``f / A``, the deformed overlap and
   the contact fraction of the nodal cell from it, the generalised forces ``f b``.

The equilibrium's adjoint takes the finite-element tangent of the Warp solver (``Equilibrium``), so the
gradient is that of the Warp model. The creep of the finite-element inlay (the von Mises field of the
whole inlay) is not differentiated: ``CycleProblem.creep_increment`` says so.

Units: mm, N, MPa; poses in mm and rad.
"""

from __future__ import annotations

import functools

import numpy as np

from ..kernels.contact_newton import FAR_FIELD
from .fields import CycleFields, _jax

__all__ = ["FECycleFields", "FEContactLayer"]


@functools.cache
def _kernel(block: int, N: int):
    import warp as wp

    from ..kernels.fe_fields import fe_fields_local
    from ..warp_runtime import init_warp

    init_warp()
    return wp.jax_kernel(fe_fields_local, num_outputs=4, enable_backward=True, launch_dims=(block, N))


class FEContactLayer:
    """The host side of the contact problems of a cycle on a finite-element inlay: their solutions (the
    forward pass) and their adjoints (the backward pass).

    ``model``: a :class:`~warpwear.fe.contact.FiniteElementInlay`. The problems are solved at the modulus
    the compliance was built at and the forces scaled to the modulus asked for (the module docstring);
    each increment's solve starts from its previous solution."""

    def __init__(self, model):
        self.model = model
        self._warm: dict[int, np.ndarray] = {}
        self._kept: tuple | None = None  # (key of the inputs, ratio, per increment (near, A, factor))

    def _ratio(self, confined_MPa: float) -> float:
        from ..contact.model import confined_modulus_MPa

        built = confined_modulus_MPa(float(self.model._fe_modulus), self.model.params.poisson_ratio)
        return float(confined_MPa) / float(built)

    def solve(self, g, face, confined_MPa):
        """From the rigid penetrations ``g`` (K, N) [mm] at the confined modulus ``confined_MPa`` (that of the
        contact parameter array): the nodal forces ``f`` (K, N) [N], the deflections ``u = S f`` [mm] of the
        nodes near the femur (a projected foot point) and the overlap ``S_jj f_j`` [mm] of every node (its
        own flexibility times its force; neither depends on the modulus)."""
        from ..fe.lcp import solve_banded

        g, face = np.asarray(g, dtype=float), np.asarray(face)
        K, N = g.shape
        S = self.model.elastic.flexibility
        diag = self.model._diag
        onset, tol = self.model.params.contact_onset_mm, self.model.fe.lcp_tolerance_mm
        band = self.model.fe.contact_band_mm
        F, U = np.zeros((K, N)), np.zeros((K, N))
        kept = []
        for k in range(K):
            near = np.flatnonzero((face[k] != int(FAR_FIELD)) & (face[k] != -1))
            prev = self._warm.get(k)
            start = prev[near] if prev is not None else None
            sol = solve_banded(
                lambda r, c, near=near: S(near[r], near[c]),
                g[k, near],
                diag[near],
                onset,
                start,
                band_mm=band,
                tol_mm=tol,
            )
            F[k, near] = sol.force_N
            U[k, near] = sol.deflection_mm
            self._warm[k] = F[k].copy()
            kept.append((near, near[sol.active], sol.solve_tangent))
        ratio = self._ratio(confined_MPa)
        self._kept = ((g.tobytes(), face.tobytes()), ratio, kept)
        return F * ratio, U, diag[None] * F

    def adjoint(self, g, face, confined_MPa, f_bar, u_bar, o_bar):
        """``g_bar`` (K, N) from the cotangents of :meth:`solve`'s three outputs: on the nodes in contact
        ``A`` of each increment, ``(D_A^-1 + S_AA)^-1 (F_bar_A + S_{A,near} u_bar)`` with ``F_bar`` the
        cotangent of the forces at the build modulus (module docstring)."""
        g, face = np.asarray(g, dtype=float), np.asarray(face)
        if self._kept is None or self._kept[0] != (g.tobytes(), face.tobytes()):
            self.solve(g, face, confined_MPa)  # another cycle was solved since
        _, ratio, kept = self._kept
        F_bar = np.asarray(f_bar, dtype=float) * ratio + self.model._diag[None] * np.asarray(o_bar, dtype=float)
        u_bar = np.asarray(u_bar, dtype=float)
        S = self.model.elastic.flexibility
        g_bar = np.zeros_like(g)
        for k, (near, A, solve) in enumerate(kept):
            if solve is not None and len(A):
                g_bar[k, A] = solve(F_bar[k, A] + S(A, near) @ u_bar[k, near])
        return g_bar


class FECycleFields(CycleFields):
    """:class:`CycleFields` of a finite-element inlay (module docstring). ``model``: the
    :class:`~warpwear.fe.contact.FiniteElementInlay` the equilibrium is solved with."""

    #: the fields solve the increments' contact problems on the host: their linearisation is kept from the
    #: forward pass, not traced again in the backward pass (which would solve them again)
    solves_on_host = True

    def __init__(self, bc, femur, knee_side, contact, free, block, wear_law, model):
        super().__init__(bc, femur, knee_side, contact, free, block, wear_law)
        self.layer = FEContactLayer(model)
        self._forces = self._make_forces()

    def _make_forces(self):
        """``(g, face, confined modulus) -> (f, u, overlap)`` of :meth:`FEContactLayer.solve`, differentiable
        in ``g`` and the modulus (``f ~ E`` at fixed ``g``)."""
        jax = _jax()
        jnp = jax.numpy
        layer = self.layer

        def call(g, face, Kc):
            shape = jax.ShapeDtypeStruct(g.shape, jnp.float64)
            return jax.pure_callback(layer.solve, (shape,) * 3, g, face, Kc)

        @jax.custom_vjp
        def forces(g, face, Kc):
            return call(g, face, Kc)

        def fwd(g, face, Kc):
            out = call(g, face, Kc)
            return out, (g, face, Kc, out[0])

        def bwd(res, cot):
            g, face, Kc, f = res
            shape = jax.ShapeDtypeStruct(g.shape, jnp.float64)
            g_bar = jax.pure_callback(layer.adjoint, shape, g, face, Kc, *cot)
            return g_bar, None, jnp.sum(cot[0] * f) / Kc

        forces.defvjp(fwd, bwd)
        return forces

    def local_terms(self, poses, prev, geometry, cparams, face, bary):
        """Per-node penetration (K, N) [mm], unit generalised force (K, N, 6), femoral normal and sliding
        (K, N, 3) [mm]: the Warp kernel, ``block`` increments per launch in a ``jax.lax.scan``."""
        from ..frame import rotation

        jax = _jax()
        jnp = jax.numpy
        B = self.block
        N = geometry[0].shape[0]
        k = _kernel(B, N)
        fverts, fnormals, ffaces = self.femur_mesh
        face_normals = fnormals.reshape(-1, 3, 3)  # rows: the corner normals of a face
        nodes, normals = geometry[0], geometry[1]

        def one(_, xs):
            f, b, q, qp = xs
            fi = jnp.where(f <= -2, -f - 2, f)
            fi = jnp.where((fi < 0) | (f == int(FAR_FIELD)), 0, fi)  # no face to gather: any will do
            o = k(f, b, fverts[ffaces[fi]], face_normals[fi], rotation(q, xp=jnp), rotation(qp, xp=jnp), q, qp,
                  nodes, normals, cparams)  # fmt: skip
            return None, tuple(o)

        blocks = lambda a: a.reshape(self.K // B, B, *a.shape[1:])  # noqa: E731
        body = jax.checkpoint(one) if self.remat else one
        _, outs = jax.lax.scan(body, None, tuple(blocks(a) for a in (face, bary, poses, prev)))
        return tuple(o.reshape(self.K, *o.shape[2:]) for o in outs)

    def fields(self, poses, prev, geometry, cparams, face, bary):
        """Per-node contact fields of every increment: (pressure, fraction, slip, generalised force), each
        (K, N, ...), of the finite-element inlay (module docstring)."""
        jnp = _jax().numpy
        g, b, femur_normal, slip = self.local_terms(poses, prev, geometry, cparams, face, bary)
        f, u, own = self._forces(g, face, cparams[0])
        normals, areas = geometry[1], geometry[2]
        near = (face != int(FAR_FIELD)) & (face != -1)
        # deformed overlap (FiniteElementInlay._overlap): in contact the node's own flexibility times its
        # force, near the femur minus the gap left after deformation; beyond, a lower bound of the gap
        pen = jnp.where(f > 0, own, jnp.where(near, jnp.minimum(g - u, 0.0), g))
        tg = femur_normal - (femur_normal * normals[None]).sum(-1, keepdims=True) * normals[None]
        rate = jnp.sqrt((tg * tg).sum(-1) + 1e-300) * jnp.sqrt(areas)[None]
        safe = jnp.where(rate > 1e-12, rate, 1.0)
        frac = jnp.where(rate > 1e-12, jnp.clip(0.5 + pen / safe, 0.0, 1.0), (pen > 0).astype(pen.dtype))
        return f / areas[None], frac, slip, f[..., None] * b
