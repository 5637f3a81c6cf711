"""Atomic writing of result files and of whole result folders.

A result that a crash, a full disk or Ctrl-C interrupts must not look like a finished one. Every
writer here therefore writes to a temporary name in the destination's own folder (so the final step
is a rename on one filesystem), flushes it to disk and then renames it over the destination with
:func:`os.replace`. A reader sees either the old file or the complete new one, never half of either.
:func:`result_folder` does the same for a whole folder of results.

Units: the writers store numbers as given; warpwear's interface units are mm, N, MPa, s, deg, and
column or key names should say theirs (``axial_force_N``, ``wear_depth_mm``).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import io
import json
import os
import secrets
import shutil
import stat
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np

from .plain import jsonable, tomlable

__all__ = [
    "result_folder",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "write_json",
    "write_toml",
    "write_csv",
    "read_csv_columns",
    "describe_unicode_error",
    "first_non_utf8",
]


# --------------------------------------------------------------------------------------------------
# Low-level helpers
# --------------------------------------------------------------------------------------------------


def _temp_name(path: Path, *, keep_suffix: bool = False) -> Path:
    """Hidden, unique sibling of ``path``: ``.name.tmp-<pid>-<rand>`` (plus ``path``'s suffix if asked)."""
    suffix = path.suffix if keep_suffix else ""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}{suffix}")


def _fsync_dir(folder: Path) -> None:
    """Flush a directory entry (a rename) to disk; a no-op where directories cannot be opened (Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _target(path: str | os.PathLike, follow_symlinks: bool = True) -> Path:
    """Destination of an atomic write: a symlink is written through (the link survives) unless
    ``follow_symlinks`` is false (then the link itself is replaced); parents are made."""
    path = Path(path)
    if follow_symlinks and path.is_symlink():
        path = path.resolve()
    if path.is_dir():
        raise IsADirectoryError(f"cannot write the file {str(path)!r}: a directory of that name exists")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` to write to; on normal exit it replaces ``path`` atomically.

    For writers that want a file name rather than bytes (meshio, matplotlib). The temporary name keeps
    the suffix of ``path`` so that such writers still infer the format from it. On an exception the
    temporary file is removed, ``path`` is left as it was and the exception propagates.
    """
    path = _target(path)
    tmp = _temp_name(path, keep_suffix=True)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"the writer of {str(path)!r} did not create its temporary file {str(tmp)!r}")
        if path.exists():
            with suppress(OSError):
                os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
        _fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        with suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


# --------------------------------------------------------------------------------------------------
# Atomic files
# --------------------------------------------------------------------------------------------------


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, follow_symlinks: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically and durably; return ``path``.

    The bytes go to a temporary file in the same folder, which is fsynced and then renamed over
    ``path`` with :func:`os.replace`. If anything fails on the way, the old content of ``path`` (if
    any) is intact and the temporary file is removed. Missing parent folders are created; an existing
    file keeps its permission bits, a new one gets the usual ones (0o666 less the umask). A symlink at
    ``path`` is written through, or, with ``follow_symlinks=False``, replaced by the file.
    """
    path = _target(path, follow_symlinks)
    view = memoryview(data).cast("B")
    tmp = _temp_name(path)
    # os.open with O_EXCL (not tempfile.mkstemp) so that a new file gets the umask's permissions, not 0o600.
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        try:
            written = 0
            while written < len(view):
                written += os.write(fd, view[written:])
            if path.exists():
                with suppress(OSError):
                    os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | os.PathLike, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`); newlines are written as given."""
    return atomic_write_bytes(path, text.encode(encoding))


# --------------------------------------------------------------------------------------------------
# Result folder
# --------------------------------------------------------------------------------------------------


def _free_previous_name(final: Path) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    candidate = final.with_name(f"{final.name}.previous-{stamp}")
    n = 1
    while candidate.exists() or candidate.is_symlink():
        candidate = final.with_name(f"{final.name}.previous-{stamp}-{n}")
        n += 1
    return candidate


