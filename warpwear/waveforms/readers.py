"""Read waveforms from a user's CSV file or an OpenSim ``.sto`` / ``.mot`` file; write them as CSV.

CSV layout: optional ``#`` comment lines (kept as provenance), one header row, one row per sample.
The first column is the phase, ``percent`` (or ``pct_cycle``, ``percent_cycle``) in percent of the
cycle, or ``time_s`` (``time_ms``) in seconds from any start. Every other column names a channel and
its unit, ``name_unit`` (``ap_displacement_mm``, ``flexion_rad``, ``ie_torque_Nmm``, ``axial_force_kN``)
or ``name [unit]`` / ``name (unit)``; values are converted to the canonical units (deg, mm, N, N m).
Channel names are those of :data:`~warpwear.waveforms.CHANNELS` without their unit (``flexion``,
``axial_force``, ``ap_displacement``, ``ap_force``, ``ml_displacement``, ``ml_force``,
``ie_rotation``, ``ie_torque``, ``vv_rotation``, ``vv_torque``) or an alias from :data:`ALIASES`.

Kinematics are tibial motion relative to the femur (anterior, medial, internal, varus, flexion
positive); loads are applied to the tibia (anterior, medial, internal, varus positive; axial
compressive positive).
"""

from __future__ import annotations

import csv
import json
import math
import re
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

__all__ = ["ALIASES", "UNIT_FACTORS", "read_csv", "read_opensim", "write_csv"]

#: Unit spellings accepted per canonical unit -> factor to the canonical unit. Spellings are compared
#: in lower case with spaces, dots, asterisks, hyphens and underscores removed ("N m" == "N.m" == "Nm").
UNIT_FACTORS: dict[str, dict[str, float]] = {
    "deg": {
        "deg": 1.0,
        "degree": 1.0,
        "degrees": 1.0,
        "°": 1.0,
        "rad": 180.0 / math.pi,
        "radian": 180.0 / math.pi,
        "radians": 180.0 / math.pi,
    },
    "mm": {"mm": 1.0, "cm": 10.0, "m": 1000.0, "um": 1e-3},
    "N": {"n": 1.0, "kn": 1000.0},
    "N m": {"nm": 1.0, "nmm": 1e-3, "knm": 1000.0},
}
_TIME_FACTORS = {"s": 1.0, "sec": 1.0, "ms": 1e-3}
_PERCENT_NAMES = ("percent", "pct_cycle", "percent_cycle", "pct", "percent_of_cycle", "cycle_percent")
_PERCENT_UNITS = ("", "%", "pct", "percent")

#: Column base names accepted besides the canonical ones (lower case) -> canonical base name.
ALIASES: dict[str, str] = {
    "flexion_angle": "flexion",
    "flexion_extension_angle": "flexion",
    "knee_flexion": "flexion",
    "axial_load": "axial_force",
    "ap_translation": "ap_displacement",
    "ap_motion": "ap_displacement",
    "ml_translation": "ml_displacement",
    "tibial_ie_rotation": "ie_rotation",
    "ie_moment": "ie_torque",
    "vv_moment": "vv_torque",
}
_BASES: dict[str, str] = {c.rsplit("_", 1)[0].lower(): c for c in CHANNELS}
_BASES.update({alias: _BASES[base] for alias, base in ALIASES.items()})
_METADATA_KEY = "warpwear-metadata:"
_BRACKETED = re.compile(r"^\s*(?P<name>.+?)\s*[\[(]\s*(?P<unit>[^\])]*?)\s*[\])]\s*$")


def _norm_unit(unit: str) -> str:
    return re.sub(r"[\s.*·_\-]", "", unit).lower()


def _norm_name(name: str) -> str:
    return re.sub(r"[\s\-]+", "_", name.strip()).lower()


def _split_label(label: str) -> tuple[str, str | None]:
    """``(name, unit)`` of a column label; unit None when the label gives none."""
    m = _BRACKETED.match(label)
    if m:
        return _norm_name(m.group("name")), m.group("unit")
    name = _norm_name(label)
    for base in sorted(_BASES, key=len, reverse=True):
        if name == base:
            return base, None
        if name.startswith(base + "_"):
            return base, label.strip()[len(base) + 1 :]
    if name in _PERCENT_NAMES:
        return name, None
    for special in sorted(_PERCENT_NAMES + ("time",), key=len, reverse=True):
        if name.startswith(special + "_"):
            return special, label.strip()[len(special) + 1 :]
    return name, None


