"""Settings of the finite-element inlay (``[contact.fe]``). Validated on construction.

Units: mm, MPa.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["FEParams"]


@dataclass(frozen=True)
class FEParams:
    """Mesh resolution and solver tolerances of the finite-element inlay (``[contact] model = "fe"``).

    The inlay is meshed by extruding every triangle of the articulating surface along the tray normal to
    the back of the inlay in ``layers`` prism layers, each prism split into three linear tetrahedra; the
    layers grow geometrically by ``layer_growth`` from the articulating surface to the back, so the
    elements are finest where the contact stresses vary fastest. The lateral resolution is the
    articulating surface's (``[implant] inlay_resolution_mm``).
    """

    layers: int = 4
    """Prism layers through the thickness [-]. The default keeps the factorisation of the default 0.9 mm
    built-in inlay near 4 GB (the fill grows as the square of the layers); more layers refine the stress
    field under the contact (``studies/fe_vs_ef.py --layers``)."""
    layer_growth: float = 1.5
    """Thickness ratio of successive layers from the articulating surface to the back [-] (1: uniform)."""
    volumetric: str = "nodal"
    """Volumetric strain of the tetrahedra: ``"nodal"`` (averaged over the elements around each node,
    Bonet & Burton 1998, free of the volumetric locking of linear tetrahedra at nu = 0.46) or
    ``"element"`` (the plain constant-strain tetrahedron)."""
    recompute_depth_mm: float = 0.3
    """The compliance is recomputed when wear and creep have moved an articulating node this far since
    it was last computed [mm]: the worn surface enters every increment's gap at once, while the
    compliance of a column changes by only about the depth over the thickness (4.6 % at 0.3 mm of a
    6.5 mm inlay), and a recomputation costs a factorisation. Measured on the built-in implant under
    ISO 14243-1, 5 MC (``python studies/fe_vs_ef.py --recompute-depth 0.1`` against the default; the
    surface moved 0.234 mm): 0.3 mm (no recomputation) against 0.1 mm (two) gave a wear volume 0.15 %,
    a creep volume 0.07 % and a deepest creep 0.09 % higher, the deepest wear the same to 5e-6 mm, for
    about 90 s less on a 2-core CPU."""
    lcp_tolerance_mm: float = 1e-8
    """Largest penetration error the contact solution leaves at a node [mm]."""
    contact_band_mm: float = 0.05
    """The contact problem of an increment is solved on the nodes whose rigid penetration exceeds minus
    this [mm] (a node in contact has a positive one: the deflection under the femur is downward), then
    checked on the others, which must stay clear (rigid penetration below their deflection); where one
    does not, the problem is solved again on every node within the search radius. The same solution,
    found on about a fifth of the nodes (``warpwear.fe.lcp.solve_banded``)."""

    def __post_init__(self):
        if not (isinstance(self.layers, int) and 1 <= self.layers <= 40):
            raise ConfigError(f"[contact.fe] layers = {self.layers} must be an integer in [1, 40]")
        if self.volumetric not in ("nodal", "element"):
            raise ConfigError(f'[contact.fe] volumetric = "{self.volumetric}": use "nodal" or "element"')
        for name, (lo, hi) in {
            "layer_growth": (1.0, 3.0),
            "recompute_depth_mm": (1e-6, 10.0),
            "lcp_tolerance_mm": (1e-12, 1e-3),
            "contact_band_mm": (0.0, 100.0),
        }.items():
            v = getattr(self, name)
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"[contact.fe] {name} = {v} must lie in [{lo}, {hi}]")

    def layer_fractions(self) -> np.ndarray:
        """Depth of each layer interface as a fraction of the column length, top (0) to back (1), (layers+1,)."""
        w = self.layer_growth ** np.arange(self.layers)
        return np.concatenate([[0.0], np.cumsum(w) / w.sum()])

    def replace(self, **changes) -> FEParams:
        return dataclasses.replace(self, **changes)
