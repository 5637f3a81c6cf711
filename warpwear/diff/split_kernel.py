"""A differentiable Warp kernel called from JAX whose CPU launches, forward and adjoint, are split over the
cores (:func:`warpwear.warp_runtime.launch_split`).

``warp.jax_kernel(..., enable_backward=True)`` launches a kernel and its adjoint inside XLA on one thread:
Warp's callbacks hold one lock, so that two of them never run at once. The contact fields of the
differentiable cycle (``kernels/contact_fields.py::contact_fields_local``) are most of the time of its
backward pass (the sensitivity job, the diagnosis' fits). :func:`split_jax_kernel` makes the same
differentiable function from two ``warp.jax_callable`` (the forward launch, the adjoint launch) tied by a
``jax.custom_vjp``, each launch split along one axis of its launch into contiguous parts launched at once
on threads. The caller names, per array argument, which of its axes that launch axis indexes
(``sliced``); every other array is whole in each part.

The results: the forward outputs and the adjoints of the sliced inputs are those of one launch to the bit
(each part computes its threads as one launch does, in the same order). The adjoint of an input shared by
the parts (whole in each) is the sum of every part's: each part accumulates into a buffer of its own
(zeroed), added to the first part's after all have run, in the order of the parts, so that it is the same
on every run with the same thread count, and differs from one launch's only by the rounding of that sum
(1e-16 relative). With one thread (:func:`warpwear.warp_runtime.set_cpu_threads`) a launch is whole and
everything is one launch's; where JAX runs on a GPU the function is ``warp.jax_kernel``'s own.
"""

from __future__ import annotations

import functools
import inspect

__all__ = ["split_jax_kernel", "MIN_WORK"]

#: The fewest threads of a launch from JAX that is split. Below it the parts are too small for the hand-off
#: to the pool and the views of every argument: the diagnosis model's field launch (25 increments x 1165
#: nodes) split over two threads made the README's example 2-4 % slower (2-core CPU, 2026-12-17), where
#: the sensitivity job's (20 x 4583) is split (its backward pass 29 s against 36 s).
MIN_WORK = 80_000


def _is_array(t) -> bool:
    return hasattr(t, "dtype") and hasattr(t, "ndim") and not isinstance(t, type)


def _cut(a, axis: int, r0: int, r1: int):
    """The indices r0:r1 of axis ``axis`` of the warp array ``a`` (a view)."""
    return a[(slice(None),) * axis + (slice(r0, r1),)]


def _annotated(func, params: list, names: list[str]):
    """Give ``func(*args)`` the signature of ``names`` annotated by the Warp types ``params`` (what
    ``jax_callable`` reads)."""
    P = inspect.Parameter
    func.__signature__ = inspect.Signature(
        [P(n, P.POSITIONAL_OR_KEYWORD, annotation=t) for n, t in zip(names, params, strict=True)]
    )
    func.__annotations__ = {**dict(zip(names, params, strict=True)), "return": None}
    return func


