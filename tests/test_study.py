"""Studies: the study file's checks, the designs, the sensitivity indices against analytic functions,
and a study of real wear runs on a Dask LocalCluster that survives a killed worker, records a failing
run and resumes."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from warpwear.config import Config
from warpwear.errors import ConfigError
from warpwear.jobs.study import run_study
from warpwear.study import load_study
from warpwear.study.spec import Parameter, RunnerSpec, StudySpec

SEED = int(os.environ.get("WARPWEAR_TEST_SEED", "0"))

BASE = """
[implant]
inlay_resolution_mm = 1.5
femur_resolution_mm = 1.0
[loading]
increments = 40
[run]
cycles = 1e5
"""


def _write(tmp_path: Path, text: str, base: str = BASE) -> Path:
    (tmp_path / "base.toml").write_text(base)
    p = tmp_path / "study.toml"
    p.write_text(text)
    return p


GOOD = """
[study]
base = "base.toml"
samples = 4
[parameters."implant.position.ap_mm"]
distribution = "uniform"
low = -2.0
high = 2.0
"""


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GOOD + "[stuff]\na = 1\n", "unknown table [stuff]"),
        (GOOD.replace("samples = 4", "samples = 4\ncolour = 1"), "unknown key [study] colour"),
        (GOOD.replace("samples = 4", 'design = "fancy"'), "design = 'fancy'"),
        (GOOD.replace("samples = 4", "samples = 0"), "samples = 0"),
        (GOOD.replace("high = 2.0", ""), "needs high"),
        (GOOD.replace("low = -2.0", "low = 3.0"), "must be smaller than high"),
        (
            GOOD.replace('"implant.position.ap_mm"', '"implant.position.apmm"'),
            "unknown key [implant.position] apmm",
        ),
        (GOOD.replace("high = 2.0", "high = 40.0"), "[implant.position] ap_mm = 40.0"),
        (GOOD.replace("samples = 4", 'sensitivity = "sobol"'), 'needs design = "saltelli"'),
        (GOOD + '[runner]\nkind = "slurm"\n', "[runner] kind = 'slurm'"),
        (GOOD.replace('distribution = "uniform"', 'distribution = "normal"'), "needs mean, std"),
        ('[study]\nbase = "base.toml"\n', "no [parameters"),
    ],
)
def test_bad_study_files_are_refused_with_the_key_and_the_remedy(tmp_path, text, message):
    """Every bad value of a study file is a ConfigError naming the file and the key."""
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_study(p)
    assert message in str(err.value)
    assert str(p) in str(err.value)


def test_a_study_file_that_is_not_utf8_is_refused(tmp_path):
    """A study file in another encoding says so."""
    p = tmp_path / "study.toml"
    p.write_bytes(GOOD.encode("utf-8") + "# caf\xe9\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_study(p)


def _ishigami(values, base, outputs, device):
    x1, x2, x3 = values["x1"], values["x2"], values["x3"]
    y = math.sin(x1) + 7.0 * math.sin(x2) ** 2 + 0.1 * x3**4 * math.sin(x1)
    return {"status": "ok", "error": "", "y": y, "seconds": 0.0}


def _analytic_spec(design: str, samples: int, seed: int) -> StudySpec:
    params = tuple(
        Parameter(key=k, distribution="uniform", low=-math.pi, high=math.pi) for k in ("x1", "x2", "x3")
    )
    return StudySpec(
        name="ishigami",
        base=Config.default(),
        parameters=params,
        design=design,
        samples=samples,
        seed=seed,
        outputs=("y",),
        runner=RunnerSpec(batch=4096),
    )


# Ishigami-Homma function, a = 7, b = 0.1: exact first-order and total indices (Saltelli et al., Global
# Sensitivity Analysis: The Primer, 2008, sec. 4.9; Ishigami & Homma 1990)
ISHIGAMI_S1 = np.array([0.3139, 0.4424, 0.0])
ISHIGAMI_ST = np.array([0.5576, 0.4424, 0.2437])


def _by_index(rows, name):
    return np.array([r["value"] for r in rows if r["index"] == name]), np.array(
        [r["confidence"] for r in rows if r["index"] == name]
    )


def test_sobol_indices_of_the_ishigami_function_match_their_closed_form():
    """The saltelli design's Sobol indices of a known function agree with the exact ones within their
    bootstrap confidence (and 0.06 absolute at worst)."""
    res = run_study(_analytic_spec("saltelli", 2048, SEED % 1000), evaluate=_ishigami)
    s1, s1c = _by_index(res.indices, "S1")
    st, stc = _by_index(res.indices, "ST")
    assert np.all(np.abs(s1 - ISHIGAMI_S1) < np.maximum(0.06, 2 * s1c)), (s1, s1c)
    assert np.all(np.abs(st - ISHIGAMI_ST) < np.maximum(0.06, 2 * stc)), (st, stc)
    assert res.statistics["ok"] == 2048 * 5


def test_given_data_indices_of_the_ishigami_function_from_a_latin_hypercube():
    """The first-order indices estimated from a plain Latin hypercube agree with the exact ones."""
    res = run_study(_analytic_spec("lhs", 4000, SEED % 1000), evaluate=_ishigami)
    s1, _ = _by_index(res.indices, "S1")
    assert np.all(np.abs(s1 - ISHIGAMI_S1) < 0.05), s1


def test_designs_cover_the_distributions():
    """Each design's values follow the parameter's distribution (uniform range, normal moments, grid levels)."""
    from warpwear.study.sampling import design_points

    params = (
        Parameter(key="a", distribution="uniform", low=2.0, high=4.0),
        Parameter(key="b", distribution="normal", mean=1.0, std=0.1),
        Parameter(key="c", distribution="values", values=("p", "q")),
    )
    for design in ("random", "lhs", "sobol"):
        spec = StudySpec(
            name="d", base=Config.default(), parameters=params, design=design, samples=1024, seed=SEED
        )
        _, values = design_points(spec)
        a = np.array([v["a"] for v in values])
        b = np.array([v["b"] for v in values])
        assert 2.0 <= a.min() and a.max() <= 4.0 and abs(a.mean() - 3.0) < 0.05
        assert abs(b.mean() - 1.0) < 0.01 and abs(b.std() - 0.1) < 0.01 and np.ptp(b) <= 0.6 + 1e-9
        assert {v["c"] for v in values} == {"p", "q"}
    spec = StudySpec(name="g", base=Config.default(), parameters=params[::2], design="grid", samples=1)
    _, values = design_points(spec)
    assert [(v["a"], v["c"]) for v in values] == [(x, c) for x in (2.0, 3.0, 4.0) for c in ("p", "q")]


def test_position_offset_of_the_config_moves_the_inlay_as_the_differentiable_cycle_does():
    """[implant.position] places the inlay exactly as CycleProblem's position parameters do."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from warpwear.build import setup
    from warpwear.config import InlayPosition
    from warpwear.frame import inlay_placement

    jax.config.update("jax_enable_x64", True)
    cfg = Config.default()
    pos = InlayPosition(ap_mm=1.3, ml_mm=-0.7, ie_deg=2.5, slope_deg=3.0)
    moved = setup(cfg.replace(implant=dataclasses.replace(cfg.implant, position=pos))).implant.inlay
    base = setup(cfg).implant.inlay
    R, t = inlay_placement(*(jnp.asarray(v) for v in (1.3, -0.7, 2.5, 3.0)), xp=jnp)
    np.testing.assert_allclose(moved.points, np.asarray(base.points @ R.T + t), atol=1e-12)
    np.testing.assert_allclose(moved.normals, np.asarray(base.normals @ R.T), atol=1e-12)
    # a posterior slope moves posterior points down
    sloped = setup(cfg.replace(implant=dataclasses.replace(cfg.implant, position=InlayPosition(slope_deg=3.0))))
    post = base.points[:, 0] < -10
    assert np.all(sloped.implant.inlay.points[post, 2] < base.points[post, 2])


