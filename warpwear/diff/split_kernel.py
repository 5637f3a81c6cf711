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

The adjoint launch is given the inputs and the cotangents only: it replays the forward code and writes the
outputs to buffers of its own (the kernels called through here never read an output), so that under
``jax.checkpoint`` no forward launch runs again to hand its outputs over. Inputs named ``nondiff``
(constants: the femoral mesh, the held foot points) have NULL adjoint arrays in it. Outputs the caller
does not differentiate come as symbolic zeros and are read from a zeroed buffer kept per thread, not
filled by XLA and handed in.
"""

from __future__ import annotations

import functools
import inspect
import threading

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

    def __init__(self, kernel, num_outputs: int, dims: tuple, axis: int, sliced: dict, min_work: int, nondiff=()):
        args = kernel.adj.args
        self.kernel, self.dims, self.axis, self.sliced, self.min_work = kernel, dims, axis, sliced, min_work
        self.names = [a.label for a in args]
        self.types = [a.type for a in args]
        self.n_out = num_outputs
        self.n_in = len(args) - num_outputs
        self.static = [i for i in range(self.n_in) if not _is_array(self.types[i])]
        unknown = set(nondiff) - set(self.names[: self.n_in])
        if unknown:
            raise ValueError(f"split_jax_kernel: nondiff names {sorted(unknown)} that are not inputs")
        #: array inputs with no adjoint (constants: their adjoint arrays are NULL in the adjoint launch)
        self.nondiff = [i for i in range(self.n_in) if self.names[i] in nondiff and i not in self.static]
        self.diff = [i for i in range(self.n_in) if i not in self.static and i not in self.nondiff]
        self._scratch = threading.local()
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

    def _kept(self, role: str, shapes: tuple, device) -> list:
        """Per-thread buffers of the adjoint launch shaped as ``shapes`` (Warp shapes of the outputs):
        ``"outputs"`` (never read, contents undefined) or ``"zeros"`` (the cotangents of outputs whose
        cotangent is a symbolic zero: zeroed once, and the adjoint launch only reads them). Kept per thread and
        shape: fresh pages of a new buffer, faulted in on the first write, cost as much as the launch work
        they save."""
        import warp as wp

        kept = self._scratch.__dict__.setdefault(role, {})
        key = (shapes, str(device))
        if key not in kept:
            make = wp.zeros if role == "zeros" else wp.empty
            types = self.types[self.n_in :]
            kept[key] = [make(sh, dtype=t.dtype, device=device) for sh, t in zip(shapes, types, strict=True)]
        return kept[key]

    def backward(self, zero: tuple, shapes: tuple, *xs) -> None:
        """The adjoint launch: ``xs`` = the inputs, the cotangents of the outputs not in ``zero`` (the mask
        of outputs whose cotangent is a symbolic zero), the adjoints of the differentiable inputs. The
        outputs are not handed in: the adjoint launch replays the forward code and never reads an output (the
        kernels called through here only write theirs), so that no forward launch runs to make them
        (``jax.checkpoint`` would, once per VJP)."""
        n_in = self.n_in
        inputs = xs[:n_in]
        n_given = self.n_out - sum(zero)
        given, adj_in = iter(xs[n_in : n_in + n_given]), xs[n_in + n_given :]
        device = inputs[self.diff[0]].device
        zeros = self._kept("zeros", shapes, device)
        adj_out = [zeros[j] if z else next(given) for j, z in enumerate(zero)]
        outputs = self._kept("outputs", shapes, device)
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
            # Warp takes an adjoint argument for every input: a scalar stands for it, NULL for a constant
            for i in sorted(self.static + self.nondiff):
                grads.insert(i, inputs[i] if i in self.static else None)
            return {
                "inputs": [x if i in self.static else self.part(i, x, r0, r1) for i, x in enumerate(inputs)],
                "outputs": [self.part(n_in + j, y, r0, r1) for j, y in enumerate(outputs)],
                "adj_inputs": grads,
                "adj_outputs": [self.part(n_in + j, y, r0, r1) for j, y in enumerate(adj_out)],
                "adjoint": True,
            }

        self._launch(arguments, device)
        for r0 in sorted(own):  # in the order of the parts: the same sum on every run
            for g, buf in own[r0]:
                g_np = g.numpy()  # a view of the CPU array (parts exist on the CPU only)
                g_np += buf.numpy()

    def forward_callable(self):
        """The forward ``warp.jax_callable``: inputs -> outputs."""
        import warp as wp

        def forward(*xs):  # a plain function: jax_callable reads the signature given to it
            self.forward(*xs)

        return wp.jax_callable(_annotated(forward, self.types, self.names), num_outputs=self.n_out)

    @functools.cache  # noqa: B019 (one per kernel of a problem, kept with it)
    def adjoint_callable(self, zero: tuple, shapes: tuple):
        """The adjoint ``warp.jax_callable`` of the outputs whose cotangent is not a symbolic zero
        (``zero``: the mask; ``shapes``: the Warp shapes of the outputs): inputs, those cotangents ->
        cotangents of the differentiable array inputs."""
        import warp as wp

        names, types, n_in = self.names, self.types, self.n_in
        outs = [j for j in range(self.n_out) if not zero[j]]

        def backward(*xs):
            self.backward(zero, shapes, *xs)

        bwd_types = types[:n_in] + [types[n_in + j] for j in outs] + [types[i] for i in self.diff]
        bwd_names = (
            names[:n_in] + [f"adj_{names[n_in + j]}" for j in outs] + [f"adj_{names[i]}" for i in self.diff]
        )
        return wp.jax_callable(_annotated(backward, bwd_types, bwd_names), num_outputs=len(self.diff))

    def warp_shape(self, i: int, shape: tuple) -> tuple:
        """The Warp shape of argument ``i`` of JAX shape ``shape`` (less the inner dimensions of a vector or
        matrix type)."""
        inner = len(getattr(self.types[i].dtype, "_shape_", ()))
        return tuple(shape[: len(shape) - inner])

    def adjoint_dims(self, xs) -> dict:
        """The Warp shapes of the cotangents of the array inputs ``xs`` (their JAX shapes less the inner
        dimensions of a vector or matrix type)."""
        return {f"adj_{self.names[i]}": self.warp_shape(i, xs[i].shape) for i in self.diff}


def split_jax_kernel(
    kernel,
    num_outputs: int,
    launch_dims: tuple,
    axis: int,
    sliced: dict,
    *,
    min_work: int = MIN_WORK,
    nondiff: tuple = (),
):
    """``kernel`` as a differentiable JAX function of its inputs (scalars static, as for
    ``warp.jax_kernel``), launched over ``launch_dims`` and split on the CPU along the launch axis
    ``axis`` where it has at least ``min_work`` threads; ``sliced`` maps the name of every array argument
    indexed by that axis (every output must be) to the axis of the array that it indexes. The inputs named
    in ``nondiff`` are constants: their cotangent is zero, and the adjoint launch has no adjoint arrays for
    them. Returns the tuple of outputs."""
    import jax
    import warp as wp
    from jax.custom_derivatives import SymbolicZero

    from ..warp_runtime import init_warp

    init_warp()
    dims = tuple(int(d) for d in launch_dims)
    sp = _SplitLaunches(kernel, num_outputs, dims, axis, sliced, min_work, nondiff)
    fwd_call = sp.forward_callable()
    static = tuple(sp.static)

    @functools.partial(jax.custom_vjp, nondiff_argnums=static)
    def call(*xs):
        return tuple(fwd_call(*xs))

    def call_fwd(*xs):
        # the residuals are the inputs only: the adjoint launch does not read the outputs, so that a
        # rematerialised forward (jax.checkpoint) is dead code that JAX and XLA remove
        xs = [getattr(x, "value", x) for x in xs]  # symbolic_zeros: the arguments come as CustomVJPPrimal
        return tuple(fwd_call(*xs)), tuple(x for i, x in enumerate(xs) if i not in static)

    def call_bwd(*rest):
        statics, values, cot = rest[: len(static)], rest[len(static)], rest[len(static) + 1]
        xs = list(values)
        for i, v in zip(static, statics, strict=True):
            xs.insert(i, v)
        # outputs the caller does not differentiate come as symbolic zeros: no zero array of XLA's to fill
        # and hand in (a kept one, zeroed once, stands for it)
        zero = tuple(isinstance(c, SymbolicZero) for c in cot)
        none = tuple(None for i in range(sp.n_in) if i not in sp.static)
        if all(zero):
            return none
        shapes = tuple(sp.warp_shape(sp.n_in + j, getattr(c, "aval", c).shape) for j, c in enumerate(cot))
        given = [c for c, z in zip(cot, zero, strict=True) if not z]
        grads = iter(sp.adjoint_callable(zero, shapes)(*xs, *given, output_dims=sp.adjoint_dims(xs)))
        return tuple(next(grads) if i in sp.diff else None for i in range(sp.n_in) if i not in sp.static)

    call.defvjp(call_fwd, call_bwd, symbolic_zeros=True)
    whole = wp.jax_kernel(kernel, num_outputs=num_outputs, enable_backward=True, launch_dims=dims)

    def dispatch(*xs):
        # JAX's backend, not Warp's device, says where the launches run: off the CPU, Warp's own wrapper
        return call(*xs) if jax.default_backend() == "cpu" else tuple(whole(*xs))

    return dispatch
