"""Wear and creep laws behind one interface: each law turns into a kernel id and a parameter array.

Units: wear factors in mm^3 / (N m), pressures in MPa, sliding in mm (m inside the Archard-type laws, as
their factors are written), creep time in minutes inside the creep law.

Wear laws (``[wear] law``):

* ``"cs-cp"`` (default): the reference paper's ``k(CS, CP) = 1e-6 (0.0202 + 0.888 (1 - exp(-50.9 CS)))
  CP^-0.649`` mm^3/(N m), ``depth = k CP dx`` (from pin-on-disk tests of the paper's polyethylene).
* ``"archard"``: a constant wear factor ``archard_k_mm3_per_Nm`` (cross-shear and pressure ignored).
* ``"contact-area"``: wear volume ``V = C(CS) A x`` with the contact area A instead of the load (the form
  of Abdelgaied et al., J Biomech 2011); ``C(CS) = c0 + c1 (1 - exp(-c2 CS))`` is dimensionless. The
  default coefficients are **not** that paper's (they were not available here): they are scaled so that
  the built-in implant under ISO 14243-1 wears at the same order as the default law; calibrate them to
  pin-on-plate data of your material before relying on this law.

Creep (``[creep]``): ``eps = (a + b (log10(t_min) - 4)) sigma_vm / reference_stress * (1 - recovery)``,
the paper's dynamic-compressive-creep law with 50 % recovery, zero before the time where it turns
positive (about 0.047 min). The von Mises stress of the column under a node is
``stress_factor * (cycle-mean pressure)``; see :class:`CreepParams` for the default.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["WearParams", "CreepParams", "WEAR_LAWS", "kp_cs_cp"]

WEAR_LAWS = {"cs-cp": 0, "archard": 1, "contact-area": 2}


@dataclass(frozen=True)
class WearParams:
    """Wear law and its coefficients. Validated on construction."""

    law: str = "cs-cp"
    cs_cp_scale: float = 1e-6
    """Scale of the paper's k(CS, CP) [mm^3/(N m)]."""
    cs_cp_c0: float = 0.0202
    cs_cp_c1: float = 0.888
    cs_cp_c2: float = 50.9
    cs_cp_exponent: float = -0.649
    """Exponent of CP in k(CS, CP) (k p then goes as p^(1 + exponent))."""
    cs_cp_pressure_floor_MPa: float = 1.0
    """Below this pressure [MPa] the wear factor is held at its value there, ``k p = k(p_s) p`` (see
    kernels/wear.py): CP^(exponent) has an infinite value and slope at 0, so nodes entering contact would
    make the cycle's wear a staircase that no gradient sees. 1 MPa is a lead (the low end of the
    pin-on-plate pressures the law was fitted to, not read in the source); it lowers the 5-MC wear of the
    built-in implant by about 1 % against 0.1 MPa."""
    archard_k_mm3_per_Nm: float = 2.0e-7
    """Constant wear factor of the Archard law [mm^3/(N m)] (the default law's value at CS 0.05, CP 10 MPa)."""
    contact_area_c0: float = 1.0e-10
    contact_area_c1: float = 2.3e-9
    contact_area_c2: float = 50.9

    def __post_init__(self):
        if self.law not in WEAR_LAWS:
            raise ConfigError(f'[wear] law = "{self.law}": use one of {", ".join(WEAR_LAWS)}')
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name != "law" and not np.isfinite(v):
                raise ConfigError(f"[wear] {f.name} = {v} must be finite")
        for name in (
            "cs_cp_scale",
            "archard_k_mm3_per_Nm",
            "cs_cp_c2",
            "contact_area_c2",
            "cs_cp_pressure_floor_MPa",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"[wear] {name} = {getattr(self, name)} must not be negative")
        if self.cs_cp_exponent <= -1.0:
            raise ConfigError("[wear] cs_cp_exponent must exceed -1 (k p must vanish with p)")

    @property
    def law_id(self) -> int:
        return WEAR_LAWS[self.law]

    def as_array(self) -> np.ndarray:
        """The kernel parameter array of the chosen law (see kernels/wear.py)."""
        if self.law == "cs-cp":
            return np.array(
                [
                    self.cs_cp_scale,
                    self.cs_cp_c0,
                    self.cs_cp_c1,
                    self.cs_cp_c2,
                    self.cs_cp_exponent,
                    self.cs_cp_pressure_floor_MPa,
                ]
            )
        if self.law == "archard":
            return np.array([self.archard_k_mm3_per_Nm, 0.0, 0.0, 0.0, 0.0, 0.0])
        return np.array([self.contact_area_c0, self.contact_area_c1, self.contact_area_c2, 0.0, 0.0, 0.0])


