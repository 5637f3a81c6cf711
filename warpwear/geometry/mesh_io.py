"""Load a user's femoral-component and inlay meshes into warpwear's frame, check them, and find the bearing.

Units: mm. The frame is the one of :mod:`warpwear.frame`: ``x`` anterior, ``y`` to the patient's left
(medial for the right knee that warpwear models), ``z`` superior along the tibial axis. A femur mesh is
placed with its origin at the midpoint of the flexion axis, an inlay mesh with its origin at the tibial
origin.

A mesh file says nothing about its units or axes, so the caller states them in a :class:`MeshFrame`;
:func:`load_mesh` then applies the frame, repairs what CAD exports get wrong (duplicate vertices, slivers,
inconsistent winding, inside-out bodies: :mod:`~warpwear.geometry.mesh_repair`) and refuses what is not a
triangle mesh of a knee implant (a STEP file, garbage, a size that no knee implant has). Open surfaces
(a femoral articular surface, an inlay's top) are accepted. :func:`articulating_faces` and
:func:`articulating_submesh` extract the top (bearing) surface of the inlay, and :func:`check_touching`
checks that the two parts, as placed, actually meet.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np
import trimesh

from ..errors import ConfigError, MeshError
from . import mesh_repair

log = logging.getLogger("warpwear.implant")

__all__ = [
    "LENGTH_UNITS",
    "MESH_FORMATS",
    "MeshFrame",
    "fine_rotation",
    "load_mesh",
    "articulating_faces",
    "articulating_submesh",
    "check_touching",
]

#: Length of one file unit in mm.
LENGTH_UNITS: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "um": 1e-3}
_UNIT_NAMES = {"mm": "millimetres", "cm": "centimetres", "m": "metres", "in": "inches", "um": "micrometres"}

#: Largest bounding-box extent [mm] that a femoral component or an inlay can plausibly have.
PLAUSIBLE_EXTENT_MM = (10.0, 300.0)
#: Largest extent [mm] of a typical component; picks the likeliest unit when several are plausible.
_TYPICAL_EXTENT_MM = 70.0
#: Femur points within this distance [mm] of the closest approach are reported as contact points.
_CONTACT_BAND_MM = 0.1
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def _num(x: float, digits: int = 3) -> str:
    """``x`` with ``digits`` significant digits and no exponent (``25400``, ``0.07``, ``14.2``)."""
    return np.format_float_positional(float(x), precision=digits, unique=False, fractional=False, trim="-")


def _span(points: np.ndarray, axes: str = "xyz") -> str:
    """Bounding box of ``points`` (n, 3) as ``x a..b, y c..d, z e..f`` over the named ``axes``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return ", ".join(f"{c} {_num(lo[_AXIS_INDEX[c]])}..{_num(hi[_AXIS_INDEX[c]])}" for c in axes)


def _parse_axis(spec, i: int) -> tuple[int, float]:
    """File-axis index and sign of one entry of :attr:`MeshFrame.axes` (``"x"``, ``"+y"``, ``"-z"``)."""
    s = spec.strip().lower() if isinstance(spec, str) else None
    sign = 1.0
    if s and s[0] in "+-":
        sign, s = (-1.0 if s[0] == "-" else 1.0), s[1:]
    if s not in _AXIS_INDEX:
        raise ConfigError(
            f"axes[{i}] = {spec!r} is not a signed file axis: write each of the three entries as one of "
            '"x", "y", "z", "-x", "-y", "-z" (the file axis that becomes warpwear\'s ' + "xyz"[i] + ")."
        )
    return _AXIS_INDEX[s], sign


