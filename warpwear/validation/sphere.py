"""Elastic-foundation sphere on a flat layer of constant thickness: the closed-form benchmark.

A rigid sphere of radius ``R`` whose centre lies at height ``c = R - delta`` above a flat elastic layer
of thickness ``h``. In warpwear's elastic foundation a node at horizontal distance ``r`` is penetrated by
``g = R - sqrt(r^2 + c^2)`` along the sphere's normal, and its spring pushes along that normal, so the
vertical force and contact radius are exactly::

    linear law:     F = pi K c delta^2 / h
    log law:        F = 2 pi K c [delta + (h - delta) ln(1 - delta / h)]
    contact radius: a = sqrt(R^2 - c^2) = sqrt(2 R delta - delta^2)

(substitute ``rho = sqrt(r^2 + c^2)``: ``dA = 2 pi rho drho``, the vertical component is ``c / rho``).
Units: mm, N, MPa.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..geometry.surface import FemurSurface, InlaySurface, nodal_areas

__all__ = ["SphereOnFlat", "flat_layer", "sphere_femur", "closed_form_force", "closed_form_radius", "evaluate"]


def closed_form_force(
    radius_mm: float,
    penetration_mm: float,
    thickness_mm: float,
    modulus_MPa: float,
    law: str = "linear",
    onset_mm: float = 0.0,
) -> float:
    """Vertical force [N] of the sphere on the elastic-foundation layer (confined modulus ``K``).

    ``onset_mm`` is the model's rounded contact onset s (a penetration u acts as u^2 / 2s below s and as
    u - s / 2 above); the force is ``2 pi c K / h`` times the integral of the law over the penetration,
    in closed form for the linear law and by quadrature for the logarithmic one.
    """
    R, d, h, K = radius_mm, penetration_mm, thickness_mm, modulus_MPa
    c = R - d
    s = onset_mm
    if s <= 0:
        if law == "linear":
            return float(np.pi * K * c * d * d / h)
        return float(2 * np.pi * K * c * (d + (h - d) * np.log(1 - d / h)))
    if law == "linear":
        lo = min(d, s)
        integral = lo**3 / (6 * s) + (max(d - s, 0.0) * (d / 2) if d > s else 0.0)
        return float(2 * np.pi * K * c / h * integral)
    from scipy.integrate import quad

    def law_log(u):
        g = u * u / (2 * s) if u < s else u - s / 2
        return -np.log(1 - g / h)

    val = quad(law_log, 0.0, min(s, d))[0] + (quad(law_log, s, d)[0] if d > s else 0.0)
    return float(2 * np.pi * K * c * val)


def closed_form_radius(radius_mm: float, penetration_mm: float) -> float:
    """Contact radius [mm]."""
    return float(np.sqrt(2 * radius_mm * penetration_mm - penetration_mm**2))


def flat_layer(half_width_mm: float, spacing_mm: float, thickness_mm: float) -> InlaySurface:
    """A square flat layer (z = 0, normals +z) meshed with a regular grid of ``spacing_mm``."""
    n = int(round(2 * half_width_mm / spacing_mm)) + 1
    xs = np.linspace(-half_width_mm, half_width_mm, n)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)])
    edge = np.minimum(half_width_mm - np.abs(pts[:, 0]), half_width_mm - np.abs(pts[:, 1]))
    return InlaySurface(
        points=pts,
        triangles=tris,
        normals=np.tile([0.0, 0.0, 1.0], (len(pts), 1)),
        areas=nodal_areas(pts, tris),
        thickness=np.full(len(pts), float(thickness_mm)),
        condyle=(pts[:, 1] >= 0).astype(np.int32),
        edge_distance=edge,
    )


def sphere_femur(radius_mm: float, subdivisions: int = 6) -> FemurSurface:
    """A sphere centred on the femoral origin, as the rigid 'femur'."""
    return FemurSurface.from_trimesh(
        trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_mm), name=f"sphere R{radius_mm:g}"
    )


@dataclass(frozen=True)
class SphereOnFlat:
    """One evaluation of the benchmark."""

    spacing_mm: float
    force_N: float
    radius_mm: float
    force_exact_N: float
    radius_exact_mm: float

    @property
    def force_error(self) -> float:
        return abs(self.force_N - self.force_exact_N) / self.force_exact_N

    @property
    def radius_error(self) -> float:
        return abs(self.radius_mm - self.radius_exact_mm) / self.radius_exact_mm


def evaluate(
    spacing_mm: float,
    *,
    radius_mm: float = 20.0,
    penetration_mm: float = 0.1,
    thickness_mm: float = 8.0,
    law: str = "linear",
    subdivisions: int = 7,
    femur: FemurSurface | None = None,
    device: str = "cpu",
) -> SphereOnFlat:
    """Press the sphere ``penetration_mm`` into a layer meshed at ``spacing_mm`` and compare."""
    from ..contact.model import ContactParams, ElasticFoundation

    a = closed_form_radius(radius_mm, penetration_mm)
    layer = flat_layer(1.6 * a + 2 * spacing_mm, spacing_mm, thickness_mm)
    femur = femur or sphere_femur(radius_mm, subdivisions)
    params = ContactParams(law=law, friction_coefficient=0.0)
    model = ElasticFoundation(femur, layer, params, device=device)
    pose = np.array([[0.0, 0.0, radius_mm - penetration_mm, 0.0, 0.0, 0.0]])
    f = model.fields(pose, pose)
    force = float(-f.normal_force_N[0, :, 2].sum())
    area = float((f.contact_fraction[0] * layer.areas).sum())
    return SphereOnFlat(
        spacing_mm=spacing_mm,
        force_N=force,
        radius_mm=float(np.sqrt(area / np.pi)),
        force_exact_N=closed_form_force(
            radius_mm, penetration_mm, thickness_mm, params.confined_modulus_MPa, law, params.contact_onset_mm
        ),
        radius_exact_mm=a,
    )
