"""Cross-shear, wear and creep laws: pin-on-disk analytic cases and the laws at tabulated points."""

from __future__ import annotations

import numpy as np
import pytest

from warpwear.wear.compute import creep_between, creep_cycles_to_depth, cycle_wear
from warpwear.wear.laws import CreepParams, WearParams, kp_cs_cp


class _Fields:
    """Per-node fields of a pin-on-disk test: one node (or a few), K increments."""

    def __init__(self, slip, pressure, fraction=None):
        self.slip_mm = np.asarray(slip, dtype=float)
        self.pressure_MPa = np.asarray(pressure, dtype=float)
        self.contact_fraction = np.ones_like(self.pressure_MPa) if fraction is None else np.asarray(fraction)


class _Node:
    def __init__(self, n: int = 1):
        self.normals = np.tile([0.0, 0.0, 1.0], (n, 1))


def _path(kind: str, K: int = 400, amplitude: float = 10.0):
    t = np.linspace(0.0, 2 * np.pi, K, endpoint=False)
    if kind == "line":  # reciprocating along a direction in the plane: x = A sin t along (3, 4)/5
        x = amplitude * np.sin(t)
        pos = np.stack([0.6 * x, 0.8 * x, 0 * x], 1)
    elif kind == "circle":
        pos = np.stack([amplitude * np.cos(t), amplitude * np.sin(t), 0 * t], 1)
    return pos - np.roll(pos, 1, axis=0)  # slip of increment k: from k-1 to k


def _rectangle(a: float, b: float, per_side: int = 100):
    sides = [(a, 0.0), (0.0, b), (-a, 0.0), (0.0, -b)]
    return np.concatenate([np.tile([dx / per_side, dy / per_side, 0.0], (per_side, 1)) for dx, dy in sides])


def _run(slip, p, law=WearParams(), fraction=None):
    slip = np.asarray(slip)[:, None, :]
    p = np.full(slip.shape[:2], p) if np.isscalar(p) else np.asarray(p)[:, None]
    frac = None if fraction is None else np.asarray(fraction)[:, None]
    return cycle_wear(_Fields(slip, p, frac), _Node(), law)


def test_reciprocating_line_has_no_cross_shear_and_archard_depth():
    """A reciprocating line: CS = 0 and the depth is exactly k(0, p) * p * s (uniform pressure)."""
    slip = _path("line")
    p = 7.5
    cw = _run(slip, p)
    s_mm = np.linalg.norm(slip, axis=1).sum()
    assert cw.cross_shear[0] == pytest.approx(0.0, abs=1e-12)
    expected = float(kp_cs_cp(0.0, p)) * s_mm * 1e-3
    assert cw.depth_per_cycle_mm[0] == pytest.approx(expected, rel=1e-12)
    assert cw.sliding_mm[0] == pytest.approx(s_mm, rel=1e-12)
    np.testing.assert_allclose(np.abs(cw.principal_direction[0]), [0.6, 0.8, 0.0], atol=1e-12)


def test_circular_path_has_cross_shear_one_half():
    """A circular path: CS = 0.5 (to 1e-9)."""
    cw = _run(_path("circle"), 5.0)
    assert cw.cross_shear[0] == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("a,b", [(3.0, 1.0), (2.0, 1.0), (1.0, 1.0), (10.0, 1.0)])
def test_rectangular_path_has_its_analytic_cross_shear(a, b):
    """An a x b rectangle: the principal direction is the diagonal and CS = 2ab / (a + b)^2 (to 1e-12)."""
    cw = _run(_rectangle(a, b), 5.0)
    assert cw.cross_shear[0] == pytest.approx(2 * a * b / (a + b) ** 2, abs=1e-12)


def test_cross_shear_ignores_the_scale_of_the_work():
    """Scaling pressure or sliding uniformly leaves CS unchanged; it weighs increments by p |ds|."""
    slip = _rectangle(3.0, 1.0)
    assert _run(slip, 1.0).cross_shear[0] == pytest.approx(_run(3.0 * slip, 20.0).cross_shear[0], abs=1e-12)
    # loading only the long sides makes the motion linear
    p = np.where(np.abs(slip[:, 0]) > 0, 10.0, 0.0)
    assert _run(slip, p).cross_shear[0] < 0.02


@pytest.mark.parametrize("cs", [0.0, 0.005, 0.02, 0.1, 0.3])
@pytest.mark.parametrize("p", [0.5, 5.0, 25.0])
def test_cs_cp_law_at_tabulated_points(cs, p):
    """k(CS, CP) CP equals 1e-6 (0.0202 + 0.888 (1 - exp(-50.9 CS))) CP^0.351 (the paper's law) at and
    above the pressure floor p_s = 1 MPa; below it the wear factor is held at k(CS, p_s): k CP = k(p_s) CP."""
    ps = 1.0
    expected = 1e-6 * (0.0202 + 0.888 * (1 - np.exp(-50.9 * cs))) * (p**0.351 if p >= ps else ps**-0.649 * p)
    assert float(kp_cs_cp(cs, p)) == pytest.approx(expected, rel=1e-14)
    # and the kernel applies it: a reciprocating line has CS 0, so test the kernel at cs = 0 only there
    if cs == 0.0:
        slip = _path("line")
        cw = _run(slip, p)
        assert cw.depth_per_cycle_mm[0] == pytest.approx(
            expected * np.linalg.norm(slip, axis=1).sum() * 1e-3, rel=1e-12
        )


