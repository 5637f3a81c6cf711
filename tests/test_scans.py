"""Tests of the scan pipeline: ICP, two-stage alignment and the axial deviation map, on synthetic scans of the
built-in inlay (scanner noise 0.02 mm along the normal, a known rigid misalignment, a known wear dimple)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from warpwear.diagnose.scans import (
    ScanData,
    align_scans,
    default_reference_mask,
    deviation_map,
    icp,
    rotation_angle_deg,
    scan_noise_estimate,
    surface_height,
)
from warpwear.diagnose.scans.icp import _rotation

NOISE_MM = 0.02
DEPTH_MM = 0.1
CENTRE_MM = (0.0, 20.0)  # the lowest point of the left dish
SIGMA_MM = 5.0
AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
R_TRUE = _rotation(np.radians(3.0) * AXIS)  # 3 deg about a tilted axis
T_TRUE = np.array([0.8, -0.6, 0.5])  # [mm], 1.1 mm
N_POINTS = 80_000  # about 14 points per mm^2 of the seen surface (0.27 mm spacing)
HEIGHT = dict(radius_mm=1.0)


def dimple(x, y):
    """Axial wear [mm]: a Gaussian dimple 0.1 mm deep, sigma 5 mm, in the left dish."""
    return DEPTH_MM * np.exp(-((x - CENTRE_MM[0]) ** 2 + (y - CENTRE_MM[1]) ** 2) / (2 * SIGMA_MM**2))


@pytest.fixture(scope="module")
def implant():
    from warpwear.implant import Implant

    return Implant.builtin(inlay_resolution_mm=1.5, femur_resolution_mm=1.0)


@pytest.fixture(scope="module")
def seen(implant):
    """The part of the inlay an optical scanner sees from above: the top surface and the side walls."""
    mesh = implant.inlay_mesh
    return mesh.submesh([np.flatnonzero(mesh.face_normals[:, 2] > -0.5)], append=True)


def scan(seen, seed, *, wear=None, pose=None, n=N_POINTS) -> ScanData:
    """A point-cloud scan: uniform samples, the top surface moved down by ``wear(x, y)``, 0.02 mm noise
    along the true normal, then moved by ``pose`` = (R, t); normals estimated from the points (PCA)."""
    rng = np.random.default_rng(seed)
    pts, face = trimesh.sample.sample_surface(seen, n, seed=seed)
    normals = seen.face_normals[face]
    pts = np.array(pts)
    if wear is not None:
        up = normals[:, 2] > 0.0
        pts[up, 2] -= wear(pts[up, 0], pts[up, 1])
    pts += rng.normal(0.0, NOISE_MM, len(pts))[:, None] * normals
    if pose is not None:
        pts = pts @ pose[0].T + pose[1]
    return ScanData.from_points(pts)


@pytest.fixture(scope="module")
def before(seen):
    return scan(seen, 1)


@pytest.fixture(scope="module")
def after_worn(seen):
    return scan(seen, 2, wear=dimple, pose=(R_TRUE, T_TRUE))


@pytest.fixture(scope="module")
def alignment(before, after_worn):
    return align_scans(before, after_worn)


def pose_errors(R, t):
    """Rotation angle [deg] and translation [mm] left of ``(R, t)`` composed with the true misalignment."""
    return rotation_angle_deg(R @ R_TRUE), float(np.linalg.norm(R @ T_TRUE + t))


def test_icp_removes_known_misalignment(seen, before):
    """Recover 3 deg and 1.1 mm between two independent noisy scans to 0.02 deg and 0.01 mm."""
    moving = scan(seen, 3, pose=(R_TRUE, T_TRUE), n=30_000)
    R, t, info = icp(moving.points, before.points, before.normals)
    assert info.converged
    angle, shift = pose_errors(R, t)
    assert angle < 0.02 and shift < 0.01
    # the residual is the two scans' noise: sqrt(2) x 0.02 mm, trimmed to the best 90 %
    assert 0.6 * np.sqrt(2) * NOISE_MM < info.rms_mm < 1.1 * np.sqrt(2) * NOISE_MM


def test_icp_is_the_same_on_one_thread_as_on_every_core(seen, before):
    """The queries' threads (``set_query_workers``: one in each process of a study's ``--jobs``) change
    nothing: the same pose to the bit."""
    from warpwear.diagnose.scans.io import query_workers, set_query_workers

    moving = scan(seen, 3, pose=(R_TRUE, T_TRUE), n=10_000)
    poses = []
    for n in (1, -1):
        set_query_workers(n)
        assert query_workers() == n
        R, t, _ = icp(moving.points, before.points, before.normals)
        poses.append(np.concatenate([R.ravel(), t]))
    assert np.array_equal(poses[0], poses[1])


def test_icp_holds_fixed_dofs(before):
    """On the flat plateau solve only (rx, ry, tz): remove a 0.3 mm lift, keep a 0.5 mm shift along x."""
    plateau = default_reference_mask(before.points, before.normals)
    fixed_p, fixed_n = before.points[plateau], before.normals[plateau]
    moving = fixed_p[::2] + [0.5, 0.0, 0.3]
    R, t, info = icp(moving, fixed_p, fixed_n, dofs=("rx", "ry", "tz"), center=fixed_p.mean(axis=0))
    assert info.converged
    assert t[2] == pytest.approx(-0.3, abs=0.003)
    assert abs(t[0]) < 0.003 and abs(t[1]) < 0.003  # a full ICP would slide back by -0.5 mm if it could
    assert rotation_angle_deg(R) < 0.05  # 0.05 deg over the 30 mm plateau: 0.026 mm at its ends


def test_align_scans_removes_misalignment(alignment):
    """Bring the worn, misaligned after-scan back onto the before-scan to 0.02 deg and 0.01 mm."""
    angle, shift = pose_errors(alignment.rotation, alignment.translation_mm)
    assert angle < 0.02 and shift < 0.01
    # the plateau residual estimates the scanner noise: sqrt(2) x 0.02 mm for the pair, 0.02 mm per scan
    assert scan_noise_estimate(alignment, per_scan=True) == pytest.approx(NOISE_MM, rel=0.2)
    assert alignment.reference_points > 500


def test_plateau_step_is_not_fooled_by_the_dimple(seen, before, alignment):
    """Align the same after-scan with and without the dimple to the same pose (0.002 mm, 0.005 deg)."""
    unworn = align_scans(before, scan(seen, 2, pose=(R_TRUE, T_TRUE)))
    assert rotation_angle_deg(alignment.rotation @ unworn.rotation.T) < 0.005
    assert np.linalg.norm(alignment.translation_mm - unworn.translation_mm) < 0.002


def test_deviation_map_recovers_the_dimple(implant, before, after_worn, alignment):
    """Recover the 0.1 mm dimple: correlation > 0.9, peak within 0.01 mm and 2 mm, plateau 0 +- 0.005 mm."""
    nodes = implant.inlay.points
    dev = deviation_map(before, alignment.apply(after_worn), nodes[:, :2], **HEIGHT)
    truth = dimple(nodes[:, 0], nodes[:, 1])
    # the outer 1 mm of the articulating surface borders the rim edge, where a point cloud's normals are
    # smoothed across the edge: not measured here
    inner = implant.inlay.edge_distance >= 1.0
    assert np.all(np.isfinite(dev[inner]))
    assert np.corrcoef(dev[inner], truth[inner])[0, 1] > 0.9
    assert np.sqrt(np.mean((dev[inner] - truth[inner]) ** 2)) < 0.012
    centre = np.hypot(nodes[:, 0] - CENTRE_MM[0], nodes[:, 1] - CENTRE_MM[1]) < 2.0
    assert np.mean(dev[centre]) == pytest.approx(np.mean(truth[centre]), abs=0.01)
    i = int(np.argmax(np.where(inner, dev, -np.inf)))
    assert np.hypot(nodes[i, 0] - CENTRE_MM[0], nodes[i, 1] - CENTRE_MM[1]) < 2 * SIGMA_MM
    plateau = default_reference_mask(nodes, implant.inlay.normals)
    assert abs(np.mean(dev[plateau])) < 0.005


def test_surface_height_of_the_model_mesh_is_exact(implant):
    """Ray-cast the closed model mesh at its own articulating nodes and get their heights to 1e-6 mm."""
    model = ScanData.from_mesh(implant.inlay_mesh)
    nodes = implant.inlay.points
    z = surface_height(model, nodes[:, :2])
    inner = implant.inlay.edge_distance > 0.5
    np.testing.assert_allclose(z[inner], nodes[inner, 2], atol=1e-6)
    assert np.all(np.isnan(surface_height(model, np.array([[100.0, 0.0]]))))


@pytest.mark.parametrize("local_fit", ["plane", "tangent"])
def test_surface_height_is_unbiased_on_a_sparse_one_sided_slope(local_fit):
    """Get z = 0.5 x at the node from three points on one side of it (the plain mean is 0.17 mm off)."""
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-3, 3, 400), rng.uniform(-3, 3, 400)])
    pts = pts[(np.hypot(*pts.T) > 0.75) | (pts[:, 0] > 0.2)]  # near the node, only points at x > 0.2
    pts = np.column_stack([pts, 0.5 * pts[:, 0]])
    normal = np.array([-0.5, 0.0, 1.0]) / np.sqrt(1.25)
    s = ScanData(pts, np.tile(normal, (len(pts), 1)))
    node = np.array([[0.0, 0.0]])
    assert surface_height(s, node, local_fit=local_fit)[0] == pytest.approx(0.0, abs=1e-9)
    assert surface_height(s, node, local_fit="mean")[0] > 0.1


def test_icp_ends_a_pairing_cycle_at_its_best_pose():
    """A plateau stage recorded from a diagnosis (WARPWEAR_TEST_SEED=490285516: 915 after-scan points on 963
    before-scan points, rx/ry/tz free, trimmed to 90 %) whose trimmed set flips between two states every
    iteration, the pose by 0.18 um each time, so the step never fell below the 0.1 um tolerance and the whole
    diagnosis stopped. The cycle is found, it is converged (its wobble is 1.5 % of the 0.021 mm scatter) and
    the pose of lower RMS of the two is returned."""
    from pathlib import Path

    d = np.load(Path(__file__).parent / "data" / "icp_pairing_cycle.npz")
    args = (d["moving"], d["fixed"], d["normals"])
    kw = dict(init=(d["R0"], d["t0"]), center=d["center"], dofs=("rx", "ry", "tz"), trim=0.9, max_iterations=200)
    R, t, info = icp(*args, tol=1e-4, **kw)
    assert info.converged and info.cycle == 2
    assert info.step_mm < 0.05 * info.rms_mm
    # the two states of the cycle: tz = -10.785 um (RMS 20.686 um) and -10.884 um (RMS 20.709 um)
    assert t[2] == pytest.approx(-0.0107851, abs=2e-7)
    assert info.rms_mm == pytest.approx(0.0206855, abs=1e-6)
    # a tighter tolerance ends in the same cycle, not in max_iterations
    _, t_tight, tight = icp(*args, tol=1e-9, **kw)
    assert tight.converged and tight.cycle == 2 and tight.iterations < 20
    np.testing.assert_allclose(t_tight, t, atol=1e-12)


def test_read_operator_is_the_scan_chain_on_a_curved_scar():
    """The chain's read of a depth field is its read operator applied to it (to rounding), and on a Gaussian
    scar (0.2 mm deep, sigma 3 mm) a plane fit over 1.2 mm reads the deepest node low: by R^2 / (4 sigma^2)
    = 4.0 % on the smooth scar, and h^2 / (8 sigma^2) = 1.1 % more between the 0.9 mm nodes (h) of the
    piecewise-linear surface, the shortfall the node-by-node comparison would take for physics."""
    from warpwear.diagnose.scans import height_read_operator

    rng = np.random.default_rng(1)
    g = np.arange(-9.0, 9.01, 0.9)
    nodes = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    depth = 0.2 * np.exp(-np.sum(nodes**2, axis=1) / (2 * 3.0**2))
    pts = rng.uniform(-10.0, 10.0, (30_000, 2))
    up = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    before = ScanData(np.column_stack([pts, np.zeros(len(pts))]), up)
    H = height_read_operator(before, nodes, radius_mm=1.2)
    # the scan moved down by the depth field, linear between the nodes as the model's surface is
    from scipy.interpolate import LinearNDInterpolator

    z = -LinearNDInterpolator(nodes, depth)(pts)
    after = ScanData(np.column_stack([pts, z]), up)
    read = surface_height(before, nodes, radius_mm=1.2) - surface_height(after, nodes, radius_mm=1.2)
    inner = np.max(np.abs(nodes), axis=1) < 8.0
    np.testing.assert_allclose(H.apply(depth)[inner], read[inner], atol=1e-12)
    deepest = int(np.argmax(depth))
    assert 1.0 - read[deepest] / depth[deepest] == pytest.approx((1.2**2 / 4 + 0.9**2 / 8) / 3.0**2, abs=0.005)
    # the JAX form (the residuals of the fits) is the same operator
    import jax

    jax.config.update("jax_enable_x64", True)  # as warpwear.diagnose runs
    jnp = jax.numpy
    np.testing.assert_allclose(np.asarray(H.apply(jnp.asarray(depth), xp=jnp)), H.apply(depth), atol=1e-15)
    # a mesh scan is read at the node itself
    mesh = ScanData.from_mesh(trimesh.creation.icosphere(subdivisions=4, radius=20.0))
    np.testing.assert_array_equal(height_read_operator(mesh, nodes).apply(depth), depth)


def test_the_fits_compare_the_model_as_the_chain_reads_it_unless_told_not_to():
    """``DiagnoseOptions.scan_read`` (the default) makes the map residuals see ``H d`` (the chain's read of
    the model's map) for a scanned specimen, and the model's own map otherwise (off, or a specimen without
    scans)."""
    from types import SimpleNamespace

    from warpwear.diagnose.model import DiagnoseOptions
    from warpwear.diagnose.residuals import model_map
    from warpwear.diagnose.scans import ReadOperator

    n = 5
    half = ReadOperator(np.arange(n), np.arange(n), np.full(n, 0.5), n)
    pred = SimpleNamespace(deviation_mm=np.linspace(0.0, 0.2, n))
    meas = SimpleNamespace(map_reads={"A": half})
    on, off = DiagnoseOptions(), DiagnoseOptions(scan_read=False)
    np.testing.assert_allclose(model_map(pred, meas, on, "A"), 0.5 * pred.deviation_mm)
    np.testing.assert_array_equal(model_map(pred, meas, off, "A"), pred.deviation_mm)
    np.testing.assert_array_equal(model_map(pred, meas, on, "bundle"), pred.deviation_mm)


def test_specimens_aligned_side_by_side_give_the_maps_of_one_at_a_time(monkeypatch):
    """The example bundle's specimens aligned in threads of their own (each query on its share of the cores)
    give every map, noise, plane covariance and read operator of one specimen at a time, to the bit."""
    import dataclasses
    from pathlib import Path

    from warpwear.diagnose import load_bundle
    from warpwear.diagnose.measurements import InlayGrid, deviation_maps
    from warpwear.diagnose.scans import io

    bundle = load_bundle(Path(__file__).resolve().parents[1] / "examples" / "iso14243-1-bench")
    bundle = dataclasses.replace(bundle, scans=dict(list(bundle.scans.items())[:2]))
    grid = InlayGrid.of(bundle.load_config())
    outs = []
    for at_once in (1, 2):
        monkeypatch.setattr(io, "scan_threads", lambda n, k=at_once: (k, 1))
        outs.append(deviation_maps(bundle, grid))
    assert io.query_workers() == -1  # each thread's share ends with its specimen
    (maps1, sig1, planes1, reads1), (maps2, sig2, planes2, reads2) = outs
    assert list(maps1) == list(maps2) == list(bundle.scans)
    for s in maps1:
        assert np.array_equal(maps1[s], maps2[s], equal_nan=True) and np.array_equal(sig1[s], sig2[s])
        assert all(np.array_equal(a, b) for a, b in zip(planes1[s], planes2[s], strict=True))
        r1, r2 = reads1[s], reads2[s]
        assert all(np.array_equal(getattr(r1, k), getattr(r2, k)) for k in ("rows", "cols", "values", "n"))


def test_scan_threads_share_the_cores():
    """Three specimens on two cores: two at a time, one query thread each; one at a time where the queries
    are held to one thread (a study's process)."""
    import os

    from warpwear.diagnose.scans import io

    at_once, each = io.scan_threads(3)
    cores = len(os.sched_getaffinity(0))
    assert at_once == min(3, cores) and each == max(1, cores // at_once) or cores == 1
    io.set_query_workers(1)
    try:
        assert io.scan_threads(3) == (1, 1)
        with io.thread_query_workers(4):
            assert io.query_workers() == 4
        assert io.query_workers() == 1
    finally:
        io.set_query_workers(-1)


def test_read_operators_are_made_on_first_use_as_height_read_operator_makes_them(after_worn):
    """The scan chain's read operators of a diagnosis are made only where asked for (a diagnosis comparing
    node by node never does), each the operator :func:`height_read_operator` gives, kept, and picklable."""
    import pickle

    from warpwear.diagnose.scans import ReadOperators, height_read_operator

    xy = np.stack(np.meshgrid(np.linspace(-15, 15, 7), np.linspace(-25, 25, 9)), -1).reshape(-1, 2)
    reads = ReadOperators({"S1": after_worn, "S2": after_worn}, xy, radius_mm=1.2)
    assert len(reads) == 2 and list(reads) == ["S1", "S2"] and reads.get("S3") is None and not reads._made
    direct = height_read_operator(after_worn, xy, radius_mm=1.2)
    got = reads["S1"]
    assert list(reads._made) == ["S1"] and reads["S1"] is got
    for k in ("rows", "cols", "values"):
        assert np.array_equal(getattr(got, k), getattr(direct, k))
    again = pickle.loads(pickle.dumps(reads))
    assert np.array_equal(again["S2"].values, direct.values)


def test_map_noise_of_a_region_a_partial_scan_misses_in_part_is_pooled_over_all_of_it(rng):
    """Three specimens' maps share a region whose posterior half is twice as noisy as its anterior half;
    one scan missed the posterior half. The region's uncertainty is pooled over every node two or more
    scans measured, each with its degrees of freedom, not over the anterior half the three share (which
    would understate the posterior nodes' noise by half and call their residuals a misfit)."""
    from warpwear.diagnose.measurements import _map_noise

    n, quiet, loud = 400, 0.010, 0.020
    sigma = np.r_[np.full(n, quiet), np.full(n, loud)]
    maps = {k: 0.05 + rng.normal(0.0, 1.0, 2 * n) * sigma for k in ("W1", "W2", "W3")}
    maps["W1"][n:] = np.nan  # the partial scan
    labels = np.zeros(2 * n, int)
    got = _map_noise(maps, 0.02, {}, labels)
    # the anterior nodes have 2 degrees of freedom each, the posterior ones 1
    expected = np.sqrt((2 * quiet**2 + loud**2) / 3.0)
    for k in maps:
        assert np.allclose(got[k], got["W1"])
        assert abs(got[k][0] / expected - 1.0) < 0.15, (got[k][0], expected)
    # the shared half alone (the rule before) would give the quiet half's noise
    assert got["W1"][0] > 1.25 * quiet