@dataclass(frozen=True)
class MeshFrame:
    """How a mesh file's coordinates map into warpwear's frame (mm).

    A file point ``p`` becomes ``M @ Q @ R @ (s * (p - origin))``: ``s`` converts ``units`` to mm, ``R``
    is the signed axis permutation of ``axes``, ``Q`` the fine rotation ``rotation_deg`` and ``M`` mirrors
    ``y`` when ``mirror`` is set. Validated on construction; a bad value raises
    :class:`~warpwear.errors.ConfigError` saying what to change.
    """

    units: str = "mm"
    """Length unit of the file's coordinates, one of :data:`LENGTH_UNITS`."""
    axes: tuple[str, str, str] = ("x", "y", "z")
    """Signed file axis that becomes warpwear's ``x``, ``y`` and ``z``, e.g. ``("-y", "x", "z")``. Must be a
    proper (right-handed) rotation; a mirror image is refused: use ``mirror=True`` for a left knee."""
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Point [file units, file coordinates] that becomes the origin: for a femur the midpoint of the
    flexion axis, for an inlay the tibial origin."""
    mirror: bool = False
    """Mirror ``y`` (a left knee into warpwear's right-knee convention). The face winding is reversed with
    it, so normals stay outward."""
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Rotations [deg] about warpwear's x, y and z axes (in that order, fixed axes) applied after ``axes``:
    for a part frame that is tilted against the anatomical axes (a few degrees of slope or rotation)."""

    def __post_init__(self):
        units = self.units.strip().lower() if isinstance(self.units, str) else self.units
        if units not in LENGTH_UNITS:
            names = ", ".join(f'"{u}"' for u in LENGTH_UNITS)
            raise ConfigError(
                f"units = {self.units!r} is not a known length unit: set units to the unit of the file's "
                f"coordinates, one of {names}."
            )
        if isinstance(self.axes, str) or len(tuple(self.axes)) != 3:
            raise ConfigError(
                f'axes = {self.axes!r} must be three signed file axes, e.g. ("-y", "x", "z"): the file '
                "axes that become warpwear's x (anterior), y (patient's left) and z (superior)."
            )
        parsed = [_parse_axis(a, i) for i, a in enumerate(self.axes)]
        canonical = tuple(("-" if sign < 0 else "") + "xyz"[k] for k, sign in parsed)
        if len({k for k, _ in parsed}) != 3:
            raise ConfigError(
                f"axes = {canonical!r} uses a file axis twice: each of x, y and z must appear exactly once "
                "(with either sign)."
            )
        if np.linalg.det(_axes_matrix(canonical)) < 0:
            fixed = list(canonical)
            fixed[1] = fixed[1][1:] if fixed[1].startswith("-") else "-" + fixed[1]
            raise ConfigError(
                f"axes = {canonical!r} is a mirror image (determinant -1), not a rotation: it would turn the "
                f"implant inside out. If the file is a left knee, use axes = {tuple(fixed)!r} with mirror=True; "
                "otherwise one axis has the wrong sign."
            )
        try:
            origin = tuple(float(v) for v in np.asarray(self.origin, dtype=np.float64).reshape(-1))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"origin = {self.origin!r} must be three numbers (file units).") from exc
        if len(origin) != 3 or not np.all(np.isfinite(origin)):
            raise ConfigError(f"origin = {self.origin!r} must be three finite numbers [file units].")
        try:
            rotation = tuple(float(v) for v in np.asarray(self.rotation_deg, dtype=np.float64).reshape(-1))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"rotation_deg = {self.rotation_deg!r} must be three angles [deg].") from exc
        if len(rotation) != 3 or not all(np.isfinite(rotation)) or max(map(abs, rotation)) > 180.0:
            raise ConfigError(
                f"rotation_deg = {self.rotation_deg!r} must be three finite angles within +/-180 deg "
                "(about warpwear's x, y, z after `axes`)."
            )
        object.__setattr__(self, "rotation_deg", rotation)
        if not isinstance(self.mirror, bool | np.bool_):
            raise ConfigError(f"mirror = {self.mirror!r} must be True or False.")
        object.__setattr__(self, "units", units)
        object.__setattr__(self, "axes", canonical)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "mirror", bool(self.mirror))

    @property
    def scale_mm(self) -> float:
        """Length of one file unit [mm]."""
        return LENGTH_UNITS[self.units]

    def transform(self) -> np.ndarray:
        """Homogeneous transform (4, 4) from file coordinates [file units] to warpwear's frame [mm]."""
        linear = self.scale_mm * fine_rotation(self.rotation_deg) @ _axes_matrix(self.axes)
        if self.mirror:
            linear = np.diag([1.0, -1.0, 1.0]) @ linear
        matrix = np.eye(4)
        matrix[:3, :3] = linear
        matrix[:3, 3] = -linear @ np.asarray(self.origin)
        return matrix