def kp_cs_cp(cs, p, params: WearParams = WearParams()):
    """``k(CS, CP) * CP`` [mm/m] of the paper's law, vectorised (the NumPy twin of the kernel function)."""
    p = np.asarray(p, dtype=float)
    c = np.asarray(cs, dtype=float)
    val = params.cs_cp_scale * (params.cs_cp_c0 + params.cs_cp_c1 * (1 - np.exp(-params.cs_cp_c2 * c)))
    a = 1.0 + params.cs_cp_exponent
    ps = params.cs_cp_pressure_floor_MPa
    low = ps ** (a - 1.0) * p if ps > 0 else p
    f = np.where(p >= ps, np.power(np.maximum(p, 0.0), a), low)
    return np.where(p > 0, val * f, 0.0)


@dataclass(frozen=True)
class CreepParams:
    """Creep law of the whole inlay. Validated on construction.

    The stress of a column: warpwear's elastic foundation is a bed of laterally confined columns (that
    is where its modulus ``(1 - nu) E / ((1 + nu)(1 - 2 nu))`` comes from). Under an axial stress p a
    confined column carries lateral stresses ``nu / (1 - nu) p`` and a von Mises stress
    ``(1 - 2 nu) / (1 - nu) p`` (0.148 p for nu = 0.46), the default ``stress_factor``. What it costs: the
    real layer is confined less near the free surface and the contact edges, where finite-element von
    Mises stresses reach 0.3-0.6 p, so this estimate gives the lower end of the creep; ``stress_factor =
    1`` (uniaxial compression, the condition of the creep tests) gives the upper end.
    """

    enabled: bool = True
    a: float = 2.076e-3
    b: float = 3.897e-4
    reference_stress_MPa: float = 0.55
    recovery_fraction: float = 0.5
    """Fraction of the creep recovered during test interruptions and after the test (the paper: 50 %)."""
    stress_factor: float | None = None
    """von Mises stress / cycle-mean pressure; None: the confined-column value (1 - 2 nu) / (1 - nu)."""

    def __post_init__(self):
        if not (0.0 <= self.recovery_fraction < 1.0):
            raise ConfigError(f"[creep] recovery_fraction = {self.recovery_fraction} must lie in [0, 1)")
        if self.reference_stress_MPa <= 0:
            raise ConfigError("[creep] reference_stress_MPa must be positive")
        if self.stress_factor is not None and not (0.0 <= self.stress_factor <= 2.0):
            raise ConfigError(f"[creep] stress_factor = {self.stress_factor} must lie in [0, 2]")
        if self.b <= 0:
            raise ConfigError("[creep] b must be positive (creep grows with time)")

    def factor(self, poisson_ratio: float) -> float:
        if self.stress_factor is not None:
            return float(self.stress_factor)
        return (1.0 - 2.0 * poisson_ratio) / (1.0 - poisson_ratio)

    def as_array(self, poisson_ratio: float) -> np.ndarray:
        """(a, b, reference stress, retained fraction, stress factor) for the creep kernel."""
        retained = (1.0 - self.recovery_fraction) if self.enabled else 0.0
        return np.array([self.a, self.b, self.reference_stress_MPa, retained, self.factor(poisson_ratio)])

    def strain(self, t_min, sigma_MPa):
        """Creep strain at time ``t_min`` [min] under ``sigma_MPa`` (NumPy twin of the kernel)."""
        t = np.asarray(t_min, dtype=float)
        with np.errstate(divide="ignore"):
            v = self.a + self.b * (np.log10(np.where(t > 0, t, 1.0)) - 4.0)
        v = np.where(t > 0, np.maximum(v, 0.0), 0.0)
        retained = (1.0 - self.recovery_fraction) if self.enabled else 0.0
        return v * np.asarray(sigma_MPa, dtype=float) / self.reference_stress_MPa * retained