_UNIT_DISPLAY = {
    "deg": "deg, rad",
    "mm": "mm, cm, m, um",
    "N": "N, kN",
    "N m": "Nm (N m, N.m), Nmm (N mm), kNm",
}


def _accepted_units(unit: str) -> str:
    return _UNIT_DISPLAY[unit]


def _channel_of(label: str, where: str) -> tuple[str, float, str]:
    """(canonical channel, factor to canonical units, unit as written) of a channel column label."""
    name, unit = _split_label(label)
    if name not in _BASES:
        names = ", ".join(sorted(c.rsplit("_", 1)[0] for c in CHANNELS))
        raise WaveformError(
            f"{where}: column {label!r} is not a known channel. Name channel columns "
            f"<name>_<unit> or '<name> [unit]' with a name among {names} (e.g. 'ap_displacement_mm'), or "
            "list the column in ignore_columns."
        )
    channel = _BASES[name]
    canonical_unit = CHANNELS[channel][2]
    if unit is None:
        suffix = channel.rsplit("_", 1)[1]
        raise WaveformError(
            f"{where}: column {label!r} gives no unit; put it in the name, e.g. '{name}_{suffix}' or "
            f"'{name} [{canonical_unit}]' (accepted units: {_accepted_units(canonical_unit)})."
        )
    factor = UNIT_FACTORS[canonical_unit].get(_norm_unit(unit))
    if factor is None:
        raise WaveformError(
            f"{where}: column {label!r} has the unknown unit {unit!r} for {channel}; accepted units: "
            f"{_accepted_units(canonical_unit)}."
        )
    return channel, factor, unit


def _phase_of(label: str, where: str) -> tuple[str, float]:
    """('percent' | 'time', factor to percent | seconds) of the first column's label."""
    name, unit = _split_label(label)
    if name in _PERCENT_NAMES and (unit is None or _norm_unit(unit) in _PERCENT_UNITS):
        return "percent", 1.0
    if name == "time" and unit is not None and _norm_unit(unit) in _TIME_FACTORS:
        return "time", _TIME_FACTORS[_norm_unit(unit)]
    raise WaveformError(
        f"{where}: the first column must be the phase: 'percent' (or {', '.join(_PERCENT_NAMES[1:3])}) in "
        f"percent of the cycle, or 'time_s' / 'time_ms'; found {label!r}."
    )


def _parse_float(text: str, where: str, label: str, line: int) -> float:
    text = text.strip()
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise WaveformError(
            f"{where}: column {label!r}, line {line}: cannot read {text!r} as a number; use a plain decimal "
            "number with '.' as the decimal separator (leave the cell empty only if you mean missing)."
        ) from None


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
    percent_or_time: str,
    phase: np.ndarray,
    phase_label: str,
    channels: dict[str, np.ndarray],
    labels: dict[str, str],
    units: dict[str, str],
    lines: list[int],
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
) -> Waveform:
    where = f"file '{path}'"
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
    return Waveform(
        name=name if name is not None else meta.get("name", path.stem),
        percent=percent,
        channels=channels,
        modes=resolved,
        restraints=restraints,
        axial_force_ml_offset_mm=(
            axial_force_ml_offset_mm
            if axial_force_ml_offset_mm is not None
            else meta.get("axial_force_ml_offset_mm", 0.0)
        ),
        axial_force_ap_offset_mm=(
            axial_force_ap_offset_mm
            if axial_force_ap_offset_mm is not None
            else meta.get("axial_force_ap_offset_mm", 0.0)
        ),
        frequency_Hz=frequency,
        source=source,
    )


