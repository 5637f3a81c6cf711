"""ParaView output of surface fields (contact pressure, wear depth, cross-shear) through meshio.

A surface is a triangle mesh: ``points`` (N, 3) [mm] in the tibial frame and ``triangles`` (T, 3)
0-based vertex indices. Fields are point data (N,) or (N, k) and cell data (T,) or (T, k), written as
float64 in a binary VTU file. Names should say their units (``pressure_MPa``, ``wear_depth_mm``).
A time series is a set of VTU files plus a ParaView collection (``.pvd``) that lists them with their
times, so that ParaView opens it as one dataset with a time slider.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .files import atomic_path, atomic_write_text

__all__ = ["write_surface_vtu", "write_vtu_series"]


def _points(points, what: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{what} must have shape (N, 3) [mm], got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{what} contain NaN or inf; ParaView cannot place such vertices")
    return p


def _triangles(triangles, n_points: int) -> np.ndarray:
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles must have shape (T, 3), got {t.shape}")
    if t.size and not np.issubdtype(t.dtype, np.integer):
        if not np.array_equal(t, np.round(t)):
            raise ValueError("triangles must hold integer vertex indices")
    t = t.astype(np.int64)
    if t.size and (t.min() < 0 or t.max() >= n_points):
        raise ValueError(
            f"triangles index vertices {t.min()}..{t.max()} but there are {n_points} points (indices are 0-based)"
        )
    return t


def _fields(data: Mapping | None, n: int, kind: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name, values in (data or {}).items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"{kind} names must be non-empty strings, got {name!r}")
        a = np.asarray(values, dtype=np.float64)
        if a.ndim not in (1, 2) or a.shape[0] != n:
            count = "points" if kind == "point data" else "triangles"
            raise ValueError(f"{kind} {name!r} has shape {a.shape}; expected ({n},) or ({n}, k) for {n} {count}")
        out[name] = np.ascontiguousarray(a)
    return out


def write_surface_vtu(
    path: str | os.PathLike,
    points,
    triangles,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write a triangle surface with its fields as a binary VTU file for ParaView; return ``path``.

    Parameters
    ----------
    path:
        Destination, normally ending in ``.vtu``. Written atomically (temporary name, then
        :func:`os.replace`), so ParaView never reads half a file.
    points:
        Vertex coordinates [mm], shape (N, 3).
    triangles:
        0-based vertex indices, shape (T, 3).
    point_data:
        ``{name: values}`` with values of shape (N,) (scalars) or (N, k) (e.g. (N, 3) vectors such as
        a sliding velocity [mm/s]). Stored as float64.
    cell_data:
        ``{name: values}`` per triangle, shape (T,) or (T, k). Stored as float64.
    """
    import meshio

    p = _points(points)
    t = _triangles(triangles, len(p))
    pd = _fields(point_data, len(p), "point data")
    cd = _fields(cell_data, len(t), "cell data")
    mesh = meshio.Mesh(p, [("triangle", t)], point_data=pd, cell_data={k: [v] for k, v in cd.items()})
    path = Path(path)
    with atomic_path(path) as tmp:
        meshio.write(tmp, mesh, file_format="vtu")
    return path


def _pvd_text(files: Sequence[str], times: Sequence[float]) -> str:
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    for name, t in zip(files, times, strict=True):
        lines.append(f'    <DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(name)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)


def write_vtu_series(
    folder: str | os.PathLike,
    basename: str,
    points,
    triangles,
    steps: Sequence[Mapping[str, np.ndarray]],
    times: Sequence[float],
    *,
    points_per_step: Sequence[np.ndarray] | None = None,
) -> Path:
    """Write a time series of one surface for ParaView; return the path of the ``.pvd`` collection.

    Writes ``basename_0000.vtu``, ``basename_0001.vtu``, ... (more digits beyond 10 000 steps) into
    ``folder`` with the point data of each entry of ``steps`` (see :func:`write_surface_vtu`), and
    then ``basename.pvd``, a ``<VTKFile type="Collection">`` whose ``<DataSet timestep=.. file=..>``
    entries list each file with its entry of ``times`` (e.g. time [s] or millions of cycles). The
    collection is written last, so it only ever refers to complete files. ``times`` must be finite
    and strictly increasing (ParaView orders and picks steps by them).

    ``points_per_step`` (one (N, 3) array [mm] per step) lets the surface move between steps, e.g. to
    show the worn surface; the connectivity stays that of ``triangles``. Without it every step uses
    ``points``.

    Files of an earlier, longer series of the same basename are not deleted; write a series into a
    fresh folder (see :func:`warpwear.io.result_folder`) to avoid leftovers.
    """
    if not isinstance(basename, str) or not basename or re.search(r"[\\/]", basename):
        raise ValueError(f"basename must be a plain file stem without folders, got {basename!r}")
    steps = list(steps)
    if not steps:
        raise ValueError("write_vtu_series needs at least one step")
    t = np.asarray(times, dtype=np.float64)
    if t.shape != (len(steps),):
        raise ValueError(f"times has shape {t.shape} but there are {len(steps)} steps; give one time per step")
    if not np.all(np.isfinite(t)):
        raise ValueError("times contain NaN or inf")
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(
            f"times must be strictly increasing for ParaView, but step {i + 1} has time {t[i + 1]!r} "
            f"after {t[i]!r}"
        )
    base_points = _points(points)
    if points_per_step is None:
        step_points = [base_points] * len(steps)
    else:
        step_points = list(points_per_step)
        if len(step_points) != len(steps):
            raise ValueError(f"points_per_step has {len(step_points)} entries but there are {len(steps)} steps")
        step_points = [_points(p, f"points_per_step[{i}]") for i, p in enumerate(step_points)]
        for i, p in enumerate(step_points):
            if p.shape != base_points.shape:
                raise ValueError(
                    f"points_per_step[{i}] has shape {p.shape} but points has {base_points.shape}; "
                    "a moving surface keeps its vertices and triangles"
                )
    tri = _triangles(triangles, len(base_points))

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    width = max(4, len(str(len(steps) - 1)))
    names = [f"{basename}_{i:0{width}d}.vtu" for i in range(len(steps))]
    for name, p, data in zip(names, step_points, steps, strict=True):
        write_surface_vtu(folder / name, p, tri, data)
    pvd = folder / f"{basename}.pvd"
    atomic_write_text(pvd, _pvd_text(names, t.tolist()))
    return pvd