DASK_STUDY = """
[study]
name = "positioning on a LocalCluster"
base = "base.toml"
design = "grid"
outputs = ["wear_rate_mm3_per_Mc", "wear_volume_mm3", "peak_pressure_MPa"]
[runner]
kind = "dask"
workers = 2
[parameters."implant.position.ap_mm"]
values = [-1.8, -1.6, -1.4, -1.2, -1.0, -0.8, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 14.9]
"""


def _dies_once(values, base, outputs, device, marker=None, index_to_kill=None):
    """The warpwear run, except that the worker that first meets ``index_to_kill`` dies (os._exit)."""
    from warpwear.study.runner import warpwear_run
    from warpwear.warp_runtime import cpu_threads

    if values.get("implant.position.ap_mm") == index_to_kill and not os.path.exists(marker):
        Path(marker).write_text("killed")
        os._exit(1)
    if cpu_threads() != 1:  # [runner] threads_per_worker, in the worker that replaced the killed one too
        raise RuntimeError(f"the worker splits its launches over {cpu_threads()} threads, not 1")
    return warpwear_run(values, base, outputs, device)


def test_dask_study_survives_a_killed_worker_records_a_failing_run_and_resumes(tmp_path):
    """A 20-run study of real wear runs on a LocalCluster of 2 workers: a worker killed mid-study is
    replaced (with the thread count of the others) and its run done again; the run that dislocates the
    joint is recorded as failed; the table has every run."""
    pytest.importorskip("distributed")
    import cloudpickle

    from warpwear.jobs.study import checkpoint_folder

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    spec = load_study(_write(tmp_path, DASK_STUDY))
    marker = tmp_path / "killed.txt"
    evaluate = _functools_partial(_dies_once, marker=str(marker), index_to_kill=0.4)
    res = run_study(spec, out_dir=tmp_path / "out", evaluate=evaluate)
    df = res.table
    assert marker.exists(), "the worker was never killed"
    assert len(df) == 20 and set(df["status"]) == {"ok", "failed"}
    failed = df[df["status"] == "failed"]
    # the run that puts the inlay 14.9 mm anterior dislocates the joint; every failure is a contact failure
    # with its message (none is a lost worker or a missing run)
    assert 14.9 in list(failed["implant.position.ap_mm"])
    assert "DislocationError" in failed[failed["implant.position.ap_mm"] == 14.9]["error"].iloc[0]
    assert all(e.split(":")[0] in ("DislocationError", "ConvergenceError") for e in failed["error"]), failed[
        "error"
    ]
    assert len(failed) <= 5, failed[["implant.position.ap_mm", "error"]].to_string()
    ok = df[df["status"] == "ok"]
    assert np.all(np.isfinite(ok["wear_rate_mm3_per_Mc"])) and np.all(ok["wear_rate_mm3_per_Mc"] > 0)
    for name in ("runs.csv", "runs.parquet", "study.json", "histograms.png", "scatter.png", "study.toml"):
        assert (tmp_path / "out" / name).is_file(), name
    assert not checkpoint_folder(tmp_path / "out").exists()