def read_csv(
    path: str | Path,
    *,
    modes: Mapping[str, str] | None = None,
    restraints: Restraints | None = None,
    frequency_Hz: float | None = None,
    name: str | None = None,
    axial_force_ml_offset_mm: float | None = None,
    axial_force_ap_offset_mm: float | None = None,
    source: str | None = None,
    cycle_closed: bool | None = None,
    ignore_columns: Sequence[str] = (),
) -> Waveform:
    """Read one cycle of boundary conditions from a CSV file (comma, semicolon or tab separated).

    Parameters
    ----------
    path:
        The CSV file. See the module docstring for the column names and units.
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
        Line of action of the axial force [mm], medial / anterior positive; default from the metadata line,
        else 0.
    source:
        Provenance text; default the metadata's, else the file path and the file's ``#`` comment lines.
    cycle_closed:
        Time column only: whether the last row is the 100 % row (the start of the next cycle). Default:
        when ``frequency_Hz`` is given, whether the time span equals one period; otherwise whether the last
        row equals the first row in every channel.
    ignore_columns:
        Column labels to skip (notes, channels warpwear does not use).

    Raises
    ------
    WaveformError
        Naming the file, the column and the line, for unknown columns or units, unreadable numbers and
        every check of :func:`~warpwear.waveforms.validate_table`.
    """
    path = Path(path)
    where = f"file '{path}'"
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise WaveformError(f"{where}: cannot read the file ({e.strerror}); check the path.") from None
    comments: list[str] = []
    header: list[str] | None = None
    header_line = 0
    rows: list[tuple[int, list[str]]] = []
    delimiter = ","
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            comments.append(line[1:].strip())
            continue
        if header is None:
            delimiter = next((d for d in (",", ";", "\t") if d in line), ",")
            header, header_line = [h.strip() for h in next(csv.reader([line], delimiter=delimiter))], number
            continue
        cells = next(csv.reader([line], delimiter=delimiter))
        if len(cells) != len(header):
            raise WaveformError(
                f"{where}: line {number} has {len(cells)} cells but the header (line {header_line}) has "
                f"{len(header)} columns; make every row as long as the header."
            )
        rows.append((number, cells))
    if header is None or not rows:
        raise WaveformError(
            f"{where}: no header row and data rows found; write a header, then one row per sample."
        )

    kind, phase_factor = _phase_of(header[0], where)
    lines = [n for n, _ in rows]
    phase = np.array([_parse_float(c[0], where, header[0], n) for n, c in rows]) * phase_factor
    channels: dict[str, np.ndarray] = {}
    labels: dict[str, str] = {}
    units: dict[str, str] = {}
    skip = set(ignore_columns)
    for j, label in enumerate(header[1:], start=1):
        if label in skip:
            continue
        channel, factor, unit = _channel_of(label, where)
        if channel in channels:
            raise WaveformError(
                f"{where}: columns {labels[channel]!r} and {label!r} both give {channel}; keep one of them."
            )
        channels[channel] = np.array([_parse_float(c[j], where, label, n) for n, c in rows]) * factor
        labels[channel], units[channel] = label, unit
    return _build(
        path=path,
        percent_or_time=kind,
        phase=phase,
        phase_label=header[0],
        channels=channels,
        labels=labels,
        units=units,
        lines=lines,
        modes=modes,
        restraints=restraints,
        frequency_Hz=frequency_Hz,
        cycle_closed=cycle_closed,
        name=name,
        axial_force_ml_offset_mm=axial_force_ml_offset_mm,
        axial_force_ap_offset_mm=axial_force_ap_offset_mm,
        source=source,
        meta=_read_metadata(comments, where),
        comments=comments,
    )


_LENGTH_UNITS = {"m": 1000.0, "cm": 10.0, "mm": 1.0}


