"""Applied loads and soft-tissue restraints as generalised forces on the femur, with their tangents.

The simulator loads the tibia (ISO 14243); warpwear holds the inlay fixed and moves the femur, so a load
``F`` applied to the tibia at a tibia-fixed point ``P`` does the virtual work of ``-F`` applied to the
femoral material point at ``P``: its generalised force is ``Q_j = -F . v_j(P)`` with ``v_j`` the velocity
of that point per unit ``q_j``. Couples enter through the angular velocities of the pose angles.

Everything is vectorised over the K increments and written against an array module ``xp`` (``numpy``
or ``jax.numpy``), so that the JAX cycle differentiates exactly the same expressions.

Units: N, N mm (moments), mm, rad inside; ISO torques are given in N m.
"""

from __future__ import annotations

import numpy as np

from ..frame import DOF_INDEX
from ..waveforms.base import smooth_ramp

__all__ = ["external_generalized_force", "restraint_generalized_force"]


def _angular_velocities(q, xp=np):
    """Angular velocity per unit rate of (psi, phi, theta) in the tibial frame, shape (K, 3, 3)."""
    cz, sz = xp.cos(q[:, 3]), xp.sin(q[:, 3])
    cx, sx = xp.cos(q[:, 4]), xp.sin(q[:, 4])
    z, o = xp.zeros_like(cz), xp.ones_like(cz)
    w_psi = xp.stack([z, z, o], -1)
    w_phi = xp.stack([cz, sz, z], -1)
    w_theta = xp.stack([-sz * cx, cz * cx, sx], -1)
    return xp.stack([w_psi, w_phi, w_theta], 1)


def external_generalized_force(
    q, axial_force_N, loads: dict, *, axial_point_xy=(0.0, 0.0), xp=np, jacobian: bool = True
):
    """Generalised force on the femur of the loads the machine applies to the tibia.

    Parameters
    ----------
    q:
        Poses (K, 6) [mm, rad].
    axial_force_N:
        Compressive axial force (K,) [N] along the tibial axis, acting on the line through
        ``axial_point_xy`` (tibial frame, mm; ISO 14243-1 offsets it medially).
    loads:
        Force-controlled loads on the tibia by degree of freedom: any of ``"ap"`` [N], ``"ml"`` [N],
        ``"ie"`` [N m], ``"vv"`` [N m], each (K,). The AP and ML forces act through the femoral origin.

    Returns
    -------
    Q (K, 6) and, if ``jacobian``, dQ/dq (K, 6, 6).
    """
    q = xp.asarray(q)
    K = q.shape[0]
    F = xp.asarray(axial_force_N)
    rx = axial_point_xy[0] - q[:, 0]
    ry = axial_point_xy[1] - q[:, 1]
    cz, sz = xp.cos(q[:, 3]), xp.sin(q[:, 3])
    cx, sx = xp.cos(q[:, 4]), xp.sin(q[:, 4])
    zero = xp.zeros(K)
    # force -F e_z on the femoral point at the load line: Q_j = -F (v_j)_z, with (w x r)_z = w_x r_y - w_y r_x
    q_phi = -F * (cz * ry - sz * rx)
    q_theta = F * cx * (sz * ry + cz * rx)
    cols = [zero, zero, -F, zero, q_phi, q_theta]
    ap = loads.get("ap")
    ml = loads.get("ml")
    ie = loads.get("ie")
    vv = loads.get("vv")
    if ap is not None:
        cols[0] = cols[0] - xp.asarray(ap)
    if ml is not None:
        cols[1] = cols[1] - xp.asarray(ml)
    if ie is not None or vv is not None:
        w = _angular_velocities(q, xp)
        couple = xp.zeros((K, 3))
        if ie is not None:
            couple = couple + xp.stack([zero, zero, -1e3 * xp.asarray(ie)], -1)
        if vv is not None:
            couple = couple + xp.stack([-1e3 * xp.asarray(vv), zero, zero], -1)
        for a in range(3):
            cols[3 + a] = cols[3 + a] + xp.sum(couple * w[:, a], -1)
    Q = xp.stack(cols, -1)
    if not jacobian:
        return Q
    # tangent, entry by entry (all others are zero): axial-force line, then the couples
    # (w_phi = (cz, sz, 0), w_theta = (-sz cx, cz cx, sx))
    t_ie = -1e3 * xp.asarray(ie) if ie is not None else zero
    t_vv = -1e3 * xp.asarray(vv) if vv is not None else zero
    entries = {
        (4, 0): -F * sz,
        (4, 1): F * cz,
        (4, 3): F * (sz * ry + cz * rx) - t_vv * sz,
        (5, 0): -F * cx * cz,
        (5, 1): -F * cx * sz,
        (5, 3): F * cx * (cz * ry - sz * rx) - t_vv * cz * cx,
        (5, 4): -F * sx * (sz * ry + cz * rx) + t_vv * sz * sx + t_ie * cx,
    }
    J = xp.stack([entries.get((i, j), zero) for i in range(6) for j in range(6)], -1)
    return Q, J.reshape(K, 6, 6)


