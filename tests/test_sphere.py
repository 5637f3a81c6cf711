"""Elastic-foundation sphere on a flat layer against the closed-form solution, and its convergence."""

from __future__ import annotations

import numpy as np
import pytest

from warpwear.validation import sphere


@pytest.fixture(scope="module")
def femur():
    # 0.6 mm facets; the half-Phong foot point makes the faceting error negligible at these meshes
    return sphere.sphere_femur(20.0, subdivisions=6)


@pytest.mark.parametrize("law", ["linear", "nonlinear"])
def test_force_and_contact_radius_match_closed_form_at_a_fine_mesh(femur, law):
    """Force against penetration and contact radius within 1 % of the closed form (node spacing 0.1 mm)."""
    for delta in (0.05, 0.1, 0.2):
        r = sphere.evaluate(0.1, penetration_mm=delta, law=law, femur=femur)
        print(
            f"{law} delta={delta}: F={r.force_N:.3f} N (exact {r.force_exact_N:.3f}), "
            f"a={r.radius_mm:.4f} mm (exact {r.radius_exact_mm:.4f})"
        )
        assert r.force_error < 0.01
        assert r.radius_error < 0.01


def test_error_falls_at_second_order_with_node_spacing(femur):
    """The force and radius errors fall as h^2 (nodal quadrature of a field with a kink at the contact edge)."""
    h = np.array([0.8, 0.4, 0.2, 0.1])
    res = [sphere.evaluate(s, femur=femur) for s in h]
    fe = np.array([r.force_error for r in res])
    re = np.array([r.radius_error for r in res])
    rate_f = np.polyfit(np.log(h), np.log(fe), 1)[0]
    rate_r = np.polyfit(np.log(h), np.log(re), 1)[0]
    print(f"force errors {fe}, observed order {rate_f:.2f}; radius errors {re}, observed order {rate_r:.2f}")
    assert rate_f > 1.8
    assert rate_r > 1.8
    assert np.all(np.diff(fe) < 0)


def test_nonlinear_law_is_stiffer_than_linear(femur):
    """The logarithmic foundation carries more force than the linear one at the same penetration."""
    lin = sphere.evaluate(0.2, penetration_mm=0.4, femur=femur)
    log = sphere.evaluate(0.2, penetration_mm=0.4, law="nonlinear", femur=femur)
    assert log.force_N > lin.force_N
    assert log.force_error < 0.01
