"""The differentiable cycle: JAX around the Warp contact and wear kernels.

``CycleProblem(config)`` turns a parameter pytree ``theta`` (:mod:`~warpwear.diff.parameters`: all leaves
JAX arrays, never Python floats) into the wear of one cycle, differentiably:

1. the waveforms (per-increment samples, then offset, scale and phase shift per channel) give the
   boundary conditions; the component position offsets move the inlay; the model parameters set the
   contact, wear and creep parameter arrays (:mod:`~warpwear.diff.parameters`);
2. the equilibrium of all increments and the contact fields at it (:mod:`~warpwear.diff.equilibrium`, a
   ``jax.custom_vjp``: the Warp Newton solver forward, the implicit adjoint of the cyclic equilibrium
   backward; :mod:`~warpwear.diff.fields`, the Warp field kernel in a ``jax.lax.scan``);
3. cross-shear (:mod:`~warpwear.diff.twins`: the sums over the cycle in JAX, the principal direction's
   sign pattern from the Warp cross-shear kernel, held fixed: the envelope of the maximum) and the wear
   density of the wear law (``jax_kernel`` of the kernel generated from the law), summed to the wear
   depth per cycle and the wear volume.

The wear after many cycles, through the wear steps, is :mod:`~warpwear.diff.wearloop`.

Units: mm, N, MPa, deg (at the interface), rad inside. Gradients are per unit of each parameter
(:meth:`CycleProblem.units`).
"""

from __future__ import annotations

import numpy as np

from ..config import Config
from ..contact.solver import free_dofs
from ..errors import ConfigError
from ..geometry.surface import displaced_geometry
from . import parameters, twins
from .equilibrium import Equilibrium
from .fields import CycleFields, default_block, kernels

__all__ = ["CycleProblem"]


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


