"""JAX twins of Warp kernels: the pieces of the wear of a cycle that JAX differentiates itself.

Each twin is pinned by a test (``tests/test_diff_twins.py``) to the code it mirrors, at a stated
tolerance:

* :func:`tangent_basis`: ``kernels/wear.py::tangent_basis`` (1e-15);
* :func:`cross_shear`: the cross-shear ratio of ``kernels/wear.py::cross_shear`` at the kernel's
  principal orientation (1e-12); the sign pattern of that orientation comes from the kernel itself
  (:func:`principal_signs`), held fixed: the envelope of the maximum;
* the surface displacement is no twin: :func:`warpwear.geometry.surface.displaced_geometry` is one
  function for NumPy and JAX (the test holds the JAX call to :meth:`InlaySurface.displaced`, 1e-12);
* the creep increment is the Warp creep kernel through ``jax_kernel`` (the test holds it to the creep
  law's NumPy twin, 1e-12).

Units: mm, MPa; cross-shear dimensionless.
"""

from __future__ import annotations

import numpy as np

__all__ = ["tangent_basis", "work_vectors", "principal_signs", "cross_shear"]


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def tangent_basis(n, xp=None):
    """(t1, t2), the unit tangents of ``kernels/wear.py::tangent_basis`` for unit normals ``n`` (N, 3)."""
    xp = xp or _jax().numpy
    a = xp.where(xp.abs(n[:, :1]) > 0.8, xp.array([[0.0, 1.0, 0.0]]), xp.array([[1.0, 0.0, 0.0]]))
    t1 = xp.cross(n, a)
    t1 = t1 / xp.linalg.norm(t1, axis=1, keepdims=True)
    return t1, xp.cross(n, t1)


def _along(v, d):
    """Components of the vectors ``v`` (..., N, m) along the per-node directions ``d`` (N, m)."""
    # summed component by component rather than reduced over the last axis: XLA's CPU backend hands a
    # reduction over an axis of 2 or 3 to YNNPACK, 10-20 ms for each (K, N) array of a wear step's VJP
    # (its elementwise fusion takes a fraction of that); the result differs only by the rounding of the sum
    out = v[..., 0] * d[:, 0]
    for j in range(1, v.shape[-1]):
        out = out + v[..., j] * d[:, j]
    return out


def work_vectors(p, slip, normals):
    """Frictional-work vectors ``w_k = p_k u_k`` of every increment in the tangent basis of each node, (K,
    N, 2), with the interval pressure the mean of both ends (trapezoid rule; the factor mu A cancels)."""
    jnp = _jax().numpy
    w = 0.5 * (p + jnp.roll(p, 1, axis=0))
    t1, t2 = tangent_basis(normals, jnp)
    # products summed component by component (_along) rather than einsum: XLA's CPU backend lowers
    # "kni,ni->kn" to a batched dot over the nodes, with two transposes of the (K, N, 3) array (about 0.2 s
    # a wear step)
    return jnp.stack([w * _along(slip, t1), w * _along(slip, t2)], -1)


def principal_signs(p, slip, normals, device: str, assumed=None):
    """The sign (+1 / -1, (K, N)) of each increment's work along the principal molecular orientation that
    the Warp cross-shear kernel finds (its global maximum), held constant (no gradient). ``assumed()``,
    called when the program runs: that orientation (N, 3) where the Warp wear run already found it for
    these fields (the adjoint through its steps), or ``None`` (the kernel is launched)."""
    jax = _jax()
    jnp = jax.numpy
    sg = jax.lax.stop_gradient
    N = p.shape[1]

    def host(p, slip, normals):
        import warp as wp

        known = None if assumed is None else assumed()
        if known is not None and known.shape == (N, 3):
            return known

        from ..kernels.wear import cross_shear as kernel
        from ..wear.compute import launch_per_node

        outs = [wp.empty(N, dtype=t, device=device) for t in (wp.float64, wp.vec3d, wp.float64, wp.float64)]
        ins = [
            wp.array(np.asarray(slip), dtype=wp.vec3d, device=device),
            wp.array(np.asarray(p), dtype=wp.float64, device=device),
            wp.array(np.asarray(normals), dtype=wp.vec3d, device=device),
        ]
        launch_per_node(kernel, np.shape(p), lambda c: ([c(a) for a in ins], [c(o) for o in outs]), device)
        return outs[1].numpy()

    p, slip, normals = sg(p), sg(slip), sg(normals)
    e3 = jax.pure_callback(host, jax.ShapeDtypeStruct((N, 3), jnp.float64), p, slip, normals)
    t1, t2 = tangent_basis(normals, jnp)
    e_star = jnp.stack([_along(e3, t1), _along(e3, t2)], -1)
    return sg(jnp.where(_along(work_vectors(p, slip, normals), e_star) >= 0, 1.0, -1.0))


def cross_shear(wv, signs):
    """Cross-shear ratio per node, ``W_perp / (W_par + W_perp)``, from the work vectors ``wv`` (K, N, 2) and
    the sign pattern (K, N) of the principal orientation: ``W_par = |sum_k s_k w_k|`` (the maximum of the
    directional work), ``W_perp = sum_k |w_k . e_perp|``. 0 for a node that does not slide."""
    jnp = _jax().numpy
    A = (signs[..., None] * wv).sum(axis=0)
    # |A| = W_par at the maximum; nodes without sliding have A = 0 (CS = 0): keep their gradients finite
    sq = jnp.sum(A * A, axis=1)
    moving = sq > 1e-300
    norm = jnp.where(moving, jnp.sqrt(jnp.where(moving, sq, 1.0)), 0.0)
    e = A / jnp.where(moving, norm, 1.0)[:, None]
    perp = jnp.stack([-e[:, 1], e[:, 0]], -1)
    w_perp = jnp.abs(_along(wv, perp)).sum(axis=0)
    total = norm + w_perp
    return jnp.where(moving, w_perp / jnp.where(moving, total, 1.0), 0.0)
