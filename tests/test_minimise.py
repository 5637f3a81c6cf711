"""The fits' minimiser (warpwear.diagnose.minimise): L-BFGS-B, and a compass search where its line search
fails at a kink of the objective (the stall of a pair's fit at a one-sided derivative, issue 14)."""

import numpy as np
import pytest
from scipy.optimize import minimize

from warpwear.diagnose.minimise import compass_search, minimise, projected_gradient, stalled

BOUNDS = [(-5.0, 5.0), (-5.0, 5.0)]


def _kinked(u):
    """A valley in y with a kink across x = 0 whose one-sided gradient (+10 at x = 0) turns L-BFGS-B's
    first direction uphill: its line search fails at the start, 9 above the minimum at (0, 3)."""
    return (u[1] - 3.0) ** 2 + 10.0 * abs(u[0])


def _kinked_fg(u):
    return _kinked(u), np.array([10.0 if u[0] >= 0 else -10.0, 2.0 * (u[1] - 3.0)])


def test_lbfgs_alone_stalls_at_the_kink_and_the_compass_search_goes_on_to_the_minimum():
    plain = minimize(_kinked_fg, np.zeros(2), jac=True, method="L-BFGS-B", bounds=BOUNDS)
    assert plain.status == 2 and plain.fun > 8.0  # the premise: stalled where it started
    r, message = minimise(_kinked_fg, _kinked, np.zeros(2), BOUNDS, 100)
    assert r.fun < 1e-6 and np.allclose(r.x, [0.0, 3.0], atol=1e-3), (r.x, r.fun)
    assert "compass search" in message


def test_a_fit_that_converges_with_a_gradient_a_minimum_does_not_have_goes_on():
    """A V-shaped kink in x (slopes -4 and +28, as the ML offset of a pair's fit showed) across a valley in
    y: L-BFGS-B's steps shrink at the kink until the relative reduction is below ftol and it reports
    convergence 0.76 above the minimum with a gradient of 4 in x: a stall, and the compass search goes on."""

    def f(u):
        return (u[1] - 3.0) ** 2 + max(-4.0 * u[0], 28.0 * u[0])

    def fg(u):
        return f(u), np.array([-4.0 if u[0] < 0 else 28.0, 2.0 * (u[1] - 3.0)])

    options = {"ftol": 1e-8, "gtol": 1e-6, "maxiter": 15}
    plain = minimize(fg, np.zeros(2), jac=True, method="L-BFGS-B", bounds=BOUNDS, options=options)
    assert plain.status == 0 and plain.fun > 0.5 and stalled(plain, BOUNDS)  # the premise
    r, message = minimise(fg, f, np.zeros(2), BOUNDS, 15)
    # the minimum is on the kink (where any gradient is one-sided): what counts is that it gets there
    assert r.fun < 1e-3 and np.allclose(r.x, [0.0, 3.0], atol=0.01), (r.x, r.fun, message)


def test_the_gradient_against_an_active_bound_is_no_stall():
    assert np.array_equal(projected_gradient([5.0, -5.0, 0.0], [-3.0, 2.0, 1.0], BOUNDS + [(-1, 1)]), [0, 0, 1])
    assert np.array_equal(projected_gradient([5.0, -5.0], [3.0, -2.0], BOUNDS), [3.0, -2.0])


@pytest.mark.parametrize("start", [(4.0, -4.0), (-2.0, 1.0)])
def test_a_smooth_fit_is_plain_lbfgs_to_the_bit(start):
    """Where L-BFGS-B converges the compass search never runs: the same result as scipy's alone."""

    def fg(u):
        a = np.array([1.0, -2.0])
        return float(np.sum((u - a) ** 2 * [1.0, 30.0])), 2.0 * (u - a) * [1.0, 30.0]

    calls = []
    plain = minimize(fg, np.array(start), jac=True, method="L-BFGS-B", bounds=BOUNDS)
    r, message = minimise(fg, lambda u: calls.append(u) or fg(u)[0], np.array(start), BOUNDS, 100)
    assert not calls and np.array_equal(r.x, plain.x) and r.fun == plain.fun and message == str(plain.message)


def test_compass_search_keeps_to_its_bounds_and_budget():
    seen = []

    def f(u):
        seen.append(np.array(u))
        return -u[0] - u[1]  # falls towards the upper bounds without end

    u, fu = compass_search(f, np.zeros(2), 0.0, [(-1.0, 1.0), (-1.0, 0.25)], step=0.5, budget=7)
    assert len(seen) <= 7
    pts = np.array(seen)
    assert pts[:, 0].max() <= 1.0 and pts[:, 1].max() <= 0.25 and pts.min() >= -1.0
    assert fu == f(u) and fu < 0.0
