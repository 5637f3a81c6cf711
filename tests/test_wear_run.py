"""The main job: 5 million cycles of wear and creep, convergence, checkpoint and resume, results files."""

from __future__ import annotations

import dataclasses
import json

import meshio
import numpy as np
import pytest

from warpwear.config import Config
from warpwear.jobs.wear import checkpoint_path, run_wear


@pytest.fixture(scope="module")
def baseline():
    """The default run: built-in implant, ISO 14243-1, 200 increments, 0.01 mm steps, 5 million cycles."""
    return run_wear(Config.default())


def _variant(**changes) -> Config:
    base = Config.default()
    out = {}
    for section, kv in changes.items():
        out[section] = dataclasses.replace(getattr(base, section), **kv)
    return base.replace(**out)


def test_iso_wear_rate_is_in_the_range_of_this_law(baseline):
    """Built-in implant, ISO 14243-1: a wear rate of the order this law gives for such implants (1-10s mm^3/Mc)."""
    s = baseline.summary()
    print(
        f"ISO 14243-1, built-in implant: wear rate {s['wear_rate_mm3_per_Mc']:.2f} mm^3/Mc, "
        f"{s['wear_volume_mm3']:.1f} mm^3 and {s['mass_loss_mg']:.1f} mg after {s['cycles']:.0f} cycles, "
        f"creep {s['creep_volume_mm3']:.2f} mm^3, {s['wear_steps']} steps, {s['runtime_s']:.1f} s"
    )
    assert 1.0 <= s["wear_rate_mm3_per_Mc"] <= 20.0
    assert s["cycles"] == pytest.approx(5e6)
    assert s["mass_loss_mg"] == pytest.approx(s["wear_volume_mm3"] * 0.935, rel=1e-12)


def test_wear_never_decreases_and_steps_move_the_surface_by_the_step_depth(baseline):
    """Wear volume and depth are monotone; every step but the last moves the deepest node by 0.01 mm."""
    h = baseline.state.history
    vols = np.array([r.wear_volume_mm3 for r in h])
    assert np.all(np.diff(vols) >= 0)
    prev_w, prev_c = np.zeros_like(baseline.state.wear_mm), np.zeros_like(baseline.state.creep_mm)
    for (_, w, c), rec in zip(baseline.state.snapshots[1:], h, strict=True):
        assert np.all(w >= prev_w - 1e-15) and np.all(c >= prev_c - 1e-15)
        if rec.limited_by != "end":
            step = max((w - prev_w).max(), (c - prev_c).max())
            assert step == pytest.approx(0.01, rel=0.02)  # rounded down to whole cycles
        prev_w, prev_c = w, c
    # creep hardens with time: the first step adds the most creep (the paper's first step, 990 cycles, was
    # limited by creep; on the built-in UC the wear reaches 0.01 mm first: its peak pressure is 24 MPa)
    creep_added = np.diff([0.0] + [r.creep_volume_mm3 for r in h])
    assert creep_added[0] == creep_added.max()
    assert h[0].cycles < h[-2].cycles


def test_every_step_after_the_first_starts_warm(baseline):
    """The first step starts cold (the sequential sweep: no Newton iteration of the whole cycle); the
    second converges from the first step's poses within its own cap, the later ones from the extrapolated
    poses within theirs: none falls back to a cold start."""
    from warpwear.wear.simulate import _FIRST_WARM_ITERATIONS, _WARM_ITERATIONS

    iterations = [r.newton_iterations for r in baseline.state.history]
    assert iterations[0] == 0
    assert 1 <= iterations[1] <= _FIRST_WARM_ITERATIONS
    assert all(1 <= it <= _WARM_ITERATIONS for it in iterations[2:])


def test_more_increments_change_the_wear_by_less_than_0_2_percent(baseline):
    """200 against 400 increments per cycle changes the 5-MC wear volume by less than 0.2 %."""
    fine = run_wear(_variant(loading={"increments": 400}))
    change = fine.wear_volume_mm3 / baseline.wear_volume_mm3 - 1
    print(
        f"400 increments: {fine.wear_volume_mm3:.4f} mm^3 against {baseline.wear_volume_mm3:.4f} ({100 * change:+.3f} %)"
    )
    assert abs(change) < 0.002


def test_halving_the_step_depth_changes_the_wear_by_less_than_2_percent(baseline):
    """A 0.005 mm step against the 0.01 mm step changes the 5-MC wear volume by less than 2 %."""
    fine = run_wear(_variant(run={"step_depth_mm": 0.005}))
    change = fine.wear_volume_mm3 / baseline.wear_volume_mm3 - 1
    print(
        f"0.005 mm steps: {fine.wear_volume_mm3:.4f} mm^3 ({100 * change:+.3f} %), {fine.summary()['wear_steps']} steps"
    )
    assert abs(change) < 0.02