class _SplitLaunches:
    """The forward and adjoint launches of one kernel from JAX, split along ``axis`` of the launch: the
    bodies of the two ``jax_callable`` (their arguments: warp arrays of XLA's buffers)."""

    def __init__(self, kernel, num_outputs: int, dims: tuple, axis: int, sliced: dict, min_work: int):
        args = kernel.adj.args
        self.kernel, self.dims, self.axis, self.sliced, self.min_work = kernel, dims, axis, sliced, min_work
        self.names = [a.label for a in args]
        self.types = [a.type for a in args]
        self.n_out = num_outputs
        self.n_in = len(args) - num_outputs
        self.static = [i for i in range(self.n_in) if not _is_array(self.types[i])]
        self.diff = [i for i in range(self.n_in) if i not in self.static]
        missing = [n for n in self.names[self.n_in :] if n not in sliced]
        if missing:
            raise ValueError(f"split_jax_kernel: the outputs {missing} must be sliced along the launch axis")

    def part(self, i: int, a, r0: int, r1: int):
        """Argument ``i``'s part r0:r1 (whole where the launch is: no view to make in a launch of a small
        model, or where it is shared)."""
        name = self.names[i]
        if not (name in self.sliced and (r0, r1) != (0, self.dims[self.axis])):
            return a
        return _cut(a, self.sliced[name], r0, r1)

    def _launch(self, arguments, device) -> None:
        from ..warp_runtime import launch_split

        launch_split(self.kernel, self.dims, arguments, device, axis=self.axis, min_work=self.min_work)

    def forward(self, *xs) -> None:
        def arguments(r0, r1):
            cut = [x if i in self.static else self.part(i, x, r0, r1) for i, x in enumerate(xs)]
            return cut[: self.n_in], cut[self.n_in :]

        self._launch(arguments, xs[self.diff[0]].device)

    def backward(self, *xs) -> None:
        n_in, n_args = self.n_in, len(self.names)
        inputs, outputs = xs[:n_in], xs[n_in:n_args]
        adj_out, adj_in = xs[n_args : n_args + self.n_out], xs[n_args + self.n_out :]
        for g in adj_in:
            g.zero_()
        own: dict = {}  # the first index of a part -> (the shared adjoint, the part's buffer)

        def arguments(r0, r1):
            import warp as wp

            grads = []
            for i, g in zip(self.diff, adj_in, strict=True):
                if self.names[i] in self.sliced or r0 == 0:
                    grads.append(self.part(i, g, r0, r1))
                else:
                    buf = wp.zeros_like(g)
                    own.setdefault(r0, []).append((g, buf))
                    grads.append(buf)
            for i in self.static:  # Warp takes an adjoint argument for every input: a scalar stands for it
                grads.insert(i, inputs[i])
            return {
                "inputs": [x if i in self.static else self.part(i, x, r0, r1) for i, x in enumerate(inputs)],
                "outputs": [self.part(n_in + j, y, r0, r1) for j, y in enumerate(outputs)],
                "adj_inputs": grads,
                "adj_outputs": [self.part(n_in + j, y, r0, r1) for j, y in enumerate(adj_out)],
                "adjoint": True,
            }

        self._launch(arguments, inputs[self.diff[0]].device)
        for r0 in sorted(own):  # in the order of the parts: the same sum on every run
            for g, buf in own[r0]:
                g_np = g.numpy()  # a view of the CPU array (parts exist on the CPU only)
                g_np += buf.numpy()

    def callables(self):
        """The two ``warp.jax_callable``: forward (inputs -> outputs) and adjoint (inputs, outputs,
        cotangents of the outputs -> cotangents of the array inputs)."""
        import warp as wp

        names, types, n_in = self.names, self.types, self.n_in

        def forward(*xs):  # plain functions: jax_callable reads the signature given to them
            self.forward(*xs)

        def backward(*xs):
            self.backward(*xs)

        fwd = wp.jax_callable(_annotated(forward, types, names), num_outputs=self.n_out)
        bwd_types = types + types[n_in:] + [types[i] for i in self.diff]
        bwd_names = names + [f"adj_{n}" for n in names[n_in:]] + [f"adj_{names[i]}" for i in self.diff]
        bwd = wp.jax_callable(_annotated(backward, bwd_types, bwd_names), num_outputs=len(self.diff))
        return fwd, bwd

    def adjoint_dims(self, xs) -> dict:
        """The Warp shapes of the cotangents of the array inputs ``xs`` (their JAX shapes less the inner
        dimensions of a vector or matrix type)."""
        out = {}
        for i in self.diff:
            inner = len(getattr(self.types[i].dtype, "_shape_", ()))
            out[f"adj_{self.names[i]}"] = tuple(xs[i].shape[: xs[i].ndim - inner])
        return out


def split_jax_kernel(
    kernel, num_outputs: int, launch_dims: tuple, axis: int, sliced: dict, *, min_work: int = MIN_WORK
):
    """``kernel`` as a differentiable JAX function of its inputs (scalars static, as for
    ``warp.jax_kernel``), launched over ``launch_dims`` and split on the CPU along the launch axis
    ``axis`` where it has at least ``min_work`` threads; ``sliced`` maps the name of every array argument
    indexed by that axis (every output must be) to the axis of the array that it indexes. Returns the tuple
    of outputs."""
    import jax
    import warp as wp

    from ..warp_runtime import init_warp

    init_warp()
    dims = tuple(int(d) for d in launch_dims)
    sp = _SplitLaunches(kernel, num_outputs, dims, axis, sliced, min_work)
    fwd_call, bwd_call = sp.callables()
    static = tuple(sp.static)

    @functools.partial(jax.custom_vjp, nondiff_argnums=static)
    def call(*xs):
        return tuple(fwd_call(*xs))

    def call_fwd(*xs):
        outs = tuple(fwd_call(*xs))
        return outs, (tuple(xs[i] for i in sp.diff), outs)

    def call_bwd(*rest):
        statics, (values, outs), cot = rest[: len(static)], rest[len(static)], rest[len(static) + 1]
        xs = list(values)
        for i, v in zip(static, statics, strict=True):
            xs.insert(i, v)
        return tuple(bwd_call(*xs, *outs, *cot, output_dims=sp.adjoint_dims(xs)))

    call.defvjp(call_fwd, call_bwd)
    whole = wp.jax_kernel(kernel, num_outputs=num_outputs, enable_backward=True, launch_dims=dims)

    def dispatch(*xs):
        # JAX's backend, not Warp's device, says where the launches run: off the CPU, Warp's own wrapper
        return call(*xs) if jax.default_backend() == "cpu" else tuple(whole(*xs))

    return dispatch