def fine_rotation(rotation_deg) -> np.ndarray:
    """Rotation matrix (3, 3) of rotations [deg] about the fixed x, y then z axes: ``Rz @ Ry @ Rx``."""
    rx, ry, rz = np.deg2rad(np.asarray(rotation_deg, dtype=np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ Ry @ Rx


def _axes_matrix(axes: tuple[str, str, str]) -> np.ndarray:
    """Signed permutation (3, 3) whose row ``i`` picks the file axis that becomes warpwear axis ``i``."""
    R = np.zeros((3, 3))
    for i, spec in enumerate(axes):
        k, sign = _parse_axis(spec, i)
        R[i, k] = sign
    return R


_DEFAULT_FRAME = MeshFrame()


def _label(mesh: trimesh.Trimesh, fallback: str) -> str:
    """``the femur mesh 'f.stl'`` for a mesh from :func:`load_mesh`, else ``the <fallback> mesh``."""
    info = mesh.metadata.get("warpwear", {}) if isinstance(mesh.metadata, dict) else {}
    if "file" in info:
        return f"the {info.get('role', fallback)} mesh '{info['file']}'"
    return f"the {fallback} mesh"


#: File formats read (lower-case suffix -> name). Anything else is refused with what to export instead.
MESH_FORMATS: dict[str, str] = {
    ".stl": "STL",
    ".ply": "PLY",
    ".obj": "OBJ",
    ".off": "OFF",
    ".glb": "glTF binary",
    ".gltf": "glTF",
}
#: CAD and other formats that users bring, with what they are.
_OTHER_FORMATS = {
    **dict.fromkeys((".step", ".stp"), "a CAD solid (STEP)"),
    **dict.fromkeys((".iges", ".igs"), "a CAD solid (IGES)"),
    ".x_t": "a CAD solid (Parasolid)",
    ".sldprt": "a SolidWorks part",
    ".prt": "a CAD part",
    ".3mf": "a 3MF print file",
    ".vtp": "a VTK polydata file",
    ".vtk": "a VTK file",
}


def _check_format(name: str, what: str) -> None:
    """Refuse a file whose suffix is not one of :data:`MESH_FORMATS`, saying what to export instead."""
    suffix = os.path.splitext(name)[1].lower()
    if suffix in MESH_FORMATS:
        return
    known = ", ".join(dict.fromkeys(MESH_FORMATS.values()))
    kind = _OTHER_FORMATS.get(suffix, f"a '{suffix}' file" if suffix else "a file without a suffix")
    raise MeshError(
        f"cannot read {what}: it is {kind}, and warpwear reads triangle meshes ({known}: "
        f"{', '.join(MESH_FORMATS)}). Export the part as a fine binary STL (CAD: File > Export/Save As > "
        "STL, chord tolerance 0.01 mm or finer) and give that file."
    )


def load_mesh(path, frame: MeshFrame | None = _DEFAULT_FRAME, *, role: str = "femur") -> trimesh.Trimesh:
    """Load a femoral-component or inlay mesh into warpwear's frame [mm], clean and orient it.

    Formats: :data:`MESH_FORMATS` (STL, PLY, OBJ, OFF, glTF); a scene is concatenated. ``frame`` is applied,
    then the mesh is cleaned (coincident vertices merged, degenerate and duplicate faces dropped, the
    winding made consistent) and every patch oriented outward (:func:`~warpwear.geometry.mesh_repair.orient`:
    closed bodies to positive volume, open patches by ``role``: a femoral articular surface faces down,
    an inlay surface up). Open surfaces are accepted: the femur needs only its articulating surface, and
    an open inlay takes its thickness from a back surface, a tray or a number (see
    :meth:`warpwear.implant.Implant.from_files`).

    Raises :class:`~warpwear.errors.MeshError` naming the file and the role when the format is not a
    triangle mesh (a STEP file, ...), the file is unreadable or has no faces, has NaN vertices, or when its
    largest extent after ``frame.units`` is outside 10-300 mm (suggesting the likely unit).

    Returns the mesh in warpwear's frame [mm]; ``mesh.metadata["warpwear"]`` records the file, role,
    frame, whether it is closed, and the repairs made (``"repairs"``, sentences for the log).
    """
    frame = _DEFAULT_FRAME if frame is None else frame
    if not isinstance(frame, MeshFrame):
        raise ConfigError(f"frame must be a MeshFrame, not {type(frame).__name__}.")
    name = os.fspath(path)
    what = f"the {role} mesh '{name}'"
    if not os.path.isfile(name):
        raise MeshError(f"cannot read {what}: no such file; check the path.")
    _check_format(name, what)
    mesh = _read(name, what)
    mesh.remove_unreferenced_vertices()  # stray points in OBJ/PLY files must not count towards the size
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{what} has vertices that are NaN or infinite; export it again.")

    mesh.apply_transform(frame.transform())  # reverses the winding itself when the frame mirrors
    # Units first: merging and the degenerate-face test use tolerances relative to the size in mm.
    _check_size(mesh, frame, what, role)
    try:
        repairs = mesh_repair.clean(mesh)
    except MeshError as exc:
        raise MeshError(f"{what}: {exc}") from None
    orient_notes, closed = mesh_repair.orient(mesh, role)
    mesh.metadata["warpwear"] = {
        "file": name,
        "role": role,
        "frame": frame,
        "closed": closed,
        "repairs": repairs + orient_notes,
    }
    for note in repairs + orient_notes:
        log.info("%s: %s", what, note)
    return mesh


def _read(name: str, what: str) -> trimesh.Trimesh:
    """The triangle mesh of a file of one of :data:`MESH_FORMATS`, or a MeshError saying it is not one."""
    suffix = os.path.splitext(name)[1]
    fmt = MESH_FORMATS[suffix.lower()]
    if os.path.getsize(name) == 0:
        raise MeshError(f"{what} has no faces: the file is empty. Export it again as {fmt}.")
    try:
        mesh = trimesh.load(name, force="mesh", process=False)
    except ImportError:  # trimesh guessing a text encoding or a foreign format: the bytes are not a mesh
        mesh = None
    except Exception as exc:  # trimesh raises many types for a malformed file
        raise MeshError(
            f"cannot read {what}: it is not a valid {fmt} file ({type(exc).__name__}: {exc}). Export it "
            f"again as {fmt}."
        ) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshError(
            f"cannot read {what}: it has no faces, so it is not a valid {fmt} triangle mesh (empty, truncated "
            f"or another format under a {suffix} name). Export it again as {fmt}."
        )
    return mesh


def _check_size(mesh: trimesh.Trimesh, frame: MeshFrame, what: str, role: str) -> None:
    """Refuse a part whose largest extent [mm] no knee implant has; name the unit that would fit."""
    extent_mm = float(np.ptp(mesh.vertices, axis=0).max())
    lo, hi = PLAUSIBLE_EXTENT_MM
    if lo <= extent_mm <= hi:
        return
    extent_file = extent_mm / frame.scale_mm
    fits = {u: extent_file * s for u, s in LENGTH_UNITS.items() if lo <= extent_file * s <= hi}
    if fits:
        unit = min(fits, key=lambda u: abs(np.log(fits[u] / _TYPICAL_EXTENT_MM)))
        hint = f'the file is probably in {_UNIT_NAMES[unit]}, set units = "{unit}"'
    else:
        hint = "no length unit makes it plausible: check the file"
    raise MeshError(
        f'{what} is {_num(extent_mm, 4)} mm wide ({_num(extent_file, 4)} in the stated units "{frame.units}"), '
        f"outside the plausible {_num(lo)}-{_num(hi)} mm of a {role}: {hint}."
    )


def articulating_faces(
    inlay: trimesh.Trimesh, *, max_normal_angle_deg: float = 70.0, min_faces: int = 100
) -> np.ndarray:
    """Boolean mask (F,) of the inlay faces that form its articulating (top) surface.

    A face qualifies when its outward normal is within ``max_normal_angle_deg`` [deg] of ``+z`` and it is
    visible from above: a ray from just above its centroid going ``+z`` does not hit the inlay again.
    Raises :class:`~warpwear.errors.MeshError` when fewer than ``min_faces`` faces qualify.
    """
    if not 0.0 < float(max_normal_angle_deg) <= 90.0:
        raise ConfigError(f"max_normal_angle_deg = {max_normal_angle_deg} must be in (0, 90] deg.")
    # Normals from the winding itself, not from normals a file may have stored beside it.
    tri = inlay.triangles
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normals, axis=1)
    nz = np.divide(normals[:, 2], length, out=np.zeros(len(tri)), where=length > 0)
    upward = nz >= np.cos(np.deg2rad(max_normal_angle_deg))
    candidates = np.flatnonzero(upward)
    if len(candidates):
        from .surface import ray_cast

        # start well clear of the face itself (float32 BVH); warp's BVH is fast for 10^6-triangle CAD meshes
        lift = max(1e-4, 1e-6 * float(np.ptp(inlay.vertices, axis=0).max()))
        directions = np.tile([0.0, 0.0, 1.0], (len(candidates), 1))
        distance, _ = ray_cast(inlay, inlay.triangles_center[candidates], directions, start_offset_mm=lift)
        upward[candidates[distance > 0]] = False
    count = int(np.count_nonzero(upward))
    if count < min_faces:
        raise MeshError(
            f"{_label(inlay, 'inlay')} has no upward-facing articulating surface: only {count} faces point "
            f"within {_num(max_normal_angle_deg)} deg of +z and are visible from above (at least {min_faces} "
            "needed): is z the tibial axis? check `axes`."
        )
    return upward


def articulating_submesh(inlay: trimesh.Trimesh, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The masked faces of ``inlay`` as a separate surface, without unused vertices.

    Returns ``(points, triangles, vertex_index)``: points [mm] shape (N, 3) float64, triangles shape (T, 3)
    int64 into ``points``, and ``vertex_index`` shape (N,) int64 into ``inlay.vertices``. The patch count
    (one per plateau, or one overall) is not checked; a surface of zero area raises
    :class:`~warpwear.errors.MeshError`.
    """
    mask = np.asarray(mask)
    if mask.dtype != np.bool_ or mask.shape != (len(inlay.faces),):
        raise MeshError(
            f"the articulating-face mask must be boolean with one entry per inlay face ({len(inlay.faces)}), "
            f"not {mask.dtype} of shape {mask.shape}: pass the result of articulating_faces(inlay)."
        )
    faces = np.asarray(inlay.faces, dtype=np.int64)[mask]
    vertex_index = np.unique(faces).astype(np.int64)
    triangles = np.searchsorted(vertex_index, faces).astype(np.int64).reshape(-1, 3)
    points = np.asarray(inlay.vertices, dtype=np.float64)[vertex_index]
    if len(triangles):
        tri = points[triangles]
        area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    else:
        area = 0.0
    if not area > 0.0:
        raise MeshError(
            f"the articulating surface of {_label(inlay, 'inlay')} has zero area ({len(triangles)} faces "
            "selected): check the mask and that z is the tibial axis (`axes`)."
        )
    return points, triangles, vertex_index


def _vertical_hits(mesh: trimesh.Trimesh, xy: np.ndarray, upward: bool) -> np.ndarray:
    """Height [mm] (n,) where vertical lines through ``xy`` (n, 2) first meet ``mesh``; NaN where they miss.

    ``upward`` casts from below the mesh and returns the lowest hit; otherwise from above, the highest.
    """
    z = np.full(len(xy), np.nan)
    if len(xy) == 0:
        return z
    from .surface import ray_cast

    lo, hi = mesh.bounds[:, 2]
    start = lo - 1.0 if upward else hi + 1.0
    origins = np.column_stack([xy, np.full(len(xy), start)])
    directions = np.tile([0.0, 0.0, 1.0 if upward else -1.0], (len(xy), 1))
    # the first hit of a ray from below is the lowest, from above the highest
    distance, _ = ray_cast(mesh, origins, directions, start_offset_mm=0.0)
    hit = distance >= 0
    z[hit] = start + (distance[hit] if upward else -distance[hit])
    return z


def check_touching(
    femur: trimesh.Trimesh,
    inlay: trimesh.Trimesh,
    *,
    femur_pose: np.ndarray | None = None,
    max_gap_mm: float = 2.0,
    max_penetration_mm: float = 2.0,
) -> dict:
    """Check that the femur, placed at ``femur_pose``, rests on the inlay's articulating surface.

    ``femur_pose`` is the (4, 4) femoral-to-tibial transform (default identity: the femur mesh is already
    placed in the tibial frame). Vertical gaps [mm] are measured along lines through every femur vertex
    and every articulating-surface vertex that lie over both parts: femur surface height minus inlay
    surface height, negative where the femur penetrates.

    Returns ``{"min_gap_mm": float, "max_penetration_mm": float, "contact_points_mm": (n, 3)}``: the smallest
    gap (negative when penetrating), the deepest penetration (0 when none) and the femur surface points
    [mm, tibial frame] within 0.1 mm of the closest approach or penetrating, closest first. Raises
    :class:`~warpwear.errors.MeshError` when no part of the femur is above the articulating surface, when
    the smallest gap exceeds ``max_gap_mm`` or the penetration exceeds ``max_penetration_mm``.
    """
    pose = np.eye(4) if femur_pose is None else np.asarray(femur_pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ConfigError(f"femur_pose must be a finite (4, 4) transform, not shape {pose.shape}.")
    R = pose[:3, :3]
    if not (
        np.allclose(R @ R.T, np.eye(3), atol=1e-6)
        and np.linalg.det(R) > 0
        and np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0])
    ):
        raise ConfigError(
            "femur_pose must be a rigid transform: a rotation (orthonormal, determinant +1) "
            "and a translation [mm], last row (0, 0, 0, 1)."
        )
    femur_name, inlay_name = _label(femur, "femur"), _label(inlay, "inlay")
    placed = femur.copy()
    placed.apply_transform(pose)
    points, triangles, _ = articulating_submesh(inlay, articulating_faces(inlay))
    surface = trimesh.Trimesh(points, triangles, process=False)

    # Femur vertices looking down onto the bearing, and bearing vertices looking up at the femur: a coarse
    # femur can miss the closest approach between its vertices, and a coarse inlay between its own.
    # The closest approach lies where the femur's outward normal points down (against the bearing's
    # normal), so femur vertices facing steeply up can be skipped, as can any outside the bearing's box.
    lo, hi = surface.bounds[:, :2]
    verts = placed.vertices
    verts = verts[
        (placed.vertex_normals[:, 2] < 0.5) & np.all((verts[:, :2] >= lo) & (verts[:, :2] <= hi), axis=1)
    ]
    h = _vertical_hits(surface, verts[:, :2], upward=False)
    z_femur = _vertical_hits(placed, points[:, :2], upward=True)
    over_f, over_i = np.isfinite(h), np.isfinite(z_femur)
    if not (over_f.any() or over_i.any()):
        raise MeshError(
            f"the femur is not above the inlay: no point of {femur_name} lies over the articulating surface "
            f"of {inlay_name} (femur {_span(placed.vertices, 'xy')}; articulating surface "
            f"{_span(points, 'xy')} mm in the tibial frame): check origin/axes of both meshes and femur_pose."
        )
    femur_points = np.concatenate([verts[over_f], np.column_stack([points[over_i, :2], z_femur[over_i]])])
    gaps = np.concatenate([verts[over_f, 2] - h[over_f], z_femur[over_i] - points[over_i, 2]])
    min_gap = float(gaps.min())
    penetration = max(0.0, -min_gap)
    if min_gap > max_gap_mm:
        raise MeshError(
            f"the components do not touch: smallest gap {_num(min_gap)} mm between {femur_name} and the "
            f"articulating surface of {inlay_name} (at most max_gap_mm = {_num(max_gap_mm)} allowed); check "
            f"origin (the femur would have to move down by {_num(min_gap)} mm)."
        )
    if penetration > max_penetration_mm:
        raise MeshError(
            f"the femur penetrates the inlay by {_num(penetration)} mm: {femur_name} reaches below the "
            f"articulating surface of {inlay_name} (at most max_penetration_mm = {_num(max_penetration_mm)} "
            f"allowed); check origin (the femur would have to move up by {_num(penetration)} mm)."
        )
    near = gaps <= max(min_gap, 0.0) + _CONTACT_BAND_MM
    contact = femur_points[near][np.argsort(gaps[near], kind="stable")]  # closest first
    return {"min_gap_mm": min_gap, "max_penetration_mm": penetration, "contact_points_mm": contact}