def test_archard_and_contact_area_laws():
    """Archard: depth = k p s; contact-area law: depth = C(CS) f s, independent of the pressure."""
    slip = _path("line")
    s = np.linalg.norm(slip, axis=1).sum()
    arch = WearParams(law="archard", archard_k_mm3_per_Nm=3e-7)
    assert _run(slip, 8.0, arch).depth_per_cycle_mm[0] == pytest.approx(3e-7 * 8.0 * s * 1e-3, rel=1e-12)
    area = WearParams(law="contact-area")
    d1 = _run(slip, 5.0, area, fraction=np.full(len(slip), 0.5)).depth_per_cycle_mm[0]
    d2 = _run(slip, 20.0, area, fraction=np.full(len(slip), 0.5)).depth_per_cycle_mm[0]
    assert d1 == pytest.approx(d2, rel=1e-12)
    assert d1 == pytest.approx(area.contact_area_c0 * 0.5 * s, rel=1e-12)


def test_no_sliding_gives_no_wear_and_wear_is_never_negative(rng):
    """Without sliding there is no wear (and no cross-shear); with random sliding the depth is >= 0."""
    K = 50
    still = np.zeros((K, 3))
    for law in ("cs-cp", "archard", "contact-area"):
        cw = _run(still, 12.0, WearParams(law=law))
        assert cw.depth_per_cycle_mm[0] == 0.0 and cw.cross_shear[0] == 0.0
        slip = rng.normal(size=(K, 3)) * [1, 1, 0]
        assert _run(slip, rng.uniform(0, 20, K), WearParams(law=law)).depth_per_cycle_mm[0] >= 0.0


def test_creep_law_at_tabulated_points():
    """The creep strain follows (a + b (log10 t - 4)) sigma / 0.55 * 0.5, and is 0 where the law turns negative."""
    c = CreepParams()
    sigma = 3.0
    for t_min, expected in ((1e4, 2.076e-3), (1e5, 2.076e-3 + 3.897e-4), (100.0, 2.076e-3 - 2 * 3.897e-4)):
        assert float(c.strain(t_min, sigma)) == pytest.approx(expected * sigma / 0.55 * 0.5, rel=1e-12)
    t_zero = 10 ** (4 - 2.076e-3 / 3.897e-4)  # about 0.047 min
    assert t_zero == pytest.approx(0.047, abs=0.001)
    assert float(c.strain(0.9 * t_zero, sigma)) == 0.0
    assert float(c.strain(0.0, sigma)) == 0.0
    t = np.logspace(-3, 6, 50)
    assert np.all(np.diff(c.strain(t, sigma)) >= 0)  # creep never recovers under load


def test_creep_kernel_adds_the_law_difference_times_thickness():
    """The creep kernel adds (eps(t1) - eps(t0)) * sigma h, with sigma the confined-column stress of p."""
    c = CreepParams()
    nu = 0.46
    p = np.array([0.0, 5.0, 20.0])
    h = np.array([7.0, 7.0, 9.0])
    got = creep_between(p, h, 10.0, 1000.0, c, nu)
    sigma = (1 - 2 * nu) / (1 - nu) * p
    expected = (c.strain(1000.0, sigma) - c.strain(10.0, sigma)) * h
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert got[0] == 0.0


def test_creep_step_reaches_the_target_depth():
    """The closed-form number of cycles to a creep depth gives exactly that depth at the deepest node."""
    c = CreepParams()
    p = np.array([3.0, 12.0, 8.0])
    h = np.array([7.0, 7.5, 8.0])
    for start in (0.0, 1e3, 1e6):
        n = creep_cycles_to_depth(p, h, start, 0.01, 1.0, c, 0.46)
        d = creep_between(p, h, start / 60.0, (start + n) / 60.0, c, 0.46)
        assert d.max() == pytest.approx(0.01, rel=1e-9)
    assert creep_cycles_to_depth(p, h, 0.0, 0.01, 1.0, CreepParams(enabled=False), 0.46) == np.inf


def test_cycle_wear_split_over_threads_gives_the_same_bits(monkeypatch):
    """The cross-shear and wear-per-cycle kernels (a thread per node looping over the increments) split
    by node over 2 threads on the CPU: the cross-shear, principal direction, depth, sliding and mean
    pressure of one thread to the bit, and the launches were split."""
    import warpwear.warp_runtime as rt

    rng = np.random.default_rng(3)
    K, N = 60, 900  # 54,000 pairs: the work of a split launch
    slip = rng.normal(size=(K, N, 3)) * [1.0, 1.0, 0.0]
    p = np.abs(rng.normal(size=(K, N))) * (rng.random((K, N)) > 0.3)
    fields, nodes = _Fields(slip, p), _Node(N)
    widths = []
    launch = rt.launch_split

    def counted(kernel, dim, arguments, device, **kw):
        widths.append(int(dim[0]))
        return launch(kernel, dim, lambda r0, r1: (widths.append((r0, r1)), arguments(r0, r1))[1], device, **kw)

    monkeypatch.setattr(rt, "launch_split", counted)
    runs = {}
    try:
        for n in (1, 2, 2):
            rt.set_cpu_threads(n)
            cw = cycle_wear(fields, nodes, WearParams())
            runs.setdefault(n, []).append(
                [
                    cw.cross_shear,
                    cw.principal_direction,
                    cw.depth_per_cycle_mm,
                    cw.sliding_mm,
                    cw.mean_pressure_MPa,
                ]
            )
    finally:
        rt.set_cpu_threads(None)
    assert (0, N // 2) in widths and (N // 2, N) in widths  # split into two halves
    assert 0.05 < np.median(runs[1][0][0]) < 0.5  # a real cross-shear field
    for run in runs[2]:
        for a, b in zip(runs[1][0], run, strict=True):
            assert np.array_equal(a, b)
