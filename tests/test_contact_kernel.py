"""The Warp contact kernels against the NumPy reference, finite differences and themselves."""

from __future__ import annotations

import numpy as np
import pytest

from warpwear.contact.reference import contact_fields_numpy

INCREMENTS = (10, 50, 90, 150)


def test_warp_fields_match_numpy_reference(model, iso1_result):
    """Per-node pressure and the generalised contact force equal the NumPy/trimesh reference."""
    sol = iso1_result.solution
    f = model.fields(sol.poses[list(INCREMENTS)], sol.poses_prev[list(INCREMENTS)])
    for j, k in enumerate(INCREMENTS):
        ref = contact_fields_numpy(
            model.femur, model.inlay, sol.poses[k], sol.poses_prev[k], model.params, model.time_step_s
        )
        contact = (ref["pressure_MPa"] > 0) | (f.pressure_MPa[j] > 0)
        same_face = ref["face"] == f.face[j]
        # both implementations pick the same foot face for the nodes in contact (ties aside)
        assert same_face[contact].mean() > 0.98
        both = contact & same_face
        np.testing.assert_allclose(f.pressure_MPa[j][both], ref["pressure_MPa"][both], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(f.slip_mm[j][both], ref["slip_mm"][both], atol=1e-9)
        q_warp = f.generalized_force[j].sum(axis=0)
        q_ref = ref["generalized_force"].sum(axis=0)
        np.testing.assert_allclose(q_warp, q_ref, rtol=1e-4, atol=1e-3 * np.abs(q_ref).max())


def test_newton_kernel_matches_field_kernel(model, iso1_result):
    """The solver's generalised force (with its skip of distant pairs) equals the per-node field sum.

    The two kernels find their foot faces by separate walks; where a node sits on an edge shared by two
    faces they may pick either, which changes its force by about 1e-5 of the total (well inside the
    solver's 0.1 N tolerance).
    """
    sol = iso1_result.solution
    ev = model.evaluate(sol.poses, sol.poses_prev, jacobian=False)
    gen = iso1_result.fields.generalized_force.sum(axis=1)
    scale = np.abs(gen).max(axis=0)
    assert np.all(np.abs(ev.Q - gen) <= 1e-4 * scale + 1e-6)
    np.testing.assert_array_equal(ev.contact_nodes, (iso1_result.fields.pressure_MPa > 0).sum(axis=1))


def test_skipping_distant_pairs_changes_nothing(model, iso1_result, rng):
    """Pairs skipped because they cannot have moved into contact would have contributed nothing."""
    sol = iso1_result.solution
    poses = sol.poses + rng.normal(scale=[0.05, 0.0, 0.01, 0.003, 0.0005, 0.0], size=sol.poses.shape)
    cached = model.evaluate(poses, sol.poses_prev)
    model.reset()
    fresh = model.evaluate(poses, sol.poses_prev)
    scale = np.abs(fresh.Q).max(axis=0)
    assert np.all(np.abs(cached.Q - fresh.Q) <= 1e-4 * scale + 1e-6)
    dscale = np.abs(fresh.D).max(axis=(0, 1))
    assert np.all(np.abs(cached.D - fresh.D) <= 1e-3 * dscale + 1e-6)
    np.testing.assert_array_equal(cached.contact_nodes, fresh.contact_nodes)


def test_a_new_surface_keeps_the_caches_and_changes_nothing(model, iso1_result):
    """After ``set_inlay`` with a surface raised 20 um towards the femur (the caches kept: each node's move is
    added to its pairs' motion), the evaluation equals a fresh model's bit for bit, and the raised surface
    touches at more nodes (pairs that were 1 to 20 um clear now touch: skipping them would lose them)."""
    sol = iso1_result.solution
    base = model.inlay
    before = model.evaluate(sol.poses, sol.poses_prev)  # fills the caches on the original surface
    try:
        model.set_inlay(base.displaced(np.full(base.node_count, -0.02)))
        cached = model.evaluate(sol.poses, sol.poses_prev)
        model.reset()
        fresh = model.evaluate(sol.poses, sol.poses_prev)
    finally:
        model.set_inlay(base)
        model.reset()
    np.testing.assert_array_equal(cached.Q, fresh.Q)
    np.testing.assert_array_equal(cached.D, fresh.D)
    np.testing.assert_array_equal(cached.contact_nodes, fresh.contact_nodes)
    assert (
        np.all(cached.contact_nodes >= before.contact_nodes)
        and cached.contact_nodes.sum() > before.contact_nodes.sum()
    )


def test_the_odometer_bounds_how_far_every_node_moved_in_the_femur_frame(model, rng):
    """For random pose changes (one angle at a time, in turn IE, VV and flexion, up to 3 deg, and
    translations up to 0.2 mm), the odometer's advance bounds the largest move of a node's femur-frame
    point R^T (x - t), and on IE turns within 1.5x of it (its lever is the distance from the vertical axis;
    |x| + |t| would be about 1.8x)."""
    from warpwear.frame import rotation

    K = 90
    a = np.zeros((K, 6))
    a[:, 2] = 40.0
    a[:, 3:] = rng.uniform(-0.2, 0.2, (K, 3))
    b = a.copy()
    b[:, :3] += rng.uniform(-0.2, 0.2, (K, 3))
    axis = np.arange(K) % 3
    b[np.arange(K), 3 + axis] += rng.uniform(-np.radians(3.0), np.radians(3.0), K)
    x = model.inlay.points
    model.reset()
    try:
        model.evaluate(a, a, jacobian=False)
        start = model._odometer.numpy()[0, :K].copy()
        model.evaluate(b, a, jacobian=False)
        bound = model._odometer.numpy()[0, :K] - start
    finally:
        model.reset()
    moved = np.array(
        [
            np.linalg.norm((x - b[k, :3]) @ rotation(b[k]) - (x - a[k, :3]) @ rotation(a[k]), axis=1).max()
            for k in range(K)
        ]
    )  # rows of (x - t) R: R^T (x - t)
    assert np.all(moved <= bound * (1 + 1e-12))
    print(
        "bound / largest move, per turned axis:",
        [np.median(bound[axis == j] / moved[axis == j]) for j in range(3)],
    )
    assert np.median(bound[axis == 0] / moved[axis == 0]) < 1.5


@pytest.mark.parametrize("k", [26, 90, 150])
def test_tangent_matches_central_differences(model, iso1_result, k):
    """dQ/dq and dQ/dq_prev from the kernel equal central differences of Q (translations and IE, VV).

    The tangent includes the curvature of the femur (osculating quadric) and the change of the friction
    direction with the current and the previous pose.
    """
    sol = iso1_result.solution
    q, qp = sol.poses[k : k + 1], sol.poses_prev[k : k + 1]
    ev = model.evaluate(q, qp, rows=[k], cycle_increments=sol.poses.shape[0])
    # steps small enough that no node enters or leaves contact (the foundation law has a kink at g = 0)
    steps = np.array([1e-6, 1e-6, 1e-6, 1e-7, 1e-7, 1e-7])
    for j in range(5):  # flexion (j = 5) is prescribed; its column is checked on the smooth sphere below
        dq = np.zeros(6)
        dq[j] = steps[j]

        def Q(a, b):
            return model.evaluate(a, b, jacobian=False, rows=[k], cycle_increments=sol.poses.shape[0]).Q[0]

        fd = (Q(q + dq, qp) - Q(q - dq, qp)) / (2 * steps[j])
        fdp = (Q(q, qp + dq) - Q(q, qp - dq)) / (2 * steps[j])
        col, colp = ev.D[0][:, j], ev.L[0][:, j]
        # dominant entries: relative to the largest entry of the column
        assert np.abs(fd - col).max() <= 0.01 * np.abs(col).max() + 1e-6, (k, j, fd, col)
        assert np.abs(fdp - colp).max() <= 0.01 * np.abs(colp).max() + 1e-6, (k, j, fdp, colp)


def test_contact_force_is_continuous_as_nodes_cross_femoral_faces():
    """A faceted sphere (1.2 mm faces) slid over a flat layer in 1 micrometre steps: the contact force
    changes by a step-sized amount at every step, also where nodes pass from one face to the next (the
    normal projection, the penetration and the normal field are continuous across faces; a projection
    onto the nearest face plane jumps there)."""
    from warpwear.contact.model import ContactParams, ElasticFoundation
    from warpwear.validation.sphere import flat_layer, sphere_femur

    femur = sphere_femur(20.0, subdivisions=4)
    model = ElasticFoundation(femur, flat_layer(4.0, 0.3, 8.0), ContactParams(friction_coefficient=0.0))
    x = np.linspace(0.0, 1.5, 1501)  # 1 micrometre steps over more than a face
    poses = np.zeros((len(x), 6))
    poses[:, 0], poses[:, 1], poses[:, 2] = x, 0.37 * x, 20.0 - 0.08
    Q = model.evaluate(poses, poses, jacobian=False).Q
    dQ = np.abs(np.diff(Q[:, :3], axis=0)).max(axis=1)
    # no step with a jump: each step's change within 3 times the mean change of the steps around it
    local = np.convolve(dQ, np.ones(11) / 11, mode="same")[5:-5]
    assert (dQ[5:-5] <= 3.0 * local + 1e-9).all(), (dQ[5:-5] / local).max()
    assert Q[:, 2].min() > 10.0  # in contact all the way


def test_smooth_surface_reproduces_the_sphere_between_its_vertices():
    """The Phong height of the smooth surface puts the face centres and edge midpoints of a faceted sphere
    (1.5 mm faces) on the sphere to within 3 micrometres, where the flat faces lie up to 23 micrometres
    inside it."""
    from warpwear.contact.reference import normal_projection_numpy, smooth_distance_numpy
    from warpwear.validation.sphere import sphere_femur

    f = sphere_femur(20.0, subdivisions=4)
    P = f.vertices[f.faces]
    b = np.tile([1 / 3, 1 / 3, 1 / 3], (len(P), 1))
    for bb in (b, np.tile([0.5, 0.5, 0.0], (len(P), 1))):
        flat = np.einsum("nj,njk->nk", bb, P)
        y = 20.0 * flat / np.linalg.norm(flat, axis=1, keepdims=True)  # on the sphere
        bp, s = normal_projection_numpy(y, P, f.corner_normals)
        phi, _ = smooth_distance_numpy(bp, s, P, f.corner_normals)
        gap_flat = 20.0 - np.linalg.norm(flat, axis=1)
        assert np.abs(phi).max() < 3e-3 and gap_flat.max() > 5 * np.abs(phi).max()


def test_a_cpu_launch_split_over_threads_gives_the_same_bits(model, iso1_result, same_bits_on_threads):
    """The contact, foot-point and field kernels split over 2 or 3 threads on the CPU
    (``warp_runtime.launch_split``): the forces, tangents, fields and a whole solved cycle are those of
    one thread to the bit, and the launches were split (the pool took parts)."""
    from warpwear.contact.cycle import solve_contact_cycle
    from warpwear.waveforms import iso14243_1

    sol, bc = iso1_result.solution, iso14243_1().resample(200)

    def one_pass():
        model.reset()
        ev = model.evaluate(sol.poses, sol.poses_prev)
        f = model.fields(sol.poses, sol.poses_prev)
        cycle = solve_contact_cycle(model, bc, initial=sol.poses)
        return (ev.Q, ev.D, ev.L, ev.contact_nodes, f.pressure_MPa, f.slip_mm, f.face, cycle.solution.poses)

    same_bits_on_threads(one_pass)


def test_threads_fitting_at_once_share_the_cores_of_a_split_launch():
    """``cpu_threads_shared(W)``: W threads launching at once split their launches over their share of the
    threads (at least one each), and the setting before is restored after, an error inside too."""
    import warpwear.warp_runtime as rt

    try:
        rt.set_cpu_threads(4)
        with rt.cpu_threads_shared(2):
            assert rt.cpu_threads() == 2
            with rt.cpu_threads_shared(3):
                assert rt.cpu_threads() == 1
            assert rt.cpu_threads() == 2
        assert rt.cpu_threads() == 4
        rt.set_cpu_threads(None)
        with pytest.raises(RuntimeError), rt.cpu_threads_shared(8):
            assert rt.cpu_threads() == 1
            raise RuntimeError("a fit failed")
        assert rt._CPU_THREADS is None  # every core again
    finally:
        rt.set_cpu_threads(None)


def test_a_cycle_s_foot_points_are_taken_again_only_while_they_hold(model, iso1_result):
    """``field_foot_points(reuse=True)`` right after :meth:`fields` at a cycle's poses takes the foot points
    that computed (no foot-point launch; what the sensitivity job's record keeps) and gives the arrays a
    fresh computation gives; after an evaluation, at other poses or on a new surface it computes them."""
    import dataclasses

    poses, prev = iso1_result.solution.poses, iso1_result.solution.poses_prev
    model.fields(poses, prev)
    fresh = model.field_foot_points(poses)
    model.fields(poses, prev)
    launches = []
    foot_points = model.foot_points
    model.foot_points = lambda *a, **k: launches.append(1) or foot_points(*a, **k)
    try:
        again = model.field_foot_points(poses, reuse=True)
        assert not launches
        assert np.array_equal(again[0], fresh[0]) and np.array_equal(again[1], fresh[1])
        model.evaluate(poses, prev, jacobian=False)
        model.field_foot_points(poses, reuse=True)
        assert len(launches) == 1
        model.fields(poses, prev)
        model.field_foot_points(poses + 1e-3, reuse=True)
        assert len(launches) == 3
        model.fields(poses, prev)
        model.set_inlay(dataclasses.replace(model.inlay))
        model.field_foot_points(poses, reuse=True)
        assert len(launches) == 5
    finally:
        del model.foot_points


def test_the_field_kernel_s_foot_points_leave_out_what_carries_no_load(model, iso1_result):
    """``field_foot_points`` (the Warp kernel ``leave_out_far``) applies the rule of the differentiable
    cycle to the foot kernel's output, as this NumPy statement of it does, to the bit and with one thread
    or two: a projected pair whose measured clearance exceeds half its cell's side (plus the margin and
    float32 rounding) is FAR_FIELD with its gap in ``bary[0]``; a pair FAR_FIELD at its increment and at the
    one before (cyclically) is left out (-1, no coordinates)."""
    from warpwear.kernels.contact_newton import FAR_FIELD, FAR_MARGIN_MM

    import warpwear.warp_runtime as rt

    poses = iso1_result.solution.poses
    K = len(poses)
    got = {}
    try:
        for n in (1, 2):
            rt.set_cpu_threads(n)
            model.reset()
            got[n] = model.field_foot_points(poses)
            raw = model.field_buffers(K)
            face, bary = raw["contact_face"].numpy()[0].copy(), raw["bary"].numpy()[0].copy()
            gap = model._clearance.numpy()[0][:K].astype(np.float64)
    finally:
        rt.set_cpu_threads(None)
    areas = model.inlay.areas
    measured = (face >= 0) & (gap > 0.5 * np.sqrt(areas) + float(FAR_MARGIN_MM) + 1.0e-6 * np.abs(gap))
    face[measured] = FAR_FIELD
    bary[measured] = 0.0
    bary[measured, 0] = gap[measured]
    far = face == FAR_FIELD
    idle = far & np.roll(far, 1, axis=0)
    face[idle] = -1
    bary[idle] = 0.0
    for n in (1, 2):
        assert np.array_equal(got[n][0], face) and np.array_equal(got[n][1], bary), n
    # the rule has work to do here: pairs marked, pairs left out, pairs projected
    assert (measured & ~idle).sum() > 100 and idle.sum() > 1000 and (face >= 0).sum() > 1000