class CycleProblem:
    """One configuration, made differentiable. See the module docstring."""

    def __init__(
        self,
        config: Config | None = None,
        *,
        implant=None,
        device: str | None = None,
        block: int | None = None,
        bc=None,
    ):
        """``bc`` (a :class:`~warpwear.waveforms.BoundaryConditions`) replaces the configuration's loading
        (for instance the same test driven in displacement control by a measured trajectory); ``block``:
        increments per launch of the field kernel (a divisor of the increments)."""
        from ..build import contact_model, setup

        jnp = _jax().numpy
        #: the configuration, implant and loading of the problem (:class:`~warpwear.build.Setup`)
        self.setup = setup(config, device=device, implant_=implant, bc=bc)
        self.config = self.setup.config
        self.device = self.setup.device
        self.implant = self.setup.implant
        self.bc0 = self.setup.bc
        self.contact = self.config.contact
        self.wear = self.config.wear
        self.creep = self.config.creep
        self.model = contact_model(self.implant, self.contact, self.device)
        self.free = np.array(free_dofs(self.bc0))
        self.K = self.bc0.increments
        self.N = self.implant.inlay.node_count
        self.dt = 1.0 / (self.bc0.frequency_Hz * self.K)
        #: increments per kernel launch in the scan over the increments (a divisor of K)
        self.block = block or default_block(self.K)
        if self.K % self.block:
            raise ValueError(f"block={self.block} must divide the {self.K} increments of the cycle")
        s = self.implant.inlay
        fields_args = (
            self.bc0,
            self.implant.femur,
            s.knee_side,
            self.contact,
            self.free,
            self.block,
            self.wear.spec,
        )
        if self.finite_element:
            from .fe_fields import FECycleFields

            self.fields = FECycleFields(*fields_args, self.model)
        else:
            self.fields = CycleFields(*fields_args)
        #: the equilibrium of the cycle (its warm start: :attr:`warm_start`)
        self.equilibrium = Equilibrium(self.model, self.fields, self.contact, self.config.solver, s)
        self._static = {
            "areas": jnp.asarray(s.areas),
            "thickness": jnp.asarray(s.thickness),
            "points": jnp.asarray(s.points),
            "normals": jnp.asarray(s.normals),
            "triangles": jnp.asarray(s.triangles),
        }
        self._cycle_jit = _jax().jit(self._cycle)  # traced once per pattern of None arguments

    # -- parameters ----------------------------------------------------------------------------------

    def default_parameters(self) -> dict:
        """The parameter pytree of the configuration as given (:func:`parameters.default_parameters`)."""
        return parameters.default_parameters(self.bc0, self.contact, self.wear)

    def units(self) -> dict:
        """The unit of every leaf of :meth:`default_parameters` (``samples.ap``: mm or N by the control mode)."""
        return parameters.leaf_units(self.bc0, self.wear)

    def channels(self, theta) -> dict:
        """Per-increment channel values after offset, scale and phase shift (:func:`parameters.channels`)."""
        return parameters.channels(theta, self.bc0)

    def inlay_nodes(self, theta):
        """Inlay node positions [mm] and normals moved by the position offsets."""
        return parameters.inlay_nodes(theta, self._static["points"], self._static["normals"])

    def contact_array(self, theta):
        """Contact kernel parameters (K [MPa], mu, slip [mm], onset [mm]) from the model parameters."""
        return parameters.contact_array(theta, self.contact, self.dt)

    def wear_array(self, theta):
        """The wear law's kernel parameter array from the model parameters."""
        return parameters.wear_array(theta, self.wear)

    @property
    def areas_mm2(self):
        """Nodal areas of the unworn inlay [mm^2], (N,): the volumes are reported on them."""
        return self._static["areas"]

    # -- warm starts -----------------------------------------------------------------------------------

    @property
    def warm_start(self) -> np.ndarray | None:
        """Start poses (K, 6) [mm, rad] of the next equilibrium solve (the last solution unless set)."""
        return self.equilibrium.warm_start

    @warm_start.setter
    def warm_start(self, poses) -> None:
        self.equilibrium.warm_start = poses

    def reset(self) -> None:
        """Forget warm starts and cached solutions (:meth:`Equilibrium.reset`)."""
        self.equilibrium.reset()

    @property
    def _last_poses(self):
        """Deprecated alias of :attr:`warm_start` (warpwear.diagnose reads and writes it)."""
        return self.warm_start

    @_last_poses.setter
    def _last_poses(self, poses) -> None:
        self.warm_start = poses

    # -- outputs ---------------------------------------------------------------------------------------

    def surface(self, theta, surface_depth=None):
        """Node positions, normals, nodal areas and thickness of the inlay moved by the position offsets
        and sunk by ``surface_depth`` (N,) along the moved normals, with normals and areas recomputed from
        the moved nodes (:func:`~warpwear.geometry.surface.displaced_geometry`, as
        :meth:`InlaySurface.displaced` does)."""
        jnp = _jax().numpy
        nodes, normals = self.inlay_nodes(theta)
        thickness = self._static["thickness"]
        if surface_depth is None:
            return nodes, normals, self._static["areas"], thickness
        return displaced_geometry(nodes, normals, thickness, self._static["triangles"], surface_depth, xp=jnp)

    def cycle(self, theta, *, surface_depth=None, branch=None, replay_step: int | None = None) -> dict:
        """Wear of one cycle: ``volume_mm3`` (per cycle), ``depth_mm`` (N,), ``cross_shear`` (N,),
        ``branch`` (K, N: the sign, +1 or -1, of each increment's frictional work along the node's
        principal molecular orientation), ``mean_pressure_MPa`` (N,), ``poses`` (K, 6), ``thickness_mm``
        (N,). Units: mm, N, MPa, deg.

        ``surface_depth`` (N,) sinks the surface (wear + creep so far) before the cycle.
        ``branch`` (K, N), when given (a ``branch`` returned by an earlier call), holds the sign pattern
        fixed instead of taking it from the global maximum of the directional work (Warp kernel). The two
        agree except where two directions of nearly equal work exchange the global maximum, where the
        cross-shear (as Kang et al. define it) jumps; the gradient is the same either way (the derivative
        along the branch). Finite-difference checks of the gradient hold the branch fixed with it.
        ``replay_step``: the index of the wear step of a replay this cycle is (its solution is kept for
        the backward pass, see :mod:`~warpwear.diff.equilibrium`).

        Compiled with ``jax.jit`` (once per problem; the first call traces and compiles, a few seconds);
        differentiate it with ``jax.grad`` / ``jax.value_and_grad`` like any JAX function."""
        tag = _jax().numpy.asarray(-1.0 if replay_step is None else replay_step, dtype=float)
        return self._cycle_jit(theta, surface_depth, branch, tag)

    def _cycle(self, theta, surface_depth, branch, tag) -> dict:
        jnp = _jax().numpy
        ch = self.channels(theta)
        geometry = self.surface(theta, surface_depth)
        inputs = (ch, geometry, self.contact_array(theta), theta["model"]["modulus_MPa"], tag)
        poses, p, frac, slip = self.equilibrium(inputs)
        normals = geometry[1]
        wv = twins.work_vectors(p, slip, normals)
        if branch is None:
            signs = twins.principal_signs(p, slip, normals, self.device, self.equilibrium.assumed_principal)
        else:
            signs = branch
        cs = twins.cross_shear(wv, signs)
        wk = kernels(self.K, self.N, self.block, self.wear.spec)["wear"]
        (dens,) = wk(p, jnp.roll(p, 1, axis=0), frac, jnp.roll(frac, 1, axis=0), slip, cs, self.wear_array(theta))
        depth = dens.sum(axis=0)
        # volumes on the original nodal areas, as the wear simulation reports them
        return {
            "volume_mm3": depth @ self._static["areas"],
            "depth_mm": depth,
            "cross_shear": cs,
            "branch": signs,
            "mean_pressure_MPa": p.mean(axis=0),
            "poses": poses,
            "thickness_mm": geometry[3],
        }

    @property
    def finite_element(self) -> bool:
        """Whether the inlay is the finite-element one (``[contact] model = "fe"``)."""
        return self.contact.model == "fe"

    def creep_increment(self, theta, mean_pressure, thickness, t0_min, t1_min):
        """Creep depth [mm] added between two times [min] (differentiable in the creep scale and the
        pressure): the Warp creep kernel of the creep law. The elastic foundation's only: the creep of the
        finite-element inlay (the von Mises field of the whole inlay) is not differentiated."""
        if self.finite_element:
            raise ConfigError(
                '[contact] model = "fe": the creep of the finite-element inlay is not differentiated, so the '
                "gradients through the wear steps (warpwear sensitivity's wear loop, warpwear diagnose) need "
                'model = "ef"; CycleProblem.cycle differentiates the wear of one cycle on either model'
            )
        jnp = _jax().numpy
        k = kernels(self.K, self.N, self.block, self.wear.spec)["creep"]
        pars = parameters.creep_array(theta, self.creep, self.contact.poisson_ratio)
        (out,) = k(mean_pressure, thickness, jnp.stack([jnp.asarray(t0_min), jnp.asarray(t1_min)]), pars)
        return out
