"""A differentiable Warp kernel whose CPU launches are split over threads (``warpwear.diff.split_kernel``)
against ``warp.jax_kernel`` launching it whole: the forward outputs and the cotangents of the inputs
indexed by the split axis to the bit, the cotangents of the inputs every part shares to the rounding of a
sum of two partial sums; with one thread everything to the bit."""

import numpy as np
import pytest

jax = pytest.importorskip("jax")
wp = pytest.importorskip("warp")

B, N = 6, 4000


@wp.kernel
def _toy(
    mask: wp.array2d(dtype=wp.int32),
    x: wp.array2d(dtype=wp.float64),
    node: wp.array(dtype=wp.vec3d),
    shift: wp.array(dtype=wp.float64),
    params: wp.array(dtype=wp.float64),
    square: int,
    # outputs
    y: wp.array2d(dtype=wp.float64),
    z: wp.array2d(dtype=wp.vec3d),
):
    k, i = wp.tid()
    v = x[k, i] * params[0] + shift[k] * params[1]
    if square == 1:
        v = v * v
    if mask[k, i] == 0:
        v = wp.float64(0.0)
    y[k, i] = wp.sin(v) * wp.length(node[i])
    z[k, i] = node[i] * wp.cos(v + shift[k])


SLICED = {"mask": 1, "x": 1, "node": 0, "y": 1, "z": 1}


def _inputs(seed: int):
    jnp = jax.numpy
    rng = np.random.default_rng(seed)
    return (
        jnp.asarray((rng.random((B, N)) > 0.2).astype(np.int32)),
        jnp.asarray(rng.normal(size=(B, N))),
        jnp.asarray(rng.normal(size=(N, 3))),
        jnp.asarray(rng.normal(size=B)),
        jnp.asarray([0.7, -1.3]),
    )


def _run(op, xs):
    """Outputs and the gradient of a scalar of both outputs with respect to x, node, shift, params."""
    jnp = jax.numpy
    mask = xs[0]

    def scalar(x, node, shift, params):
        y, z = op(mask, x, node, shift, params, 1)
        return jnp.sum(y * y) + jnp.sum(z[..., 0] * jnp.arange(N)) + jnp.sum(jnp.sin(z))

    outs = op(*xs, 1)
    grads = jax.grad(scalar, argnums=(0, 1, 2, 3))(*xs[1:])
    return [np.asarray(o) for o in outs], [np.asarray(g) for g in grads]


@pytest.fixture
def threads():
    from warpwear.warp_runtime import set_cpu_threads

    yield set_cpu_threads
    set_cpu_threads(None)


