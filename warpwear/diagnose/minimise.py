"""The minimiser of the fits: L-BFGS-B on JAX gradients, with a compass search where its line search
fails, and the parameters' standard uncertainties from L-BFGS-B's own curvature pairs.

Units: the optimiser's variables are the departures of a cause's parameters from nominal in their
typical sizes (dimensionless); the objective is a chi-square scaled to 1 at the start.
"""

from __future__ import annotations

import numpy as np

__all__ = ["minimise", "compass_search", "lbfgs_std", "projected_gradient", "stalled", "KINK_GRADIENT"]

#: L-BFGS-B's end is taken for a stall where a free parameter's gradient (of the objective scaled to 1 at
#: the start, per typical size) is above this. Measured on 2026-12-17 (2-core CPU): the 12 fits of the
#: README's example and the single fits of a two-effect case ended with at most 0.004; the stalled pair fit
#: of that case (``WARPWEAR_TEST_SEED=21887319``, wear scale 1.80, a kink in the ML offset near 0) with
#: 0.39 and 2.1, "converged" by a relative reduction below ``ftol`` after steps the kink kept tiny.
KINK_GRADIENT = 0.05


def minimise(fg, f, u0, bounds, max_iterations: int, restarts: int = 3):
    """L-BFGS-B on ``fg`` (value and gradient) from ``u0`` within ``bounds``; where it stalls
    (:func:`stalled`: at a kink of the objective, a contact set that changes or a one-sided derivative,
    the gradient points nowhere useful) a compass search on the values of ``f`` steps over the kink and
    L-BFGS-B goes on from there (at most ``restarts`` times). Returns scipy's result and a message saying
    what ran."""
    from scipy.optimize import minimize

    # a relative change of 1e-8 of a chi-square (scaled to 1 at the start) is far below what a BIC judges
    options = {"maxiter": max_iterations, "ftol": 1e-8, "gtol": 1e-6}
    r = minimize(fg, u0, jac=True, method="L-BFGS-B", bounds=bounds, options=options)
    message = str(r.message)
    for _ in range(restarts):
        if not stalled(r, bounds):
            break
        u, fu = compass_search(f, r.x, float(r.fun), bounds)
        if not fu < r.fun:
            break
        # L-BFGS-B's iterates only descend: it ends at or below the compass search's point
        r = minimize(fg, u, jac=True, method="L-BFGS-B", bounds=bounds, options=options)
        message = f"{message}; a compass search moved on from it, then L-BFGS-B: {r.message}"
    return r, message


def stalled(r, bounds) -> bool:
    """Whether L-BFGS-B's result ``r`` is a stall: its line search failed (status 2), or it "converged"
    (status 0) with a free gradient above :data:`KINK_GRADIENT`, which a minimum does not have. A fit out
    of iterations (status 1) is left as it is: ``max_iterations`` is the user's."""
    if r.status == 2:
        return True
    return (
        r.status == 0
        and float(np.max(np.abs(projected_gradient(r.x, r.jac, bounds)), initial=0.0)) > KINK_GRADIENT
    )


def projected_gradient(u, g, bounds) -> np.ndarray:
    """The gradient ``g`` at ``u`` with the components that push against an active bound set to zero."""
    u, g = np.asarray(u, float), np.array(g, float)
    for i, (lo, hi) in enumerate(bounds):
        if (lo is not None and u[i] <= lo and g[i] > 0) or (hi is not None and u[i] >= hi and g[i] < 0):
            g[i] = 0.0
    return g


def compass_search(f, u, fu: float, bounds, step: float = 0.5, smallest: float = 0.02, budget: int = 40):
    """Minimise ``f`` from ``u`` (value ``fu``) by compass search (Kolda, Lewis & Torczon 2003, SIAM Rev.
    45): along each coordinate ``+-step`` within ``bounds``, moving to the first point that lowers the
    value, halving the step where none does, until it is below ``smallest`` or ``budget`` evaluations are
    spent. Derivative-free, so a kink of ``f`` does not stop it. Units: those of ``u`` (here typical sizes
    of the parameters). Returns ``(u, f(u))`` of the best point found."""
    u = np.array(u, dtype=float)
    lo = np.array([-np.inf if b[0] is None else b[0] for b in bounds])
    hi = np.array([np.inf if b[1] is None else b[1] for b in bounds])
    n = 0
    while step >= smallest and n < budget:
        moved = False
        for i in range(len(u)):
            for sign in (1.0, -1.0):
                trial = u.copy()
                trial[i] = np.clip(u[i] + sign * step, lo[i], hi[i])
                if trial[i] == u[i] or n >= budget:
                    continue
                n += 1
                ft = f(trial)
                if ft < fu:
                    u, fu, moved = trial, ft, True
                    break
        if not moved:
            step /= 2
    return u, fu


def lbfgs_std(r, typ, scale) -> np.ndarray:
    """Standard uncertainties of the parameters from L-BFGS-B's inverse-Hessian approximation of the
    scaled objective ``chi2 / scale``: cov = 2 H_chi2^-1 = (2 / scale) H^-1 (NaN where it has no curvature
    pairs yet: a fit that did not move)."""
    if int(getattr(r, "nit", 0)) < 1:
        return np.full(len(typ), np.nan)
    cov = (2.0 / scale) * np.asarray(r.hess_inv.todense())
    var = np.diag(cov)
    return typ * np.sqrt(np.where(var > 0, var, np.nan))
