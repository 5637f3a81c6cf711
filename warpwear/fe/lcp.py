"""The normal contact problem of one increment on a compliant inlay, with the onset of contact rounded.

Given the rigid penetration ``g`` [mm] of the nodes near the femur (the overlap of the undeformed
surfaces) and the surface flexibility ``S`` [mm/N] (normal displacement into the inlay per unit normal
force at a node), frictionless unilateral contact asks for nodal normal forces ``f`` [N] with::

    f >= 0,   g - S f <= 0,   f_j (g - S f)_j = 0

(``S`` symmetric positive definite: a unique solution, that of the quadratic programme
``min 1/2 f^T S f - g^T f`` over ``f >= 0``). That solution is continuous in ``g`` but only piecewise
smooth: a node entering or leaving contact is a kink of the contact resultant, and on a coarse patch of a
few nodes (a lightly loaded condyle in swing) Newton's method on the equilibrium cycles between two
active sets. As the elastic foundation rounds its onset of contact (``contact_onset_mm``), every node gets
a stiff interface whose onset is rounded::

    f_j = k_j rho(x_j),   x = g - S f,   rho(x) = 0 (x <= 0), x^2 / (2 delta) (x < delta), x - delta / 2

with ``k_j = 1 / (eps S_jj)`` (the interface adds ``eps`` = 0.1 % to a node's own flexibility, so the
contact pressures move by less than that) and ``delta = onset / (1 + 1 / (2 eps))``, which turns a node's
force on over a rigid penetration of about ``onset``. The forces are then C1 in ``g``, zero away from
the contact, and ``df_A/dg_A = (D_A^-1 + S_AA)^-1`` on the nodes in contact ``A`` with
``D = k rho'(x)``. The system is solved by Newton's method (its Jacobian ``I + D S`` is continuous), in
the symmetric form above, warm-started from the previous solution of the increment: full steps, as
in a semismooth Newton method (Hintermueller, Ito & Kunisch, SIAM J Optim 13, 2002), halved should the
active set keep changing.

:func:`solve_banded` solves the same problem on the nodes whose rigid penetration exceeds ``-band``
and checks the others (each must stay clear: ``g <= S f``), solving again on all of them where one does
not: the same solution, while the solve on a near set five to ten times larger than the contact spent most
of its time on deflections of nodes far from it.

Units: mm, N.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve

__all__ = ["ContactSolution", "solve_contact", "solve_banded", "INTERFACE_FRACTION"]

#: Flexibility of the contact interface as a fraction of a node's own flexibility (see the docstring).
INTERFACE_FRACTION = 1e-3

#: Largest band of nodes whose flexibility :func:`solve_banded` gathers into one block (16 MB).
_LOCAL_BLOCK = 1400


@dataclass
class ContactSolution:
    """Solution of one increment's contact problem on the nodes near the femur."""

    force_N: np.ndarray
    """Nodal normal forces [N], (n,), zero away from the contact."""
    active: np.ndarray
    """Nodes in contact (f > 0), bool (n,)."""
    deflection_mm: np.ndarray
    """Normal displacement into the inlay ``S f`` [mm], (n,)."""
    solve_tangent: Callable[[np.ndarray], np.ndarray] | None
    """``x -> (D_A^-1 + S_AA)^-1 x`` on the nodes in contact ``A`` (``df_A/dg_A`` for the tangent; ``x``
    (|A|,) or (|A|, m)), None without contact or where not asked for."""
    iterations: int


