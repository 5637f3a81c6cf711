"""Candidate causes of a discrepancy between the model and a bench test: the registry.

Each cause is a small extension of the model with few parameters, in a file of its own in this folder.
Adding a cause is adding a file: define a subclass of :class:`Cause` with a ``name``, a ``title``, the
``extension`` it makes (one sentence for the report), its :class:`Parameter` s and :meth:`Cause.theta`
(how the parameters enter the differentiable cycle's parameter pytree, see
:meth:`warpwear.diff.CycleProblem.default_parameters`), and set ``CAUSE = YourCause()`` at module level.
:data:`CAUSES` finds it.

A cause may also

* drive the model differently (``drive = "bench"``: AP and IE in displacement control along the nominal
  model's trajectory, which its parameters then modify, instead of the commanded force control);
* bias a measurement rather than the physics (:meth:`Cause.gravimetry_bias_mm3_per_Mc`);
* change the kinematics from one measurement interval to the next (:meth:`Cause.interval_factors`);
* take data of the bundle as an input (:meth:`Cause.for_measurements`) and change the drive from one
  wear step to the next (:meth:`Cause.step_thetas`); whatever it takes from the data counts in its
  :attr:`Cause.degrees_of_freedom` (the BIC's penalty) even where it fits nothing.

Units: mm, N, MPa, s, deg; wear rates in mm^3 per million cycles.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["Parameter", "Cause", "CAUSES", "registry"]


@dataclass(frozen=True)
class Parameter:
    """One parameter of a cause. ``nominal`` is its value in the unextended model (the cause absent)."""

    name: str
    unit: str
    nominal: float
    lower: float
    upper: float
    typical: float
    """Typical size of a departure from nominal (scales the optimiser's variables)."""
    realistic: tuple[float, float]
    """Range of the size |value - nominal| of a realistic effect (the hidden-effect tests draw from it)."""


class Cause:
    """A candidate cause: a model extension with a few parameters (see the module docstring)."""

    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    extension: ClassVar[str] = ""
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    drive: ClassVar[str] = "commanded"
    """``"commanded"``: the bundle's commanded control modes; ``"bench"``: AP and IE in displacement control."""
    sees: ClassVar[tuple[str, ...]] = ()
    """The measures the cause changes, for the report: kinematics, gravimetry, deviation map."""

    @property
    def nominal(self) -> np.ndarray:
        return np.array([p.nominal for p in self.parameters], dtype=float)

    @property
    def degrees_of_freedom(self) -> int:
        """The number of values the cause adjusts to the data, the k of its BIC: its parameters."""
        return len(self.parameters)

    def for_measurements(self, meas, model) -> Cause:
        """The cause for a bundle's measurements (:class:`~warpwear.diagnose.measurements.Measurements`) and
        its :class:`~warpwear.diagnose.model.TestModel` (default: itself; a cause that takes data as an
        input returns a copy holding them)."""
        return self

    def step_thetas(self, theta, model):
        """One parameter pytree per wear step of ``model`` (a drive that changes over the test), or ``None``
        (default: ``theta`` throughout)."""
        return None

    def theta(self, theta, x):
        """The cycle parameters with the cause's parameters ``x`` (k,) applied (default: unchanged)."""
        return theta

    def gravimetry_bias_mm3_per_Mc(self, x):
        """Bias the cause adds to every gravimetric wear rate [mm^3 per million cycles] (default 0)."""
        return 0.0

    def interval_factors(self, x, tau_Mc):
        """Factors (M, 2) on the AP and IE traces of the measurement intervals whose midpoints lie
        ``tau_Mc`` (M,) million cycles from the middle of the test; ``None``: the same motion throughout."""
        return None

    def applicable(self, bundle) -> str | None:
        """Why the cause cannot be fitted to this bundle (``None``: it can)."""
        return None

    def random_effect(self, rng: np.random.Generator) -> np.ndarray:
        """A realistic effect: every parameter departs from nominal by a size drawn from its realistic
        range, with a random sign where both signs lie within the bounds."""
        out = []
        for p in self.parameters:
            size = rng.uniform(*p.realistic)
            sign = rng.choice([-1.0, 1.0])
            v = p.nominal + sign * size
            if not p.lower <= v <= p.upper:
                v = p.nominal - sign * size
            out.append(v)
        return np.array(out)

    def describe(self, x, std=None) -> str:
        parts = []
        for i, p in enumerate(self.parameters):
            s = f"{p.name} = {x[i]:.4g} {p.unit}".rstrip()
            if std is not None and np.isfinite(std[i]):
                s += f" (+- {std[i]:.2g})"
            parts.append(s)
        return ", ".join(parts)

    def __repr__(self) -> str:
        return f"<cause {self.name}>"


def registry() -> dict[str, Cause]:
    """Every cause defined in this folder (one module each, a module-level ``CAUSE``), by name."""
    out: dict[str, Cause] = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        mod = importlib.import_module(f"{__name__}.{info.name}")
        cause = getattr(mod, "CAUSE", None)
        if isinstance(cause, Cause):
            if cause.name in out:
                raise RuntimeError(f"two causes are named {cause.name!r} ({info.name})")
            out[cause.name] = cause
    return out


CAUSES: dict[str, Cause] = registry()
