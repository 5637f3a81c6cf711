"""An implant ready for the contact model: the femoral component and the inlay's articulating surface.

Two sources: the built-in parametric ultra-congruent implant (:meth:`Implant.builtin`) and a user's part
files (:meth:`Implant.from_files`): STL/PLY/OBJ/OFF meshes with their units and axes declared, each in
its own part frame or in one assembly, closed solids or open articular surfaces, CAD meshes at any
resolution. The femoral and tibial origins are declared or found from the geometry, and the femur is
seated on the inlay at zero flexion (or placed as assembled, or as declared); what was found is in
:attr:`Implant.report` and goes into the resolved configuration (:meth:`Implant.resolved_config`).

Units: mm. Frames: :mod:`warpwear.frame`.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from .errors import ConfigError, MeshError
from .geometry import mesh_repair
from .geometry.design import ImplantParams, femur_mesh, inlay_mesh
from .geometry.mesh_io import (
    MeshFrame,
    articulating_faces,
    articulating_submesh,
    check_touching,
    fine_rotation,
    load_mesh,
)
from .geometry.placement import FlexionAxis, dish_minima, fit_flexion_axis, seat
from .geometry.surface import FemurSurface, InlaySurface

__all__ = ["Implant", "PLACEMENTS"]

log = logging.getLogger("warpwear.implant")

#: Where the femur sits at zero flexion: seated on the inlay, as the files assemble it, or as declared.
PLACEMENTS: tuple[str, ...] = ("seated", "assembled", "declared")


@dataclass(frozen=True, eq=False)
class Implant:
    """Femoral component (femoral frame) and inlay (tibial frame), static geometry [mm]."""

    femur: FemurSurface
    inlay: InlaySurface
    femur_mesh: trimesh.Trimesh
    """Closed femoral mesh, femoral frame."""
    inlay_mesh: trimesh.Trimesh
    """Closed inlay mesh, tibial frame."""
    name: str
    description: str = ""
    params: ImplantParams | None = None
    reference_pose: np.ndarray = field(default_factory=lambda: np.zeros(6))
    """Pose of the femur in the tibial frame at zero flexion (mm, rad): the femur touches the inlay."""
    report: dict = field(default_factory=dict)
    """What :meth:`from_files` found and did: frames, flexion axis, dish minima, repairs, remeshing."""

    @classmethod
    def builtin(
        cls,
        params: ImplantParams = ImplantParams(),
        *,
        inlay_resolution_mm: float = 0.9,
        femur_resolution_mm: float = 0.5,
        knee_side: str = "right",
    ) -> Implant:
        """The built-in ultra-congruent implant (see :mod:`warpwear.geometry.design`) meshed at the
        given resolutions (the paper: 0.9 mm on the inlay's and 0.5 mm on the femur's contact surfaces)."""
        fm = femur_mesh(params, femur_resolution_mm)
        im, art = inlay_mesh(params, inlay_resolution_mm)
        pose = np.zeros(6)
        pose[2] = params.sagittal_radius_distal_mm
        return cls(
            femur=FemurSurface.from_trimesh(fm, name="built-in femoral component"),
            inlay=InlaySurface.from_inlay_mesh(im, art, knee_side=knee_side),
            femur_mesh=fm,
            inlay_mesh=im,
            name="builtin-uc",
            description=(
                "built-in parametric ultra-congruent cruciate-sacrificing implant (not the Innex "
                f"implant of the reference paper), inlay {inlay_resolution_mm} mm, femur "
                f"{femur_resolution_mm} mm"
            ),
            params=params,
            reference_pose=pose,
        )

    @classmethod
    def from_files(
        cls,
        femur_path: str | Path,
        inlay_path: str | Path,
        *,
        femur_frame: MeshFrame = MeshFrame(),
        inlay_frame: MeshFrame = MeshFrame(),
        find_femur_origin: bool = False,
        find_inlay_origin: bool = False,
        placement: str = "assembled",
        seat_offset_mm: tuple[float, float] = (0.0, 0.0),
        femur_position_mm: tuple[float, float, float] | None = None,
        femur_axis: str = "declared",
        inlay_back_path: str | Path | None = None,
        inlay_thickness_mm: float | None = None,
        inlay_resolution_mm: float = 0.9,
        femur_resolution_mm: float = 0.5,
        remesh: str = "auto",
        knee_side: str = "right",
        max_normal_angle_deg: float = 70.0,
        max_gap_mm: float = 2.0,
    ) -> Implant:
        """A user's implant from its part files: the femoral component and the inlay (and optionally the
        inlay's back surface or the tray).

        ``femur_frame`` maps the femur file into the femoral orientation, ``inlay_frame`` the inlay file
        (and ``inlay_back_path``) into the tibial orientation; their ``origin`` is the femoral origin (the
        midpoint of the flexion axis) and the tibial origin in file coordinates, unless
        ``find_femur_origin`` / ``find_inlay_origin`` have them found from the geometry (the fitted flexion
        axis; the midpoint of the two dish minima, at their mean height: :mod:`warpwear.geometry.placement`).
        ``femur_axis = "fitted"`` also turns the femur so that the fitted flexion axis is its y axis.

        ``placement`` says where the femur sits at zero flexion (:attr:`reference_pose`): ``"seated"``
        lowers it along the tibial axis onto the inlay, its condyles' lowest points centred over the dish
        minima (shifted by ``seat_offset_mm``, AP and ML); ``"assembled"`` keeps the two files' relative
        position (one assembly: both frames must share axes, rotation and mirroring) and checks that the
        parts touch within ``max_gap_mm``; ``"declared"`` puts the femoral origin at ``femur_position_mm``
        in the tibial frame.

        The articulating surface of the inlay is remeshed to ``inlay_resolution_mm`` (a uniform grid on the
        smooth surface) when ``remesh = "always"``, or ``"auto"`` and its triangles are slivers or far from
        that size; a femur much finer than ``femur_resolution_mm`` is decimated. The thickness comes from
        the closed inlay itself, ``inlay_back_path`` or ``inlay_thickness_mm``
        (:func:`~warpwear.geometry.surface.measure_thickness`). What was found and repaired is in :attr:`report`
        and the log."""
        _check_choices(placement, femur_axis, remesh)
        report: dict = {"placement": placement, "repairs": {}}
        femur_load, inlay_load = _load_frames((femur_frame, find_femur_origin), (inlay_frame, find_inlay_origin))
        fm, im, back = _load_parts(femur_path, inlay_path, inlay_back_path, femur_load, inlay_load, report)
        fm, femur_frame, axis = _femoral_frame(fm, femur_frame, femur_load, find_femur_origin, femur_axis, report)
        fm = _femur_resolution(fm, femur_resolution_mm, remesh, report)
        points, tris, minima, inlay_frame = _articulating_surface(
            im, back, inlay_path, inlay_frame, inlay_load, find_inlay_origin, max_normal_angle_deg
        )
        points, tris = _inlay_resolution(points, tris, inlay_resolution_mm, remesh, report)
        report["dish_minima_mm"] = minima
        pose = _reference_pose(
            placement,
            fm,
            trimesh.Trimesh(points, tris, process=False),
            axis=axis,
            minima=minima,
            seat_offset_mm=seat_offset_mm,
            femur_position_mm=femur_position_mm,
            frames=(femur_frame, inlay_frame),
            max_gap_mm=max_gap_mm,
            report=report,
        )
        inlay = _inlay_surface(points, tris, im, back, inlay_thickness_mm, knee_side, report)
        _log_report(report, Path(femur_path).name, Path(inlay_path).name)
        return cls(
            femur=FemurSurface.from_trimesh(fm, name=Path(femur_path).name),
            inlay=inlay,
            femur_mesh=fm,
            inlay_mesh=im,
            name=Path(inlay_path).stem,
            description=f"user meshes {Path(femur_path).name} (femur) and {Path(inlay_path).name} (inlay)",
            reference_pose=pose,
            report=report,
        )

    @property
    def outline_xy(self) -> np.ndarray:
        """Boundary loop of the articulating surface projected on the tibial xy plane (M, 2) [mm]."""
        tris = self.inlay.triangles
        edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
        uniq, count = np.unique(edges, axis=0, return_counts=True)
        boundary = uniq[count == 1]
        if len(boundary) == 0:
            return np.zeros((0, 2))
        # order the boundary edges into the longest loop
        nxt: dict[int, list[int]] = {}
        for a, b in boundary:
            nxt.setdefault(int(a), []).append(int(b))
            nxt.setdefault(int(b), []).append(int(a))
        start = int(boundary[0, 0])
        loop, prev, cur = [start], -1, start
        for _ in range(len(boundary)):
            options = [v for v in nxt[cur] if v != prev]
            if not options:
                break
            prev, cur = cur, options[0]
            if cur == start:
                break
            loop.append(cur)
        pts = self.inlay.points[loop][:, :2]
        return np.vstack([pts, pts[:1]])

    def resolved_config(self) -> dict:
        """The ``[implant]`` keys that rebuild this implant without searching again (what was found).

        For a user's implant: the femoral and tibial origins in file coordinates, the femur's fine rotation
        (the fitted axis alignment folded in), ``placement = "declared"`` and the femoral position found;
        empty for the built-in implant.
        """
        r = self.report
        if "femur_frame" not in r:
            return {}
        ff, fi = r["femur_frame"], r["inlay_frame"]
        return {
            "femur_origin": [float(v) for v in ff.origin],
            "inlay_origin": [float(v) for v in fi.origin],
            "femur_rotation_deg": [float(v) for v in ff.rotation_deg],
            "femur_axis": "declared",
            "placement": "declared",
            "femur_position_mm": [float(v) for v in r["femur_position_mm"]],
        }


def _euler_xyz_deg(R: np.ndarray) -> tuple[float, float, float]:
    """Angles [deg] about fixed x, y, z with ``R = Rz @ Ry @ Rx`` (the convention of ``fine_rotation``)."""
    ry = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    rx = np.arctan2(R[2, 1], R[2, 2])
    rz = np.arctan2(R[1, 0], R[0, 0])
    return tuple(float(v) for v in np.degrees([rx, ry, rz]))


def _femoral_frame(
    fm: trimesh.Trimesh, frame: MeshFrame, loaded: MeshFrame, find_origin: bool, femur_axis: str, report: dict
) -> tuple[trimesh.Trimesh, MeshFrame, FlexionAxis]:
    """Put the loaded femur into its femoral frame: origin on the fitted (or declared) flexion-axis
    midpoint, optionally turned onto the fitted axis. Returns the mesh, the resolved frame and the axis
    fitted in the final frame."""
    what = f"the femur mesh '{fm.metadata['warpwear']['file']}'"
    axis = fit_flexion_axis(fm.vertices, what=what)
    report["flexion_axis_as_loaded"] = axis
    # The frontal circles' centres lie above the axis: on a tilted femur their ML midpoint is off by the
    # tilt times that height. Refit on the femur turned onto the fitted axis and turn the midpoint back.
    turn = axis.alignment()
    origin = turn.T @ fit_flexion_axis(fm.vertices @ turn.T, what=what).midpoint_mm if find_origin else np.zeros(3)
    A = turn if femur_axis == "fitted" else np.eye(3)
    T = np.eye(4)
    T[:3, :3] = A
    T[:3, 3] = -A @ origin
    fm.apply_transform(T)
    resolved = frame
    if find_origin:
        resolved = dataclasses.replace(
            resolved, origin=tuple((np.linalg.inv(loaded.transform()) @ np.append(origin, 1.0))[:3])
        )
    if femur_axis == "fitted":
        M = np.diag([1.0, -1.0, 1.0]) if frame.mirror else np.eye(3)
        resolved = dataclasses.replace(
            resolved, rotation_deg=_euler_xyz_deg(M @ A @ M @ fine_rotation(frame.rotation_deg))
        )
    axis = fit_flexion_axis(fm.vertices, what=what)
    tilt = axis.tilt_deg
    if max(map(abs, tilt)) > 2.0:
        log.warning(
            "%s: its fitted flexion axis is tilted %.1f deg (about x) and %.1f deg (about z) from the femoral y "
            'axis: check femur_axes / femur_rotation_deg, or set femur_axis = "fitted"',
            what,
            *tilt,
        )
    return fm, resolved, axis


def _femur_resolution(fm: trimesh.Trimesh, resolution_mm: float, remesh: str, report: dict) -> trimesh.Trimesh:
    """The femur decimated to ``resolution_mm`` when it is much finer (or ``remesh = "always"``)."""
    q = mesh_repair.edge_quality(np.asarray(fm.vertices), np.asarray(fm.faces))
    report["femur_mesh_quality"] = q
    if remesh == "never" or (remesh == "auto" and q["median_edge_mm"] >= 0.5 * resolution_mm):
        return fm
    out = mesh_repair.decimate(fm, resolution_mm)
    if len(out.faces) < len(fm.faces):
        report["femur_decimated"] = f"{len(fm.faces)} -> {len(out.faces)} triangles"
    return out


def _inlay_resolution(
    points: np.ndarray, tris: np.ndarray, resolution_mm: float, remesh: str, report: dict
) -> tuple[np.ndarray, np.ndarray]:
    """The articulating surface, remeshed as a uniform grid of ``resolution_mm`` when it needs it."""
    q = mesh_repair.edge_quality(points, tris)
    report["inlay_mesh_quality"] = q
    reason = mesh_repair.needs_resampling(q, resolution_mm)
    if remesh == "never" or (remesh == "auto" and reason is None):
        return points, tris
    surface = trimesh.Trimesh(points, tris, process=False)
    new_points, new_tris = mesh_repair.resample_height_field(surface, resolution_mm)
    report["inlay_remeshed"] = (
        f"{len(points)} -> {len(new_points)} nodes at {resolution_mm:g} mm ({reason or 'remesh = always'})"
    )
    return new_points, new_tris


def _assembled_position(femur_frame: MeshFrame, inlay_frame: MeshFrame) -> np.ndarray:
    """The femoral origin in the tibial frame [mm] when both files are in one assembly."""
    same = (
        tuple(femur_frame.axes) == tuple(inlay_frame.axes)
        and femur_frame.mirror == inlay_frame.mirror
        and np.allclose(femur_frame.rotation_deg, inlay_frame.rotation_deg)
    )
    if not same:
        raise MeshError(
            'placement = "assembled": the femur and inlay frames must use the same axes, rotation and '
            f"mirroring (one assembly); got femur axes {femur_frame.axes} and inlay axes {inlay_frame.axes}. "
            'For part files in their own frames use placement = "seated".'
        )
    origin = np.asarray(femur_frame.origin, float) * femur_frame.scale_mm / inlay_frame.scale_mm
    return (inlay_frame.transform() @ np.append(origin, 1.0))[:3]


def _log_report(report: dict, femur_name: str, inlay_name: str) -> None:
    """One log line per finding, so that a wrong axis or frame is seen at once."""
    axis = report["flexion_axis"]
    x, y, z = report["femur_position_mm"]
    log.info(
        "%s on %s: %s at zero flexion, femoral origin at [%.3f, %.3f, %.3f] mm in the tibial frame; femoral "
        "origin (file coordinates) %s, tibial origin (file coordinates) %s",
        femur_name,
        inlay_name,
        report["placement"],
        x,
        y,
        z,
        np.round(report["femur_frame"].origin, 4).tolist(),
        np.round(report["inlay_frame"].origin, 4).tolist(),
    )
    log.info(
        "flexion axis: distal sagittal radii %s mm, frontal radii %s mm, fit residual %.3g mm, tilt %.2f / %.2f "
        "deg (about x / z); dish minima %s mm",
        np.round(axis.sagittal_radii_mm, 2).tolist(),
        np.round(axis.frontal_radii_mm, 2).tolist(),
        axis.residual_mm,
        *axis.tilt_deg,
        np.round(report["dish_minima_mm"], 3).tolist(),
    )
    for key in ("femur_decimated", "inlay_remeshed"):
        if key in report:
            log.info("%s: %s", key.replace("_", " "), report[key])


def _check_choices(placement: str, femur_axis: str, remesh: str) -> None:
    """The string options of :meth:`Implant.from_files`."""
    if placement not in PLACEMENTS:
        raise ConfigError(f'placement = "{placement}": use one of {", ".join(PLACEMENTS)}')
    if femur_axis not in ("declared", "fitted"):
        raise ConfigError(f'femur_axis = "{femur_axis}": use "declared" or "fitted"')
    if remesh not in ("auto", "always", "never"):
        raise ConfigError(f'remesh = "{remesh}": use "auto", "always" or "never"')


def _femur_position(
    placement: str,
    femur: trimesh.Trimesh,
    surface: trimesh.Trimesh,
    *,
    lowest_points_mm: np.ndarray,
    minima: np.ndarray,
    seat_offset_mm: tuple[float, float],
    femur_position_mm,
    frames: tuple,
    max_gap_mm: float,
) -> np.ndarray:
    """The femoral origin at zero flexion in the tibial frame [mm] for ``placement`` (seated on the dish
    minima, declared, or as assembled in the files); a declared or assembled femur must touch the inlay."""
    if placement == "seated":
        return seat(femur, surface, lowest_points_mm, minima, offset_mm=seat_offset_mm)
    if placement == "declared":
        if femur_position_mm is None:
            raise ConfigError('placement = "declared" needs femur_position_mm = [x, y, z] (tibial frame, mm)')
        position = np.asarray(femur_position_mm, dtype=np.float64)
    else:
        position = _assembled_position(*frames)
    T = np.eye(4)
    T[:3, 3] = position
    gap_limit = max_gap_mm if placement == "assembled" else max(max_gap_mm, 5.0)
    check_touching(femur, surface, femur_pose=T, max_gap_mm=gap_limit)
    return position


def _load_frames(*declared: tuple[MeshFrame, bool]) -> list[MeshFrame]:
    """The frames the part files are loaded in, one per (declared frame, origin to be found): the declared
    frame, its origin at zero where the origin is to be found from the geometry."""
    return [frame if not find else dataclasses.replace(frame, origin=(0.0,) * 3) for frame, find in declared]


def _reference_pose(
    placement: str, femur, surface, *, axis: FlexionAxis, frames: tuple, report: dict, **kw
) -> np.ndarray:
    """The femur's pose at zero flexion in the tibial frame (mm, rad; :attr:`Implant.reference_pose`)
    from :func:`_femur_position` (``kw``: its other keywords), with the frames, position and flexion axis
    recorded in ``report``."""
    pose = np.zeros(6)
    pose[:3] = _femur_position(
        placement, femur, surface, lowest_points_mm=axis.lowest_points_mm, frames=frames, **kw
    )
    femur_frame, inlay_frame = frames
    report.update(femur_frame=femur_frame, inlay_frame=inlay_frame, femur_position_mm=pose[:3].copy())
    report["flexion_axis"] = axis
    return pose


def _load_parts(
    femur_path, inlay_path, inlay_back_path, femur_load: MeshFrame, inlay_load: MeshFrame, report: dict
):
    """The femur, inlay and (if given) inlay back meshes read in the frames they are loaded in, with
    what was repaired in each recorded in ``report["repairs"]``."""
    fm = load_mesh(femur_path, femur_load, role="femur")
    im = load_mesh(inlay_path, inlay_load, role="inlay")
    back = load_mesh(inlay_back_path, inlay_load, role="inlay back") if inlay_back_path is not None else None
    for mesh in (fm, im, back):
        if mesh is not None:
            info = mesh.metadata["warpwear"]
            report["repairs"][info["role"]] = info["repairs"]
    return fm, im, back


def _articulating_surface(
    im: trimesh.Trimesh,
    back: trimesh.Trimesh | None,
    inlay_path,
    inlay_frame: MeshFrame,
    inlay_load: MeshFrame,
    find_origin: bool,
    max_normal_angle_deg: float,
):
    """(points, triangles, dish minima, inlay frame) of the inlay's articulating surface [mm]; with
    ``find_origin`` the tibial origin is the midpoint of the dish minima: the meshes (``im``, ``back``)
    are moved onto it in place and the frame's origin is that point in file coordinates."""
    points, tris, _ = articulating_submesh(im, articulating_faces(im, max_normal_angle_deg=max_normal_angle_deg))
    minima = dish_minima(points, tris, what=f"the articulating surface of '{Path(inlay_path).name}'")
    if not find_origin:
        return points, tris, minima, inlay_frame
    shift = minima.mean(axis=0)
    inlay_frame = dataclasses.replace(
        inlay_frame, origin=tuple(np.linalg.inv(inlay_load.transform()) @ np.append(shift, 1.0))[:3]
    )
    for mesh in (im, back):
        if mesh is not None:
            mesh.apply_translation(-shift)
    return points - shift, tris, minima - shift, inlay_frame


def _inlay_surface(
    points, tris, im, back, thickness_mm: float | None, knee_side: str, report: dict
) -> InlaySurface:
    """The inlay's surface with its thickness against the back mesh, the closed inlay or ``thickness_mm``
    (:func:`~warpwear.geometry.surface.measure_thickness`); the rim nodes filled are counted in ``report``."""
    inlay = InlaySurface.from_surface(
        points,
        tris,
        back=back if back is not None else (im if thickness_mm is None else None),
        thickness_mm=thickness_mm,
        back_offset_mm=0.5 if back is not None else 1e-4,
        knee_side=knee_side,
    )
    report["rim_nodes_filled"] = int(np.count_nonzero(~inlay.thickness_measured))
    return inlay
