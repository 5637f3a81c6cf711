"""The studies in studies/ run at their --smoke size and report what they claim."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, STUDIES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sphere_validation_smoke(capsys):
    """The sphere study reports second-order convergence of the force."""
    out = _load("sphere_validation").main(["--smoke"])
    assert out["order_force"] > 1.5
    assert "observed order" in capsys.readouterr().out


def test_mesh_convergence_smoke():
    """Peak pressure and contact area change by less than 2 % between the two smoke meshes."""
    rows = _load("mesh_convergence").main(["--smoke"])
    assert abs(rows[-1]["pressure_change"]) < 0.02
    assert abs(rows[-1]["area_change"]) < 0.02


@pytest.mark.parametrize("extra", [[]])
def test_contact_benchmark_smoke(extra):
    """The contact benchmark runs and reports its figures (timings are printed, never asserted)."""
    out = _load("bench_contact").main(["--smoke", "--no-numpy", *extra])
    assert out["nodes"] > 100 and out["increments"] == 40
    assert out["warm_newton_iterations"] >= 1


def test_batch_benchmark_smoke():
    """The batch benchmark runs three coarse runs batched and one by one, and they agree."""
    out = _load("bench_batch").main(["--smoke"])
    row = out["rows"][0]
    assert row["runs"] == 3 and row["failed"] == 0
    assert row["max_relative_difference"] < 1e-9


def test_solver_sweep_smoke():
    """The sweep over the diagnosis causes' bounds solves at its smoke size with no convergence stall."""
    out = _load("solver_sweep").main(["--smoke"])
    assert out["solves"] == 8 and out["stalls"] == 0


def test_identification_study_runs_case_major_and_resumes(tmp_path):
    """The identification study's cases come case-major (a study stopped early holds about as many cases of
    each effect), with the seeds of the serial study; its shards share the cases out, each case to one shard
    whatever is already done; and a case already written, or written by another machine since the start, is
    not run again."""
    mod = _load("diagnose_identification")
    effects = ["none", "wear-factor", "slope"]
    args = mod.argparse.Namespace(effects=effects, cases=3, smoke=False, seed=7, out=tmp_path, shard=None)
    todo = mod._todo(args)
    assert [(t, c) for _, t, c, _ in todo[:4]] == [("none", 0), ("wear-factor", 0), ("slope", 0), ("none", 1)]
    assert len(todo) == 9 and len({s for *_, s in todo}) == 9
    assert dict(((t, c), s) for _, t, c, s in todo)[("slope", 2)] == 7 + 1000 * 2 + 2
    shards = [mod._todo(mod.argparse.Namespace(**(vars(args) | {"shard": f"{i}/4"}))) for i in range(4)]
    assert sorted(sum(shards, []), key=str) == sorted(todo, key=str) and all(len(s) in (2, 3) for s in shards)
    (tmp_path / "wear-factor-001.json").write_text("{}")
    assert ("wear-factor", 1) not in [(t, c) for _, t, c, _ in mod._todo(args)]
    shard = mod._todo(mod.argparse.Namespace(**(vars(args) | {"shard": "1/4"})))
    assert shard == [item for item in shards[1] if item[1:3] != ("wear-factor", 1)]
    mod._Worker.state = {}  # a case written meanwhile (by a machine sharing the study) is not run again:
    mod._Worker.case("wear-factor", "wear-factor", 1, 7 + 1000 + 1, tmp_path)  # no model needed to skip it
    assert (tmp_path / "wear-factor-001.json").read_text() == "{}"


def test_identification_table_per_effect_of_two_runs(tmp_path, capsys):
    """``compare_identification.py --table``: per effect, the cases both runs hold and how many each named
    and recovered, counted from the case files (one case changed to a miss in the second run is counted
    there alone)."""
    import json
    import shutil

    root = Path(__file__).resolve().parents[1] / "docs"
    mod = _load("compare_identification")
    other = tmp_path / "other"
    shutil.copytree(root / "identification-h100", other)
    row = json.loads((other / "fluid-uptake-002.json").read_text())
    row |= {"identified": False, "recovered": False}
    (other / "fluid-uptake-002.json").write_text(json.dumps(row))
    out = mod.main([str(root / "identification"), str(other), "--table"])
    table = {r["effect"]: r for r in out["table"]}
    assert sum(r["cases"] for r in table.values()) == 8
    fu = table["fluid-uptake"]
    assert fu["identified_a"] == fu["cases"] and fu["identified_b"] == fu["cases"] - 1
    assert fu["recovered_b"] == fu["recovered_a"] - 1
    assert "| fluid-uptake |" in capsys.readouterr().out


def test_identification_on_an_h100_agrees_with_the_cpu_case_by_case(tmp_path):
    """The H100 shard of the identification study (docs/identification-h100/) has the CPU's verdicts, named
    causes and fitted values (1e-4); a case whose verdict or fitted value is changed is found."""
    import json
    import shutil

    root = Path(__file__).resolve().parents[1] / "docs"
    compare = _load("compare_identification").compare
    out = compare(root / "identification", root / "identification-h100")
    assert out["agree"] and len(out["rows"]) == 8
    assert max(r["fitted_rel"] for r in out["rows"]) < 1e-5
    for change in ("verdict", "fitted"):
        other = tmp_path / change
        shutil.copytree(root / "identification-h100", other)
        f = other / "fluid-uptake-002.json"
        row = json.loads(f.read_text())
        if change == "verdict":
            row["verdict"] = "no significant discrepancy"
        else:
            row["fitted"] = {k: v * 1.001 for k, v in row["fitted"].items()}
        f.write_text(json.dumps(row))
        bad = compare(root / "identification", other)
        assert not bad["agree"], change
        assert [r["case"] for r in bad["rows"] if not r["verdict"] or r["fitted_rel"] > 1e-4] == [
            "fluid-uptake-002"
        ]