def test_mesh_refinement_changes_the_wear_by_less_than_2_percent(baseline):
    """Inlay 0.6 mm (femur 0.35 mm) against 0.9 mm (0.5 mm) changes the 5-MC wear volume by less than 2 %."""
    fine = run_wear(_variant(implant={"inlay_resolution_mm": 0.6, "femur_resolution_mm": 0.35}))
    change = fine.wear_volume_mm3 / baseline.wear_volume_mm3 - 1
    print(f"0.6 mm mesh: {fine.wear_volume_mm3:.4f} mm^3 ({100 * change:+.3f} %)")
    assert abs(change) < 0.02


def _small(cycles: float = 2e6) -> Config:
    return Config.from_dict(
        {
            "implant": {"inlay_resolution_mm": 1.8, "femur_resolution_mm": 1.0},
            # 40 increments are too coarse for the toe-off with the standard's ISO signs: the tibia moves 3 mm
            # AP and 3.6 deg IE within one increment under 168 N, past what Newton resolves (issue 10)
            "loading": {"increments": 50},
            "run": {"cycles": cycles},
            "output": {"vtu": True, "figures": False},
        }
    )


def test_killed_and_resumed_run_gives_the_same_wear(tmp_path, monkeypatch):
    """A run killed after three steps and resumed gives exactly the wear of an uninterrupted run; nothing
    half-written is left behind by the killed run."""
    from warpwear.wear import simulate

    cfg = _small()
    full = run_wear(cfg, out_dir=tmp_path / "full")
    out = tmp_path / "killed"
    real_step = simulate.WearSimulation.step
    calls = {"n": 0}

    def dying_step(self, state):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt("killed")
        return real_step(self, state)

    monkeypatch.setattr(simulate.WearSimulation, "step", dying_step)
    with pytest.raises(KeyboardInterrupt):
        run_wear(cfg, out_dir=out)
    monkeypatch.setattr(simulate.WearSimulation, "step", real_step)
    assert not out.exists() and checkpoint_path(out).exists()
    resumed = run_wear(cfg, out_dir=out, resume=True)
    assert resumed.wear_volume_mm3 == full.wear_volume_mm3
    assert resumed.creep_volume_mm3 == full.creep_volume_mm3
    assert len(resumed.state.history) == len(full.state.history)
    assert not checkpoint_path(out).exists()
    assert json.loads((out / "summary.json").read_text())["wear_steps"] == len(full.state.history)


def test_resume_refuses_a_checkpoint_of_another_configuration(tmp_path):
    """Resuming with a changed configuration is refused (the checkpoint is tied to the configuration)."""
    from warpwear.build import setup, wear_simulation
    from warpwear.errors import CheckpointError
    from warpwear.wear.simulate import WearState

    cfg = _small(1e5)
    sim = wear_simulation(setup(cfg))
    state, _, _ = sim.step(WearState.initial(sim.base.node_count))
    state.save(checkpoint_path(tmp_path / "r"), sim.fingerprint)
    other = cfg.replace(contact=dataclasses.replace(cfg.contact, friction_coefficient=0.06))
    with pytest.raises(CheckpointError, match="another configuration"):
        run_wear(other, out_dir=tmp_path / "r", resume=True)


def test_run_command_writes_the_results_folder(tmp_path):
    """`warpwear run` writes summary, history, maps and the VTU time series with one frame per wear step."""
    from warpwear.cli import main
    from warpwear.io import write_toml

    cfg = tmp_path / "small.toml"
    write_toml(
        cfg,
        {
            "implant": {"inlay_resolution_mm": 1.8, "femur_resolution_mm": 1.0},
            "loading": {"increments": 50},
            "run": {"cycles": 1e6},
        },
    )
    out = tmp_path / "run"
    main(["run", str(cfg), "--out", str(out), "--quiet"])
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "wear_rate_mm3_per_Mc",
        "wear_volume_mm3",
        "creep_volume_mm3",
        "mass_loss_mg",
        "cycles",
        "wear_steps",
        "max_wear_depth_mm",
        "max_creep_mm",
        "runtime_s",
        "device",
    ):
        assert key in s
    assert s["cycles"] == pytest.approx(1e6)
    for name in (
        "maps.png",
        "volume.png",
        "cycle.png",
        "history.csv",
        "kinematics.csv",
        "config.toml",
        "wear.pvd",
    ):
        assert (out / name).exists(), name
    vtus = sorted(out.glob("wear_*.vtu"))
    assert len(vtus) == s["wear_steps"] + 1
    last = meshio.read(vtus[-1])
    np.testing.assert_allclose(last.point_data["wear_mm"].max(), s["max_wear_depth_mm"], rtol=1e-12)
