"""Checkpoints of a wear run: written whole after every wear step, read back only if intact and ours.

A checkpoint (``.npz``, NumPy arrays only, read with ``allow_pickle=False``) holds the whole
:class:`~warpwear.wear.state.WearState`, the fingerprint of the configuration, a digest of the
inputs that the configuration names by path only (the meshes' nodes and the boundary conditions, so
that a mesh or waveform file edited in place is found), a format version, and a SHA-256 digest of all
of it. :func:`load_checkpoint` refuses, with :class:`~warpwear.errors.CheckpointError` and what to do:
a path that is not a regular file (a symlink), a damaged or truncated file (zip CRC), an edited one
(digest), one of another configuration or of other inputs, and one whose arrays do not fit the mesh.

Units: cycles, mm, mm and rad (poses).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..errors import CheckpointError

__all__ = ["FORMAT_VERSION", "save_checkpoint", "load_checkpoint", "inputs_digest", "checkpoint_summary"]

#: Version of the checkpoint layout (2: digest, inputs digest and the last step's start poses).
FORMAT_VERSION = 2

_RESTART = "start the run again without --resume, adding --restart to set this checkpoint aside"


def inputs_digest(implant, bc) -> str:
    """SHA-256 of the geometry and boundary conditions a run is built from (what a file path hides)."""
    h = hashlib.sha256()
    for a in (
        implant.inlay.points,
        implant.inlay.triangles,
        implant.inlay.thickness,
        implant.femur_mesh.vertices,
        implant.femur_mesh.faces,
        bc.flexion_deg,
        bc.axial_force_N,
        *[bc.targets[d] for d in sorted(bc.targets)],
    ):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    h.update(json.dumps(dict(bc.modes), sort_keys=True).encode())
    return h.hexdigest()


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _poses(p) -> np.ndarray:
    return np.asarray(p, dtype=np.float64) if p is not None else np.zeros((0, 6))


def _arrays(state, fingerprint: str, inputs: str) -> dict[str, np.ndarray]:
    snap = state.snapshots
    return {
        "version": np.asarray(FORMAT_VERSION),
        "cycles": np.asarray(float(state.cycles)),
        "wear": np.asarray(state.wear_mm, dtype=np.float64),
        "creep": np.asarray(state.creep_mm, dtype=np.float64),
        "poses": _poses(state.poses),
        "poses_before": _poses(state.poses_before),
        "last_start_poses": _poses(state.last_start_poses),
        "history": np.asarray(json.dumps([dataclasses.asdict(h) for h in state.history])),
        "snap_cycles": np.array([s[0] for s in snap], dtype=np.float64),
        "snap_wear": np.array([s[1] for s in snap], dtype=np.float64),
        "snap_creep": np.array([s[2] for s in snap], dtype=np.float64),
        "fingerprint": np.asarray(fingerprint),
        "inputs": np.asarray(inputs),
    }


def _check_regular(path: Path) -> None:
    from ..io.guard import require_regular_file

    require_regular_file(path, "checkpoint", error=CheckpointError)


def save_checkpoint(state, path: str | os.PathLike, *, fingerprint: str, inputs: str = "") -> Path:
    """Write ``state`` to ``path`` atomically (never through a symlink: one is refused)."""
    from ..io import atomic_write_bytes

    path = Path(path)
    _check_regular(path)
    arrays = _arrays(state, fingerprint, inputs)
    arrays["digest"] = np.asarray(_digest(arrays))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue(), follow_symlinks=False)


def _read(path: Path) -> dict[str, np.ndarray]:
    _check_regular(path)
    if not path.exists():
        raise CheckpointError(f"nothing to resume: no checkpoint {path}; run without --resume")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {name: z[name] for name in z.files}
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError) as exc:
        raise CheckpointError(
            f"checkpoint {path} is damaged or truncated ({type(exc).__name__}: {exc}); it cannot be resumed: "
            f"{_RESTART}"
        ) from None


def _state_from(z: dict[str, np.ndarray], path: Path, node_count: int | None):
    from .state import StepRecord, WearState

    def bad(what: str) -> CheckpointError:
        return CheckpointError(f"checkpoint {path} is inconsistent ({what}); it cannot be resumed: {_RESTART}")

    wear, creep = z["wear"], z["creep"]
    n = wear.shape[0] if wear.ndim == 1 else -1
    if n < 0 or creep.shape != wear.shape or (node_count is not None and n != node_count):
        raise bad(f"wear and creep of shapes {wear.shape} and {creep.shape}, the mesh has {node_count} nodes")
    s_cycles, s_wear, s_creep = z["snap_cycles"], z["snap_wear"], z["snap_creep"]
    if s_wear.shape != (len(s_cycles), n) or s_creep.shape != s_wear.shape:
        raise bad("snapshots of another shape than the state")
    try:
        history = [StepRecord(**h) for h in json.loads(str(z["history"]))]
    except (ValueError, TypeError) as exc:
        raise bad(f"its step history does not read: {exc}") from None
    cycles = float(z["cycles"])
    arrays = (wear, creep, s_cycles, s_wear, s_creep, z["poses"], z["poses_before"], z["last_start_poses"])
    if not all(np.all(np.isfinite(a)) for a in arrays) or not np.isfinite(cycles):
        raise bad("NaN or infinite values")
    if len(s_cycles) != len(history) + 1 or np.any(np.diff(s_cycles) <= 0) or s_cycles[-1] != cycles:
        raise bad("its step history, snapshots and cycles disagree")
    if wear.min() < 0 or creep.min() < 0:
        raise bad("negative wear or creep depth")

    def poses(a):
        return a.copy() if a.size else None

    return WearState(
        cycles=cycles,
        wear_mm=wear.copy(),
        creep_mm=creep.copy(),
        poses=poses(z["poses"]),
        poses_before=poses(z["poses_before"]),
        last_start_poses=poses(z["last_start_poses"]),
        history=history,
        snapshots=list(zip(s_cycles.tolist(), list(s_wear), list(s_creep), strict=True)),
    )


def load_checkpoint(path: str | os.PathLike, *, fingerprint: str, inputs: str | None = None, node_count=None):
    """The :class:`~warpwear.wear.state.WearState` in ``path``, if the file is intact, of the
    configuration ``fingerprint`` and (when given) of the inputs ``inputs`` and a mesh of ``node_count``
    nodes; else :class:`~warpwear.errors.CheckpointError` saying what is wrong and what to do."""
    path = Path(path)
    z = _read(path)
    required = {"version", "digest", "fingerprint", "cycles", "wear", "creep", "history", "snap_cycles"}
    if not required <= set(z):
        missing = ", ".join(sorted(required - set(z)))
        raise CheckpointError(
            f"checkpoint {path} lacks {missing}: it was written by another program or an older warpwear "
            f"(checkpoint format {FORMAT_VERSION}); it cannot be resumed: {_RESTART}"
        )
    if int(z["version"]) != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format {int(z['version'])}, this warpwear reads {FORMAT_VERSION}: resume it "
            f"with the warpwear version that wrote it, or {_RESTART}"
        )
    stored = str(z.pop("digest"))
    if _digest(z) != stored:
        raise CheckpointError(
            f"checkpoint {path} was edited or damaged (its content does not match its SHA-256 digest); it "
            f"cannot be resumed: {_RESTART}"
        )
    if str(z["fingerprint"]) != fingerprint:
        raise CheckpointError(
            f"checkpoint {path} belongs to another configuration: resume with the configuration it was started "
            "with, or give another --out (or add --restart to set it aside and start this one)"
        )
    if inputs is not None and str(z["inputs"]) != inputs:
        raise CheckpointError(
            f"checkpoint {path} was computed from other input files (a mesh or waveform file named in the "
            "configuration has changed since): restore those files to resume, or add --restart to start again"
        )
    return _state_from(z, path, node_count)


def checkpoint_summary(path: str | os.PathLike) -> str:
    """One phrase on what a checkpoint holds (``"3 wear steps, 178,001 cycles"``), for messages."""
    try:
        with np.load(path, allow_pickle=False) as z:
            steps = len(z["snap_cycles"]) - 1
            return f"{steps} wear steps, {float(z['cycles']):,.0f} cycles"
    except Exception:  # noqa: BLE001 - only for a message; a damaged file is reported on --resume
        return "unreadable"