def test_split_launch_matches_one_launch(threads, monkeypatch):
    from warpwear.diff.split_kernel import split_jax_kernel

    jax.config.update("jax_enable_x64", True)
    whole = wp.jax_kernel(_toy, num_outputs=2, enable_backward=True, launch_dims=(B, N))
    split = split_jax_kernel(_toy, 2, (B, N), 1, SLICED, min_work=B * N)  # so that 2 threads split it
    xs = _inputs(7)
    ref_out, ref_grad = _run(lambda *a: tuple(whole(*a)), xs)

    widths = []
    launch = wp.launch

    def counted(kernel, *args, **kw):
        if kernel.key == _toy.key:
            widths.append(tuple(kw["dim"]))
        return launch(kernel, *args, **kw)

    monkeypatch.setattr(wp, "launch", counted)
    threads(2)
    _run(split, xs)  # the first split launch of a kernel is whole (it loads the module)
    widths.clear()
    out, grad = _run(split, xs)
    assert sorted(widths) == [(B, N // 2)] * len(widths) and len(widths) >= 4  # forward, adjoint: 2 parts each
    for a, b in zip(out, ref_out, strict=True):
        np.testing.assert_array_equal(a, b)
    g_x, g_node, g_shift, g_params = grad
    np.testing.assert_array_equal(g_x, ref_grad[0])  # indexed by the split axis: one launch's
    np.testing.assert_array_equal(g_node, ref_grad[1])
    for g, ref in ((g_shift, ref_grad[2]), (g_params, ref_grad[3])):  # shared: a sum of the parts
        np.testing.assert_allclose(g, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        assert np.abs(ref).min() > 0  # the comparison is of something

    threads(1)
    widths.clear()
    out, grad = _run(split, xs)
    assert set(widths) == {(B, N)}
    for a, b in zip(out + grad, ref_out + ref_grad, strict=True):
        np.testing.assert_array_equal(a, b)

    threads(2)  # the same thread count gives the same bits on every call
    for a, b in zip(_run(split, xs)[1], _run(split, xs)[1], strict=True):
        np.testing.assert_array_equal(a, b)


def test_an_output_not_sliced_is_refused():
    from warpwear.diff.split_kernel import split_jax_kernel

    with pytest.raises(ValueError, match="must be sliced"):
        split_jax_kernel(_toy, 2, (B, N), 1, {"x": 1, "y": 1})


def test_a_constant_input_has_no_adjoint_and_the_others_are_unchanged(threads):
    """``nondiff`` inputs get a zero cotangent (their adjoint arrays NULL in the launch); the cotangents of
    the other inputs are those of the launch that differentiates every input."""
    from warpwear.diff.split_kernel import split_jax_kernel

    jax.config.update("jax_enable_x64", True)
    threads(1)
    every = split_jax_kernel(_toy, 2, (B, N), 1, SLICED)
    const = split_jax_kernel(_toy, 2, (B, N), 1, SLICED, nondiff=("node", "shift"))
    xs = _inputs(11)
    out_e, (gx_e, gnode_e, gshift_e, gpar_e) = _run(every, xs)
    out_c, (gx_c, gnode_c, gshift_c, gpar_c) = _run(const, xs)
    for a, b in zip(out_c, out_e, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(gx_c, gx_e)
    np.testing.assert_array_equal(gpar_c, gpar_e)
    assert np.abs(gnode_e).max() > 0 and np.abs(gshift_e).max() > 0  # what the constants leave out
    assert not np.any(gnode_c) and not np.any(gshift_c)
    with pytest.raises(ValueError, match="not inputs"):
        split_jax_kernel(_toy, 2, (B, N), 1, SLICED, nondiff=("y",))


def test_a_rematerialised_forward_launch_is_not_run_again(monkeypatch):
    """The adjoint launch needs the inputs only (it replays the forward code): under ``jax.checkpoint`` the
    value and gradient launch the kernel forward once and its adjoint once per block, not the forward a
    second time to hand its outputs to the adjoint."""
    from warpwear.diff.split_kernel import split_jax_kernel

    jax.config.update("jax_enable_x64", True)
    jnp = jax.numpy
    split = split_jax_kernel(_toy, 2, (B, N), 1, SLICED)
    mask, x, node, shift, params = _inputs(3)

    def f(x):  # a scan over two blocks, each a checkpoint, as the cycle's field kernel runs
        def block(_, xb):
            return None, split(mask, xb, node, shift, params, 1)

        y, z = jax.lax.scan(jax.checkpoint(block), None, jnp.stack([x, 2 * x]))[1]
        return jnp.sum(y * y) + jnp.sum(jnp.sin(z))

    grad = jax.jit(jax.value_and_grad(f))
    grad(x)[1].block_until_ready()  # compiled, the module loaded
    launches = []
    launch = wp.launch

    def counted(kernel, *args, **kw):
        if kernel.key == _toy.key:
            launches.append(bool(kw.get("adjoint", False)))
        return launch(kernel, *args, **kw)

    monkeypatch.setattr(wp, "launch", counted)
    v, g = grad(x)
    g.block_until_ready()
    parts = len(launches) // 2
    assert parts >= 1 and sorted(launches) == [False] * parts + [True] * parts
    v_ref, g_ref = jax.value_and_grad(f)(x)
    assert float(v) == float(v_ref)
    np.testing.assert_array_equal(np.asarray(g), np.asarray(g_ref))


def test_an_output_not_differentiated_is_a_kept_zero_that_stays_zero(threads):
    """The cotangent of an output the caller does not use comes as a symbolic zero and is read from a
    zeroed buffer kept between launches: gradients of one output, again and again, are those of the
    whole launch of ``warp.jax_kernel`` (a buffer the adjoint wrote to would change the later ones)."""
    from warpwear.diff.split_kernel import split_jax_kernel

    jax.config.update("jax_enable_x64", True)
    jnp = jax.numpy
    whole = wp.jax_kernel(_toy, num_outputs=2, enable_backward=True, launch_dims=(B, N))
    split = split_jax_kernel(_toy, 2, (B, N), 1, SLICED)
    mask, x, node, shift, params = _inputs(5)

    def of_y(op):
        return jax.jit(jax.grad(lambda x: jnp.sum(op(mask, x, node, shift, params, 1)[0] ** 2)))

    def of_z(op):
        return jax.jit(jax.grad(lambda x: jnp.sum(jnp.sin(op(mask, x, node, shift, params, 1)[1]))))

    threads(1)
    ref_y, ref_z = (
        np.asarray(of_y(lambda *a: tuple(whole(*a)))(x)),
        np.asarray(of_z(lambda *a: tuple(whole(*a)))(x)),
    )
    assert np.abs(ref_y).max() > 0 and np.abs(ref_z).max() > 0
    gy, gz = of_y(split), of_z(split)
    for _ in range(3):
        np.testing.assert_array_equal(np.asarray(gy(x)), ref_y)
        np.testing.assert_array_equal(np.asarray(gz(x)), ref_z)
