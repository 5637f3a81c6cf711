"""The equilibrium of the cycle as a JAX function, differentiated implicitly (never unrolled).

Forward, the Warp Newton solver of :mod:`warpwear.contact.solver` runs through ``jax.pure_callback``
(warm-started from the last solution, :attr:`Equilibrium.warm_start`), then the contact fields at the
solution in JAX (:class:`~warpwear.diff.fields.CycleFields`). Backward, the implicit-function theorem on
the coupled equilibrium ``R(q*, theta) = 0`` of the cycle (friction couples each increment to the
previous one): ``J^T lambda = g`` is solved by a backward recurrence over the increments
(:func:`cyclic_adjoint`) with the exact tangent blocks of the Warp Newton kernel at the solution, then
``theta_bar = -lambda^T dR/dtheta`` by the VJP of the residual (the same field kernels, the Warp adjoint).
The tangent is evaluated again at the solution in the backward pass: the solver's last evaluation is one
Newton correction short of its solution (``contact.newton._final_correction`` moves the poses without
evaluating again), and on the conforming joint the blocks change by up to 0.3 % (D) and 2 % (L) over that
correction, which put the IE-torque and flexion-offset gradients 3.6 and 4.5 % off.

Warm starts are public: :attr:`Equilibrium.warm_start` (read and set) and :meth:`Equilibrium.reset`.
Solutions of the steps of a wear-step replay are kept by step (``tag``), so that rematerialising a step
in the backward pass (``jax.checkpoint``) finds the solution of its forward pass instead of solving again,
and the adjoint through the wear steps can hand in the Warp wear run's solutions
(:meth:`Equilibrium.assume`).

Units: mm, N, MPa; poses in mm and rad, moments in N mm.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import threading

import numpy as np

from ..contact.solver import residual as solver_residual
from ..contact.solver import solve_cycle
from ..errors import ContactError, ConvergenceError

__all__ = ["Equilibrium", "cyclic_adjoint"]


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def _digest(*arrays) -> bytes:
    """A digest of the bytes of host arrays (the key of the callbacks' caches)."""
    h = hashlib.sha1()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.digest()


def _same_inputs(kept, flat) -> bool:
    """Whether a kept solution was solved for these inputs: ``None`` (assumed), or the same inputs to
    rounding (the rematerialised step of a replay recomputes them in another compiled program)."""
    if kept is None:
        return True
    return kept.shape == flat.shape and bool(np.all(np.abs(kept - flat) <= 1e-12 * (1.0 + np.abs(flat))))


def _serialised(method):
    """One callback on the contact model at a time: XLA may run independent callbacks (the solve or foot
    points of one step, the tangent of another) on several threads, and each sets the model's inlay and
    parameters before it evaluates."""

    @functools.wraps(method)
    def locked(self, *args):
        with self._lock:
            return method(self, *args)

    return locked


def _host(*arrays):
    # callbacks receive JAX arrays: work on NumPy copies only (indexing a JAX array here would dispatch
    # a JAX operation from inside the callback, which deadlocks)
    return [np.asarray(a, dtype=float) for a in arrays]


class Equilibrium:
    """``equilibrium(inputs) -> (poses, pressure, fraction, slip)`` at the solution of the cycle, with the
    implicit-function adjoint. ``inputs = (channels, geometry, contact_array, modulus_MPa, tag)``; the field
    kernel runs once forward (its linearisation is kept) and twice backward: for the cotangents of the
    outputs, then for ``-lambda`` on the residual."""

    def __init__(self, model, cycle_fields, contact, solver, inlay):
        self.model = model
        self.fields = cycle_fields
        self.contact = contact
        self.solver = solver
        self.inlay = inlay
        self._warm: np.ndarray | None = None
        self._replay: dict[int, tuple] = {}  # tag -> (the inputs, or None: assumed; poses)
        self._foot_cache: tuple | None = None  # (digest of the inputs, foot faces and coordinates)
        self._assumed_foot: tuple | None = None  # the foot points of the next request (assume)
        self._assumed_principal: np.ndarray | None = None  # the cross-shear orientation (assume)
        self._tangent_cache: tuple | None = None  # (digest of the inputs, tangent blocks at the solution)
        self._lock = threading.RLock()
        self._function = self._make()

    def __call__(self, inputs):
        return self._function(inputs)

    # -- warm starts -----------------------------------------------------------------------------------

    @property
    def warm_start(self) -> np.ndarray | None:
        """Start poses (K, 6) [mm, rad] of the next solve: the last solution, or what was set here; ``None``:
        a cold start (the contact model's caches stay: :meth:`reset` forgets those too)."""
        return self._warm

    @warm_start.setter
    def warm_start(self, poses) -> None:
        self._warm = None if poses is None else np.array(poses, dtype=float)

    def reset(self) -> None:
        """Forget the warm start, the kept solutions and the caches (and the contact model's): what follows
        does not depend on what was solved before."""
        self._warm = None
        self._replay.clear()
        self._foot_cache = self._tangent_cache = self._assumed_foot = self._assumed_principal = None
        self.model.reset()

    def forget_replay(self) -> None:
        """Forget the solutions kept by wear step (a new replay starts)."""
        self._replay.clear()
        self._assumed_foot = self._assumed_principal = None

    def assume(self, tag: int, poses, foot_points=None, principal=None) -> None:
        """Take ``poses`` (K, 6) [mm, rad] as the solution of the next solve tagged ``tag``, without solving:
        the solution of the same cycle found by the Warp wear run (the adjoint through its steps). Its
        tangent is evaluated at these poses in the backward pass (one evaluation, no solve).
        ``foot_points``: the field kernel's foot points (face, bary) at these poses on the surface of that
        solve, as the run computed them: the next foot-point request takes them instead of computing them.
        ``principal`` (N, 3): the principal molecular orientation of every node that the run's cross-shear
        kernel found for this cycle (:attr:`~warpwear.wear.compute.CycleWear.principal_direction`): the
        cross-shear's sign pattern is taken along it (:meth:`assumed_principal`) until the next ``assume``,
        instead of launching that kernel again on the same fields."""
        self._replay[int(tag)] = (None, np.array(poses, dtype=float))
        self._assumed_foot = foot_points
        self._assumed_principal = None if principal is None else np.asarray(principal, dtype=float)

    def assumed_principal(self) -> np.ndarray | None:
        """The principal orientation (N, 3) of the cycle assumed last (:meth:`assume`), or ``None``."""
        return self._assumed_principal

    # -- the Warp side, through callbacks --------------------------------------------------------------

    def _host_bc(self, flexion, axial, ap, ie, axial_ml):
        bc = self.fields.bc
        targets = dict(bc.targets)
        targets["ap"], targets["ie"] = np.asarray(ap, float), np.asarray(ie, float)
        return dataclasses.replace(
            bc,
            flexion_deg=np.asarray(flexion, float),
            axial_force_N=np.asarray(axial, float),
            targets=targets,
            axial_force_ml_offset_mm=float(np.asarray(axial_ml)),
        )

    def _host_setup(self, nodes, normals, areas, thickness, cparams, modulus):
        surf = dataclasses.replace(self.inlay, points=nodes, normals=normals, areas=areas, thickness=thickness)
        self.model.set_inlay(surf)
        params = dataclasses.replace(
            self.contact, elastic_modulus_MPa=float(modulus), friction_coefficient=float(cparams[1])
        )
        self.model.set_params(params)

    @_serialised
    def _host_solve(self, *args):
        *args, tag = _host(*args)
        flexion, axial, ap, ie, axial_ml, nodes, normals, areas, thickness, cparams, modulus = args
        flat = np.concatenate([a.ravel() for a in args])
        kept = self._replay.get(int(tag)) if tag >= 0 else None
        if kept is not None and _same_inputs(kept[0], flat):  # assumed (once), or solved for these inputs
            poses = kept[1]
        else:
            self._host_setup(nodes, normals, areas, thickness, cparams, modulus)
            poses = self._robust_solve(self._host_bc(flexion, axial, ap, ie, axial_ml)).poses
        if tag >= 0:
            self._replay[int(tag)] = (flat, poses.copy())
        self._warm = poses.copy()
        return poses

    def _robust_solve(self, bc):
        """The cycle's equilibrium, from the warm start; where that fails (a poor start for other
        parameters or another surface, or cached foot points that mislead the face walk), again with the
        caches cleared, then from the cold start, then with steps a quarter as long and, as the last
        fallback, five times the tolerances (an increment that stalls just above them on a coarse, faceted
        femur). Used by the many parameter sets of the fits of warpwear diagnose."""
        sp = self.solver
        short = dataclasses.replace(
            sp,
            max_iterations=2 * sp.max_iterations,
            max_step_mm=sp.max_step_mm / 4,
            max_step_deg=sp.max_step_deg / 4,
        )
        relaxed = dataclasses.replace(short, tol_force_N=5 * sp.tol_force_N, tol_moment_Nmm=5 * sp.tol_moment_Nmm)
        warm = self._warm
        attempts = [
            (sp, warm, False),
            (sp, warm, True),
            (sp, None, True),
            (short, warm, True),
            (relaxed, warm, True),
            (relaxed, None, True),
        ]
        if warm is None:  # a cold start: the warm variants are the same solve
            attempts = [(sp, None, False), (short, None, True), (relaxed, None, True)]
        error = None
        for params, start, reset in attempts:
            if reset:
                self.model.reset()
            try:
                return solve_cycle(self.model, bc, params, initial=start)
            except (ConvergenceError, ContactError) as err:
                error = error or err
        raise error

    @_serialised
    def _host_jacobian(self, poses, *args):
        poses, *args = _host(poses, *args)
        args = args[:-1]  # the tag does not enter the tangent
        # evaluated at the solution itself, never taken from the solve: its last evaluation precedes the
        # solver's final Newton correction (module docstring); kept for a second adjoint of the same cycle
        key = _digest(poses[:, self.fields.free], *args)
        if self._tangent_cache is not None and self._tangent_cache[0] == key:
            D, L = self._tangent_cache[1]
        else:
            flexion, axial, ap, ie, axial_ml, nodes, normals, areas, thickness, cparams, modulus = args
            self._host_setup(nodes, normals, areas, thickness, cparams, modulus)
            bc = self._host_bc(flexion, axial, ap, ie, axial_ml)
            _, D, L, _ = solver_residual(self.model, bc, poses, np.roll(poses, 1, axis=0))
            self._tangent_cache = (key, (np.array(D), np.array(L)))  # copies: the model reuses its buffers
        fi = self.fields.free
        return D[:, fi][:, :, fi], L[:, fi][:, :, fi]

    @_serialised
    def _host_foot(self, poses, nodes, normals, areas, thickness):
        # the forward pass and the adjoint ask for the foot points of the same poses: keep the last answer
        key = _digest(poses, nodes, normals, areas, thickness)
        if self._foot_cache is not None and self._foot_cache[0] == key:
            return self._foot_cache[1]
        assumed, self._assumed_foot = self._assumed_foot, None
        if assumed is not None and assumed[0].shape == np.shape(poses)[:1] + np.shape(nodes)[:1]:
            self._foot_cache = (key, assumed)  # those of the assumed solution (assume)
            return assumed
        poses, nodes, normals, areas, thickness = _host(poses, nodes, normals, areas, thickness)
        surf = dataclasses.replace(self.inlay, points=nodes, normals=normals, areas=areas, thickness=thickness)
        self.model.set_inlay(surf)
        # pairs beyond any contact FAR_FIELD (the field kernel takes their sliding only), pairs that carry no
        # load over the interval before their increment left out (kernels/contact_newton.py::leave_out_far)
        out = self.model.field_foot_points(poses)
        self._foot_cache = (key, out)
        return out

    def foot_points(self, poses, geometry):
        """Foot faces and barycentric coordinates at the poses (no gradient: held constant)."""
        jax = _jax()
        jnp = jax.numpy
        K, N = poses.shape[0], geometry[0].shape[0]
        shapes = (jax.ShapeDtypeStruct((K, N), jnp.int32), jax.ShapeDtypeStruct((K, N, 3), jnp.float64))
        sg = jax.lax.stop_gradient
        return jax.pure_callback(self._host_foot, shapes, sg(poses), *[sg(a) for a in geometry])

    # -- the custom VJP --------------------------------------------------------------------------------

    def _make(self):
        jax = _jax()
        jnp = jax.numpy
        eq = self
        cf = self.fields

        def host_args(inputs):
            ch, geometry, cparams, modulus, tag = inputs
            channels = (ch["flexion_deg"], ch["axial_force_N"], ch["ap"], ch["ie"], ch["axial_ml_mm"])
            return (*channels, *geometry, cparams, modulus, tag)

        def solve(inputs):
            sg = jax.lax.stop_gradient
            shape = jax.ShapeDtypeStruct((cf.K, 6), jnp.float64)
            poses = jax.pure_callback(eq._host_solve, shape, *[sg(a) for a in host_args(inputs)])
            free_values = poses[:, cf.free]
            moved = cf.prescribed(sg(inputs[0])).at[:, cf.free].set(free_values)
            face, bary = eq.foot_points(moved, inputs[1])
            return free_values, face, bary

        @jax.custom_vjp
        def equilibrium(inputs):
            free_values, face, bary = solve(inputs)
            return cf.solved(free_values, inputs, face, bary)[0]

        def fwd(inputs):
            free_values, face, bary = solve(inputs)
            solved = lambda fv, inp: cf.solved(fv, inp, face, bary)  # noqa: E731
            if cf.solves_on_host:  # keep the linearisation: tracing it again would solve again
                (outs, R), vjp = jax.vjp(solved, free_values, inputs)
                return outs, (inputs, free_values, face, bary, outs[0], (vjp, R))
            outs = solved(free_values, inputs)[0]
            return outs, (inputs, free_values, face, bary, outs[0], None)

        def bwd(res, cot):
            inputs, free_values, face, bary, poses, kept = res
            nf = len(cf.free)
            shapes = (jax.ShapeDtypeStruct((cf.K, nf, nf), jnp.float64),) * 2
            D, L = jax.pure_callback(eq._host_jacobian, shapes, poses, *host_args(inputs))

            def vjp_of(part, g):
                # the VJP of the outputs (0) or of the residual (1) alone, so that the cotangent of the other
                # is a symbolic zero, never a zero array sent through the field kernel's adjoint; its forward
                # pass is dead code (the field kernel's blocks are checkpoints, their adjoints need the inputs)
                if kept is not None:  # the forward pass's linearisation, the other cotangent zero
                    vjp, R = kept
                    zero = jax.tree_util.tree_map(jnp.zeros_like, (cot, R)[1 - part])
                    return vjp((g, zero) if part == 0 else (zero, g))
                f = lambda fv, inp: cf.solved(fv, inp, face, bary)[part]  # noqa: E731
                return jax.vjp(f, free_values, inputs)[1](g)

            # explicit dependence of the outputs, and their cotangent on the free components
            g_free, g_explicit = vjp_of(0, cot)
            lam = cyclic_adjoint(D, L, g_free)
            # implicit dependence through the equilibrium: -lambda^T dR/dtheta
            _, g_implicit = vjp_of(1, -lam)
            return (jax.tree_util.tree_map(jnp.add, g_explicit, g_implicit),)

        equilibrium.defvjp(fwd, bwd)
        return equilibrium


def cyclic_adjoint(D, L, g):
    """Solve ``J^T lam = g`` for the cyclic block-bidiagonal ``J`` (diagonal blocks D_k, L_k coupling
    increment k to k-1, L_0 to K-1) by a backward affine recurrence over the increments (lax.scan):
    ``D_k^T lam_k + L_{k+1}^T lam_{k+1} = g_k``."""
    jax = _jax()
    jnp = jax.numpy
    Dt = jnp.swapaxes(D, 1, 2)
    Lnext_t = jnp.swapaxes(jnp.roll(L, -1, axis=0), 1, 2)  # L_{k+1}^T
    a = jnp.linalg.solve(Dt, g[..., None])[..., 0]
    M = -jnp.linalg.solve(Dt, Lnext_t)
    n = g.shape[1]

    # lam_k = a_k + M_k lam_{k+1}; compose from K-1 down: lam_k = A_k + B_k lam_K with lam_K = lam_0
    def step(carry, xs):
        A_next, B_next = carry
        a_k, M_k = xs
        A_k = a_k + M_k @ A_next
        B_k = M_k @ B_next
        return (A_k, B_k), (A_k, B_k)

    init = (jnp.zeros(n), jnp.eye(n))
    _, (A, B) = jax.lax.scan(step, init, (a, M), reverse=True)
    lam0 = jnp.linalg.solve(jnp.eye(n) - B[0], A[0])
    return A + jnp.einsum("kij,j->ki", B, lam0)
