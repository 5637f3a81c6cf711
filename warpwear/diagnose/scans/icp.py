"""Rigid registration of point sets: point-to-plane ICP (:func:`icp`), the principal-axes candidates that
start it from any pose, and the dense reference surfaces it pairs with.

Units: mm at the interface; rotations in radians inside (rotation vectors), degrees in
:func:`rotation_angle_deg`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .io import ScanAlignmentError, query_workers

__all__ = ["DOF_NAMES", "ICPInfo", "icp", "rotation_angle_deg"]

#: Pairings remembered to detect a cycle of the ICP iteration (see :func:`icp`).
CYCLE_MEMORY = 8
#: A pairing cycle is converged when its largest step is below this fraction of the trimmed RMS [-]
#: (lead: a twentieth of the scatter; on scanner noise of 0.02 mm a cycle of 1 um).
CYCLE_RMS_FRACTION = 0.05

#: The rigid degrees of freedom, in the order of ICP's ``dofs`` mask: rotations about x, y, z, translations.
DOF_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector [rad] (Rodrigues)."""
    theta = float(np.linalg.norm(rotvec))
    if theta < 1e-300:
        return np.eye(3)
    k = rotvec / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix [deg] (0 for the identity); e.g. of ``R_found @ R_true.T``."""
    c = (np.trace(np.asarray(rotation, dtype=np.float64)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _dof_mask(dofs: Sequence[bool] | Sequence[str] | None) -> np.ndarray:
    if dofs is None:
        return np.ones(6, dtype=bool)
    dofs = list(dofs)
    if all(isinstance(d, str) for d in dofs):
        unknown = [d for d in dofs if d not in DOF_NAMES]
        if unknown:
            raise ValueError(f"unknown dofs {unknown}; use names among {', '.join(DOF_NAMES)}")
        return np.array([n in dofs for n in DOF_NAMES])
    mask = np.asarray(dofs, dtype=bool)
    if mask.shape != (6,):
        raise ValueError(f"dofs must be 6 booleans (rx, ry, rz, tx, ty, tz) or names, got {dofs!r}")
    return mask


def _init_transform(init) -> tuple[np.ndarray, np.ndarray]:
    if init is None:
        return np.eye(3), np.zeros(3)
    if isinstance(init, np.ndarray) and init.shape == (4, 4):
        return init[:3, :3].astype(np.float64).copy(), init[:3, 3].astype(np.float64).copy()
    R, t = init
    return np.asarray(R, dtype=np.float64).copy(), np.asarray(t, dtype=np.float64).copy()


def _icp_inputs(moving_points, fixed_points, fixed_normals, trim: float):
    """The point sets of :func:`icp` as float arrays, their shapes and the trimmed fraction checked."""
    mov = np.asarray(moving_points, dtype=np.float64)
    fix = np.asarray(fixed_points, dtype=np.float64)
    nrm = np.asarray(fixed_normals, dtype=np.float64)
    if mov.ndim != 2 or mov.shape[1] != 3 or fix.ndim != 2 or fix.shape[1] != 3 or nrm.shape != fix.shape:
        raise ValueError(
            f"icp needs (P, 3) moving, (Q, 3) fixed points and normals; got {mov.shape}, {fix.shape}, {nrm.shape}"
        )
    if not 0.0 < trim <= 1.0:
        raise ValueError(f"trim = {trim} must lie in (0, 1]")
    return mov, fix, nrm


@dataclass(frozen=True)
class ICPInfo:
    """How an ICP run ended."""

    iterations: int
    rms_mm: float
    """RMS of the point-to-plane residuals of the kept (trimmed) pairs at the final pose [mm]."""
    converged: bool
    step_mm: float
    """Largest displacement of a moving point by the last update [mm]."""
    pairs: int
    """Number of pairs kept after trimming."""
    cycle: int = 0
    """Period of the pairing cycle the iteration ended in (0: it converged by its step; see :func:`icp`)."""


def point_to_plane(x: np.ndarray, fix: np.ndarray, nrm: np.ndarray, tree: cKDTree):
    """The nearest fixed point of each point ``x`` (its index into ``fix``, ``tree`` the tree of ``fix``) and
    the point-to-plane residual there, ``n . (x - q)`` [mm]: ``(idx, r)``."""
    _, idx = tree.query(x, workers=query_workers())
    return idx, np.einsum("ij,ij->i", x - fix[idx], nrm[idx])


def _pairs(tree, fix, nrm, x, keep: int, reject_sigmas):
    """One ICP pairing: the nearest fixed point of each moving point ``x``, the normals there, the
    point-to-plane residuals [mm] and the pairs kept (sorted: the ``keep`` smallest, or the robust inliers
    with ``reject_sigmas``)."""
    idx, r = point_to_plane(x, fix, nrm, tree)
    n = nrm[idx]
    if reject_sigmas is not None:
        return idx, n, r, robust_inliers(r, reject_sigmas)
    return idx, n, r, np.sort(np.argpartition(np.abs(r), keep - 1)[:keep] if keep < len(r) else np.arange(len(r)))


def icp(
    moving_points: np.ndarray,
    fixed_points: np.ndarray,
    fixed_normals: np.ndarray,
    *,
    init=None,
    max_iterations: int = 60,
    tol: float = 1e-7,
    dofs: Sequence[bool] | Sequence[str] | None = None,
    trim: float = 0.9,
    center: np.ndarray | None = None,
    raise_on_failure: bool = True,
    fixed_tree: cKDTree | None = None,
    reject_sigmas: float | None = None,
) -> tuple[np.ndarray, np.ndarray, ICPInfo]:
    """Point-to-plane ICP: the rigid ``x -> R x + t`` [mm] that maps ``moving_points`` onto the fixed surface.

    Each iteration pairs every moving point with its nearest fixed point (``cKDTree``), keeps the
    ``trim`` fraction of pairs with the smallest point-to-plane residual ``n . (x - q)`` (trimmed ICP: a
    worn region or a part that one scan lacks drops out), and solves the small-angle linearisation
    ``r + ((x - c) x n) . w + n . d = 0`` in least squares for the rotation vector ``w`` [rad] about the
    centre ``c`` (default: the centroid of the fixed points) and the translation ``d`` [mm]; the update
    is applied as an exact rotation. It stops when no moving point moves by more than ``tol`` [mm].

    The pairing is discrete, so near the solution the iteration can fall into a cycle: the trimmed set
    (or a nearest neighbour) flips between two or more states and the pose with it, by a step that never
    drops below ``tol``. When a pairing repeats one of the last :data:`CYCLE_MEMORY` iterations, the
    iteration is periodic from there; it is converged if the cycle's largest step is below ``max(tol,
    CYCLE_RMS_FRACTION * rms)`` (a wobble far below the residual scatter), and the cycle's pose of lowest
    trimmed RMS is returned (``ICPInfo.cycle`` its period). A wider cycle is a failure.

    ``dofs`` (6 booleans in the order of :data:`DOF_NAMES`, or names like ``("rx", "ry", "tz")``)
    selects the degrees of freedom solved; the others are held exactly (their columns are left out of
    the least squares; no Tikhonov term is used). With every DOF free on a surface that fixes only some
    (a plane), the pseudo-inverse gives the minimum-norm step, which also leaves the unfixed ones alone.
    ``init`` is ``(R, t)`` or a 4x4 matrix. ``reject_sigmas`` (with ``trim`` 1) keeps, instead of a fixed
    fraction, the pairs within that many robust standard deviations of the median residual
    (:func:`robust_inliers`): under scanner noise alone nearly every pair (the least-squares fit, an
    efficient one), without the spikes of a scan artefact. Returns ``(R, t, ICPInfo)``; raises
    :class:`ScanAlignmentError` if it does not converge in ``max_iterations`` (unless ``raise_on_failure``
    is false).
    """
    mov, fix, nrm = _icp_inputs(moving_points, fixed_points, fixed_normals, trim)
    if reject_sigmas is not None and (trim < 1.0 or not reject_sigmas > 0):
        raise ValueError(f"icp: reject_sigmas = {reject_sigmas} needs trim = 1 (got {trim}) and a positive value")
    mask = _dof_mask(dofs)
    free = np.flatnonzero(mask)
    if len(mov) < 2 * len(free) or len(fix) < 3:
        raise ScanAlignmentError(f"icp: {len(mov)} moving and {len(fix)} fixed points are too few to align")
    tree = fixed_tree if fixed_tree is not None else cKDTree(fix)
    R, t = _init_transform(init)
    c = fix.mean(axis=0) if center is None else np.asarray(center, dtype=np.float64)
    keep = int(max(len(free) + 1, round(trim * len(mov))))
    converged, step, iterations, period = False, math.inf, 0, 0
    seen: list[tuple[bytes, np.ndarray, np.ndarray, float, float]] = []  # pairing, pose, rms, step
    for _ in range(max_iterations):
        iterations += 1
        x = mov @ R.T + t
        idx, n, r, sel = _pairs(tree, fix, nrm, x, keep, reject_sigmas)
        keep = len(sel) if reject_sigmas is not None else keep
        pairing = sel.tobytes() + idx[sel].tobytes()
        rms_now = float(np.sqrt(np.mean(r[sel] ** 2)))
        cyc = _cycle(seen, pairing, max(tol, CYCLE_RMS_FRACTION * rms_now))
        if cyc:
            best = min(cyc, key=lambda p: p[3])
            R, t, step, period, converged = best[1], best[2], max(p[4] for p in cyc), len(cyc), True
            break
        Rinc, shift, step = _point_to_plane_step(x[sel] - c, n[sel], r[sel], free)
        seen = [*seen[-(CYCLE_MEMORY - 1) :], (pairing, R, t, rms_now, step)]
        R, t = Rinc @ R, Rinc @ (t - c) + c + shift
        if step < tol:
            converged = True
            break
    info = ICPInfo(iterations, _trimmed_rms(mov @ R.T + t, fix, nrm, tree, keep), converged, step, keep, period)
    if not converged and raise_on_failure:
        raise ScanAlignmentError(
            f"ICP did not converge in {max_iterations} iterations (last step {step:.3g} mm, tolerance {tol:g} mm, "
            f"RMS {info.rms_mm:.3g} mm); check that the scans overlap and are in mm, or raise max_iterations"
        )
    return R, t, info


def robust_inliers(r: np.ndarray, sigmas: float) -> np.ndarray:
    """Indices of the residuals ``r`` within ``sigmas`` robust standard deviations (1.4826 times the median
    absolute deviation, at least 1e-9 mm) of their median."""
    med = np.median(r)
    spread = max(1.4826 * float(np.median(np.abs(r - med))), 1e-9)
    return np.flatnonzero(np.abs(r - med) <= sigmas * spread)


def _trimmed_rms(x: np.ndarray, fix: np.ndarray, nrm: np.ndarray, tree: cKDTree, keep: int) -> float:
    """RMS of the ``keep`` smallest point-to-plane distances of the points ``x`` to the fixed surface [mm]."""
    r = np.abs(point_to_plane(x, fix, nrm, tree)[1])
    kept = np.partition(r, keep - 1)[:keep] if keep < len(r) else r
    return float(np.sqrt(np.mean(kept**2)))


def _point_to_plane_step(xs: np.ndarray, ns: np.ndarray, r: np.ndarray, free: np.ndarray):
    """One linearised point-to-plane step for pairs at ``xs`` [mm] (about the centre) with fixed normals
    ``ns`` and residuals ``r`` [mm]: the rotation matrix, the translation [mm] and the largest displacement
    of a paired point it causes [mm]."""
    A = np.hstack([np.cross(xs, ns), ns])[:, free]
    # the least-squares step from the 6 x 6 normal equations (their pseudo-inverse: the same minimum-norm
    # step as lstsq of A, a hundred times cheaper on tens of thousands of pairs)
    sol = np.linalg.pinv(A.T @ A, rcond=1e-12, hermitian=True) @ (A.T @ -r)
    xi = np.zeros(6)
    xi[free] = sol
    reach = float(np.max(np.linalg.norm(xs, axis=1)))
    return _rotation(xi[:3]), xi[3:], float(np.linalg.norm(xi[3:]) + np.linalg.norm(xi[:3]) * reach)


def _cycle(seen: list, pairing: bytes, wobble_tol_mm: float) -> list:
    """The states of a converged pairing cycle (see :func:`icp`), or an empty list: ``pairing`` repeats
    one of ``seen`` (pairing, R, t, rms, step) at least two iterations back and every step since is below
    ``wobble_tol_mm`` [mm]. The last iteration's pairing again is a Gauss-Newton step on the same pairs,
    not a cycle."""
    for k in range(len(seen) - 2, -1, -1):
        if seen[k][0] == pairing:
            cyc = seen[k:]
            return cyc if max(p[4] for p in cyc) < wobble_tol_mm else []
    return []


def _dense(points, normals, faces, spacing_mm: float, seed: int = 0):
    """Vertices plus area-uniform samples of the faces (with face normals), so that a point-to-plane pair
    exists near every moving point even on long triangles (the side walls of a model mesh)."""
    if faces is None:
        return points, normals
    tri = points[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    ok = area > 0
    face_n = np.zeros_like(cross)
    face_n[ok] = cross[ok] / (2.0 * area[ok, None])
    # orient face normals like the (outward) vertex normals of their corners
    flip = np.einsum("ij,ij->i", face_n, normals[faces].sum(axis=1)) < 0
    face_n[flip] *= -1.0
    rng = np.random.default_rng(seed)
    counts = np.floor(area / spacing_mm**2 + rng.random(len(area))).astype(np.int64)
    counts[~ok] = 0
    if counts.sum() == 0:
        return points, normals
    f = np.repeat(np.arange(len(faces)), counts)
    u, v = rng.random(len(f)), rng.random(len(f))
    outside = u + v > 1.0
    u[outside], v[outside] = 1.0 - u[outside], 1.0 - v[outside]
    p = tri[f, 0] + u[:, None] * (tri[f, 1] - tri[f, 0]) + v[:, None] * (tri[f, 2] - tri[f, 0])
    return np.vstack([points, p]), np.vstack([normals, face_n[f]])


def _moments(points, faces):
    """Centroid [mm] and principal axes (columns, largest spread first) of a surface or point cloud.

    For a mesh the moments are area-weighted over the triangles (exact: the integral of x x^T over a
    triangle is A/12 (sum of v v^T over its corners + s s^T, s the sum of the corners)), so they do not
    depend on how the scanner distributed its vertices.
    """
    if faces is None:
        c = points.mean(axis=0)
        d = points - c
        cov = d.T @ d / len(points)
    else:
        tri = points[faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        total = area.sum()
        c = (area[:, None] * tri.mean(axis=1)).sum(axis=0) / total
        d = tri - c
        s = d.sum(axis=1)
        second = np.einsum("f,fki,fkj->ij", area, d, d) + np.einsum("f,fi,fj->ij", area, s, s)
        cov = second / (12.0 * total)
    vals, vecs = np.linalg.eigh(cov)
    return c, vecs[:, ::-1], vals[::-1]


def _axis_candidates(moving_axes, fixed_axes, moving_values, fixed_values):
    """Rotations taking the moving principal axes onto the fixed ones: the proper sign flips (4), and all
    proper signed permutations (24) when two principal spreads are within 10 % (axes not well defined)."""
    values = np.concatenate([moving_values, fixed_values])
    close = False
    for v in (moving_values, fixed_values):
        close |= bool(np.any(np.abs(np.diff(v)) <= 0.1 * np.abs(v[:-1])))
    perms = [(0, 1, 2)]
    if close or not np.all(values > 0):
        import itertools

        perms = list(itertools.permutations(range(3)))
    out = []
    for perm in perms:
        P = np.eye(3)[:, list(perm)]
        for sx in (1.0, -1.0):
            for sy in (1.0, -1.0):
                for sz in (1.0, -1.0):
                    R = fixed_axes @ np.diag([sx, sy, sz]) @ P.T @ moving_axes.T
                    if np.linalg.det(R) > 0:
                        out.append(R)
    return out


def _subsample(points: np.ndarray, max_points: int) -> np.ndarray:
    if len(points) <= max_points:
        return points
    return points[:: int(math.ceil(len(points) / max_points))]


def _best_candidate(mov, fix_p, fix_n, tree, candidates, trim, iterations: int = 25, max_points: int = 4000):
    """Refine each candidate (R, t) by a short ICP of at most ``max_points`` moving points; return the best
    and the trimmed RMS [mm] each reached."""
    best, best_rms, rms = None, math.inf, []
    mov = _subsample(mov, max_points)
    for R0, t0 in candidates:
        R, t, info = icp(
            mov,
            fix_p,
            fix_n,
            init=(R0, t0),
            max_iterations=iterations,
            tol=1e-5,
            trim=trim,
            raise_on_failure=False,
            fixed_tree=tree,
        )
        rms.append(info.rms_mm)
        if info.rms_mm < best_rms:
            best, best_rms = (R, t), info.rms_mm
    return best, tuple(rms)
