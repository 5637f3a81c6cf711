"""Gradients through the wear-step loop, the sensitivity API and CLI, the inverse problem, and the
sensitivity studies at their --smoke size (CPU)."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

jax = pytest.importorskip("jax")

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, STUDIES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def smoke_problem():
    from warpwear.diff import CycleProblem
    from warpwear.jobs.sensitivity import study_config

    cfg = study_config(smoke=True)
    cfg = cfg.replace(
        wear=dataclasses.replace(cfg.wear, law="archard"), run=dataclasses.replace(cfg.run, cycles=3e5)
    )
    return CycleProblem(cfg)


def test_replay_reproduces_the_wear_simulation_and_its_gradient(smoke_problem):
    """The differentiable replay of the wear steps gives the Warp simulation's wear volume within 1e-4
    (both solve every cycle to the solver's tolerances, from different starting poses: measured 7e-6),
    and its gradient with the step lengths held fixed matches central differences of the replay within
    2 % (Archard law, smoke mesh: the wear scale, the axial-force scale and the friction coefficient)."""
    from warpwear.diff.wearloop import replay_wear, wear_after_cycles

    prob = smoke_problem
    steps, result, value_and_grad, theta = wear_after_cycles(prob)
    assert len(steps) >= 2
    v, g = value_and_grad(theta)
    assert float(v) == pytest.approx(result.wear_volume_mm3, rel=1e-4)

    freq = prob.bc0.frequency_Hz if prob.config.run.frequency_Hz is None else prob.config.run.frequency_Hz

    def f(th):
        return float(replay_wear(prob, th, steps, freq)["wear_volume_mm3"])

    for (grp, name), h in (
        (("model", "wear_scale"), 1e-3),
        (("scale", "axial_force_N"), 2.5e-3),
        (("model", "friction"), 1e-3),
    ):
        t_plus = jax.tree_util.tree_map(lambda x: x, theta)
        t_minus = jax.tree_util.tree_map(lambda x: x, theta)
        t_plus[grp][name] = theta[grp][name] + h
        t_minus[grp][name] = theta[grp][name] - h
        fd = (f(t_plus) - f(t_minus)) / (2 * h)
        ad = float(g[grp][name])
        print(f"{grp}.{name}: gradient {ad:.6e}, central difference {fd:.6e}")
        assert ad == pytest.approx(fd, rel=0.02)


def test_inverse_problem_recovers_a_random_hidden_offset(smoke_problem, rng):
    """A hidden AP offset (+-1 mm) and IE malrotation (+-2 deg) of the inlay, drawn at random (seeded;
    WARPWEAR_TEST_SEED overrides), are recovered from the wear map by L-BFGS-B on the JAX gradients
    within 0.02 mm and 0.05 deg."""
    seed = int(os.environ.get("WARPWEAR_TEST_SEED", rng.integers(1 << 30)))
    r = np.random.default_rng(seed)
    hidden = (float(r.uniform(-1.0, 1.0)), float(r.uniform(-2.0, 2.0)))
    print(f"seed {seed}: hidden AP {hidden[0]:+.4f} mm, IE {hidden[1]:+.4f} deg")
    out = _load("inverse_offset").recover(smoke_problem, hidden, methods=("L-BFGS-B",))
    res = out["L-BFGS-B"]
    print(f"recovered {res['x']} in {res['cycle_evaluations']} cycle evaluations")
    assert res["error"][0] < 0.02 and res["error"][1] < 0.05


def test_sensitivity_api_and_files(tmp_path):
    """sensitivity() returns the cycle and wear-loop gradients for every parameter; the results folder
    has its JSON and figures; the normalised table ranks real entries."""
    from warpwear.jobs.sensitivity import sensitivity, study_config, write_sensitivity_results

    cfg = study_config(smoke=True)
    cfg = cfg.replace(run=dataclasses.replace(cfg.run, cycles=2e5))
    res = sensitivity(cfg)
    assert res.cycle_volume_mm3 > 0 and res.wear_volume_mm3 > res.cycle_volume_mm3
    for group in ("samples", "offset", "scale", "phase_pct", "position", "model"):
        assert set(res.cycle_gradient[group]) == set(res.theta[group])
        assert set(res.wear_gradient[group]) == set(res.theta[group])
    # the wear-law scale enters linearly: its elasticity is exactly 1 for the cycle's wear
    rows = {(r["group"], r["name"]): r for r in res.table("cycle")}
    assert rows[("model", "wear_scale")]["normalised"] == pytest.approx(1.0, rel=1e-9)
    out = write_sensitivity_results(res, tmp_path / "sens")
    for name in ("sensitivity.json", "time_resolved.png", "tornado.png", "config.toml"):
        assert (out / name).is_file()


def test_sensitivity_cli(tmp_path, capsys):
    from warpwear.cli import main
    from warpwear.io import write_toml
    from warpwear.jobs.sensitivity import study_config

    cfg = tmp_path / "smoke.toml"
    write_toml(cfg, study_config(smoke=True).to_dict())
    main(["sensitivity", str(cfg), "--cycle-only", "--out", str(tmp_path / "s")])
    text = capsys.readouterr().out
    assert "cycle wear volume" in text and "largest normalised sensitivities" in text
    assert (tmp_path / "s" / "sensitivity.json").is_file()


def test_study_time_resolved_smoke(tmp_path):
    out = _load("sensitivity_time_resolved").main(["--smoke", "--cycle-only", "--out", str(tmp_path)])
    assert set(out["peaks_percent"]) == {"flexion_deg", "axial_force_N", "ap", "ie"}
    assert (tmp_path / "time_resolved.png").is_file()


def test_study_tornado_smoke(tmp_path):
    rows = _load("sensitivity_tornado").main(["--smoke", "--out", str(tmp_path)])
    assert len(rows) > 10 and (tmp_path / "tornado.png").is_file()


def test_study_inverse_offset_smoke():
    out = _load("inverse_offset").main(["--smoke"])
    lb, nm = out["L-BFGS-B"], out["Nelder-Mead"]
    assert lb["error"][0] < 0.02 and lb["error"][1] < 0.05
    # the gradient-driven search needs fewer cycle evaluations than the derivative-free one
    assert lb["cycle_evaluations"] < nm["cycle_evaluations"]


def test_bench_jax_smoke():
    out = _load("bench_jax").main(["--smoke", "--repeat", "1"])
    assert out["forward_s"] > 0 and out["forward_backward_s"] > 0 and out["increments"] == 40


def test_study_gradient_check_smoke():
    """The gradient-check study runs; under the Archard law its smoke parameters (flexion and axial
    scale, flexion phase, wear scale: smooth at the smoke mesh) agree within 2 % with the central
    difference at one of its two steps (the coarse smoke mesh adds finite-difference noise at one step or
    the other; the 2 % check at both converged steps is tests/test_diff.py, on the study mesh)."""
    rows = _load("gradient_check").main(["--smoke", "--law", "archard"])
    assert len(rows) == 4
    for r in rows:
        assert min(r["rel_h"], r["rel_h4"]) < 0.02, r


def test_adjoint_of_the_wear_run_matches_the_replay_without_solving(smoke_problem):
    """The explicit adjoint through the Warp wear run's recorded steps (what `warpwear sensitivity` uses)
    gives the gradient of the differentiable replay within 1e-3 on the leaves that carry the wear (the two
    linearise at solutions that agree to the solver's tolerance), solving no equilibrium, and takes the
    run's own foot points and cross-shear orientations (the same gradient as computing them); the replay's
    checkpointed backward pass solves each step once (its rematerialised steps reuse the solutions)."""
    from warpwear.build import wear_simulation
    from warpwear.diff import WearRecord, replay_wear, wear_gradient
    from warpwear.wear import compute

    prob = smoke_problem
    solves = []
    solve = prob.equilibrium._robust_solve
    prob.equilibrium._robust_solve = lambda bc: solves.append(1) or solve(bc)
    try:
        sim = wear_simulation(prob.setup)
        record = WearRecord(sim.frequency_Hz, model=sim.model)
        sim.run(on_step=record.on_step)
        assert len(record.feet) == len(record.steps)  # the run's own foot points, for the adjoint
        theta = prob.default_parameters()
        steps = [(s[0], s[1]) for s in record.steps]
        v, g = jax.value_and_grad(lambda th: replay_wear(prob, th, steps, sim.frequency_Hz)["wear_volume_mm3"])(
            theta
        )
        assert len(solves) == len(steps)
        adj = wear_gradient(prob, theta, record)
        assert len(solves) == len(steps)
        record.feet.clear()  # the adjoint computes the foot points itself: the same gradient
        prob.equilibrium.reset()
        own = wear_gradient(prob, theta, record)
        # and the principal orientation of the cross-shear too: the run's is that of the same fields
        launches = []
        launch = compute.launch_per_node
        compute.launch_per_node = lambda kernel, *a: launches.append(kernel.key) or launch(kernel, *a)
        try:
            kept = wear_gradient(prob, theta, record)
            assert not launches  # the recorded orientations, no cross-shear kernel
            assert len(record.principal) == len(record.steps)
            record.principal.clear()
            prob.equilibrium.reset()
            recomputed = wear_gradient(prob, theta, record)
            assert len(launches) == len(record.steps) + 1  # step 0 twice: its two cotangents
        finally:
            compute.launch_per_node = launch
    finally:
        prob.equilibrium._robust_solve = solve
    for a, b in zip(jax.tree_util.tree_leaves(kept), jax.tree_util.tree_leaves(recomputed), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        assert np.max(np.abs(a - b), initial=0.0) <= 1e-12 * np.max(np.abs(b), initial=0.0)
    for a, b in zip(jax.tree_util.tree_leaves(adj), jax.tree_util.tree_leaves(own), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        assert np.max(np.abs(a - b), initial=0.0) <= 1e-9 * np.max(np.abs(b), initial=0.0)
    assert adj["wear_volume_mm3"] == pytest.approx(float(v), rel=1e-4)
    for grp, name in (
        ("model", "wear_scale"),
        ("model", "friction"),
        ("scale", "flexion_deg"),
        ("position", "ap_mm"),
    ):
        assert float(adj["wear_gradient"][grp][name]) == pytest.approx(float(g[grp][name]), rel=1e-3)
    # the cycle gradient at the first step: the wear scale enters linearly (elasticity 1)
    assert float(adj["cycle_gradient"]["model"]["wear_scale"]) == pytest.approx(adj["cycle_volume_mm3"], rel=1e-12)


def test_sensitivity_cli_writes_csv_tables_with_units_and_progress(tmp_path, capsys):
    """`warpwear sensitivity --cycle-only` reports its stages on stderr, heads its table with what it is of,
    and writes the normalised table and the time-resolved gradients as CSV; sensitivity.json states the unit
    of every parameter and gradient (AP force control: samples.ap in N, its gradient in mm^3/N)."""
    import json

    from warpwear.cli import main
    from warpwear.io import read_csv_columns, write_toml
    from warpwear.jobs.sensitivity import study_config

    cfg = tmp_path / "smoke.toml"
    write_toml(cfg, study_config(smoke=True).to_dict())
    main(["sensitivity", str(cfg), "--cycle-only", "--out", str(tmp_path / "s")])
    io = capsys.readouterr()
    assert "sensitivity: cycle gradient" in io.err
    assert "normalised sensitivities of the wear of one cycle" in io.out and "wear wear" not in io.out
    table = read_csv_columns(tmp_path / "s" / "cycle_sensitivities.csv")
    assert {"group", "name", "unit", "gradient_mm3_per_unit", "gradient_unit", "normalised_percent"} <= set(table)
    rows = {(g, n): i for i, (g, n) in enumerate(zip(table["group"], table["name"], strict=True))}
    assert float(table["normalised_percent"][rows[("model", "wear_scale")]]) == pytest.approx(100.0, rel=1e-6)
    time_resolved = read_csv_columns(tmp_path / "s" / "time_resolved.csv")
    assert len(time_resolved["percent_cycle"]) == 40 and "d_cycle_wear_d_ap_mm3_per_N" in time_resolved
    data = json.loads((tmp_path / "s" / "sensitivity.json").read_text())
    assert data["parameter_units"]["samples"]["ap"] == "N"
    assert data["gradient_units"]["samples"]["ap"] == "mm^3/N"


def test_bench_sensitivity_smoke():
    """The benchmark of the command runs at its smoke size and reports time, CPU time and peak memory."""
    out = _load("bench_sensitivity").main(["--smoke", "--cycle-only"])
    assert out["wall_s"] > 0 and out["cpu_s"] > 0 and out["peak_rss_MB"] > 0 and "cycle" in out["stages_s"]
