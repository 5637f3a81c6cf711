"""The finite-element inlay: mesh checks, elasticity against closed forms, contact against Hertz, the
contact tangent against finite differences, the complementarity solver, creep of a loaded block."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from warpwear.contact.model import ContactParams
from warpwear.errors import ConfigError, MeshError
from warpwear.fe.creep import creep_depth_coefficient
from warpwear.fe.elastic import ElasticInlay
from warpwear.fe.lcp import solve_contact
from warpwear.fe.mesh import TetMesh, check_tets, extrude_columns, extrude_inlay
from warpwear.fe.params import FEParams
from warpwear.validation.hertz import graded_block, hertz, sphere_on_block
from warpwear.validation.sphere import flat_layer
from warpwear.wear.laws import CreepParams

SEED = int(os.environ.get("WARPWEAR_TEST_SEED", "0"))
E, NU = 463.0, 0.46


def _block(spacing=1.0, half=3.0, thickness=2.0, layers=3):
    s = flat_layer(half, spacing, thickness)
    return s, extrude_inlay(s, None, FEParams(layers=layers, layer_growth=1.0))


def test_extrusion_is_conforming_and_fills_the_volume():
    """Extrude a wavy surface: positive tetrahedra, closed boundary, the volume of the columns."""
    rng = np.random.default_rng(SEED)
    s = flat_layer(4.0, 1.0, 3.0)
    pts = s.points.copy()
    pts[:, 2] = 0.3 * np.sin(pts[:, 0]) * np.cos(0.7 * pts[:, 1]) + 0.05 * rng.standard_normal(len(pts))
    back = pts.copy()
    back[:, 2] = -3.0
    mesh = extrude_columns(pts, s.triangles, back, np.array([0.0, 0.0, 1.0]), FEParams(layers=4, layer_growth=1.4))
    assert np.all(mesh.volumes > 0)
    # the prisms' volume: the mean height of each triangle times its area in plan
    tri = s.triangles
    u, v = pts[tri[:, 1], :2] - pts[tri[:, 0], :2], pts[tri[:, 2], :2] - pts[tri[:, 0], :2]
    plan = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    expected = float((plan * (pts[tri, 2].mean(axis=1) + 3.0)).sum())
    assert mesh.volumes.sum() == pytest.approx(expected, rel=1e-12)


def test_inverted_and_open_tet_meshes_are_refused():
    """An inverted tetrahedron and a mesh with a missing element give a MeshError that says so."""
    _, mesh = _block()
    bad = mesh.tets.copy()
    bad[5] = bad[5][[1, 0, 2, 3]]
    with pytest.raises(MeshError, match="inverted"):
        TetMesh(mesh.points, bad, mesh.surface_nodes, mesh.fixed_nodes)
    with pytest.raises(MeshError, match="not closed"):
        # drop one tetrahedron from the middle of the block: its faces are left open
        inner = int(np.argmin(np.linalg.norm(mesh.points[mesh.tets].mean(axis=1) - [0, 0, -1.0], axis=1)))
        check_tets(mesh.points, np.delete(mesh.tets, inner, axis=0))


def test_open_inlay_mesh_and_incompressible_material_are_refused():
    """An inlay mesh with a hole, nu >= 0.5 and an overhanging surface give clear errors."""
    s = flat_layer(3.0, 1.0, 2.0)
    box = trimesh.creation.box(extents=(6.0, 6.0, 2.0))
    box.apply_translation([0, 0, -1.0])
    holed = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    with pytest.raises(MeshError, match="not closed"):
        extrude_inlay(s, holed, FEParams())
    _, mesh = _block()
    with pytest.raises(ConfigError, match="0.5"):
        ElasticInlay(mesh, E, 0.5)
    with pytest.raises(ConfigError):
        ContactParams(poisson_ratio=0.5)
    folded = s.points.copy()
    folded[[0, 1]] = folded[[1, 0]]
    with pytest.raises(MeshError, match="overhang"):
        extrude_columns(folded, s.triangles, folded - [0, 0, 2.0], np.array([0.0, 0.0, 1.0]), FEParams())


@pytest.mark.parametrize("volumetric", ["element", "nodal"])
def test_confined_compression_and_uniaxial_creep(volumetric):
    """Uniform pressure on a block with rollers: the confined modulus, and creep against the creep law."""
    p, h = 2.0, 2.0
    s, mesh = _block(thickness=h)
    x = mesh.points
    lo, hi = x.min(axis=0), x.max(axis=0)
    on = np.isclose(x, lo) | np.isclose(x, hi)
    # rollers on the sides and the back: confined compression (the elastic foundation's column)
    sides = np.concatenate(
        [np.flatnonzero(on[:, a]) * 3 + a for a in (0, 1)] + [np.flatnonzero(np.isclose(x[:, 2], lo[2])) * 3 + 2]
    )
    el = ElasticInlay(mesh, E, NU, volumetric, fixed_dofs=sides)
    load = np.zeros((mesh.node_count, 3))
    load[mesh.surface_nodes, 2] = -p * s.areas
    w = -el.solve(load)[mesh.surface_nodes, 2]
    M = (1 - NU) * E / ((1 + NU) * (1 - 2 * NU))
    assert np.allclose(w, p * h / M, rtol=1e-9)
    creep = CreepParams()
    c, vm = creep_depth_coefficient(el, load, s.normals)
    assert np.allclose(vm, (1 - 2 * NU) / (1 - NU) * p, rtol=1e-9)
    # an isochoric creep strain in a confined column: the column shortens by (1 - 2 nu)/(1 - nu) of it
    t = 1e4
    depth = creep.strain(t, 1.0) * c
    assert np.allclose(depth, creep.strain(t, vm[0]) * h * (1 - 2 * NU) / (1 - NU), rtol=1e-9)
    # uniaxial compression (the creep test): free sides, the back on rollers, rigid motions held
    back = np.flatnonzero(np.isclose(x[:, 2], lo[2]))
    corner = back[np.argmin(np.linalg.norm(x[back, :2] - lo[:2], axis=1))]
    along = back[np.isclose(x[back, 1], lo[1])]
    fixed = np.concatenate([back * 3 + 2, [corner * 3, corner * 3 + 1], along * 3 + 1])
    el = ElasticInlay(mesh, E, NU, volumetric, fixed_dofs=fixed)
    c, vm = creep_depth_coefficient(el, load, s.normals)
    assert np.allclose(vm, p, rtol=1e-9)
    assert np.allclose(creep.strain(t, 1.0) * c, creep.strain(t, p) * h, rtol=1e-9)


def _random_contact_problem(n: int):
    """A random SPD flexibility C (n, n) with couplings of both signs, rigid penetrations g of both signs,
    the gather ``flex(rows, cols)`` of C, and the generator that drew them (seeded by SEED)."""
    rng = np.random.default_rng(SEED)
    X = rng.standard_normal((n, n))
    C = X @ X.T / n + np.eye(n)
    g = rng.standard_normal(n)
    return rng, C, g, lambda rows, cols: C[np.ix_(rows, cols)]


def test_contact_solution_is_the_quadratic_programmes_and_smooth():
    """The contact forces with the rounded onset tend to the exact contact problem's (NNLS on the
    quadratic programme) as the onset width falls, from a cold or a warm start; df/dg of the factor is
    the finite difference."""
    from scipy.optimize import nnls

    from warpwear.fe.lcp import INTERFACE_FRACTION

    rng, C, g, flex = _random_contact_problem(30)
    n = len(g)
    Lc = np.linalg.cholesky(C)
    exact, _ = nnls(Lc.T, np.linalg.solve(Lc, g))
    for onset in (1e-3, 1e-6):
        f = solve_contact(flex, g, np.diag(C), onset).force_N
        # the interface adds INTERFACE_FRACTION to each node's own flexibility; the onset rounds the rest
        assert np.abs(f - exact).max() <= 2 * INTERFACE_FRACTION * exact.max() + onset
    warm = solve_contact(flex, g, np.diag(C), 1e-6, f0=np.where(rng.random(n) < 0.5, exact + 0.1, -1.0))
    assert np.allclose(warm.force_N, f, atol=1e-8)
    # the forces are C1 in g: the factor of D_A^-1 + S_AA gives df_A/dg_A
    dg = 1e-7 * rng.standard_normal(n)
    base = solve_contact(flex, g, np.diag(C), 1e-2, tol_mm=1e-13)
    hi = solve_contact(flex, g + dg, np.diag(C), 1e-2, tol_mm=1e-13).force_N
    lo = solve_contact(flex, g - dg, np.diag(C), 1e-2, tol_mm=1e-13).force_N
    A = base.active
    predicted = base.solve_tangent(dg[A])
    assert np.allclose((hi - lo)[A] / 2, predicted, atol=1e-5 * np.abs(predicted).max())
    assert np.all(hi[~A] == 0) and np.all(lo[~A] == 0)


def test_warm_start_from_a_lifted_femur_keeps_its_contact():
    """A warm start from the solution before the femur lifted by a fraction of the deflections (every
    gap of the patch opens a little) gives the cold start's forces, in fewer iterations over ten such
    problems: the first step keeps the contact it starts from (a semismooth step from there would drop
    every node and take one iteration more than the cold start)."""
    rng, C, _, flex = _random_contact_problem(60)
    onset, warm_iterations, cold_iterations = 1e-3, 0, 0
    for _ in range(10):
        g = rng.standard_normal(len(C)) + 1.0  # most nodes in contact
        before = solve_contact(flex, g, np.diag(C), onset, tol_mm=1e-12)
        lifted = g - 1e-2 * np.abs(before.deflection_mm).max()
        assert np.all((lifted - before.deflection_mm)[before.active] < 0)  # every gap of the old patch open
        cold = solve_contact(flex, lifted, np.diag(C), onset, tol_mm=1e-12)
        warm = solve_contact(flex, lifted, np.diag(C), onset, before.force_N, tol_mm=1e-12)
        assert np.allclose(warm.force_N, cold.force_N, rtol=0, atol=1e-9 * cold.force_N.max())
        assert np.array_equal(warm.active, cold.active)
        warm_iterations, cold_iterations = warm_iterations + warm.iterations, cold_iterations + cold.iterations
    assert warm_iterations <= 0.85 * cold_iterations


def test_kept_factor_solves_nearby_active_sets():
    """The contact solver's kept factorisation solves ``S_AA + diag(d)`` for active sets that lost, gained
    or changed the slope of a few nodes as a new factorisation would, and declines larger changes."""
    from warpwear.fe.lcp import _Factorised, _operators

    rng, C, _, _ = _random_contact_problem(80)
    _, gather, shifted = _operators(C, len(C))
    A0 = np.sort(rng.choice(len(C), 48, replace=False))
    d0 = rng.random(48) + 0.1
    kept = _Factorised(A0, d0, gather, shifted)
    others = np.setdiff1d(np.arange(len(C)), A0)
    for removed, added, changed in ((0, 0, 0), (2, 0, 0), (0, 3, 0), (2, 2, 1), (1, 0, 2)):
        keep = np.ones(48, dtype=bool)
        keep[rng.choice(48, removed, replace=False)] = False
        A = np.union1d(A0[keep], rng.choice(others, added, replace=False))
        d = np.where(np.isin(A, A0), 0.0, rng.random(len(A)) + 0.1)
        d[np.isin(A, A0)] = d0[np.searchsorted(A0, A[np.isin(A, A0)])]
        d[rng.choice(np.flatnonzero(np.isin(A, A0)), changed, replace=False)] *= 2.0
        b = rng.standard_normal(len(A))
        x = kept.solve(A, d, b)
        assert np.allclose(x, np.linalg.solve(C[np.ix_(A, A)] + np.diag(d), b), rtol=1e-10, atol=1e-12)
    assert kept.solve(A0[7:], d0[7:], np.ones(41)) is None  # 7 of 48 nodes: a new factorisation


def test_banded_contact_solution_is_the_full_one():
    """Solved on the nodes within a band of contact and checked on the rest, the contact problem gives the
    full solve's forces, active set and deflections, also where a node outside the band is pulled into
    contact by its neighbours (negative coupling: a bulge) and the solve falls back to every node."""
    from warpwear.fe.lcp import solve_banded

    _, C, g, _ = _random_contact_problem(40)
    # a bulge by construction, whatever the draw: nodes 0 and 1 strongly coupled with the opposite sign (a
    # positive semi-definite term keeps C positive definite), node 0 pressed in, node 1 clear by 0.3 mm;
    # the force on node 0 lifts node 1 by about 2.5 mm, about seven times what the other nodes move it
    v = np.zeros(len(g))
    v[:2] = (1.0, -1.0)
    C = C + 10.0 * np.outer(v, v)
    g[:2] = (3.0, -0.3)

    def flex(rows, cols):
        return C[np.ix_(rows, cols)]

    full = solve_contact(flex, g, np.diag(C), 1e-3, tol_mm=1e-12)
    for band in (0.0, 0.5, 100.0):
        b = solve_banded(flex, g, np.diag(C), 1e-3, band_mm=band, tol_mm=1e-12)
        assert np.array_equal(b.active, full.active)
        assert np.allclose(b.force_N, full.force_N, atol=1e-9)
        assert np.allclose(b.deflection_mm, full.deflection_mm, atol=1e-9)
        A = np.flatnonzero(full.active)
        assert np.allclose(b.solve_tangent(np.eye(len(A))), full.solve_tangent(np.eye(len(A))), atol=1e-9)
    # the fallback was needed: a node in contact whose rigid penetration is negative (outside a band of 0)
    assert full.active[1] and g[1] < 0.0
    # the check screened by the lower bound -lift sum(f) of the deflections: the same solution, the
    # deflections of the screened nodes not computed (NaN); the bulging node still found (band 0)
    lift = np.maximum((-C).max(axis=1), 0.0)
    for band in (0.0, 0.5):
        b = solve_banded(flex, g, np.diag(C), 1e-3, band_mm=band, tol_mm=1e-12, lift=lift, deflections=False)
        assert np.array_equal(b.active, full.active)
        assert np.allclose(b.force_N, full.force_N, atol=1e-9)
        known = ~np.isnan(b.deflection_mm)
        assert np.all(known[g > -band]) and np.allclose(
            b.deflection_mm[known], full.deflection_mm[known], atol=1e-9
        )
    # far from contact (a rigid penetration below -lift sum(f)) nothing is gathered for the check
    far = g.copy()
    far[g < 0] -= 10.0 * lift.max() * full.force_N.sum() + 1.0
    calls = []
    b = solve_banded(
        lambda r, c: calls.append((len(r), len(c))) or flex(r, c),
        far,
        np.diag(C),
        1e-3,
        band_mm=0.5,
        tol_mm=1e-12,
        lift=lift,
        deflections=False,
    )
    assert all(r == c for r, c in calls) and np.isnan(b.deflection_mm[far < -0.5]).all()
    # no node in reach: nothing in contact, no factor
    none = solve_banded(flex, -1.0 - np.abs(g), np.diag(C), 1e-3, band_mm=0.5)
    assert not none.active.any() and none.solve_tangent is None and np.all(none.force_N == 0)


def test_hertz_contact_radius_and_peak_pressure():
    """Rigid sphere on a thick block: a and p0 within 3 % of Hertz at a/4 elements.

    The test mesh (0.5 mm over a 2 mm contact radius, every interior node in six triangles) holds the
    contact radius to 3 % (measured -1.2 %) and the fitted peak pressure too (measured +2.8 %);
    ``python studies/fe_hertz.py`` refines it and fits the rate."""
    R, a0 = 20.0, 2.0
    F = 4 * E / (1 - NU**2) * a0**3 / (3 * R)
    s = graded_block(0.5, 1.3 * a0, 8 * a0, 8 * a0, growth=1.4)
    r = sphere_on_block(s, radius_mm=R, force_N=F, layers=8, layer_growth=1.45)
    hz = hertz(F, R, E, NU)
    assert r.force_N == pytest.approx(F, rel=1e-6)
    assert r.a_mm == pytest.approx(hz["a_mm"], rel=0.03)
    assert r.p0_MPa == pytest.approx(hz["p0_MPa"], rel=0.03)
    assert r.peak_nodal_MPa == pytest.approx(hz["p0_MPa"], rel=0.03)


def test_contact_tangent_matches_finite_differences():
    """dQ/dq and dQ/dq_prev of the FE contact (friction on) against central differences of Q."""
    from warpwear.fe.contact import FiniteElementInlay
    from warpwear.validation.sphere import sphere_femur

    rng = np.random.default_rng(SEED)
    s = graded_block(0.6, 2.0, 6.0, 5.0, growth=1.5)
    params = ContactParams(friction_coefficient=0.3)
    model = FiniteElementInlay(sphere_femur(15.0, 5), s, params, fe=FEParams(layers=4))
    model.set_time_step(0.01)
    q = np.array([[0.2, -0.1, 15.0 - 0.12, 0.02, 0.01, -0.015]]) + 0.01 * rng.standard_normal((1, 6)) * [
        1,
        1,
        0,
        0,
        0,
        0,
    ]
    qp = q + np.array([[0.3, 0.2, 0.0, 0.01, 0.0, 0.02]])
    ev = model.evaluate(q, qp)
    assert ev.contact_nodes[0] > 20
    steps = np.array([1e-6, 1e-6, 1e-6, 1e-7, 1e-7, 1e-7])
    for which, J in (("q", ev.D[0]), ("q_prev", ev.L[0])):
        fd = np.zeros((6, 6))
        for j in range(6):
            dq = np.zeros((1, 6))
            dq[0, j] = steps[j]
            if which == "q":
                hi, lo = model.evaluate(q + dq, qp, jacobian=False), model.evaluate(q - dq, qp, jacobian=False)
            else:
                hi, lo = model.evaluate(q, qp + dq, jacobian=False), model.evaluate(q, qp - dq, jacobian=False)
            fd[:, j] = (hi.Q[0] - lo.Q[0]) / (2 * steps[j])
        scale = np.abs(fd).max()
        assert np.abs(J - fd).max() <= 2e-3 * scale, which


def _coarse_fe_config(inlay_mm: float, femur_mm: float, increments: int, layers: int):
    """The default configuration on a coarse built-in implant with the FE inlay (ISO 14243-1)."""
    import dataclasses

    from warpwear import Config

    cfg = Config.default()
    return cfg.replace(
        implant=dataclasses.replace(cfg.implant, inlay_resolution_mm=inlay_mm, femur_resolution_mm=femur_mm),
        loading=dataclasses.replace(cfg.loading, increments=increments),
        contact=cfg.contact.replace(model="fe", fe=FEParams(layers=layers)),
    )


def test_equilibrium_of_the_fe_cycle(tmp_path):
    """A short ISO 14243-1 cycle on the coarse built-in implant with the FE inlay meets the solver's
    tolerances at every increment, and its contact resultant balances the axial load."""
    from warpwear.build import boundary_conditions, contact_model
    from warpwear.build import implant as build_implant
    from warpwear.contact.cycle import solve_contact_cycle

    cfg = _coarse_fe_config(1.8, 1.0, 50, layers=3)
    implant = build_implant(cfg.implant)
    bc = boundary_conditions(cfg.loading)
    model = contact_model(implant, cfg.contact)
    r = solve_contact_cycle(model, bc, cfg.solver)
    assert r.solution.max_force_residual_N <= cfg.solver.tol_force_N
    assert r.solution.max_moment_residual_Nmm <= cfg.solver.tol_moment_Nmm
    # the vertical contact force on the inlay carries the axial load (friction and restraints aside)
    fz = -r.contact_force_N[:, 2]
    assert np.allclose(fz, np.asarray(bc.axial_force_N), rtol=0.05)


def test_the_fe_kernels_split_over_threads_give_the_same_bits(same_bits_on_threads):
    """The FE pair-term and tangent kernels split by increment over 2 or 3 threads on the CPU
    (``warp_runtime.launch_split``): the resultants, tangents, pressures and a solved cycle are those of
    one thread to the bit, and the launches were split (the pool took parts)."""
    from warpwear.build import boundary_conditions, contact_model
    from warpwear.build import implant as build_implant
    from warpwear.contact.cycle import solve_contact_cycle

    cfg = _coarse_fe_config(2.2, 1.2, 40, layers=2)
    bc = boundary_conditions(cfg.loading)
    model = contact_model(build_implant(cfg.implant), cfg.contact)
    sol = solve_contact_cycle(model, bc, cfg.solver).solution

    def one_pass():
        model.set_inlay(model.inlay)  # the warm starts forgotten: every pass starts alike
        ev = model.evaluate(sol.poses, sol.poses_prev)
        f = model.fields(sol.poses, sol.poses_prev)
        cycle = solve_contact_cycle(model, bc, cfg.solver, initial=sol.poses)
        return ev.Q, ev.D, ev.L, np.asarray(f.pressure_MPa), cycle.solution.poses

    same_bits_on_threads(one_pass)


def test_contact_model_key_is_validated():
    """An unknown [contact] model is refused with the two names to use."""
    from warpwear import Config

    with pytest.raises(ConfigError, match='"ef"'):
        Config.from_dict({"contact": {"model": "bem"}})
    cfg = Config.from_dict({"contact": {"model": "fe", "fe": {"layers": 4}}})
    assert cfg.contact.model == "fe" and cfg.contact.fe.layers == 4
    with pytest.raises(ConfigError, match="layers"):
        Config.from_dict({"contact": {"model": "fe", "fe": {"layers": 0}}})


def _study(name: str):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "studies" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fe_hertz_study_smoke():
    """fe_hertz --smoke: Hertz's a and p0 within 3 % at a/3; the thin bonded layer approaches the confined
    foundation as it thins (the force error falls from a/t = 4 to 8)."""
    out = _study("fe_hertz").main(["--smoke"])
    coarse = out["hertz"][-1]
    assert abs(coarse["a_err"]) < 0.03 and abs(coarse["p0_err"]) < 0.03
    thin = out["thin"]
    assert abs(thin[1]["force_err"]) < abs(thin[0]["force_err"])


def test_fe_vs_ef_and_bench_smoke():
    """fe_vs_ef --smoke --no-wear: the FE and EF inlays give the same kinematics of the built-in implant
    under ISO 14243-1 (AP and IE ranges within 5 %) and the FE contact spreads wider (a larger area, a
    lower peak pressure: the foundation's columns do not share load); bench_fe runs and reports."""
    fe_vs_ef = _study("fe_vs_ef")
    out = fe_vs_ef.main(["--smoke", "--no-wear"])
    ef, fe = out["ef"], out["fe"]
    assert fe["ap_range_mm"] == pytest.approx(ef["ap_range_mm"], rel=0.05)
    assert fe["ie_range_deg"] == pytest.approx(ef["ie_range_deg"], rel=0.05)
    assert fe["max_contact_area_mm2"] > ef["max_contact_area_mm2"]
    assert fe["peak_pressure_MPa"] < ef["peak_pressure_MPa"]
    bench = _study("bench_fe").main(["--smoke", "--no-run"])
    assert all(bench[m]["cold_cycle_s"] > 0 for m in ("ef", "fe")) and bench["warm_cycle_ratio_fe_over_ef"] > 0


def test_batched_runs_take_the_fe_inlay_alone():
    """run_batch runs a finite-element configuration by itself (the batched model is the elastic
    foundation's): its creep is the FE inlay's, as warpwear run gives it, not the foundation's."""
    import dataclasses

    from warpwear import Config
    from warpwear.batch import run_batch
    from warpwear.jobs.wear import run_wear

    cfg = Config.default()
    cfg = cfg.replace(
        implant=dataclasses.replace(cfg.implant, inlay_resolution_mm=1.8, femur_resolution_mm=1.0),
        loading=dataclasses.replace(cfg.loading, increments=50),
        run=dataclasses.replace(cfg.run, cycles=2e3),
    )
    fe = cfg.replace(contact=cfg.contact.replace(model="fe", fe=FEParams(layers=2)))
    ef_res, fe_res = run_batch([cfg, fe])
    alone = run_wear(fe).summary()["creep_volume_mm3"]
    assert fe_res.summary()["creep_volume_mm3"] == pytest.approx(alone, rel=1e-9)
    assert fe_res.summary()["creep_volume_mm3"] > 1.5 * ef_res.summary()["creep_volume_mm3"]


def test_flexibility_blocks_serve_the_same_entries(monkeypatch):
    """The blocks kept per increment give the entries of the whole flexibility: from the kept block where
    it holds the nodes, grown to the union where it does not, gathered directly once over the budget."""
    import warpwear.fe.blocks as fb

    _, C, _, flex = _random_contact_problem(60)
    calls = []

    def gather(rows, cols):
        calls.append(len(rows))
        return flex(rows, cols)

    blocks = fb.FlexibilityBlocks(gather, len(C))
    a, b, c = np.arange(10, 30), np.arange(15, 35), np.arange(16, 33)
    for k, nodes in ((0, a), (0, b), (0, c), (1, a)):
        assert np.array_equal(blocks(k, nodes), C[np.ix_(nodes, nodes)])
    # increment 0 gathered a, then the union of a and b (25 nodes), then served c from it; 1 gathered a
    assert calls == [20, 25, 20] and blocks.nbytes == (25**2 + 20**2) * 8
    monkeypatch.setattr(fb, "BLOCK_BYTES", 0)
    small = fb.FlexibilityBlocks(gather, len(C))
    assert np.array_equal(small(0, a), C[np.ix_(a, a)]) and small.nbytes == 0
