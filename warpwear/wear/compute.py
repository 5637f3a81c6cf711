"""Per-node wear and creep of one cycle, by the Warp kernels of kernels/wear.py.

Units: mm, MPa, cycles, minutes (creep time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .laws import CreepParams, WearParams, cycles_to_minutes, minutes_to_cycles
from .laws.creep import I as CREEP

__all__ = ["CycleWear", "cycle_wear", "creep_between", "creep_cycles_to_depth"]


@dataclass(frozen=True)
class CycleWear:
    """Wear of one cycle, per node of the articulating surface."""

    cross_shear: np.ndarray
    """Cross-shear ratio [-], (N,)."""
    principal_direction: np.ndarray
    """Principal molecular orientation (unit tangent), (N, 3); zero without sliding."""
    depth_per_cycle_mm: np.ndarray
    """Wear depth per cycle [mm], (N,)."""
    sliding_mm: np.ndarray
    """Sliding distance under load over the cycle [mm], (N,)."""
    mean_pressure_MPa: np.ndarray
    """Cycle-mean contact pressure [MPa], (N,) (the static load of the creep law)."""


def launch_per_node(kernel, shape: tuple, arguments, device) -> None:
    """Launch a kernel with a thread per node that loops over the K increments of its (K, N) arrays, split
    by node over the cores on the CPU (:func:`~warpwear.warp_runtime.launch_split`, the same bits; split
    where it has as much work, K x N, as a split launch of a thread per pair). ``arguments(cut)`` gives
    ``(inputs, outputs)`` with ``cut`` applied to every array indexed by the node, (K, N) or (N, ...)."""
    from ..warp_runtime import MIN_SPLIT_WORK, launch_split

    K, N = (int(n) for n in shape)

    def parts(r0, r1):
        def cut(a):
            return a[:, r0:r1] if a.ndim == 2 else a[r0:r1]

        return arguments(cut)

    launch_split(kernel, (N,), parts, device, min_work=max(1, MIN_SPLIT_WORK // max(K, 1)))


def cycle_wear(fields, inlay, wear: WearParams, device: str = "cpu") -> CycleWear:
    """Cross-shear, wear depth per cycle, sliding and mean pressure of every node from the per-node
    contact fields of one cycle (:class:`~warpwear.contact.model.ContactFields`)."""
    import warp as wp

    from ..kernels.wear import cross_shear

    wear_per_cycle, _ = wear.spec.kernels
    d = device

    def on_device(name: str, dtype):
        a = fields.device_array(name) if hasattr(fields, "device_array") else getattr(fields, name)
        if isinstance(a, wp.array) and str(a.device) == str(wp.get_device(d)):
            return a
        return wp.array(np.ascontiguousarray(np.asarray(a)), dtype=dtype, device=d)

    slip = on_device("slip_mm", wp.vec3d)
    p = on_device("pressure_MPa", wp.float64)
    frac = on_device("contact_fraction", wp.float64)
    N = p.shape[1]
    normals = wp.array(inlay.normals, dtype=wp.vec3d, device=d)
    cs = wp.empty(N, dtype=wp.float64, device=d)
    principal = wp.empty(N, dtype=wp.vec3d, device=d)
    wpar = wp.empty(N, dtype=wp.float64, device=d)
    wperp = wp.empty(N, dtype=wp.float64, device=d)
    launch_per_node(
        cross_shear,
        p.shape,
        lambda c: ([c(slip), c(p), c(normals)], [c(x) for x in (cs, principal, wpar, wperp)]),
        d,
    )
    depth = wp.empty(N, dtype=wp.float64, device=d)
    sliding = wp.empty(N, dtype=wp.float64, device=d)
    pmean = wp.empty(N, dtype=wp.float64, device=d)
    params = wp.array(wear.as_array(), dtype=wp.float64, device=d)
    launch_per_node(
        wear_per_cycle,
        p.shape,
        lambda c: ([c(slip), c(p), c(frac), c(cs), params], [c(depth), c(sliding), c(pmean)]),
        d,
    )
    return CycleWear(
        cross_shear=cs.numpy(),
        principal_direction=principal.numpy(),
        depth_per_cycle_mm=depth.numpy(),
        sliding_mm=sliding.numpy(),
        mean_pressure_MPa=pmean.numpy(),
    )


def creep_between(
    mean_pressure_MPa: np.ndarray,
    thickness_mm: np.ndarray,
    t0_min: float,
    t1_min: float,
    creep: CreepParams,
    poisson_ratio: float,
    device: str = "cpu",
) -> np.ndarray:
    """Creep depth [mm] added to every node from ``t0_min`` to ``t1_min`` under the cycle-mean pressure."""
    import warp as wp

    from .laws.creep import increment_kernel

    N = len(mean_pressure_MPa)
    out = wp.empty(N, dtype=wp.float64, device=device)
    wp.launch(
        increment_kernel(),
        dim=N,
        inputs=[
            wp.array(mean_pressure_MPa, dtype=wp.float64, device=device),
            wp.array(thickness_mm, dtype=wp.float64, device=device),
            wp.array(np.array([t0_min, t1_min]), dtype=wp.float64, device=device),
            wp.array(creep.as_array(poisson_ratio), dtype=wp.float64, device=device),
        ],
        outputs=[out],
        device=device,
    )
    return out.numpy()


def creep_cycles_to_depth(
    mean_pressure_MPa: np.ndarray,
    thickness_mm: np.ndarray,
    cycles: float,
    depth_mm: float,
    frequency_Hz: float,
    creep: CreepParams,
    poisson_ratio: float,
) -> float:
    """Cycles from ``cycles`` after which the deepest creep increment of any node reaches ``depth_mm``.

    The creep law is log-linear in time, so this is closed-form: the node with the largest
    ``sigma h / reference * retained`` sets it. ``inf`` when nothing creeps.
    """
    pars = creep.as_array(poisson_ratio)
    a, b = pars[CREEP.a], pars[CREEP.b]
    c = (
        pars[CREEP.stress_factor]
        * np.asarray(mean_pressure_MPa)
        * np.asarray(thickness_mm)
        / pars[CREEP.reference_stress_MPa]
        * pars[CREEP.retained_fraction]
    )
    cmax = float(c.max()) if len(c) else 0.0
    if cmax <= 0.0:
        return np.inf
    t0 = cycles_to_minutes(cycles, frequency_Hz)
    g0 = max(a + b * (np.log10(t0) - 4.0), 0.0) if t0 > 0 else 0.0
    g1 = g0 + depth_mm / cmax
    t1 = 10.0 ** ((g1 - a) / b + 4.0)
    return minutes_to_cycles(max(t1 - t0, 0.0), frequency_Hz)
