"""Differentiable wear: the JAX-wrapped cycle and wear-step loop around the Warp kernels."""

from .problem import CHANNELS, MODEL, POSITION, CycleProblem

__all__ = ["CycleProblem", "CHANNELS", "POSITION", "MODEL"]
