"""Read one cycle of boundary conditions from an OpenSim storage or motion file (``.sto`` / ``.mot``).

Units: OpenSim's (metres, radians or degrees as the header says, N, N m) in, warpwear's (mm, deg, N, N m)
out. Signs: pass ``signs`` to bring a model's coordinate onto warpwear's convention (:mod:`warpwear.frame`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from warpwear.errors import WaveformError
from warpwear.waveforms.base import CHANNELS, Restraints, Waveform
from warpwear.waveforms.lab_files import decode_text
from warpwear.waveforms.readers import _build, _parse_float
from warpwear.waveforms.vocabulary import UNIT_FACTORS, norm_unit

__all__ = ["read_opensim"]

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
    tibial_width_mm: float = 74.0,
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
    frequency_Hz, cycle_closed, restraints, name, axial_force_ml_offset_mm, axial_force_ap_offset_mm,
    tibial_width_mm, source:
        As in :func:`read_csv` (time columns).
    """
    path = Path(path)
    where = f"file '{path}'"
    lines, end, in_degrees = _header(path, where, in_degrees)
    if length_unit not in _LENGTH_UNITS:
        raise WaveformError(
            f"{where}: length_unit must be one of {', '.join(_LENGTH_UNITS)}, got {length_unit!r}."
        )
    label_line, labels_in_file, data_lines, cells = _table(lines, end, where)
    _check_columns(columns, signs, labels_in_file, label_line, where)
    return _build(
        path=path,
        table=_channels(columns, signs, labels_in_file, data_lines, cells, in_degrees, length_unit, where),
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
        tibial_width_mm=tibial_width_mm,
    )


def _header(path: Path, where: str, in_degrees: bool | None) -> tuple[list[str], int, bool]:
    """The file's lines, the index of its ``endheader`` line and whether its angles are in degrees."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise WaveformError(f"{where}: cannot read the file ({e.strerror}); check the path.") from None
    text, _ = decode_text(data, where)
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
    return lines, end, in_degrees


def _table(lines: list[str], end: int, where: str) -> tuple[int, list[str], list[int], list[list[str]]]:
    """The label line's number, the labels, the data rows' line numbers and their cells."""
    body = [(n, s) for n, s in enumerate(lines[end + 1 :], start=end + 2) if s.strip()]
    if len(body) < 3:
        raise WaveformError(f"{where}: need a label line and at least 2 data rows after 'endheader'.")
    label_line, label_text = body[0]
    labels_in_file = label_text.split("\t") if "\t" in label_text else label_text.split()
    labels_in_file = [s.strip() for s in labels_in_file]
    cells = []
    for n, s in body[1:]:
        row = s.split()
        if len(row) != len(labels_in_file):
            raise WaveformError(
                f"{where}: line {n} has {len(row)} values but line {label_line} has {len(labels_in_file)} labels; "
                "make every row as long as the label line."
            )
        cells.append(row)
    return label_line, labels_in_file, [n for n, _ in body[1:]], cells


def _channels(columns, signs, labels_in_file, data_lines, cells, in_degrees: bool, length_unit: str, where: str):
    """The time [s] and the mapped channels of the file's rows in canonical units (signs applied), in the
    form of :func:`~warpwear.waveforms.readers.table_channels`."""
    time_label = labels_in_file[0]
    t = np.array([_parse_float(r[0], where, time_label, n) for n, r in zip(data_lines, cells, strict=True)])
    index = {s: j for j, s in enumerate(labels_in_file)}
    channels, labels, units = {}, {}, {}
    for channel, label in columns.items():
        written = _written_unit(CHANNELS[channel][2], in_degrees, length_unit)
        factor = UNIT_FACTORS[CHANNELS[channel][2]].get(norm_unit(written), 1.0)
        if signs and channel in signs:
            factor *= float(signs[channel])
        j = index[label]
        channels[channel] = (
            np.array([_parse_float(r[j], where, label, n) for n, r in zip(data_lines, cells, strict=True)])
            * factor
        )
        labels[channel], units[channel] = label, written
    return {
        "kind": "time",
        "phase": t,
        "phase_label": time_label,
        "channels": channels,
        "labels": labels,
        "units": units,
        "lines": data_lines,
    }


def _check_columns(
    columns: Mapping[str, str],
    signs: Mapping[str, float] | None,
    labels_in_file: list[str],
    label_line: int,
    where: str,
) -> None:
    """Every mapped channel is canonical and its label is in the file; signs name mapped channels only."""
    for channel, label in columns.items():
        if channel not in CHANNELS:
            raise WaveformError(
                f"{where}: columns maps the unknown channel {channel!r}; use canonical names: "
                f"{', '.join(CHANNELS)}."
            )
        if label not in labels_in_file:
            raise WaveformError(
                f"{where}: no column {label!r} (for {channel}) in the labels on line {label_line}; the file has: "
                f"{', '.join(labels_in_file)}."
            )
    for channel in signs or {}:
        if channel not in columns:
            raise WaveformError(f"{where}: signs names {channel!r}, which columns does not map.")


def _written_unit(unit: str, in_degrees: bool, length_unit: str) -> str:
    """The unit the file writes a channel of canonical ``unit`` in."""
    if unit == "deg":
        return "deg" if in_degrees else "rad"
    return length_unit if unit == "mm" else unit
