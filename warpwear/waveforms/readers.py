"""Read waveforms from a laboratory's table (CSV in any common dialect, or Excel) or an OpenSim ``.sto`` /
``.mot`` file; write them as CSV.

Table layout: optional ``#`` comment lines (kept as provenance), one header row (optionally a units row
under it), one row per sample. The first column is the phase, ``percent`` (or ``pct_cycle``,
``percent_cycle``, ``Percent (%)``) in percent of the cycle, or ``time_s`` (``time_ms``, ``Time [s]``) in
seconds from any start. Every other column names a channel of the vocabulary of
:mod:`~warpwear.waveforms.vocabulary` and its unit, ``name_unit`` (``ap_mm``, ``flexion_rad``,
``ie_torque_Nmm``, ``axial_force_kN``) or ``name [unit]`` / ``name (unit)`` / ``Name unit``; values are
converted to the canonical units (deg, mm, N, N m). Older names (``ap_displacement_mm``,
``ie_rotation_deg``) and :data:`ALIASES` are read too. Encodings, separators, decimal commas and Excel
workbooks: :mod:`~warpwear.waveforms.lab_files`.

Kinematics are tibial motion relative to the femur (anterior, medial, internal, varus, flexion
positive); loads are applied to the tibia (anterior, medial, internal, varus positive; axial
compressive positive).

The line of action of the axial force matters (ISO 14243 applies it 0.07 x the tibial width medial of
the centre: 5.18 mm for a 74 mm inlay, and the medial plateau then carries most of the load). A plain
table does not say it; when neither the metadata line of :func:`write_csv` nor the caller gives
``axial_force_ml_offset_mm``, the ISO default is used and said, in the log and in the waveform's
``notes`` that go into every run's summary (``axial_force_ml_offset_mm = 0`` puts the load on the centre).
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from warpwear.errors import WaveformError
from warpwear.waveforms.base import (
    CHANNELS,
    Restraints,
    Waveform,
    _check_modes,
    _Origin,
    _resolve_modes,
    validate_table,
)
from warpwear.waveforms.lab_files import parse_number, read_table
from warpwear.waveforms.vocabulary import (
    ALIASES,
    FILE_NAMES,
    UNIT_FACTORS,
    channel_of,
    is_channel_label,
    phase_of,
)

__all__ = [
    "ALIASES",
    "UNIT_FACTORS",
    "ISO_AXIAL_OFFSET_FRACTION",
    "read_csv",
    "table_channels",
    "write_csv",
]

log = logging.getLogger("warpwear.loading")

_METADATA_KEY = "warpwear-metadata:"
#: ISO 14243-1/-3: the axial force acts 0.07 x the tibial component width medial of the centre (the
#: fraction the built-in ISO builders use; lead, see warpwear.waveforms.iso).
ISO_AXIAL_OFFSET_FRACTION = 0.07


def _parse_float(text, where: str, label: str, line: int) -> float:
    return parse_number(text, where, label, line)


def default_axial_offset(tibial_width_mm: float, where: str) -> tuple[float, str]:
    """The ISO 14243 medial offset of the axial force [mm] for a tibial width, and the sentence saying so."""
    offset = ISO_AXIAL_OFFSET_FRACTION * float(tibial_width_mm)
    note = (
        f"{where} does not give the line of action of the axial force: the ISO 14243 default, "
        f"{ISO_AXIAL_OFFSET_FRACTION:g} x {float(tibial_width_mm):g} mm tibial width = {offset:.3g} mm medial of "
        "the centre, is used (set axial_force_ml_offset_mm, or tibial_width_mm, in [loading.parameters] to change "
        "it; 0 puts the load on the centre)"
    )
    return offset, note


def _time_to_percent(
    t: np.ndarray,
    values: Mapping[str, np.ndarray],
    frequency_Hz: float | None,
    cycle_closed: bool | None,
    origin: _Origin,
    time_label: str,
) -> tuple[np.ndarray, float]:
    """Percent of cycle for times ``t`` [s] and the cycle frequency [Hz].

    The cycle starts at the first row. Its length is ``1 / frequency_Hz`` when given; otherwise it is
    the time span if the last row closes the cycle (it equals the first row in every channel, or
    ``cycle_closed=True``), else the span plus the median time step (the last row is then the last
    sample before the next cycle's first).
    """
    w = origin.what
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise WaveformError(
            f"{w}: column {time_label!r} is not a finite number at {origin.row(int(bad[0]))}; fill it in or "
            "remove the row."
        )
    if t.size < 2:
        raise WaveformError(f"{w}: need at least 2 rows to span a cycle, found {t.size}.")
    steps = np.diff(t)
    back = np.flatnonzero(steps <= 0.0)
    if back.size:
        i = int(back[0]) + 1
        raise WaveformError(
            f"{w}: column {time_label!r} is not strictly increasing at {origin.row(i)}: {t[i]:.6g} s follows "
            f"{t[i - 1]:.6g} s at {origin.row(i - 1)}; sort the rows and remove duplicates."
        )
    span = float(t[-1] - t[0])
    if frequency_Hz is not None:
        period = 1.0 / float(frequency_Hz)
        matches = math.isclose(span, period, rel_tol=1e-6)
        if span > period and not matches:
            raise WaveformError(
                f"{w}: column {time_label!r} spans {span:.6g} s, more than one cycle of {period:.6g} s at "
                f"{frequency_Hz:g} Hz; trim the data to one cycle or correct frequency_Hz."
            )
        closed = matches if cycle_closed is None else bool(cycle_closed)
        if closed and not matches:
            raise WaveformError(
                f"{w}: cycle_closed=True but the time span {span:.6g} s is not one cycle ({period:.6g} s at "
                f"{frequency_Hz:g} Hz); correct frequency_Hz or pass cycle_closed=False."
            )
    else:
        if cycle_closed is None:
            closed = all(
                math.isclose(a[-1], a[0], rel_tol=1e-9, abs_tol=1e-9 * max(1.0, float(np.nanmax(np.abs(a)))))
                for a in values.values()
            )
        else:
            closed = bool(cycle_closed)
        period = span if closed else span + float(np.median(steps))
    percent = 100.0 * (t - t[0]) / period
    if closed:
        percent[-1] = 100.0
    return percent, 1.0 / period


def _read_metadata(comments: Sequence[str], where: str) -> dict:
    for text in comments:
        if text.startswith(_METADATA_KEY):
            try:
                return json.loads(text[len(_METADATA_KEY) :])
            except json.JSONDecodeError as e:
                raise WaveformError(
                    f"{where}: the '# {_METADATA_KEY}' line is not valid JSON ({e}); fix or delete it."
                ) from None
    return {}


def _restraints_from(meta: Mapping, where: str) -> Restraints:
    try:
        return Restraints(**meta)
    except TypeError as e:
        raise WaveformError(f"{where}: bad restraints in the metadata line ({e}).") from None


def _build(
    *,
    path: Path,
    table: Mapping,
    modes: Mapping[str, str] | None,
    restraints: Restraints | None,
    frequency_Hz: float | None,
    cycle_closed: bool | None,
    name: str | None,
    axial_force_ml_offset_mm: float | None,
    axial_force_ap_offset_mm: float | None,
    source: str | None,
    meta: Mapping,
    comments: Sequence[str],
    tibial_width_mm: float = 74.0,
    where: str | None = None,
) -> Waveform:
    """The waveform of ``table`` (the phase and channels of a file, in canonical units, as
    :func:`table_channels` returns them) with the caller's keywords, else the file's metadata ``meta``,
    else the defaults."""
    percent_or_time, phase, phase_label = table["kind"], table["phase"], table["phase_label"]
    channels, labels, units, lines = table["channels"], table["labels"], table["units"], table["lines"]
    where = where or f"file '{path}'"
    origin = _Origin(what=where, labels=labels, units=units, lines=lines, percent_label=phase_label)
    _check_modes(dict(modes or {}), where)
    if frequency_Hz is not None and not (math.isfinite(frequency_Hz) and frequency_Hz > 0):
        raise WaveformError(f"{where}: frequency_Hz must be finite and positive, got {frequency_Hz!r}.")
    if percent_or_time == "time":
        percent, inferred = _time_to_percent(phase, channels, frequency_Hz, cycle_closed, origin, phase_label)
        frequency = inferred if frequency_Hz is None else float(frequency_Hz)
    else:
        percent = phase
        frequency = float(frequency_Hz if frequency_Hz is not None else meta.get("frequency_Hz", 1.0))
    resolved = _resolve_modes(modes if modes is not None else meta.get("modes"), channels, where)
    validate_table(percent, channels, resolved, origin=origin)
    if restraints is None:
        restraints = _restraints_from(meta["restraints"], where) if "restraints" in meta else Restraints()
    if source is None:
        notes = [c for c in comments if not c.startswith(_METADATA_KEY)]
        source = meta["source"] if "source" in meta else "; ".join([f"read from {path}"] + notes)
    notes = []
    if axial_force_ml_offset_mm is None:
        if "axial_force_ml_offset_mm" in meta:
            axial_force_ml_offset_mm = meta["axial_force_ml_offset_mm"]
        else:
            axial_force_ml_offset_mm, note = default_axial_offset(tibial_width_mm, where)
            notes.append(note)
            log.warning("%s", note)
    return Waveform(
        name=name if name is not None else meta.get("name", path.stem),
        percent=percent,
        channels=channels,
        modes=resolved,
        restraints=restraints,
        axial_force_ml_offset_mm=axial_force_ml_offset_mm,
        axial_force_ap_offset_mm=(
            axial_force_ap_offset_mm
            if axial_force_ap_offset_mm is not None
            else meta.get("axial_force_ap_offset_mm", 0.0)
        ),
        frequency_Hz=frequency,
        source=source,
        notes=tuple(notes),
    )


def table_channels(table, *, ignore_columns: Sequence[str] = (), skip_unknown: bool = False) -> dict:
    """The phase and the channels of a :class:`~warpwear.waveforms.lab_files.Table`, in canonical units.

    Returns ``{"kind": "percent" | "time", "phase", "phase_label", "channels", "labels", "units", "lines",
    "skipped"}``. A column that is no channel of the vocabulary raises a WaveformError, or with
    ``skip_unknown`` is listed in ``"skipped"``; ``ignore_columns`` are left out either way.
    """
    where, header, rows = table.where, table.header, table.rows
    kind, phase_factor = phase_of(header[0], where)
    comma = table.decimal_comma
    phase = (
        np.array([parse_number(c[0], where, header[0], n, decimal_comma=comma) for n, c in rows]) * phase_factor
    )
    channels: dict[str, np.ndarray] = {}
    labels: dict[str, str] = {}
    units: dict[str, str] = {}
    skipped = []
    skip = set(ignore_columns)
    for j, label in enumerate(header[1:], start=1):
        if label in skip:
            continue
        if skip_unknown and not is_channel_label(label):
            skipped.append(label)
            continue
        channel, factor, unit = channel_of(label, where)
        if channel in channels:
            raise WaveformError(
                f"{where}: columns {labels[channel]!r} and {label!r} both give {FILE_NAMES[channel]}; keep one "
                "of them."
            )
        values = [parse_number(c[j], where, label, n, decimal_comma=comma) for n, c in rows]
        channels[channel] = np.array(values) * factor
        labels[channel], units[channel] = label, unit
    return {
        "kind": kind,
        "phase": phase,
        "phase_label": header[0],
        "channels": channels,
        "labels": labels,
        "units": units,
        "lines": [n for n, _ in rows],
        "skipped": skipped,
    }


def read_csv(
    path: str | Path,
    *,
    modes: Mapping[str, str] | None = None,
    restraints: Restraints | None = None,
    frequency_Hz: float | None = None,
    name: str | None = None,
    axial_force_ml_offset_mm: float | None = None,
    axial_force_ap_offset_mm: float | None = None,
    tibial_width_mm: float = 74.0,
    source: str | None = None,
    cycle_closed: bool | None = None,
    ignore_columns: Sequence[str] = (),
    sheet: str | None = None,
) -> Waveform:
    """Read one cycle of boundary conditions from a laboratory table: CSV (comma, semicolon, tab or space
    separated; UTF-8, UTF-16 or cp1252; decimal commas) or an Excel ``.xlsx`` workbook.

    Parameters
    ----------
    path:
        The file. See the module docstring for the column names and units.
    modes:
        Control mode of any of :data:`~warpwear.waveforms.FREE_DOFS`. Default for each dof: displacement if
        its displacement column is present, else force (zero load, i.e. free, if its load column is absent).
    restraints:
        Soft-tissue restraint of force-controlled ap / ie. Default: from the metadata line of a file written
        by :func:`write_csv`, else ``Restraints()``.
    frequency_Hz:
        Cycle frequency [Hz]. Default: inferred from the time span of a ``time_s`` column; for a percent
        column, from the metadata line, else 1 Hz.
    name:
        Waveform name; default from the metadata line, else the file name.
    axial_force_ml_offset_mm, axial_force_ap_offset_mm:
        Line of action of the axial force [mm], medial / anterior positive; default from the metadata line;
        else (ML) the ISO 14243 offset ``0.07 x tibial_width_mm``, said in the log and the waveform's notes,
        and (AP) 0.
    tibial_width_mm:
        Tibial component width [mm] for that default offset (74 mm: the built-in inlay).
    source:
        Provenance text; default the metadata's, else the file path and the file's ``#`` comment lines.
    cycle_closed:
        Time column only: whether the last row is the 100 % row (the start of the next cycle). Default:
        when ``frequency_Hz`` is given, whether the time span equals one period; otherwise whether the last
        row equals the first row in every channel.
    ignore_columns:
        Column labels to skip (notes, channels warpwear does not use).
    sheet:
        Excel workbooks: the sheet's name (default the first).

    Raises
    ------
    WaveformError
        Naming the file, the column and the line, for undecodable files, unknown columns or units,
        unreadable numbers and every check of :func:`~warpwear.waveforms.validate_table`.
    """
    path = Path(path)
    table = read_table(path, sheet=sheet)
    t = table_channels(table, ignore_columns=ignore_columns)
    return _build(
        path=path,
        table=t,
        modes=modes,
        restraints=restraints,
        frequency_Hz=frequency_Hz,
        cycle_closed=cycle_closed,
        name=name,
        axial_force_ml_offset_mm=axial_force_ml_offset_mm,
        axial_force_ap_offset_mm=axial_force_ap_offset_mm,
        source=source,
        meta=_read_metadata(table.comments, table.where),
        comments=table.comments,
        tibial_width_mm=tibial_width_mm,
        where=table.where,
    )


def write_csv(waveform: Waveform, path: str | Path) -> Path:
    """Write ``waveform`` as CSV: ``percent`` first, then its channels in canonical units and order.

    A ``# warpwear-metadata: {json}`` comment line keeps the name, modes, restraints, axial-force offsets,
    frequency and source, so :func:`read_csv` gives back an equal waveform. Values are written with
    Python's shortest round-trip representation (no loss). Returns the path written.
    """
    path = Path(path)
    names = [c for c in CHANNELS if c in waveform.channels]
    with path.open("w", encoding="utf-8", newline="") as f:
        f.write(f"# {_METADATA_KEY} {waveform.metadata_json()}\n")
        f.write("# units in the column names; kinematics: tibia relative to femur; loads: applied to the tibia\n")
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["percent"] + [FILE_NAMES[c] for c in names])
        columns = [waveform.percent] + [waveform.channels[c] for c in names]
        for row in zip(*columns, strict=True):
            writer.writerow([repr(float(v)) for v in row])
    return path