def read_opensim(
    path: str | Path,
    *,
    columns: Mapping[str, str],
    modes: Mapping[str, str] | None = None,
    restraints: Restraints | None = None,
    frequency_Hz: float | None = None,
    name: str | None = None,
    in_degrees: bool | None = None,
    length_unit: str = "m",
    signs: Mapping[str, float] | None = None,
    axial_force_ml_offset_mm: float | None = None,
    axial_force_ap_offset_mm: float | None = None,
    source: str | None = None,
    cycle_closed: bool | None = None,
) -> Waveform:
    """Read one cycle from an OpenSim storage file (``.sto`` / ``.mot``, tab or space separated).

    The header runs until the ``endheader`` line; then comes the line of column labels and one row per
    time sample, the first column being time [s]. Angles are in degrees if the header says
    ``inDegrees=yes`` and in radians (converted to degrees) if ``inDegrees=no``. OpenSim stores
    translations in metres (``length_unit``), forces in N and moments in N m.

    Parameters
    ----------
    path:
        The storage file.
    columns:
        Canonical channel name (:data:`~warpwear.waveforms.CHANNELS`) -> the file's column label, e.g.
        ``{"flexion_deg": "knee_angle_r", "axial_force_N": "knee_r_on_tibia_r_in_tibia_r_fy"}``. The file's
        other columns are ignored.
    modes:
        As in :func:`read_csv`.
    in_degrees:
        Overrides (or supplies, if the header has none) the ``inDegrees`` flag.
    length_unit:
        Unit of translational columns: "m" (OpenSim's), "cm" or "mm".
    signs:
        Canonical channel name -> factor (usually -1) applied after the unit conversion, to bring a model's
        coordinate onto warpwear's sign convention (e.g. knee_angle_r of gait2392 is negative in flexion).
    frequency_Hz, cycle_closed, restraints, name, axial_force_ml_offset_mm, axial_force_ap_offset_mm, source:
        As in :func:`read_csv` (time columns).
    """
    path = Path(path)
    where = f"file '{path}'"
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise WaveformError(f"{where}: cannot read the file ({e.strerror}); check the path.") from None
    lines = text.splitlines()
    end = next((i for i, s in enumerate(lines) if s.strip().lower() == "endheader"), None)
    if end is None:
        raise WaveformError(
            f"{where}: no 'endheader' line; an OpenSim storage file has a header ending with 'endheader', then "
            "the column labels. For a plain table use read_csv."
        )
    header = {}
    for s in lines[:end]:
        if "=" in s:
            key, _, value = s.partition("=")
            header[key.strip().lower()] = value.strip()
    if in_degrees is None:
        flag = header.get("indegrees", "").lower()
        if flag not in ("yes", "no"):
            raise WaveformError(
                f"{where}: the header has no inDegrees=yes/no line (found {flag or 'none'}); pass in_degrees=True "
                "or False."
            )
        in_degrees = flag == "yes"
    if length_unit not in _LENGTH_UNITS:
        raise WaveformError(
            f"{where}: length_unit must be one of {', '.join(_LENGTH_UNITS)}, got {length_unit!r}."
        )
    body = [(n, s) for n, s in enumerate(lines[end + 1 :], start=end + 2) if s.strip()]
    if len(body) < 3:
        raise WaveformError(f"{where}: need a label line and at least 2 data rows after 'endheader'.")
    label_line, label_text = body[0]
    labels_in_file = label_text.split("\t") if "\t" in label_text else label_text.split()
    labels_in_file = [s.strip() for s in labels_in_file]
    index = {s: j for j, s in enumerate(labels_in_file)}
    for channel, label in columns.items():
        if channel not in CHANNELS:
            raise WaveformError(
                f"{where}: columns maps the unknown channel {channel!r}; use canonical names: "
                f"{', '.join(CHANNELS)}."
            )
        if label not in index:
            raise WaveformError(
                f"{where}: no column {label!r} (for {channel}) in the labels on line {label_line}; the file has: "
                f"{', '.join(labels_in_file)}."
            )
    for channel in signs or {}:
        if channel not in columns:
            raise WaveformError(f"{where}: signs names {channel!r}, which columns does not map.")
    data_lines = [n for n, _ in body[1:]]
    cells = []
    for n, s in body[1:]:
        row = s.split()
        if len(row) != len(labels_in_file):
            raise WaveformError(
                f"{where}: line {n} has {len(row)} values but line {label_line} has {len(labels_in_file)} labels; "
                "make every row as long as the label line."
            )
        cells.append(row)
    time_label = labels_in_file[0]
    t = np.array([_parse_float(r[0], where, time_label, n) for n, r in zip(data_lines, cells, strict=True)])
    channels, labels, units = {}, {}, {}
    for channel, label in columns.items():
        unit = CHANNELS[channel][2]
        if unit == "deg":
            written = "deg" if in_degrees else "rad"
        elif unit == "mm":
            written = length_unit
        else:
            written = unit
        factor = UNIT_FACTORS[unit].get(_norm_unit(written), 1.0)
        if signs and channel in signs:
            factor *= float(signs[channel])
        j = index[label]
        channels[channel] = (
            np.array([_parse_float(r[j], where, label, n) for n, r in zip(data_lines, cells, strict=True)])
            * factor
        )
        labels[channel], units[channel] = label, written
    return _build(
        path=path,
        percent_or_time="time",
        phase=t,
        phase_label=time_label,
        channels=channels,
        labels=labels,
        units=units,
        lines=data_lines,
        modes=modes,
        restraints=restraints,
        frequency_Hz=frequency_Hz,
        cycle_closed=cycle_closed,
        name=name,
        axial_force_ml_offset_mm=axial_force_ml_offset_mm,
        axial_force_ap_offset_mm=axial_force_ap_offset_mm,
        source=source,
        meta={},
        comments=[],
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
        writer.writerow(["percent"] + names)
        columns = [waveform.percent] + [waveform.channels[c] for c in names]
        for row in zip(*columns, strict=True):
            writer.writerow([repr(float(v)) for v in row])
    return path
