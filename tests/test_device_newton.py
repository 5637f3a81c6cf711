"""The device-side cyclic Newton solve against its NumPy twin, and many runs in one solve against each alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import warp as wp
from warpwear.kernels.contact_funcs import mat66d, vec6d
from warpwear.kernels.cycle_residual import applied_force, applied_tangent, restraint

from warpwear.contact.loads import external_generalized_force, restraint_generalized_force


@wp.kernel
def _loads_twin(
    poses: wp.array(dtype=vec6d),
    loads: wp.array2d(dtype=wp.float64),
    rd: wp.array(dtype=wp.float64),
    ri: wp.array(dtype=wp.int32),
    Q: wp.array(dtype=vec6d),
    J: wp.array(dtype=mat66d),
):
    k = wp.tid()
    q = poses[k]
    rs = restraint(q, rd, ri)
    Qk = applied_force(q, loads[k], rd)
    Jk = applied_tangent(q, loads[k], rd)
    Qk[0] = Qk[0] + rs[0]
    Jk[0, 0] = Jk[0, 0] + rs[1]
    Qk[3] = Qk[3] + rs[2]
    Jk[3, 3] = Jk[3, 3] + rs[3]
    Q[k] = Qk
    J[k] = Jk


@pytest.fixture(scope="module")
def coarse():
    """The coarse study model (inlay 1.8 mm, femur 1.0 mm) under ISO 14243-1 at 40 increments."""
    from warpwear.contact.model import ContactParams, ElasticFoundation
    from warpwear.implant import Implant
    from warpwear.waveforms import iso14243_1

    imp = Implant.builtin(inlay_resolution_mm=1.8, femur_resolution_mm=1.0)
    bc = iso14243_1().resample(40)
    return imp, bc, ElasticFoundation(imp.femur, imp.inlay, ContactParams())


def test_device_loads_equal_the_numpy_loads(rng):
    """The applied loads, the ISO restraint and their tangents of the device kernels equal loads.py."""
    from warpwear.contact.device_newton import RunProblem, _run_data
    from warpwear.contact.solver import SolverParams
    from warpwear.waveforms import iso14243_1

    bc = iso14243_1().resample(30)
    bc = dataclasses.replace(bc, modes=dict(bc.modes, ml="force", vv="force"),
                             targets=dict(bc.targets, ml=rng.normal(0, 20, 30), vv=rng.normal(0, 2, 30)))  # fmt: skip
    poses = rng.normal(scale=[4.0, 2.0, 1.0, 0.2, 0.05, 0.5], size=(30, 6))
    rd, ri, loads = _run_data(RunProblem(bc, SolverParams(), poses, axial_y_mm=3.1))
    Q = wp.zeros(30, dtype=vec6d)
    J = wp.zeros(30, dtype=mat66d)
    arr = lambda a, t: wp.array(a, dtype=t)  # noqa: E731
    wp.launch(_loads_twin, dim=30, inputs=[arr(poses, vec6d), arr(loads, wp.float64), arr(rd, wp.float64),
                                           arr(ri, wp.int32), Q, J])  # fmt: skip
    applied = {d: np.asarray(bc.targets[d]) for d in ("ap", "ml", "ie", "vv") if bc.modes[d] == "force"}
    Qe, Je = external_generalized_force(
        poses, bc.axial_force_N, applied, axial_point_xy=(bc.axial_force_ap_offset_mm, 3.1)
    )
    Qr, Jr = restraint_generalized_force(poses, bc.restraints, bc.modes)
    np.testing.assert_allclose(Q.numpy(), Qe + Qr, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(J.numpy(), Je + Jr, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("start", ["cold", "warm"])
def test_device_newton_follows_the_host_newton(coarse, start):
    """From the same start, the device solve takes the same iterations as its NumPy twin (the worst
    residual of every iteration to 1e-9 of the first: near the solution it is a difference of forces
    a million times larger, rounded) and ends at the same poses."""
    from warpwear.contact.newton import host_cyclic_newton
    from warpwear.contact.solver import SolverParams, _cyclic_newton, prescribed_poses, solve_cycle
    from warpwear.contact.sweep import lift_and_drop

    imp, bc, model = coarse
    model.set_time_step(1.0 / (bc.frequency_Hz * bc.increments))
    if start == "cold":
        poses = lift_and_drop(model, prescribed_poses(bc), 0.03)
    else:
        poses = solve_cycle(model, bc).poses + np.array([0.2, 0.0, 0.01, 0.01, 0.002, 0.0])
    runs = []
    for solve in (host_cyclic_newton, _cyclic_newton):
        model.reset()
        runs.append(solve(model, bc, SolverParams(), poses.copy(), None))
    host, dev = runs
    assert host.converged and dev.converged and host.iterations == dev.iterations
    np.testing.assert_allclose(dev.history, host.history, rtol=1e-9, atol=1e-9 * host.history[0])
    # the same poses to 1e-8 mm / rad, a thousandth of what the solver's force tolerance resolves (0.1 N
    # on a contact stiffness of about 1e4 N/mm): the two round differently, and the module's model keeps
    # the foot faces of whichever tests ran before on it as the seeds of its walks (the same faces, other
    # rounding), so an increment whose tangent is nearly singular once differed by 2.2e-9 (CI, 2026-12-17)
    np.testing.assert_allclose(dev.poses, host.poses, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(dev.converged_at, host.converged_at)


def test_runs_solved_together_equal_each_solved_alone(coarse):
    """Three runs (other loads, friction and an inlay moved 1 mm) in one device solve give each run's
    own solve: the runs do not see each other."""
    from warpwear.contact.device_newton import RunProblem, axial_y
    from warpwear.contact.model import ContactParams, ElasticFoundation
    from warpwear.contact.solver import SolverParams, prescribed_poses
    from warpwear.contact.sweep import lift_and_drop

    imp, bc, _ = coarse
    moved = dataclasses.replace(imp.inlay, points=imp.inlay.points + np.array([1.0, 0.0, 0.0]))
    cases = [
        (imp.inlay, ContactParams(), bc),
        (moved, ContactParams(), bc),
        (
            imp.inlay,
            ContactParams(friction_coefficient=0.08),
            dataclasses.replace(bc, axial_force_N=0.8 * bc.axial_force_N),
        ),
    ]
    dt = 1.0 / (bc.frequency_Hz * bc.increments)

    def problem(model, run, inlay, params, b):
        model.set_inlay(inlay, run=run)
        model.set_params(params, run=run)
        model.set_time_step(dt, run=run)
        from warpwear.contact.views import RunView

        poses = lift_and_drop(RunView(model, run), prescribed_poses(b), 0.03)
        return RunProblem(b, SolverParams(), poses, axial_y(b, inlay))

    together = ElasticFoundation(imp.femur, imp.inlay, ContactParams(), runs=3)
    probs = [problem(together, r, *c) for r, c in enumerate(cases)]
    joint = together.device_newton(bc.increments, 80).solve(probs)
    for r, case in enumerate(cases):
        alone = ElasticFoundation(imp.femur, imp.inlay, ContactParams())
        one = alone.device_newton(bc.increments, 80).solve([problem(alone, 0, *case)])[0]
        # the same outcome, converged or not (a batched start that fails takes the sequential fallback)
        assert (joint[r].converged, joint[r].iterations) == (one.converged, one.iterations)
        np.testing.assert_allclose(joint[r].poses, one.poses, rtol=0, atol=1e-12)
    assert joint[0].converged
    assert np.abs(joint[1].poses[:, 0] - joint[0].poses[:, 0]).max() > 0.3  # the moved inlay moved the femur


def test_a_refused_coupled_step_gives_way_to_block_steps(coarse):
    """The recorded case (tests/data/coupled_step_refused.npz: a wear step of the diagnosis's exact re-run
    of bench kinematics x0.55 / x0.6, the worn inlay and its warm start): every residual is below the
    coupled step's thresholds, but at the swing increment 44 (168 N axial, 11 nodes in contact) one
    condyle carries the load and the z / varus-valgus tangent is nearly singular (a pivot about it), so
    the coupled step of the cycle, one length for all increments, rises at every length: the solve held
    every increment at its pose until it stalled and took the sequential start. The block steps that take
    over converge it, on the host and on the device alike."""
    from pathlib import Path

    from warpwear.contact.model import ContactParams, ElasticFoundation
    from warpwear.contact.newton import host_cyclic_newton
    from warpwear.contact.solver import SolverParams, _cyclic_newton
    from warpwear.waveforms import iso14243_1

    imp, _, _ = coarse
    d = np.load(Path(__file__).parent / "data" / "coupled_step_refused.npz")
    inlay = dataclasses.replace(
        imp.inlay, points=d["points"], normals=d["normals"], areas=d["areas"], thickness=d["thickness"]
    )
    K = d["start"].shape[0]
    case = dataclasses.replace(
        iso14243_1().resample(K),
        percent=d["percent"],
        flexion_deg=d["flexion"],
        axial_force_N=d["axial"],
        modes={"ap": "displacement", "ml": "displacement", "ie": "displacement", "vv": "force"},
        targets={k: d[k] for k in ("ap", "ml", "ie", "vv")},
        axial_force_ml_offset_mm=float(d["axial_ml_offset"]),
        frequency_Hz=1.0,
    )
    params = ContactParams(elastic_modulus_MPa=float(d["E"]), friction_coefficient=float(d["mu"]))
    model = ElasticFoundation(imp.femur, inlay, params)
    model.set_time_step(1.0 / (case.frequency_Hz * K))
    runs = []
    for solve in (host_cyclic_newton, _cyclic_newton):
        model.reset()
        runs.append(solve(model, case, SolverParams(), d["start"].copy(), None))
    host, dev = runs
    assert host.history[1] == pytest.approx(host.history[0], rel=1e-9)  # the refused coupled step
    assert host.converged and dev.converged and host.iterations == dev.iterations <= 8, (host.history, dev.history)
    np.testing.assert_allclose(dev.poses, host.poses, rtol=0, atol=1e-9)