def _ramp(x: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """``rho(x)`` and ``rho'(x)`` of the rounded onset (module docstring)."""
    xc = np.clip(x, 0.0, delta)
    rho = np.where(x >= delta, x - 0.5 * delta, 0.5 * xc * xc / delta)
    return rho, xc / delta


def _warm_linearisation(f, x, k, r, drho, delta):
    """The residual and slope the first Newton step from a previous solution ``f`` takes: a node that
    carried force keeps the linear law ``f / k = x - delta / 2`` of a node fully in contact, wherever its
    gap ``x`` [mm] now lies. Semismooth Newton would drop every node whose gap opened, however slightly
    (``rho' = 0`` there): a femur lifted by a thousandth of a millimetre (one Newton iteration of the
    cycle) opens the gaps of the whole patch, and the first step threw the warm start away, to take the
    iterations of a cold start. The step is Newton's on the linear law over the previous contact (the
    primal-dual active-set start of Hintermueller, Ito & Kunisch, SIAM J Optim 13, 2002); the later steps
    are the semismooth Newton steps of the rounded law, so the solution is the same."""
    held = (f > 0) & (x < delta)
    if not held.any():
        return r, drho
    r = np.where(held, f / k - (x - 0.5 * delta), r)
    return r, np.where(held, 1.0, drho)


def _operators(flexibility, n: int):
    """``times(rows, cols, v) = S[rows][:, cols] @ v`` (``rows`` None: every node), ``gather(rows, cols) =
    S[rows][:, cols]`` and ``shifted(A, d) = S_AA + diag(d)``, a new array (F-contiguous or the transpose
    of one: it is symmetric) that LAPACK may factorise in place, from a gather ``flexibility(rows, cols)``
    or from the dense (n, n) matrix itself, where a product is one matrix-vector product with ``v``
    scattered into a zero vector rather than a gather of columns."""
    if isinstance(flexibility, np.ndarray):
        S = flexibility

        def times(rows, cols, v):
            z = np.zeros(n)
            z[cols] = v
            out = S @ z
            return out if rows is None else out[rows]

        def gather(rows, cols):  # whole rows, then columns: 2-3x faster than S[np.ix_(rows, cols)]
            return S.take(rows, axis=0).take(cols, axis=1)

        def shifted(A, d):
            M = gather(A, A)  # a copy, shifted in place
            M[np.diag_indices(len(A))] += d
            return M

        return times, gather, shifted
    every = np.arange(n)

    def times(rows, cols, v):
        return flexibility(every if rows is None else rows, cols) @ v

    def shifted(A, d):  # the caller's block may be a view of its matrix: copied before the shift
        M = np.array(flexibility(A, A), order="F")
        M[np.diag_indices(len(A))] += d
        return M

    return times, flexibility, shifted


def _factor(M: np.ndarray):
    """The lower Cholesky factor of the symmetric ``M`` (``cho_factor``'s), computed in ``M``'s memory:
    a C-contiguous ``M`` is handed over as its transpose, the same matrix in the order LAPACK takes without
    a copy (the factor is the one of a copy, to the bit)."""
    return cho_factor(M.T if M.flags.c_contiguous else M, lower=True, overwrite_a=True, check_finite=False)


class _Factorised:
    """Solves with ``M_A = S_AA + diag(d_A)`` for active sets ``A`` near the one factorised, ``A0``.

    A Newton step of the contact problem changes its active set by a few nodes at the edge of the contact
    (and the slopes of the few on the rounded onset); a new Cholesky factorisation costs ``|A|^3 / 3``, a
    solve with the kept one ``2 |A0|^2`` per right-hand side. With ``C`` the nodes of ``A`` whose row of
    ``M`` is unchanged, ``R = A0 - C`` and ``N = A - C``: ``M_CC^-1`` from the factor of ``M_A0`` with
    the components on ``R`` held at zero (``z = M_A0^-1 (b - E_R mu)``, ``mu`` from the ``|R| x |R|`` block
    of ``M_A0^-1``), then the Schur complement of ``M_CC`` in ``M_A`` on ``N``: ``|R| + |N| + 1``
    right-hand sides in one solve. A change of more than ``UPDATE_FRACTION`` of the nodes is factorised
    afresh."""

    #: the largest ``(|R| + |N|) / |A0|`` solved with the kept factor (its cost is that of a new
    #: factorisation at about a sixth)
    UPDATE_FRACTION = 0.125

    def __init__(self, A: np.ndarray, d: np.ndarray, gather, shifted):
        self.A, self.d, self._gather = A, d, gather
        self.H = _factor(shifted(A, d))

    def matches(self, A: np.ndarray, d: np.ndarray) -> bool:
        return np.array_equal(self.A, A) and np.array_equal(self.d, d)

    def _split(self, A: np.ndarray, d: np.ndarray):
        """(rows of ``A`` kept, their positions in ``A0``, the positions of ``R``), or None where the change
        is larger than ``UPDATE_FRACTION``."""
        A0 = self.A
        at = np.minimum(np.searchsorted(A0, A), len(A0) - 1)
        keep = (A0[at] == A) & (self.d[at] == d)
        out = np.ones(len(A0), dtype=bool)
        out[at[keep]] = False
        posR = np.flatnonzero(out)  # (masks: np.setdiff1d sorts, a tenth of a solve's time)
        if len(posR) + np.count_nonzero(~keep) > self.UPDATE_FRACTION * len(A0):
            return None
        return keep, at[keep], posR

    def solver(self, A: np.ndarray, d: np.ndarray) -> Callable[[np.ndarray], np.ndarray] | None:
        """``b -> M_A^-1 b`` (``b`` (|A|,) or (|A|, m)), or None where ``A`` and ``d`` differ too much from
        the factorised ones; the change from them is worked out once, here, for every later call."""
        if self.matches(A, d):
            return functools.partial(cho_solve, self.H, check_finite=False)
        split = self._split(A, d)
        return None if split is None else functools.partial(self._bordered, A, d, split)

    def solve(self, A: np.ndarray, d: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """``M_A^-1 b`` (``b`` (|A|,) or (|A|, m)), or None where ``A`` and ``d`` differ too much from the
        factorised ones."""
        solve = self.solver(A, d)
        return None if solve is None else solve(b)

    def _bordered(self, A: np.ndarray, d: np.ndarray, split, b: np.ndarray) -> np.ndarray:
        keep, posC, posR = split
        C, N = A[keep], A[~keep]
        b2 = b.reshape(len(A), -1)
        nR, nN, m = len(posR), len(N), b2.shape[1]
        B = np.zeros((len(self.A), nR + nN + m))
        B[posR, np.arange(nR)] = 1.0
        M_CN = self._gather(C, N) if nN else np.zeros((len(C), 0))
        B[posC, nR : nR + nN] = M_CN
        B[posC, nR + nN :] = b2[keep]
        Z = cho_solve(self.H, B, check_finite=False)
        if nR:  # hold the components on R at zero: M_CC^-1 of the other columns
            W = Z[:, :nR]
            Z = Z[:, nR:] - W @ np.linalg.solve(W[posR], Z[posR, nR:])
        Y, xC = Z[posC, :nN], Z[posC, nN:]
        x = np.empty((len(A), m))
        if nN:
            Sc = self._gather(N, N) - M_CN.T @ Y
            Sc[np.diag_indices(nN)] += d[~keep]
            xN = np.linalg.solve(Sc, b2[~keep] - M_CN.T @ xC)
            xC = xC - Y @ xN
            x[~keep] = xN
        x[keep] = xC
        return x.reshape(b.shape)


def solve_contact(
    flexibility: Callable[[np.ndarray, np.ndarray], np.ndarray] | np.ndarray,
    g: np.ndarray,
    self_flexibility: np.ndarray,
    onset_mm: float,
    f0: np.ndarray | None = None,
    *,
    tol_mm: float = 1e-9,
    max_iter: int = 60,
    tangent: bool = True,
) -> ContactSolution:
    """Forces of the ``n`` nodes with rigid penetrations ``g`` (n,) [mm] (module docstring).

    ``flexibility(rows, cols)`` gives ``S[rows][:, cols]`` [mm/N] of these nodes (or ``flexibility`` is the
    dense (n, n) ``S``), ``self_flexibility`` (n,) its diagonal; ``f0`` (n,) a previous solution to start from. Converged when ``|f / k - rho(x)|`` is
    below ``tol_mm`` at every node (a penetration error) [mm]. ``tangent`` False: no solve with the nodes in
    contact (``ContactSolution.solve_tangent`` None)."""
    n = len(g)
    k = 1.0 / (INTERFACE_FRACTION * np.asarray(self_flexibility))
    delta = onset_mm / (1.0 + 0.5 / INTERFACE_FRACTION)
    times, gather, shifted = _operators(flexibility, n)
    f = np.zeros(n) if f0 is None else np.where(np.asarray(f0) > 0, f0, 0.0)

    def state(f):
        P = np.flatnonzero(f)
        u = times(None, P, f[P]) if len(P) else np.zeros(n)
        rho, drho = _ramp(g - u, delta)
        return u, drho, f / k - rho  # residual in mm

    u, drho, r = state(f)
    iterations = 0
    kept = None  # the last factorisation (_Factorised)
    for iterations in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        err = float(np.abs(r).max()) if n else 0.0
        if err <= tol_mm:
            break
        if iterations == 1 and f0 is not None:
            r, drho = _warm_linearisation(f, g - u, k, r, drho, delta)
        on = drho > 0
        A = np.flatnonzero(on)
        # Newton: a node with rho' = 0 has f = 0 next; on A, (D^-1 + S_AA) df_A = -r_A k / D - S_AZ df_Z
        step = -f.copy()
        if len(A):
            leave = np.flatnonzero((f != 0) & ~on)  # forces on nodes leaving the contact
            Dinv = 1.0 / (k[A] * drho[A])
            rhs = -r[A] * k[A] * Dinv
            if len(leave):
                rhs -= times(A, leave, step[leave])
            x = None if kept is None else kept.solve(A, Dinv, rhs)
            if x is None:
                try:
                    kept = _Factorised(A, Dinv, gather, shifted)
                except LinAlgError:
                    break
                x = kept.solve(A, Dinv, rhs)
            step[A] = x
        # full steps (the active set settles in a few, as in a semismooth Newton method); damped ones
        # should a node keep switching between in and out of contact
        f = f + (1.0 if iterations <= max_iter // 2 else 0.5) * step
        u, drho, r = state(f)
    f = np.maximum(f, 0.0)  # a converged node out of contact may sit at -tol k
    active = f > 0
    A = np.flatnonzero(active)
    solve = None
    if len(A) and tangent:
        Dinv = 1.0 / (k[A] * np.maximum(drho[A], 1e-300))
        solve = None if kept is None else kept.solver(A, Dinv)
        if solve is None:
            solve = _Factorised(A, Dinv, gather, shifted).solver(A, Dinv)
    return ContactSolution(force_N=f, active=active, deflection_mm=u, solve_tangent=solve, iterations=iterations)


def solve_banded(
    flexibility: Callable[[np.ndarray, np.ndarray], np.ndarray],
    g: np.ndarray,
    self_flexibility: np.ndarray,
    onset_mm: float,
    f0: np.ndarray | None = None,
    *,
    band_mm: float,
    tol_mm: float = 1e-9,
    max_iter: int = 60,
    lift: np.ndarray | None = None,
    deflections: bool = True,
    tangent: bool = True,
) -> ContactSolution:
    """:func:`solve_contact` of the ``n`` nodes, solved on those with ``g > -band_mm`` and checked on the
    rest (module docstring): the forces, active set and deflections of all ``n`` nodes, the solve with the
    nodes in contact (in their order among the ``n``).

    ``lift`` (n,) [mm/N]: the largest upward deflection of each node under a unit force at any node
    (``max_j max(-S_ij, 0)``), which bounds its deflection under the forces ``f >= 0`` from below by
    ``-lift_i sum(f)``; with it and ``deflections=False``, a node outside the band whose rigid penetration
    stays below that bound is clear without its deflection being computed (it is NaN in the solution),
    and only the others are checked. ``tangent``: as :func:`solve_contact`'s."""
    g = np.asarray(g, dtype=float)
    n = len(g)
    inside = g > -band_mm
    band, rest = np.flatnonzero(inside), np.flatnonzero(~inside)
    start = None if f0 is None else np.asarray(f0)[band]
    if len(band):
        # the band's flexibility gathered once: the Newton iterations read it again and again, and a gather
        # from the whole inlay's matrix costs about ten times one from this small block
        local = np.asarray(flexibility(band, band)) if len(band) <= _LOCAL_BLOCK else None
        sol = solve_contact(
            local if local is not None else (lambda r, c: flexibility(band[r], band[c])),
            g[band],
            np.asarray(self_flexibility)[band],
            onset_mm,
            start,
            tol_mm=tol_mm,
            max_iter=max_iter,
            tangent=tangent,
        )
        A = band[sol.active]
    else:
        sol, A = None, band
    deflection = np.zeros(n)
    if sol is not None:
        deflection[band] = sol.deflection_mm
    check = rest
    if len(A):
        f_A = sol.force_N[sol.active]
        if lift is not None and not deflections:
            # g - S f <= g + lift sum(f) <= 0: clear whatever the forces' distribution
            check = rest[g[rest] + np.asarray(lift)[rest] * f_A.sum() > 0.0]
            deflection[rest] = np.nan
        if len(check):
            deflection[check] = flexibility(check, A) @ f_A
    if np.any(g[check] - deflection[check] > 0.0):  # a node outside the band comes into contact: all of them
        full0 = np.zeros(n)
        if sol is not None:
            full0[band] = sol.force_N
        return solve_contact(
            flexibility, g, self_flexibility, onset_mm, full0, tol_mm=tol_mm, max_iter=max_iter, tangent=tangent
        )
    force = np.zeros(n)
    active = np.zeros(n, dtype=bool)
    if sol is None:
        return ContactSolution(
            force_N=force, active=active, deflection_mm=deflection, solve_tangent=None, iterations=0
        )
    force[band] = sol.force_N
    active[A] = True
    return ContactSolution(
        force_N=force,
        active=active,
        deflection_mm=deflection,
        solve_tangent=sol.solve_tangent,
        iterations=sol.iterations,
    )
