"""Errors that warpwear raises for bad input and failed solves.

Every error says what went wrong, where (file, column, row, increment, percent of cycle) and what to
change. All derive from :class:`WarpwearError`, so a script can catch the family in one place.
"""

from __future__ import annotations

__all__ = [
    "WarpwearError",
    "ConfigError",
    "MeshError",
    "WaveformError",
    "ContactError",
    "ContactLostError",
    "DislocationError",
    "ConvergenceError",
    "BundleError",
]


class WarpwearError(Exception):
    """Base class of every error raised by warpwear for bad input or a failed solve."""


class ConfigError(WarpwearError, ValueError):
    """A configuration value is missing, of the wrong type or outside its valid range."""


class MeshError(WarpwearError, ValueError):
    """A femoral or inlay mesh is unusable: not closed, flipped, wrong units, or the parts do not touch."""


class WaveformError(WarpwearError, ValueError):
    """A boundary-condition waveform is unusable: missing columns, NaN, gaps, not periodic, absurd values."""


class ContactError(WarpwearError, RuntimeError):
    """The quasi-static contact problem of an increment has no acceptable solution.

    Attributes
    ----------
    increment:
        Index of the first failing increment (0-based), or ``None``.
    percent:
        Percent of the cycle of that increment, or ``None``.
    """

    def __init__(self, message: str, increment: int | None = None, percent: float | None = None):
        super().__init__(message)
        self.increment = increment
        self.percent = percent


class ContactLostError(ContactError):
    """The femur lifts off the inlay: no contact force can balance the applied load."""


class DislocationError(ContactError):
    """The femur rides over the rim or lip of the inlay (edge loading beyond the allowed limit)."""


class ConvergenceError(ContactError):
    """Newton's method did not reach the stated force and moment tolerances."""


class BundleError(WarpwearError, ValueError):
    """A measured-data bundle is missing files, has unknown columns or inconsistent contents."""