@contextmanager
def result_folder(final: str | os.PathLike, *, keep_previous: bool = True) -> Iterator[Path]:
    """Yield a fresh temporary folder that becomes ``final`` when the block completes.

    The temporary folder lies next to ``final`` (same filesystem), named ``.<final>.tmp-<pid>-<rand>``.
    Write every result into it. On normal exit its files are flushed to disk and it is renamed to
    ``final``, so a results folder is either complete or absent.

    If ``final`` already exists it is first renamed to ``<final>.previous-YYYYmmdd-HHMMSS`` (with a
    ``-1``, ``-2`` ... appended if that name is taken): nothing a user computed is deleted. With
    ``keep_previous=False`` the old folder is deleted instead, after the new one is in place.

    On an exception inside the block the temporary folder is removed, ``final`` is left untouched and
    the exception propagates. If the final rename itself fails, the old ``final`` is put back and the
    temporary folder is kept (its path is in the error), so the new results are not lost either.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(final)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise

    # Files written by third-party code (np.save, savefig) were not fsynced; without this a power cut
    # shortly after the rename could leave a "complete" folder of empty files.
    for root, _dirs, names in os.walk(tmp):
        for name in names:
            p = Path(root, name)
            if p.is_file() and not p.is_symlink():
                _fsync_file(p)
        _fsync_dir(Path(root))

    moved_away: Path | None = None
    try:
        if final.exists() or final.is_symlink():
            if keep_previous:
                moved_away = _free_previous_name(final)
            else:
                moved_away = _temp_name(final.with_name(final.name + ".old"))
            os.rename(final, moved_away)
        os.rename(tmp, final)
    except OSError as exc:
        if moved_away is not None and moved_away.exists() and not final.exists():
            with suppress(OSError):
                os.rename(moved_away, final)
        raise OSError(
            f"could not move the finished results into {str(final)!r} ({exc}); they are kept in {str(tmp)!r}"
        ) from exc
    _fsync_dir(final.parent)
    if moved_away is not None and not keep_previous:
        if moved_away.is_dir() and not moved_away.is_symlink():
            shutil.rmtree(moved_away)
        else:
            moved_away.unlink()


# --------------------------------------------------------------------------------------------------
# JSON and TOML
# --------------------------------------------------------------------------------------------------


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as JSON (sorted keys, indent 2, trailing newline) atomically; return ``path``.

    numpy arrays become (nested) lists and numpy scalars Python numbers; dataclasses become objects,
    paths strings, enums their values. NaN and +-inf, which JSON cannot represent, become ``null``.
    Anything else that JSON cannot hold raises :class:`TypeError` naming where it sits in ``obj``,
    before anything is written.
    """
    text = json.dumps(jsonable(obj), sort_keys=True, indent=2, allow_nan=False, ensure_ascii=False)
    return atomic_write_text(path, text + "\n")


def write_toml(path: str | os.PathLike, obj: Mapping[str, Any], *, header: str | None = None) -> Path:
    """Write the mapping ``obj`` as TOML atomically (through ``tomli_w``); return ``path``.

    ``header`` (lines of text) goes first, each line as a TOML comment.

    numpy scalars and arrays become Python numbers and lists, tuples and sets lists, paths strings,
    enums their values, dataclasses tables. Keys whose value is ``None`` are left out, since TOML has
    no null (so a config with optional ``None`` fields reads back with their defaults). NaN and inf
    are written as TOML's ``nan`` and ``inf``.
    """
    import tomli_w

    if not (isinstance(obj, Mapping) or (dataclasses.is_dataclass(obj) and not isinstance(obj, type))):
        raise TypeError(f"the top level of a TOML document must be a mapping, not {type(obj).__name__}")
    text = tomli_w.dumps(tomlable(obj))
    if header:
        text = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines()) + "\n" + text
    return atomic_write_text(path, text)


# --------------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------------


def _format_column(name: str, a: np.ndarray, float_format: str) -> list[str]:
    if a.dtype.kind == "b":
        return ["1" if v else "0" for v in a]
    if a.dtype.kind in "iu":
        return [str(int(v)) for v in a]
    if a.dtype.kind == "f":
        return [float_format % v for v in a.tolist()]
    if a.dtype.kind == "c":
        raise TypeError(f"column {name!r} is complex; write its real and imaginary parts as two columns")
    return [str(v) for v in a.tolist()]