def restraint_generalized_force(q, restraints, modes: dict, *, xp=np, jacobian: bool = True):
    """ISO 14243-1 soft-tissue restraint of force-controlled AP and IE, as generalised force on the femur.

    The restraint resists the tibial displacement ``u = -t_x`` beyond ``+-ap_dead_zone_mm`` with
    ``ap_stiffness_anterior_N_per_mm`` (``u > 0``) and ``ap_stiffness_posterior_N_per_mm`` (``u < 0``),
    and the tibial rotation ``-psi`` beyond ``+-ie_dead_zone_deg`` with ``ie_stiffness_Nm_per_deg``; the
    dead-zone edges are rounded over ``smoothing_mm`` / ``smoothing_deg`` so that Newton's method sees a
    continuous tangent: the law of :meth:`Restraints.ap_force_N` and :meth:`Restraints.ie_torque_Nm`.
    Returns Q (K, 6) and dQ/dq (K, 6, 6) (diagonal).
    """
    q = xp.asarray(q)
    K = q.shape[0]
    cols = [xp.zeros(K) for _ in range(6)]
    diag = [xp.zeros(K) for _ in range(6)]
    if modes.get("ap") == "force":
        r = restraints
        u = -q[:, DOF_INDEX["ap"]]
        ra, sa = smooth_ramp(u - r.ap_dead_zone_mm, r.smoothing_mm, xp)
        rp, sp = smooth_ramp(-u - r.ap_dead_zone_mm, r.smoothing_mm, xp)
        force_on_tibia = -r.ap_stiffness_anterior_N_per_mm * ra + r.ap_stiffness_posterior_N_per_mm * rp
        dforce_du = -r.ap_stiffness_anterior_N_per_mm * sa - r.ap_stiffness_posterior_N_per_mm * sp
        cols[0] = -force_on_tibia
        diag[0] = dforce_du  # dQ/dt_x = -dF/du * du/dt_x = dF/du
    if modes.get("ie") == "force":
        r = restraints
        deg = 180.0 / np.pi
        phi_deg = -q[:, DOF_INDEX["ie"]] * deg
        ra, sa = smooth_ramp(phi_deg - r.ie_dead_zone_deg, r.smoothing_deg, xp)
        rp, sp = smooth_ramp(-phi_deg - r.ie_dead_zone_deg, r.smoothing_deg, xp)
        torque_on_tibia = r.ie_stiffness_Nm_per_deg * (rp - ra)  # N m
        dtorque = -r.ie_stiffness_Nm_per_deg * (sa + sp)  # N m / deg
        cols[3] = -1e3 * torque_on_tibia
        diag[3] = 1e3 * dtorque * deg  # dQ/dpsi = -1e3 dT/dphi_deg * dphi_deg/dpsi
    Q = xp.stack(cols, -1)
    if not jacobian:
        return Q
    J = xp.stack(diag, -1)[:, :, None] * xp.eye(6)[None]
    return Q, J
