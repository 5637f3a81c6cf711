"""The built-in parametric implant: an ultra-congruent, cruciate-sacrificing total knee.

It is *like* the implant of the reference paper (an ultra-congruent, cruciate-sacrificing fixed-bearing
design, tested at a 6 deg posterior slope) but it is **not** that implant: the paper's implant geometry
is proprietary. Every dimension below is a documented, overridable parameter; the defaults are one
representative mid-size. Its conformity (:meth:`ImplantParams.conformity`; docs/conventions.md has the
table and what is read or a lead):

* sagittal femoral/tibial radius ratio 40/60 = 0.67 posterior and anterior of the dwell point, coronal
  25/26 = 0.96, dish depth 4 mm to the posterior and side rims, 6.4 mm at the anterior edge (the dish
  itself is the anterior lip: the ``anterior_lip_height_mm`` block lies above it). Leads: no numeric
  conformity of a UC insert could be read in the stored sources. The sagittal ratio is bounded by a
  requirement read in the paper: the in vivo level-walking kinematics measured on its UC implant (AP
  -5.1 to 0.7 mm with IE -0.1 to 4.0 deg, Table 1) must not drive the contact onto a rim. A ratio of
  0.83 (tibial radius 48 mm) puts the medial contact on the anterior edge under them (50 % edge
  load, 72 MPa) and 0.91 dislocates; 0.67 keeps the contact 7 mm inside the edge (24 MPa), see
  ``studies/paper_validation.py``.

Units: mm, deg. Frames: see :mod:`warpwear.frame`.

Femoral component (in the femoral frame)
    Two condyles, each a surface swept by a frontal circle of radius ``frontal_radius_mm`` along a
    sagittal J-curve: a distal arc of radius ``sagittal_radius_distal_mm`` centred on the flexion axis,
    tangent-continued by a posterior arc of radius ``sagittal_radius_posterior_mm`` beyond
    ``posterior_arc_start_deg`` of flexion. Each condyle is closed into a solid (a D-shaped tube capped at
    both ends) so that the mesh is a closed surface. The condyles' lowest points lie at
    ``y = +-condyle_spacing_mm / 2``.

Inlay (in the tibial frame)
    A block with a superelliptic outline, flat back at ``z = -min_thickness_mm``, whose top is carved by
    two toroidal dishes that conform to the condyles (sagittal radii posterior/anterior of the dish
    bottom, frontal radius), leaving a flat intercondylar plateau at ``plateau_height_mm``, an anterior
    lip that rises to ``anterior_lip_height_mm`` and rims rounded over ``rim_blend_mm``. The whole inlay
    can be tilted by ``posterior_slope_deg`` (posterior down) about the medial-lateral axis through the
    centre of the posterior sagittal arc of the dishes, which keeps the dwell points at the tibial origin.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import Delaunay

from ..errors import ConfigError

__all__ = ["ImplantParams", "femur_mesh", "inlay_mesh", "inlay_top_height", "sloped_heights"]


@dataclass(frozen=True)
class ImplantParams:
    """Dimensions of the built-in implant [mm, deg]. Validated on construction."""

    # femoral component
    condyle_spacing_mm: float = 44.0
    """ML distance between the lowest points of the two condyles."""
    sagittal_radius_distal_mm: float = 40.0
    """Sagittal radius of the distal condyle, centred on the flexion axis."""
    sagittal_radius_posterior_mm: float = 22.0
    """Sagittal radius of the posterior condyle (J-curve); the distal radius gives a single-radius design."""
    posterior_arc_start_deg: float = 30.0
    """Flexion angle at which contact passes from the distal to the posterior arc."""
    frontal_radius_mm: float = 25.0
    """Frontal (coronal) radius of each condyle."""
    condyle_width_mm: float = 22.0
    """ML width of the articulating arc of each condyle (the edge fillets come on top)."""
    edge_fillet_radius_mm: float = 2.0
    """Radius of the fillet that rounds each condyle's medial and lateral edge up into its side wall."""
    femur_arc_anterior_deg: float = 35.0
    """Extent of the articulating arc anterior of the distal point."""
    femur_arc_posterior_deg: float = 115.0
    """Extent of the articulating arc posterior of the distal point."""
    # inlay
    inlay_width_mm: float = 74.0
    """ML width of the inlay (also the tibial width that scales the ISO axial-force offset)."""
    inlay_depth_mm: float = 50.0
    """AP depth of the inlay."""
    outline_exponent: float = 2.6
    """Exponent of the superelliptic outline (2 = ellipse; larger = squarer)."""
    outline_ap_offset_mm: float = 2.0
    """AP position of the outline centre relative to the dish bottoms (positive: dishes lie posterior)."""
    tibial_sagittal_radius_posterior_mm: float = 60.0
    """Sagittal radius of each dish posterior of its lowest point."""
    tibial_sagittal_radius_anterior_mm: float = 60.0
    """Sagittal radius of each dish anterior of its lowest point (smaller: a steeper anterior lip)."""
    tibial_frontal_radius_mm: float = 26.0
    """Frontal radius of each dish (frontal conformity = frontal_radius_mm / this)."""
    plateau_height_mm: float = 4.0
    """Height of the flat intercondylar plateau and posterior/side rims above the dish bottoms."""
    anterior_lip_height_mm: float = 9.0
    """Height of the top surface at the anterior lip above the dish bottoms."""
    lip_start_mm: float = 8.0
    """AP position (tibial frame) where the top surface starts rising towards the lip."""
    lip_end_mm: float = 20.0
    """AP position where the lip reaches its full height."""
    rim_blend_mm: float = 2.0
    """Width of the smooth blend between the dishes and the flat top (rounded rims)."""
    min_thickness_mm: float = 7.0
    """Polyethylene thickness under the lowest point of the dishes."""
    posterior_slope_deg: float = 0.0
    """Posterior slope of the inlay (the paper's implant was tested at 6 deg)."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ConfigError(f"[implant.builtin] {f.name} = {v} is not a finite number")
        positive = [
            f.name
            for f in dataclasses.fields(self)
            if f.name.endswith("_mm") and f.name not in ("outline_ap_offset_mm", "lip_start_mm", "lip_end_mm")
        ]
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"[implant.builtin] {name} = {getattr(self, name)} must be positive [mm]")
        if self.sagittal_radius_posterior_mm > self.sagittal_radius_distal_mm:
            raise ConfigError(
                "[implant.builtin] sagittal_radius_posterior_mm must not exceed sagittal_radius_distal_mm "
                "(a J-curve closes towards posterior)"
            )
        if self.tibial_frontal_radius_mm < self.frontal_radius_mm:
            raise ConfigError(
                f"[implant.builtin] tibial_frontal_radius_mm ({self.tibial_frontal_radius_mm}) must be at least "
                f"frontal_radius_mm ({self.frontal_radius_mm}): the femoral condyle must fit in the dish"
            )
        for side in ("posterior", "anterior"):
            rt = getattr(self, f"tibial_sagittal_radius_{side}_mm")
            if rt < self.sagittal_radius_distal_mm:
                raise ConfigError(
                    f"[implant.builtin] tibial_sagittal_radius_{side}_mm ({rt}) must be at least "
                    f"sagittal_radius_distal_mm ({self.sagittal_radius_distal_mm})"
                )
            if rt <= self.tibial_frontal_radius_mm:
                raise ConfigError(
                    f"[implant.builtin] tibial_sagittal_radius_{side}_mm must exceed tibial_frontal_radius_mm"
                )
        if self.condyle_width_mm / 2 >= self.frontal_radius_mm:
            raise ConfigError("[implant.builtin] condyle_width_mm / 2 must be smaller than frontal_radius_mm")
        if self.condyle_spacing_mm + self.condyle_width_mm > self.inlay_width_mm:
            raise ConfigError(
                "[implant.builtin] the condyles (spacing + width) are wider than the inlay: "
                "increase inlay_width_mm"
            )
        if not (-30.0 <= self.posterior_slope_deg <= 30.0):
            raise ConfigError(
                f"[implant.builtin] posterior_slope_deg = {self.posterior_slope_deg} is outside [-30, 30] deg"
            )
        if self.anterior_lip_height_mm < self.plateau_height_mm:
            raise ConfigError("[implant.builtin] anterior_lip_height_mm must be at least plateau_height_mm")
        if self.lip_end_mm <= self.lip_start_mm:
            raise ConfigError("[implant.builtin] lip_end_mm must be larger than lip_start_mm")
        if not (2.0 <= self.outline_exponent <= 8.0):
            raise ConfigError("[implant.builtin] outline_exponent must lie in [2, 8]")

    def conformity(self) -> dict[str, float]:
        """The conformity figures a design is compared by: sagittal femoral/tibial radius ratios posterior
        and anterior of the dwell point, the coronal ratio, the dish depth to the posterior and side rims
        and the height of the articulating surface at the anterior edge of the outline on the condyle line
        [mm], before the slope."""
        half = self.condyle_spacing_mm / 2.0
        a, _ = self.outline_semi_axes
        x_front = self.outline_ap_offset_mm + a - 1e-6
        return {
            "sagittal_ratio_posterior": self.sagittal_radius_distal_mm / self.tibial_sagittal_radius_posterior_mm,
            "sagittal_ratio_anterior": self.sagittal_radius_distal_mm / self.tibial_sagittal_radius_anterior_mm,
            "coronal_ratio": self.frontal_radius_mm / self.tibial_frontal_radius_mm,
            "dish_depth_mm": float(self.plateau_height_mm),
            "anterior_edge_height_mm": float(inlay_top_height(self, x_front, half)),
        }

    @property
    def slope_pivot_height_mm(self) -> float:
        """Height [mm] above the tibial origin of the ML axis about which the posterior slope tilts the
        inlay: the centre of the posterior sagittal arc of the dishes. A rotation about the centre of a
        circle maps the circle onto itself, so the dwell points (the lowest points of the dishes, where
        the femur seats at 0 deg flexion: the reference position at which the ISO 14243-1 restraints are
        zero) stay at the tibial origin at any slope while the rims, the lip and the back tilt."""
        return float(self.tibial_sagittal_radius_posterior_mm)

    @property
    def outline_semi_axes(self) -> tuple[float, float]:
        """Semi-axes (AP, ML) of the inlay outline [mm]."""
        return self.inlay_depth_mm / 2.0, self.inlay_width_mm / 2.0

    @property
    def slope_rotation(self) -> np.ndarray:
        """Rotation (3x3) that applies the posterior slope: posterior points move down."""
        s = np.deg2rad(self.posterior_slope_deg)
        # rotation about +y by -s maps a posterior point (x < 0) downwards
        c, sn = np.cos(s), np.sin(s)
        return np.array([[c, 0.0, -sn], [0.0, 1.0, 0.0], [sn, 0.0, c]])


# ---------------------------------------------------------------------------------------------------
# femoral component
# ---------------------------------------------------------------------------------------------------


def _sagittal_profile(p: ImplantParams, alpha: np.ndarray):
    """Sagittal J-curve of a condyle at arc angles ``alpha`` [rad] (0 = distal, + = posterior).

    Returns the profile points (x, z) in the femoral frame and the unit vectors pointing from the
    profile to its local centre of curvature (into the condyle).
    """
    rd, rp = p.sagittal_radius_distal_mm, p.sagittal_radius_posterior_mm
    at = np.deg2rad(p.posterior_arc_start_deg)
    direction = np.stack([-np.sin(alpha), -np.cos(alpha)], -1)  # from centre to profile
    centre = np.zeros(alpha.shape + (2,))
    post = alpha > at
    centre[post] = (rd - rp) * np.array([-np.sin(at), -np.cos(at)])
    radius = np.where(post, rp, rd)
    pts = centre + radius[..., None] * direction
    return pts, -direction


def femur_mesh(p: ImplantParams, resolution_mm: float = 0.5) -> trimesh.Trimesh:
    """Closed triangle mesh of the femoral component in the femoral frame [mm].

    The articulating surfaces are meshed with edges of about ``resolution_mm`` (the paper used 0.5 mm
    on the femoral contact surfaces).
    """
    if not (0.05 <= resolution_mm <= 5.0):
        raise ConfigError(f"femur resolution_mm = {resolution_mm} must lie in [0.05, 5] mm")
    rd, rp, rf = p.sagittal_radius_distal_mm, p.sagittal_radius_posterior_mm, p.frontal_radius_mm
    a0, a1 = -np.deg2rad(p.femur_arc_anterior_deg), np.deg2rad(p.femur_arc_posterior_deg)
    at = np.deg2rad(p.posterior_arc_start_deg)
    arc_len = rd * (min(a1, at) - a0) + rp * max(a1 - at, 0.0)
    n_alpha = int(np.ceil(arc_len / resolution_mm)) + 1
    # arc-length-uniform sampling of alpha over the two arcs
    s = np.linspace(0.0, arc_len, n_alpha)
    s_t = rd * (at - a0)
    alpha = np.where(s <= s_t, a0 + s / rd, at + (s - s_t) / rp)
    beta_max = np.arcsin(p.condyle_width_mm / 2.0 / rf)
    n_beta = int(np.ceil(2 * beta_max * rf / resolution_mm)) + 1
    beta = np.linspace(-beta_max, beta_max, n_beta)
    re = p.edge_fillet_radius_mm
    n_fillet = max(int(np.ceil(re * (np.pi / 2 - beta_max) / resolution_mm)), 2)
    beta_f = np.linspace(beta_max, np.pi / 2, n_fillet + 1)  # fillet angles, from the arc end
    depth = 0.35 * rp  # how far the closing walls reach into the condyle (not articulating)

    meshes = []
    for sign in (1.0, -1.0):
        yc = sign * p.condyle_spacing_mm / 2.0
        prof, u_in = _sagittal_profile(p, alpha)  # (n_alpha, 2)
        # frontal cross-section, in the (u_in, e_y) plane of each profile point: the articulating arc of
        # radius rf, continued on both sides by an edge fillet of radius re that turns the surface up
        # to the (vertical) side walls, so the condyle has no sharp edge where it can meet the dish
        fa = np.concatenate([-beta_f[::-1], beta[1:-1], beta_f])  # -90 deg .. +90 deg
        on_arc = np.abs(fa) <= beta_max + 1e-12
        # local (u, w) coordinates of each cross-section point relative to the profile point P
        cu = np.where(on_arc, rf * (1 - np.cos(fa)), 0.0)
        cw = np.where(on_arc, rf * np.sin(fa), 0.0)
        sg = np.sign(fa)
        e_u = rf * (1 - np.cos(beta_max))
        e_w = rf * np.sin(beta_max)
        # fillet centre: from the arc end E, re along the arc's inward normal
        fc_u = e_u + re * np.cos(beta_max)
        fc_w = e_w - re * np.sin(beta_max)
        cu = np.where(on_arc, cu, fc_u - re * np.cos(np.abs(fa)))
        cw = np.where(on_arc, cw, sg * (fc_w + re * np.sin(np.abs(fa))))
        px = prof[:, None, 0] + cu[None, :] * u_in[:, None, 0]
        pz = prof[:, None, 1] + cu[None, :] * u_in[:, None, 1]
        py = yc + cw[None, :] * np.ones((n_alpha, 1))
        arc = np.stack([px, py, pz], -1)  # (n_alpha, n_section, 3)
        # two closing points above the section ends, inside the condyle along u_in
        inner = []
        for end in (0, -1):
            e = arc[:, end, :].copy()
            e[:, 0] += (depth - cu[end]) * u_in[:, 0]
            e[:, 2] += (depth - cu[end]) * u_in[:, 1]
            inner.append(e)
        # ring order: section from -90 deg to +90 deg, then inner(+ end), inner(- end): closed polygon
        ring = np.concatenate([arc, inner[1][:, None, :], inner[0][:, None, :]], axis=1)
        meshes.append(_closed_tube(ring))
    femur = trimesh.util.concatenate(meshes)
    femur.metadata["name"] = "builtin femoral component"
    return femur


def _closed_tube(ring: np.ndarray) -> trimesh.Trimesh:
    """Closed, outward-oriented mesh of a tube of rings ``ring`` (n_alpha, m, 3) [mm]: quads between
    consecutive rings split in two triangles, each end capped by a fan around the ring's centroid."""
    n_alpha, m = ring.shape[:2]
    verts = ring.reshape(-1, 3)
    faces = []
    idx = np.arange(n_alpha * m).reshape(n_alpha, m)
    for j in range(m):
        j1 = (j + 1) % m
        a, b = idx[:-1, j], idx[:-1, j1]
        c, d = idx[1:, j], idx[1:, j1]
        faces.append(np.stack([a, c, b], -1))
        faces.append(np.stack([b, c, d], -1))
    faces = np.concatenate(faces)
    # caps: fan around the ring centroid
    caps_v, caps_f = [], []
    base = len(verts)
    for end, flip in ((0, False), (n_alpha - 1, True)):
        centre = ring[end].mean(0)
        ci = base + len(caps_v)
        caps_v.append(centre)
        r = idx[end]
        f = np.stack([np.full(m, ci), r, np.roll(r, -1)], -1)
        caps_f.append(f[:, ::-1] if flip else f)
    verts = np.concatenate([verts, np.array(caps_v)])
    faces = np.concatenate([faces] + caps_f)
    mesh = trimesh.Trimesh(verts, faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


# ---------------------------------------------------------------------------------------------------
# inlay
# ---------------------------------------------------------------------------------------------------


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum: exactly ``min(a, b)`` where ``|a - b| >= k``, C1 blend within ``k``."""
    h = np.clip(k - np.abs(a - b), 0.0, None) / k
    return np.minimum(a, b) - h * h * k / 4.0


def _dish_height(p: ImplantParams, x: np.ndarray, y: np.ndarray, yc: float) -> np.ndarray:
    """Height [mm] of the toroidal dish centred at ``(0, yc)`` (its lowest point at z = 0); +inf outside."""
    rt = np.where(x > 0.0, p.tibial_sagittal_radius_anterior_mm, p.tibial_sagittal_radius_posterior_mm)
    rtf = p.tibial_frontal_radius_mm
    dy = y - yc
    inside = np.abs(dy) < rtf
    rho = (rt - rtf) + np.sqrt(np.clip(rtf**2 - dy**2, 0.0, None))
    under = inside & (np.abs(x) < rho)
    z = np.where(under, rt - np.sqrt(np.clip(rho**2 - x**2, 0.0, None)), np.inf)
    return z


def inlay_top_height(p: ImplantParams, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height of the inlay's top surface above the dish bottoms at ``(x, y)`` [mm], before the slope."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    t = np.clip((x - p.lip_start_mm) / (p.lip_end_mm - p.lip_start_mm), 0.0, 1.0)
    ramp = t * t * (3.0 - 2.0 * t)
    block = p.plateau_height_mm + (p.anterior_lip_height_mm - p.plateau_height_mm) * ramp
    half = p.condyle_spacing_mm / 2.0
    # +inf outside a dish is clamped to a large finite height so that the smooth minimum stays finite
    big = 1e3
    d_med = np.minimum(_dish_height(p, x, y, half), big)
    d_lat = np.minimum(_dish_height(p, x, y, -half), big)
    return _smin(_smin(d_med, d_lat, p.rim_blend_mm), block, p.rim_blend_mm)


def sloped_heights(p: ImplantParams, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heights [mm] of the top and of the back of the tilted inlay above the points ``(x, y)`` of the
    tibial frame.

    The inlay is the solid of :func:`inlay_top_height` over a flat back at ``z = -min_thickness_mm``,
    rotated by :attr:`ImplantParams.slope_rotation` about the ML axis at
    :attr:`ImplantParams.slope_pivot_height_mm` above the origin (the dwell points stay at the origin).
    The tilted surfaces are sampled as height fields over the footprint, so the side walls stay vertical
    (a wall tilted with the slope would put the outline nodes' vertical rays inside its plane). The top
    point above ``x`` comes from the untilted point ``x0`` with ``x = c x0 - s (h(x0) - pz)``, a
    contraction (``s |dh/dx| < 1``) solved by fixed-point iteration.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    s = np.sin(np.deg2rad(p.posterior_slope_deg))
    c = np.cos(np.deg2rad(p.posterior_slope_deg))
    pz = p.slope_pivot_height_mm
    x0 = x.copy()
    for _ in range(60 if s else 1):
        x_new = (x + s * (inlay_top_height(p, x0, y) - pz)) / c
        done = np.max(np.abs(x_new - x0), initial=0.0) < 1e-12
        x0 = x_new
        if done:
            break
    top = pz + s * x0 + c * (inlay_top_height(p, x0, y) - pz)
    back = pz + (s / c) * x + (-p.min_thickness_mm - pz) / c
    return top, back


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z component of the cross product of 2D vectors (twice the signed triangle area)."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _outline(p: ImplantParams, n: int) -> np.ndarray:
    """``n`` points of the superelliptic outline (x, y), counter-clockwise seen from above [mm]."""
    a, b = p.outline_semi_axes
    e = p.outline_exponent
    # sample by arc length: oversample the parameter, then resample uniformly
    t = np.linspace(0.0, 2 * np.pi, 8 * n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    x = a * np.sign(c) * np.abs(c) ** (2.0 / e) + p.outline_ap_offset_mm
    y = b * np.sign(s) * np.abs(s) ** (2.0 / e)
    pts = np.stack([x, y], -1)
    seg = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.linspace(0.0, cum[-1], n, endpoint=False)
    xi = np.interp(target, cum, np.append(pts[:, 0], pts[0, 0]))
    yi = np.interp(target, cum, np.append(pts[:, 1], pts[0, 1]))
    return np.stack([xi, yi], -1)


def _inside_outline(p: ImplantParams, xy: np.ndarray) -> np.ndarray:
    """Superelliptic 'radius' of points: < 1 inside the outline."""
    a, b = p.outline_semi_axes
    e = p.outline_exponent
    return (np.abs((xy[:, 0] - p.outline_ap_offset_mm) / a) ** e + np.abs(xy[:, 1] / b) ** e) ** (1.0 / e)


def inlay_mesh(p: ImplantParams, resolution_mm: float = 0.9) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Closed triangle mesh of the inlay in the tibial frame [mm] and the mask of its articulating faces.

    The top surface is a uniform triangular grid of spacing ``resolution_mm`` (the paper used 0.9 mm
    elements on the contact surfaces) bounded by a ring of nodes on the outline; the back is flat at
    ``z = -min_thickness_mm``; side walls join them. The posterior slope is applied last.
    """
    if not (0.05 <= resolution_mm <= 5.0):
        raise ConfigError(f"inlay resolution_mm = {resolution_mm} must lie in [0.05, 5] mm")
    h = resolution_mm
    a, b = p.outline_semi_axes
    # outline ring
    perimeter = np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))  # ellipse estimate
    n_ring = max(int(np.ceil(perimeter * 1.05 / h)), 16)
    ring = _outline(p, n_ring)
    # interior: equilateral-ish grid (rows offset by half a spacing), kept away from the ring by 0.6 h
    dy_row = h * np.sqrt(3.0) / 2.0
    xs = np.arange(-a - h, a + h, h) + p.outline_ap_offset_mm
    rows = np.arange(-b - h, b + h, dy_row)
    grid = []
    for r, yv in enumerate(rows):
        grid.append(np.stack([xs + (h / 2 if r % 2 else 0.0), np.full_like(xs, yv)], -1))
    grid = np.concatenate(grid)
    rad = _inside_outline(p, grid)
    # distance to the outline is approximately (1 - rad) * local semi-axis; keep > 0.6 h
    local = np.hypot((grid[:, 0] - p.outline_ap_offset_mm) / a * a, grid[:, 1] / b * b)
    keep = (rad < 1.0) & ((1.0 - rad) * np.maximum(local, 1e-9) / np.maximum(rad, 1e-9) > 0.6 * h)
    interior = grid[keep]
    pts2d = np.vstack([ring, interior])
    tri = Delaunay(pts2d).simplices
    # drop slivers of the convex hull that lie on the ring only (all three vertices on the ring and
    # nearly collinear)
    area2 = np.abs(_cross2(pts2d[tri[:, 1]] - pts2d[tri[:, 0]], pts2d[tri[:, 2]] - pts2d[tri[:, 0]]))
    tri = tri[area2 > 1e-6 * h * h]
    # orient counter-clockwise seen from above
    cr = _cross2(pts2d[tri[:, 1]] - pts2d[tri[:, 0]], pts2d[tri[:, 2]] - pts2d[tri[:, 0]])
    tri[cr < 0] = tri[cr < 0][:, [0, 2, 1]]
    n2 = len(pts2d)
    z_top, z_bot = sloped_heights(p, pts2d[:, 0], pts2d[:, 1])
    top = np.column_stack([pts2d, z_top])
    bottom = np.column_stack([pts2d, z_bot])
    verts = np.vstack([top, bottom])
    faces_top = tri
    faces_bot = tri[:, ::-1] + n2
    # side walls along the ring (indices 0..n_ring-1 in both layers, ring is counter-clockwise)
    i = np.arange(n_ring)
    j = np.roll(i, -1)
    wall = np.concatenate([np.stack([i, i + n2, j], -1), np.stack([j, i + n2, j + n2], -1)])
    faces = np.vstack([faces_top, faces_bot, wall])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:  # never expected; keep outward normals whatever the ring orientation
        mesh.invert()
        faces = mesh.faces
    articulating = np.zeros(len(faces), dtype=bool)
    articulating[: len(faces_top)] = True
    mesh.metadata["name"] = "builtin inlay"
    return mesh, articulating