def write_csv(path: str | os.PathLike, columns: Mapping[str, Any], *, float_format: str = "%.6g") -> Path:
    """Write named 1-D columns as a comma-separated table atomically; return ``path``.

    The header row holds the column names (which should say their units, ``time_s``,
    ``axial_force_N``); floats are written with ``float_format`` (``"%.17g"`` round-trips exactly),
    integers and booleans as integers, anything else as text. All columns must have the same length,
    otherwise :class:`ValueError` names the offending column.
    """
    if not columns:
        raise ValueError("write_csv needs at least one column")
    try:
        float_format % 1.0
    except (TypeError, ValueError) as exc:
        raise ValueError(f"float_format {float_format!r} cannot format a float ({exc}); use e.g. '%.6g'") from exc
    names = list(columns)
    texts: list[list[str]] = []
    first: str | None = None
    n_rows = 0
    for name in names:
        if not isinstance(name, str) or not name:
            raise ValueError(f"column names must be non-empty strings, got {name!r}")
        a = np.asarray(columns[name])
        if a.ndim != 1:
            raise ValueError(f"column {name!r} has shape {a.shape}; every column must be 1-D")
        if first is None:
            first, n_rows = name, len(a)
        elif len(a) != n_rows:
            raise ValueError(
                f"column {name!r} has {len(a)} rows but column {first!r} has {n_rows}; "
                "all columns must have the same length"
            )
        texts.append(_format_column(name, a, float_format))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(names)
    writer.writerows(zip(*texts, strict=True))
    return atomic_write_text(path, buf.getvalue())


def read_csv_columns(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a table written by :func:`write_csv` into ``{name: column}``, in file order.

    Numeric columns come back as float64 arrays (empty cells as NaN); a column that does not parse as
    numbers comes back as an array of strings.
    """
    path = Path(path)
    with open(path, newline="", encoding="utf-8-sig") as f:
        rows = [row for row in csv.reader(f) if row]
    if not rows:
        raise ValueError(f"{str(path)!r} is empty: expected a header row of column names")
    header, body = rows[0], rows[1:]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise ValueError(f"{str(path)!r} repeats the column name(s) {dup}")
    for i, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise ValueError(f"{str(path)!r} row {i} has {len(row)} fields but the header has {len(header)}")
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        cells = [row[j].strip() for row in body]
        try:
            out[name] = np.array([float(c) if c else np.nan for c in cells], dtype=np.float64)
        except ValueError:
            out[name] = np.array(cells, dtype=str)
    return out


# --------------------------------------------------------------------------------------------------
# Text encodings
# --------------------------------------------------------------------------------------------------


def describe_unicode_error(path: str | os.PathLike, raw: bytes, exc: UnicodeDecodeError) -> str:
    """``"<path> is not UTF-8 text: ... at line L, column C ...; save it as UTF-8"`` for a failed decode."""
    pos = exc.start
    line = raw.count(b"\n", 0, pos) + 1
    column = pos - (raw.rfind(b"\n", 0, pos) + 1) + 1
    bad = raw[pos : pos + 1]
    try:
        guess = f" ({bad.decode('cp1252')!r} in Windows-1252 / Latin-1)"
    except UnicodeDecodeError:
        guess = ""
    kind = "UTF-16 text" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else "not UTF-8 text"
    return (
        f"{path} is {kind}: byte 0x{bad.hex()} at line {line}, column {column}{guess} is not UTF-8. Save the file "
        "as UTF-8 (in most editors: Save as, encoding UTF-8; or iconv -f WINDOWS-1252 -t UTF-8)"
    )


def first_non_utf8(paths) -> str | None:
    """The description (:func:`describe_unicode_error`) of the first of ``paths`` that is a readable file but
    not UTF-8 text, or ``None``."""
    for path in paths:
        if path is None:
            continue
        try:
            raw = Path(path).read_bytes()
        except OSError:
            continue
        try:
            raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            return describe_unicode_error(path, raw, exc)
    return None
