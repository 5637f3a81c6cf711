"""The differentiable cycle on the finite-element inlay: the JAX fields against the Warp path, the adjoint
of the contact problem, the residual's derivative against the Warp solver's tangent, and gradients of the
cycle's wear against central finite differences within 2 %.

The problem: the built-in implant at a coarse mesh (inlay 2.5 mm, 614 nodes; femur 1.0 mm), ISO 14243-1
with the restraint springs acting everywhere (``study_config(dead_zones=False)``, as ``tests/test_diff.py``
for the reasons given there), 20 increments, the Archard law.

Which gradients are asserted. The dominant sensitivities (the axial-force and flexion scales, the
largest flexion and IE samples) agree with central differences within 0.06 % at the default solver
tolerances (0.1 N, 2 N mm). The weak ones (the flexion offset, the AP position, the friction, the modulus:
normalised sensitivities 0.0006 to 0.09, each the small difference of an explicit and an implicit part
up to 500x larger) move with the residual the solution is left with: at the default tolerances the
gradient of the AP position was 34 % from the difference and the modulus 4.6 %, at tolerances 1000x
tighter both agree within 0.8 %. The problem here is solved that tightly (a few seconds more), and all
eight are asserted at 2 % (they agree within 0.75 %). ``python studies/gradient_check.py --law archard
--model fe --inlay-mm 2.5 --increments 40 --step-factor 0.01 --tolerance-factor 0.001`` shows the same
at 40 increments, at h and h/4 (0.0-1.2 %).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

jax = pytest.importorskip("jax")

RTOL = 0.02


def _config(model="fe"):
    from warpwear.jobs.sensitivity import study_config

    cfg = study_config(dead_zones=False)
    return cfg.replace(
        implant=dataclasses.replace(cfg.implant, inlay_resolution_mm=2.5, femur_resolution_mm=1.0),
        loading=dataclasses.replace(cfg.loading, increments=20),
        contact=cfg.contact.replace(model=model),
        wear=dataclasses.replace(cfg.wear, law="archard"),
        # the weak sensitivities move with the solution's residual: solved 1000x tighter than the default
        solver=dataclasses.replace(cfg.solver, tol_force_N=1e-4, tol_moment_Nmm=2e-3),
    )


class _Case:
    def __init__(self):
        from warpwear.diff import CycleProblem

        self.prob = CycleProblem(_config())
        self.theta = self.prob.default_parameters()

        def volume_and_branch(th):
            out = self.prob.cycle(th)
            return out["volume_mm3"], (out["branch"], out["poses"], out["depth_mm"])

        (v, aux), self.grad = jax.value_and_grad(volume_and_branch, has_aux=True)(self.theta)
        self.value = float(v)
        self.branch, poses, depth = aux
        self.poses, self.depth = np.asarray(poses), np.asarray(depth)
        self.base = self.prob.warm_start.copy()

    def fd(self, path, h, index=None):
        values = []
        for d in (h, -h):
            t = jax.tree_util.tree_map(lambda x: x, self.theta)
            x = t[path[0]][path[1]]
            t[path[0]][path[1]] = x + d if index is None else x.at[index].add(d)
            self.prob.warm_start = self.base.copy()
            values.append(float(self.prob.cycle(t, branch=self.branch)["volume_mm3"]))
        return (values[0] - values[1]) / (2 * h)


@pytest.fixture(scope="module")
def fe():
    return _Case()


def test_fe_jax_cycle_equals_the_warp_fe_path(fe):
    """At the poses of the JAX cycle, the Warp path (FiniteElementInlay.fields -> cycle_wear) gives the
    same wear of a cycle and depth map within 1e-10, and those poses are the equilibrium of the Warp
    finite-element solver (its residual within the solver's tolerances)."""
    from warpwear.contact.solver import residual
    from warpwear.wear.compute import cycle_wear

    prob = fe.prob
    prob.model.set_inlay(prob.implant.inlay)
    fields = prob.model.fields(fe.poses, np.roll(fe.poses, 1, axis=0))
    w = cycle_wear(fields, prob.implant.inlay, prob.wear, device=prob.device)
    volume = float(w.depth_per_cycle_mm @ prob.implant.inlay.areas)
    assert volume > 0 and fe.value == pytest.approx(volume, rel=1e-10)
    assert np.abs(fe.depth - w.depth_per_cycle_mm).max() <= 1e-10 * np.abs(w.depth_per_cycle_mm).max()
    R = residual(prob.model, prob.bc0, fe.poses, np.roll(fe.poses, 1, axis=0))[0][:, prob.free]
    assert np.abs(R[:, :3]).max() <= prob.config.solver.tol_force_N
    assert np.abs(R[:, 3:]).max() <= prob.config.solver.tol_moment_Nmm


def test_contact_problem_adjoint_matches_finite_differences(fe):
    """The adjoint of the contact problems (FEContactLayer.adjoint) against a central difference of the
    forces, deflections and overlaps along a random change of the penetrations: within 1e-4 (the
    difference itself moves by 5e-6 with the warm starts of the solves, at their 1e-8 mm tolerance)."""
    import jax.numpy as jnp

    prob = fe.prob
    cf = prob.fields
    geometry, cparams = prob.surface(fe.theta), prob.contact_array(fe.theta)
    q = jnp.asarray(fe.poses)
    face, bary = prob.equilibrium.foot_points(q, geometry)
    g = np.asarray(cf.local_terms(q, jnp.roll(q, 1, axis=0), geometry, cparams, face, bary)[0])
    face = np.asarray(face)
    Kc = float(cparams[0])
    rng = np.random.default_rng(0)
    d = 1e-3 * rng.standard_normal(g.shape)
    bars = [rng.standard_normal(g.shape) for _ in range(3)]
    h = 0.1
    plus, minus = cf.layer.solve(g + h * d, face, Kc), cf.layer.solve(g - h * d, face, Kc)
    fd = sum(float(((p - m) / (2 * h) * b).sum()) for p, m, b in zip(plus, minus, bars, strict=True))
    f0 = cf.layer.solve(g, face, Kc)[0]
    assert (f0 > 0).sum() > 50  # nodes in contact at several increments
    ad = float((cf.layer.adjoint(g, face, Kc, *bars) * d).sum())
    assert ad == pytest.approx(fd, rel=1e-4)


def test_jax_residual_derivative_is_the_warp_fe_tangent(fe):
    """The derivative of the JAX residual with respect to the free pose components, now and at the previous
    increment, equals the tangent blocks D and L of the Warp finite-element model (which the equilibrium's
    adjoint takes) within 1e-4 of each block's largest entry."""
    import jax.numpy as jnp

    from warpwear.contact.solver import residual

    prob = fe.prob
    cf, free = prob.fields, prob.free
    ch, geometry, cparams = prob.channels(fe.theta), prob.surface(fe.theta), prob.contact_array(fe.theta)
    q = jnp.asarray(fe.poses)
    face, bary = prob.equilibrium.foot_points(q, geometry)
    base = cf.prescribed(ch)

    def R(qf, qpf):
        now, before = base.at[:, free].set(qf), base.at[:, free].set(qpf)
        from warpwear.contact.loads import external_generalized_force, restraint_generalized_force

        gen = cf.fields(now, jnp.roll(before, 1, axis=0), geometry, cparams, face, bary)[3]
        bc = cf.bc
        Qe = external_generalized_force(
            now, ch["axial_force_N"], cf.loads(ch), axial_point_xy=(bc.axial_force_ap_offset_mm, cf.side * ch["axial_ml_mm"]),
            xp=jnp, jacobian=False,
        )  # fmt: skip
        Qr = restraint_generalized_force(now, bc.restraints, bc.modes, xp=jnp, jacobian=False)
        return (gen.sum(axis=1) + Qe + Qr)[:, free]

    qf = q[:, free]
    _, vjp = jax.vjp(R, qf, qf)
    K, nf = qf.shape
    D, L = np.zeros((K, nf, nf)), np.zeros((K, nf, nf))
    for i in range(nf):
        a, b = vjp(jnp.zeros((K, nf)).at[:, i].set(1.0))
        D[:, i], L[:, i] = np.asarray(a), np.roll(np.asarray(b), 1, axis=0)
    prob.model.set_inlay(prob.implant.inlay)
    _, Dw, Lw, _ = residual(prob.model, prob.bc0, fe.poses, np.roll(fe.poses, 1, axis=0))
    Dw, Lw = np.asarray(Dw)[:, free][:, :, free], np.asarray(Lw)[:, free][:, :, free]
    for mine, warp in ((D, Dw), (L, Lw)):
        assert np.abs(mine - warp).max(axis=0).max() <= 1e-4 * np.abs(warp).max()


@pytest.mark.parametrize(
    "path,h,index",
    [
        (("scale", "axial_force_N"), 0.0025, None),
        (("scale", "flexion_deg"), 0.0025, None),
        (("samples", "flexion_deg"), 0.05, "max"),
        (("samples", "ie"), 0.0025, "max"),
        (("offset", "flexion_deg"), 0.001, None),
        (("position", "ap_mm"), 0.001, None),
        (("model", "friction"), 4e-5, None),
        (("model", "modulus_MPa"), 0.1, None),
    ],
)
def test_fe_gradient_matches_central_differences(fe, path, h, index):
    g = np.asarray(fe.grad[path[0]][path[1]])
    if index == "max":
        index = int(np.argmax(np.abs(g)))
    ad = float(g if index is None else g[index])
    fd = fe.fd(path, h, index)
    print(f"{path}[{index}]: gradient {ad:.6e}, central difference (h = {h:g}) {fd:.6e}")
    assert ad == pytest.approx(fd, rel=RTOL)


def test_fe_creep_and_diagnosis_say_they_need_the_foundation(fe):
    """The creep of the finite-element inlay is not differentiated: the wear-step gradients (before any
    run) and the diagnosis say so and name the model or option to use."""
    from warpwear.diagnose.model import TestModel
    from warpwear.errors import ConfigError
    from warpwear.jobs.sensitivity import sensitivity

    out = fe.prob.cycle(fe.theta)
    with pytest.raises(ConfigError, match='model = "ef"'):
        fe.prob.creep_increment(fe.theta, out["mean_pressure_MPa"], out["thickness_mm"], 0.0, 1.0)
    with pytest.raises(ConfigError, match="--cycle-only"):
        sensitivity(_config(), wear_loop=True, progress=False)
    with pytest.raises(ConfigError, match='model = "ef"'):
        TestModel(_config(), test_cycles=1e6, weigh_cycles=[0.0, 1e6], frequency_Hz=1.0)


def test_the_backward_pass_does_not_solve_the_contact_problems_again(monkeypatch):
    """The FE fields solve the increments' contact problems on the host: the equilibrium's backward pass
    applies the forward pass's linearisation, so a value and gradient solves them once (tracing the VJPs
    of the outputs and of the residual apart, as the elastic foundation's does, would solve them twice
    more, from other warm starts)."""
    import warpwear.diff.fe_fields as ff
    from warpwear.diff import CycleProblem

    calls = []
    solve = ff.FEContactLayer.solve
    monkeypatch.setattr(ff.FEContactLayer, "solve", lambda self, *a: calls.append(1) or solve(self, *a))
    prob = CycleProblem(_config())  # traced after the patch: its callbacks call the counted solve
    jax.value_and_grad(lambda th: prob.cycle(th)["volume_mm3"])(prob.default_parameters())
    assert len(calls) == 1
