"""Warp kernels of warpwear (installed as ``warpwear.kernels``).

Each module holds kernels of one kind; arguments are inputs, then parameters, then outputs (after an
``# outputs`` marker). Kernels write to separate output arrays so that they differentiate.
"""