class _Stop(Exception):
    pass


def _stop_after(values, base, outputs, device, calls=None, limit=10):
    if len(calls) >= limit:
        raise _Stop("interrupted")
    calls.append(values)
    return _ishigami(values, base, outputs, device)


def test_an_interrupted_study_resumes_with_only_the_missing_runs(tmp_path):
    """Killed after 10 of 30 runs, a study resumed runs the other 20 and gives the uninterrupted table;
    resuming into a folder of another study is refused."""
    import dataclasses

    from warpwear.jobs.study import checkpoint_folder
    from warpwear.study.runner import completed_runs

    spec = dataclasses.replace(_analytic_spec("lhs", 30, SEED), runner=RunnerSpec(batch=1))
    with pytest.raises(_Stop):
        run_study(spec, out_dir=tmp_path / "s", evaluate=_functools_partial(_stop_after, calls=[], limit=10))
    assert len(completed_runs(checkpoint_folder(tmp_path / "s"))) == 10
    with pytest.raises(ConfigError, match="--resume"):
        run_study(spec, out_dir=tmp_path / "s", evaluate=_ishigami)
    other = dataclasses.replace(spec, seed=spec.seed + 1)
    with pytest.raises(ConfigError, match="another study"):
        run_study(other, out_dir=tmp_path / "s", resume=True, evaluate=_ishigami)
    calls = []
    again = run_study(
        spec, out_dir=tmp_path / "s", resume=True, evaluate=_functools_partial(_stop_after, calls=calls, limit=99)
    )
    whole = run_study(spec, evaluate=_ishigami)
    assert len(calls) == 20
    np.testing.assert_allclose(again.table["y"], whole.table["y"], rtol=1e-12)
    assert (tmp_path / "s" / "runs.csv").is_file() and not checkpoint_folder(tmp_path / "s").exists()


def _functools_partial(f, **kw):
    import functools

    return functools.partial(f, **kw)


def test_local_gradient_of_a_position_key_is_the_derivative_of_the_positioned_run():
    """The local (JAX) row of a study for implant.position.ap_mm equals the central difference of the
    cycle wear of the configuration moved by that key: the key and the gradient leaf are one input.
    Under the Archard law, whose wear is smooth in the contact fields (under k(CS, CP) the cross-shear is
    only piecewise smooth in the position: see tests/test_diff.py)."""
    import dataclasses

    from warpwear.config import InlayPosition
    from warpwear.diff import CycleProblem
    from warpwear.study.analysis import local_gradients

    # the default mesh (on the 1.5 mm smoke mesh the central difference of a position moves by 5-15 %
    # between steps of 0.1 and 0.0125 mm) and the restraint's springs acting from the reference position
    # on (inside its free zones a finite difference measures a secant: tests/test_diff.py, "Which loading")
    base = Config.from_dict(
        {
            "loading": {"restraints": {"ap_dead_zone_mm": 0.0, "ie_dead_zone_deg": 0.0}},
            "wear": {"law": "archard"},
        }
    )
    par = Parameter(key="implant.position.ap_mm", distribution="uniform", low=-1.0, high=1.0)
    spec = StudySpec(name="local", base=base, parameters=(par,), design="lhs", samples=4)
    (row,) = local_gradients(spec)

    def volume(ap):
        cfg = base.replace(implant=dataclasses.replace(base.implant, position=InlayPosition(ap_mm=ap)))
        prob = CycleProblem(cfg)
        return float(prob.cycle(prob.default_parameters())["volume_mm3"])

    h, v0 = 0.05, volume(0.0)
    fd = (volume(h) - volume(-h)) / (2 * h) * (2.0 / np.sqrt(12.0)) / v0
    assert row["value"] == pytest.approx(fd, rel=0.03)


def test_the_example_studies_are_valid_study_files():
    """The positioning studies of examples/ read and check (every range accepted by the configuration)."""
    root = Path(__file__).resolve().parents[1] / "examples" / "positioning-study"
    for name in ("iso14243-1.toml", "level-walking.toml"):
        spec = load_study(root / name)
        assert {p.key for p in spec.parameters} >= {"implant.position.ap_mm", "loading.scale.ie"}
        assert spec.base.loading.kind in ("iso14243-1", "level-walking")
