"""Retrieval analysis (`warpwear retrieval`): an explant scan of the built-in inlay with a known wear
dimple, in a random pose with scanner noise, is aligned to the design inlay; the penetration volume is
recovered within its stated uncertainty, and set beside a model run."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

SEED = int(os.environ["WARPWEAR_TEST_SEED"])


def _explant(grid, rng, **options):
    """A synthetic explant of the built-in inlay: a 5-mm-wide dimple 0.12 mm deep, 20-um noise, random pose."""
    from warpwear.diagnose.synthetic import explant_scan

    return explant_scan(grid, rng, **options)


@pytest.fixture(scope="module")
def case():
    from warpwear.diagnose.measurements import InlayGrid
    from warpwear.diagnose.retrieval import retrieval
    from warpwear.diagnose.trials import trial_config

    cfg = trial_config()
    grid = InlayGrid.of(cfg)
    scan, dev = _explant(grid, np.random.default_rng(SEED))
    return cfg, grid, dev, retrieval(scan, cfg)


def test_retrieval_recovers_the_penetration_volume_within_its_uncertainty(case):
    _, grid, dev, r = case
    ok = np.isfinite(r.deviation_mm)
    truth = float(np.sum(grid.areas[ok] * dev[ok]))
    print(
        f"volume {r.volume_mm3:.3f} +- {r.volume_std_mm3:.3f} (noise {r.noise_std_mm3:.3f}, alignment "
        f"{r.alignment_std_mm3:.3f}) mm^3, truth {truth:.3f}, node noise {r.node_noise_mm * 1e3:.1f} um"
    )
    assert r.covered_fraction > 0.95
    assert abs(r.volume_mm3 - truth) < 5 * r.volume_std_mm3
    assert r.volume_std_mm3 < 0.25 * truth
    # the map is the dimple plus noise of the stated size, up to the plane (height and tilt) the plateau's
    # alignment leaves uncertain, whose part of the volume is the alignment's share of volume_std_mm3 (checked
    # above). That plane alone can take the map's plain correlation with the dimple below 0.9: a tilt of 1.5
    # of its sigmas did (0.892 at WARPWEAR_TEST_SEED=55555, 0.93 to 0.98 over seeds 100-179), where the
    # correlation without it stays at 0.977 to 0.981 and the scatter about it at 0.9 to 1.3 node noises
    res = r.deviation_mm[ok] - dev[ok]
    A = np.column_stack([np.ones(ok.sum()), grid.nodes_xy[ok]])
    plane = A @ np.linalg.lstsq(A, res, rcond=None)[0]
    assert np.std(res - plane) < 2.0 * r.node_noise_mm
    assert np.corrcoef(r.deviation_mm[ok] - plane, dev[ok])[0, 1] > 0.95
    assert r.max_deviation_mm == pytest.approx(0.12, abs=0.05)


def test_retrieval_beside_a_model_run_and_the_cli(case, tmp_path):
    """A `warpwear run` folder whose last map is the dimple itself: the ratio retrieval / model is 1 within
    the uncertainty; the CLI writes retrieval.json and the figure."""
    import meshio

    from warpwear.cli import main
    from warpwear.diagnose.retrieval import model_beside
    from warpwear.diagnose.synthetic import _rotation, _scan, _seen_mesh

    cfg, grid, dev, r = case
    run = tmp_path / "run"
    run.mkdir()
    inlay = grid.implant.inlay
    pd = {"wear_mm": dev, "creep_mm": np.zeros_like(dev)}
    meshio.Mesh(inlay.points, [("triangle", inlay.triangles)], point_data=pd).write(run / "wear_0001.vtu")
    (run / "summary.json").write_text(json.dumps({"wear_volume_mm3": 1.0, "creep_volume_mm3": 0.0, "cycles": 5e6}))
    m = model_beside(r, run=run)
    assert m["ratio_retrieval_to_model"] == pytest.approx(
        1.0, abs=5 * r.volume_std_mm3 / m["penetration_volume_mm3"]
    )
    # the run's map is the dimple at the same nodes: the comparison is the retrieval's own against the dimple
    # (how close that is to the truth is the test above's)
    ok = np.isfinite(r.deviation_mm)
    assert m["map_correlation"] == pytest.approx(np.corrcoef(r.deviation_mm[ok], dev[ok])[0, 1], abs=1e-9)
    assert m["map_rms_difference_mm"] == pytest.approx(np.sqrt(np.mean((r.deviation_mm[ok] - dev[ok]) ** 2)))
    rng = np.random.default_rng(SEED + 1)
    scan = _scan(
        _seen_mesh(grid.implant),
        grid.nodes_xy,
        dev,
        rng,
        0.02,
        20_000,
        pose=(_rotation([0.02, 0.0, 0.1]), [1.0, 0, 0]),
    )
    path = tmp_path / "explant.ply"
    path.write_bytes(scan.to_trimesh().export(file_type="ply"))
    (tmp_path / "c.toml").write_text(
        "[implant]\ninlay_resolution_mm = 1.8\nfemur_resolution_mm = 1.0\n[loading]\nincrements = 50\n"
    )
    main(
        [
            "retrieval",
            str(path),
            "--config",
            str(tmp_path / "c.toml"),
            "--run",
            str(run),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    out = json.loads((tmp_path / "o" / "retrieval.json").read_text())
    # the CLI writes what the API finds for the same file ...
    from warpwear.config import load_config
    from warpwear.diagnose.retrieval import retrieval

    api = retrieval(path, load_config(tmp_path / "c.toml"))
    assert out["penetration_volume_mm3"] == pytest.approx(api.volume_mm3, rel=1e-9)
    # ... and that recovers the dimple as the accuracy test asks (5 of its standard uncertainties): this
    # scan is another draw than the fixture's, and comparing the two within 30 % failed for some seeds
    ok = np.isfinite(api.deviation_mm)
    truth = float(np.sum(grid.areas[ok] * dev[ok]))
    assert abs(api.volume_mm3 - truth) < 5 * api.volume_std_mm3, (api.volume_mm3, api.volume_std_mm3, truth)
    assert (tmp_path / "o" / "retrieval.png").exists()


def test_the_plateau_is_fitted_on_every_pair_but_spikes_and_the_uncertainty_study_runs(case):
    """The retrieval's stage-2 alignment (``reference_trim=1``, ``reference_reject_sigmas=4``) is the
    least-squares fit of the plateau's pairs within four robust sigmas: at its result their point-to-plane
    residuals are orthogonal to the fit's three directions (height, the two tilts), which the trimmed fit
    of a bundle's scans (a tenth of the pairs dropped) leaves them not; and
    ``studies/retrieval_uncertainty.py`` runs at its smoke size and reports a z-score per explant."""
    import sys
    from pathlib import Path

    from scipy.spatial import cKDTree

    from warpwear.diagnose.scans import ScanData, align_scans, default_reference_mask, register_to_model
    from warpwear.diagnose.scans.icp import _dense, robust_inliers

    cfg, grid, _, _ = case
    mesh = grid.implant.inlay_mesh
    design = ScanData.from_mesh(mesh, source="design inlay")
    scan, _ = _explant(grid, np.random.default_rng(SEED + 1))
    reg = register_to_model(scan, mesh, tol=1e-4, max_iterations=200)
    fix_p, fix_n = _dense(design.points, design.normals, design.faces, 0.5)
    ref = np.asarray(default_reference_mask(fix_p, fix_n), dtype=bool)
    ref_p, ref_n = fix_p[ref], fix_n[ref]
    tree = cKDTree(ref_p)
    centre = ref_p.mean(axis=0)

    def optimality(**options):
        ali = align_scans(design, reg.scan, tol=1e-9, max_iterations=200, **options)
        placed = ali.apply(reg.scan)
        pts = placed.points[np.asarray(default_reference_mask(placed.points, placed.normals), dtype=bool)]
        _, idx = tree.query(pts)
        n = ref_n[idx]
        r = np.einsum("ij,ij->i", pts - ref_p[idx], n)
        keep = robust_inliers(r, 4.0) if options.get("reference_reject_sigmas") else np.arange(len(r))
        J = np.column_stack([np.cross(pts - centre, n)[:, :2], n[:, 2]])[keep]  # rx, ry, tz
        return np.abs(J.T @ r[keep]) / (np.linalg.norm(J, axis=0) * np.linalg.norm(r[keep]))

    robust = optimality(reference_trim=1.0, reference_reject_sigmas=4.0)
    trimmed = optimality()
    print("normal equations, the retrieval's fit:", robust, "trimmed:", trimmed)
    assert robust.max() < 1e-3 < trimmed.max()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studies"))
    import retrieval_uncertainty

    out = retrieval_uncertainty.main(["--smoke", "--seed", str(SEED % 100_000)])
    assert out["explants"] == 3 and np.isfinite(out["rms_z"]) and out["mean_stated_std_mm3"] > 0


def test_spikes_on_the_plateau_do_not_move_the_retrieval(case):
    """Twenty-four points spread around the plateau 0.3 mm high (a scan artefact, 1 % of its points): the
    retrieval's volume moves by less than half its stated uncertainty, where a least-squares fit of every
    pair moves it by more than two. Over seeds 0-59: the retrieval moved by at most 0.34 of its stated
    uncertainty (RMS 0.12), least squares by 3.5 to 5.3 (with a random draw of the 24 points, which
    clusters, least squares moved by 1.8 to 7: the CI's seed of stop 29 failed the test)."""
    from warpwear.diagnose.retrieval import retrieval

    cfg, grid, _, _ = case
    clean, _ = _explant(grid, np.random.default_rng(SEED + 2))
    spiked, _ = _explant(grid, np.random.default_rng(SEED + 2), spikes=24)
    before, after = retrieval(clean, cfg), retrieval(spiked, cfg)
    plain = retrieval(spiked, cfg, reference_fit="least-squares")
    moved, moved_plain = after.volume_mm3 - before.volume_mm3, plain.volume_mm3 - before.volume_mm3
    print(f"volume {before.volume_mm3:.2f} +- {before.volume_std_mm3:.2f}; spikes move it {moved:+.2f}, "
          f"least squares of every pair {moved_plain:+.2f} mm^3")  # fmt: skip
    assert abs(moved) < 0.5 * before.volume_std_mm3 < 0.25 * abs(moved_plain)


def test_an_unknown_reference_fit_is_refused_before_any_work():
    from warpwear.diagnose.retrieval import REFERENCE_FITS, retrieval

    with pytest.raises(ValueError, match="one of robust, least-squares, trimmed"):
        retrieval("no-such-scan.ply", None, reference_fit="magic")
    assert REFERENCE_FITS["robust"] == {"reference_trim": 1.0, "reference_reject_sigmas": 4.0}
