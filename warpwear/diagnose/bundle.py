"""The measured-data bundle of a knee-simulator wear test: format, loading, validation and writing.

A bundle is one folder::

    BUNDLE/
      manifest.toml             # what the test was and which file holds what
      config.toml               # a normal warpwear config: implant and commanded loading
      kinematics.csv            # the measured mean cycle
      kinematics_intervals.csv  # optional: one measured mean cycle per measurement interval
      gravimetry.csv            # long format: cycles, specimen, mass_mg
      scans/...                 # optional: before/after scans per wear specimen (PLY/STL/OBJ)
      deviation.csv             # optional alternative to scans: x_mm, y_mm, deviation_mm

Units: mm, N, s, deg, N m; masses in mg, volumes in mm^3, density in g/cm^3 (= mg/mm^3), cycles as
plain counts. Every column and key name that carries a unit says it.

:func:`load_bundle` reads and checks everything; whatever is wrong raises :class:`~warpwear.errors.BundleError`
with the file, the line or key, and what to change. :func:`write_bundle` writes a whole bundle atomically
(into a temporary folder that is checked with :func:`load_bundle` and then renamed), so a bundle on disk
is complete or absent. The README section "Measured-data bundles" documents the format.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import os
import shutil
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import BundleError, WarpwearError
from ..io.files import atomic_write_text, result_folder, write_toml
from ..waveforms.base import PLAUSIBLE_RANGES

__all__ = [
    "MANIFEST_NAME",
    "KINEMATICS_COLUMNS",
    "REQUIRED_KINEMATICS_COLUMNS",
    "KINEMATICS_TO_WAVEFORM",
    "GRAVIMETRY_COLUMNS",
    "DEVIATION_COLUMNS",
    "MASS_RANGE_MG",
    "FREQUENCY_RANGE_HZ",
    "DENSITY_RANGE_G_PER_CM3",
    "REGRESSION_START_CYCLES",
    "SCAN_EXTENT_TOLERANCE",
    "DEFAULT_KINEMATICS_UNCERTAINTY",
    "TestInfo",
    "Uncertainty",
    "MeasuredCycle",
    "GravimetryTable",
    "DeviationMap",
    "Bundle",
    "load_bundle",
    "check_scan_matches",
    "manifest_dict",
    "write_manifest",
    "write_kinematics_csv",
    "write_kinematics_intervals_csv",
    "write_gravimetry_csv",
    "write_deviation_csv",
    "write_bundle",
]

#: File name of the manifest inside a bundle folder.
MANIFEST_NAME = "manifest.toml"

#: Channel columns a kinematics CSV may have (after its first column, ``percent`` or ``time_s``).
KINEMATICS_COLUMNS: tuple[str, ...] = (
    "flexion_deg",
    "axial_force_N",
    "ap_mm",
    "ie_deg",
    "ap_force_N",
    "ie_torque_Nm",
)
#: Channel columns every kinematics CSV must have.
REQUIRED_KINEMATICS_COLUMNS: tuple[str, ...] = ("flexion_deg", "axial_force_N", "ap_mm", "ie_deg")
#: Bundle kinematics column -> canonical waveform channel (:data:`warpwear.waveforms.CHANNELS`); same signs.
KINEMATICS_TO_WAVEFORM: dict[str, str] = {
    "flexion_deg": "flexion_deg",
    "axial_force_N": "axial_force_N",
    "ap_mm": "ap_displacement_mm",
    "ie_deg": "ie_rotation_deg",
    "ap_force_N": "ap_force_N",
    "ie_torque_Nm": "ie_torque_Nm",
}
_PHASE_COLUMNS = ("percent", "time_s")
_INTERVAL_COLUMN = "interval_end_cycles"
#: Columns of the gravimetry CSV (long format, one weighing per row).
GRAVIMETRY_COLUMNS: tuple[str, ...] = ("cycles", "specimen", "mass_mg")
#: Columns of the deviation-map CSV (model tibial frame).
DEVIATION_COLUMNS: tuple[str, ...] = ("x_mm", "y_mm", "deviation_mm")
#: Plausible mass of a weighed inlay or soak control [mg]; outside, the column is likely in g or kg.
MASS_RANGE_MG: tuple[float, float] = (1e2, 1e7)
#: Simulator frequencies accepted [Hz].
FREQUENCY_RANGE_HZ: tuple[float, float] = (0.1, 10.0)
#: Plausible polyethylene densities [g/cm^3]; outside, the value is likely in kg/m^3.
DENSITY_RANGE_G_PER_CM3: tuple[float, float] = (0.5, 2.0)
#: Start of the wear-rate regression (the paper regresses from 0.5 to 5 million cycles) [cycles].
REGRESSION_START_CYCLES = 0.5e6
_MIN_WEIGHINGS_AFTER_START = 3
#: Relative mismatch of a scan's extent and the implant's beyond which the scan is refused.
SCAN_EXTENT_TOLERANCE = 0.2
#: Standard uncertainty of the measured kinematics per channel, used where the manifest gives none.
DEFAULT_KINEMATICS_UNCERTAINTY: dict[str, float] = {
    "ap_mm": 0.1,
    "ie_deg": 0.2,
    "flexion_deg": 0.2,
    "axial_force_N": 20.0,
    "ap_force_N": 5.0,
    "ie_torque_Nm": 0.2,
}
_MAX_DEVIATION_MM = 5.0
_PERCENT_TOL = 1e-3  # [percent of cycle]
_CYCLES_SLACK = 1.01  # measurements may run up to 1 % past the nominal test length

_MANIFEST_TABLES = ("bundle", "test", "files", "uncertainty")
_BUNDLE_KEYS = ("name", "synthetic", "description")
_TEST_KEYS = ("frequency_Hz", "density_g_per_cm3", "cycles", "wear_specimens", "soak_controls")
_FILES_KEYS = ("config", "kinematics", "kinematics_intervals", "gravimetry", "deviation_map", "scans")
_FILES_REQUIRED = ("config", "kinematics", "gravimetry")
_UNCERTAINTY_KEYS = ("balance_mg", "scanner_mm", "kinematics")


# --------------------------------------------------------------------------------------------------
# Dataclasses
# --------------------------------------------------------------------------------------------------


def _did_you_mean(key: str, allowed: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
    if close:
        return f'did you mean "{close[0]}"?'
    return f"allowed: {', '.join(allowed)}"


def _positive_finite(value: Any, where: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise BundleError(f"{where} must be a number [{unit}], got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise BundleError(f"{where} = {value!r} must be a finite number > 0 [{unit}]")
    return v


def _names(value: Any, where: str) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise BundleError(f'{where} must be a list of specimen names, e.g. ["W1", "W2"]; got {value!r}')
    out = []
    for v in value:
        if not isinstance(v, str) or not v.strip() or v != v.strip() or "," in v:
            raise BundleError(
                f"{where}: {v!r} is not a usable specimen name; use non-empty text without surrounding "
                "spaces or commas"
            )
        out.append(v)
    dup = sorted({v for v in out if out.count(v) > 1})
    if dup:
        raise BundleError(f"{where} lists {', '.join(dup)} more than once; list every specimen once")
    return tuple(out)


@dataclass(frozen=True)
class TestInfo:
    """What the wear test was: the ``[test]`` table of the manifest. Validated on construction."""

    __test__ = False  # not a pytest test class

    frequency_Hz: float
    """Cycle frequency of the simulator [Hz], within :data:`FREQUENCY_RANGE_HZ`."""
    density_g_per_cm3: float
    """Density of the polyethylene [g/cm^3] (= mg/mm^3), converts mass loss to volume."""
    cycles: float
    """Nominal length of the test [cycles]."""
    wear_specimens: tuple[str, ...]
    """Names of the loaded (worn) specimens."""
    soak_controls: tuple[str, ...]
    """Names of the loaded soak controls (fluid uptake without wear)."""

    def __post_init__(self):
        w = "manifest [test]"
        f = _positive_finite(self.frequency_Hz, f"{w} frequency_Hz", "Hz")
        lo, hi = FREQUENCY_RANGE_HZ
        if not lo <= f <= hi:
            raise BundleError(
                f"{w} frequency_Hz = {f} lies outside {lo}..{hi} Hz; knee simulators run at about 1 Hz "
                "(is it in rad/s or in cycles per minute?)"
            )
        rho = _positive_finite(self.density_g_per_cm3, f"{w} density_g_per_cm3", "g/cm^3")
        lo, hi = DENSITY_RANGE_G_PER_CM3
        if not lo <= rho <= hi:
            raise BundleError(
                f"{w} density_g_per_cm3 = {rho} lies outside {lo}..{hi} g/cm^3; UHMWPE is about 0.935 g/cm^3 "
                "(a value near 935 is in kg/m^3: divide by 1000)"
            )
        n = _positive_finite(self.cycles, f"{w} cycles", "cycles")
        wear = _names(self.wear_specimens, f"{w} wear_specimens")
        soak = _names(self.soak_controls, f"{w} soak_controls")
        if not wear:
            raise BundleError(f"{w} wear_specimens is empty; list the loaded specimens that were weighed")
        if not soak:
            raise BundleError(
                f"{w} soak_controls is empty; the fluid-uptake correction needs at least one loaded soak "
                "control (ISO 14243-2)"
            )
        both = sorted(set(wear) & set(soak))
        if both:
            raise BundleError(f"{w}: {', '.join(both)} is listed both as wear specimen and as soak control")
        object.__setattr__(self, "frequency_Hz", f)
        object.__setattr__(self, "density_g_per_cm3", rho)
        object.__setattr__(self, "cycles", n)
        object.__setattr__(self, "wear_specimens", wear)
        object.__setattr__(self, "soak_controls", soak)


@dataclass(frozen=True)
class Uncertainty:
    """Standard uncertainties of the measurements: the ``[uncertainty]`` table of the manifest."""

    balance_mg: float = 0.1
    """Standard deviation of one weighing [mg]."""
    scanner_mm: float = 0.02
    """Standard deviation of one scanned point along the surface normal [mm]."""
    kinematics: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_KINEMATICS_UNCERTAINTY))
    """Standard uncertainty of each kinematics channel (units in the names); missing channels get
    :data:`DEFAULT_KINEMATICS_UNCERTAINTY`."""

    def __post_init__(self):
        w = "manifest [uncertainty]"
        object.__setattr__(self, "balance_mg", _positive_finite(self.balance_mg, f"{w} balance_mg", "mg"))
        object.__setattr__(self, "scanner_mm", _positive_finite(self.scanner_mm, f"{w} scanner_mm", "mm"))
        if not isinstance(self.kinematics, Mapping):
            raise BundleError(f"{w} kinematics must be a table like {{ ap_mm = 0.1, ie_deg = 0.2 }}")
        merged = dict(DEFAULT_KINEMATICS_UNCERTAINTY)
        for key, value in self.kinematics.items():
            if key not in KINEMATICS_COLUMNS:
                raise BundleError(
                    f"{w} kinematics has the unknown channel {key!r}; {_did_you_mean(key, KINEMATICS_COLUMNS)}"
                )
            unit = key.rsplit("_", 1)[1]
            merged[key] = _positive_finite(value, f"{w} kinematics.{key}", unit)
        object.__setattr__(self, "kinematics", merged)


@dataclass(frozen=True, eq=False)
class MeasuredCycle:
    """One measured mean cycle of the simulator. Validated on construction.

    Signs as in :mod:`warpwear.waveforms` (kinematics: tibia relative to femur; loads applied to the tibia).
    """

    percent: np.ndarray
    """Phase [percent of cycle], shape (K,), strictly increasing from 0 to 100 (or to 100 - step if the
    spacing is uniform and the cycle is periodic)."""
    channels: Mapping[str, np.ndarray]
    """Channel name (one of :data:`KINEMATICS_COLUMNS`, unit in the name) -> values, shape (K,)."""
    source: str = ""
    """Where the cycle was read from (for messages)."""

    def __post_init__(self):
        percent = np.asarray(self.percent, dtype=np.float64)
        channels = {str(k): np.asarray(v, dtype=np.float64) for k, v in self.channels.items()}
        _check_cycle(percent, channels, self.source or "measured cycle", lines=None)
        object.__setattr__(self, "percent", percent)
        object.__setattr__(self, "channels", channels)

    def __getitem__(self, channel: str) -> np.ndarray:
        return self.channels[channel]

    def as_waveform_channels(self) -> dict[str, np.ndarray]:
        """The channels under their canonical waveform names (``ap_mm`` -> ``ap_displacement_mm`` ...)."""
        return {KINEMATICS_TO_WAVEFORM[k]: v for k, v in self.channels.items()}


@dataclass(frozen=True, eq=False)
class GravimetryTable:
    """Weighings of the wear specimens and soak controls, all at the same times. Validated on construction."""

    cycles: np.ndarray
    """Times of the weighings [cycles], shape (M,), strictly increasing from 0."""
    masses_mg: Mapping[str, np.ndarray]
    """Specimen -> mass [mg] at each of ``cycles``, shape (M,)."""
    wear_specimens: tuple[str, ...]
    """The loaded (worn) specimens, a subset of ``masses_mg``'s keys."""
    soak_controls: tuple[str, ...]
    """The loaded soak controls; ``wear_specimens + soak_controls`` are exactly ``masses_mg``'s keys."""
    source: str = ""

    def __post_init__(self):
        where = self.source or "gravimetry table"
        cycles = np.asarray(self.cycles, dtype=np.float64)
        wear = _names(self.wear_specimens, f"{where}: wear_specimens")
        soak = _names(self.soak_controls, f"{where}: soak_controls")
        if not wear or not soak:
            raise BundleError(f"{where}: needs at least one wear specimen and one soak control")
        masses = {str(k): np.asarray(v, dtype=np.float64) for k, v in self.masses_mg.items()}
        expected = set(wear) | set(soak)
        if set(masses) != expected:
            extra, missing = sorted(set(masses) - expected), sorted(expected - set(masses))
            raise BundleError(
                f"{where}: masses are given for {sorted(masses)} but the specimens are {sorted(expected)}"
                + (f"; not listed: {', '.join(extra)}" if extra else "")
                + (f"; no masses for: {', '.join(missing)}" if missing else "")
            )
        if cycles.ndim != 1 or not np.all(np.isfinite(cycles)):
            raise BundleError(f"{where}: cycles must be a 1-D array of finite counts")
        if cycles[0] != 0.0:
            raise BundleError(f"{where}: the first weighing is at {cycles[0]:g} cycles; it must be at 0 cycles")
        if np.any(np.diff(cycles) <= 0):
            raise BundleError(f"{where}: cycles must increase strictly (each time once)")
        for name, m in masses.items():
            if m.shape != cycles.shape:
                raise BundleError(f"{where}: specimen {name} has {m.shape} masses for {cycles.shape} times")
            bad = ~np.isfinite(m) | (m < MASS_RANGE_MG[0]) | (m > MASS_RANGE_MG[1])
            if bad.any():
                i = int(np.argmax(bad))
                raise BundleError(
                    f"{where}: specimen {name} at {cycles[i]:g} cycles has mass {m[i]!r} mg, outside "
                    f"{MASS_RANGE_MG[0]:g}..{MASS_RANGE_MG[1]:g} mg; write masses in milligrams"
                )
        n_late = int(np.sum(cycles >= REGRESSION_START_CYCLES))
        if n_late < _MIN_WEIGHINGS_AFTER_START:
            raise BundleError(
                f"{where}: only {n_late} weighing(s) at or after {REGRESSION_START_CYCLES:g} cycles; the "
                "wear-rate "
                f"regression needs at least {_MIN_WEIGHINGS_AFTER_START} (are the cycles in millions? write "
                "counts)"
            )
        object.__setattr__(self, "cycles", cycles)
        object.__setattr__(self, "masses_mg", masses)
        object.__setattr__(self, "wear_specimens", wear)
        object.__setattr__(self, "soak_controls", soak)

    @property
    def specimens(self) -> tuple[str, ...]:
        """Every weighed specimen: the wear specimens, then the soak controls."""
        return self.wear_specimens + self.soak_controls


class DeviationMap(NamedTuple):
    """A measured axial deviation map in the model's tibial frame (positive: the surface moved down)."""

    x_mm: np.ndarray
    """Anterior coordinate of each sample [mm], shape (N,)."""
    y_mm: np.ndarray
    """Left coordinate of each sample [mm], shape (N,)."""
    deviation_mm: np.ndarray
    """Downward displacement of the articulating surface, wear plus creep [mm], shape (N,)."""


@dataclass(frozen=True, eq=False)
class Bundle:
    """A loaded, validated measured-data bundle (see the module docstring for the folder layout)."""

    path: Path
    """The bundle folder."""
    name: str
    synthetic: bool
    """Whether the data were generated (a virtual test) rather than measured."""
    description: str
    test: TestInfo
    config_path: Path
    """The warpwear configuration of the test (implant and commanded loading)."""
    kinematics: MeasuredCycle
    """The measured mean cycle over the whole test."""
    kinematics_intervals: tuple[tuple[float, MeasuredCycle], ...]
    """(end of the measurement interval [cycles], its mean cycle), in increasing order; empty if absent."""
    gravimetry: GravimetryTable
    scans: Mapping[str, tuple[Path, Path]]
    """Wear specimen -> (before-test scan, after-test scan) files; empty if absent."""
    deviation_map: DeviationMap | None
    uncertainty: Uncertainty

    def load_config(self):
        """The bundle's :class:`warpwear.config.Config`."""
        from ..config import load_config

        return load_config(self.config_path)


# --------------------------------------------------------------------------------------------------
# Checks shared by readers and constructors
# --------------------------------------------------------------------------------------------------


def _at(where: str, lines: Sequence[int] | None, i: int) -> str:
    return f"{where}, line {lines[i]}" if lines is not None else f"{where}, row {i}"


def _check_cycle(
    percent: np.ndarray, channels: Mapping[str, np.ndarray], where: str, lines: Sequence[int] | None
) -> None:
    """Refuse a mean cycle with unknown or missing channels, NaN, bad phase or implausible values."""
    for name in channels:
        if name not in KINEMATICS_COLUMNS:
            raise BundleError(
                f"{where}: unknown column {name!r}; {_did_you_mean(name, KINEMATICS_COLUMNS)} "
                f"(allowed: percent or time_s first, then {', '.join(KINEMATICS_COLUMNS)})"
            )
    missing = [c for c in REQUIRED_KINEMATICS_COLUMNS if c not in channels]
    if missing:
        raise BundleError(
            f"{where}: missing column(s) {', '.join(missing)}; a measured cycle needs all of "
            f"{', '.join(REQUIRED_KINEMATICS_COLUMNS)}"
        )
    if percent.ndim != 1 or len(percent) < 3:
        raise BundleError(f"{where}: a cycle needs at least 3 rows, got {len(np.atleast_1d(percent))}")
    for name, values in list(channels.items()) + [("percent", percent)]:
        if values.shape != percent.shape:
            raise BundleError(f"{where}: column {name!r} has shape {values.shape}, percent {percent.shape}")
        bad = ~np.isfinite(values)
        if bad.any():
            raise BundleError(
                f"{_at(where, lines, int(np.argmax(bad)))}: column {name!r} is NaN or infinite; "
                "fill in the value or drop the row"
            )
    step = np.diff(percent)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0)) + 1
        raise BundleError(
            f"{_at(where, lines, i)}: the phase {percent[i]:g} % does not increase after {percent[i - 1]:g} %; "
            "sort the rows by phase and remove repeated rows (percent must be strictly increasing)"
        )
    if abs(percent[0]) > _PERCENT_TOL:
        raise BundleError(
            f"{where}: the cycle starts at {percent[0]:g} %; it must start at 0 % (heel strike) and cover the "
            "whole cycle to 100 %"
        )
    if percent[-1] > 100.0 + _PERCENT_TOL:
        raise BundleError(f"{_at(where, lines, len(percent) - 1)}: the phase {percent[-1]:g} % exceeds 100 %")
    if percent[-1] < 100.0 - _PERCENT_TOL:
        h = float(np.mean(step))
        uniform = np.max(np.abs(step - h)) <= 1e-3 * h + 1e-9
        if not (uniform and abs(percent[-1] + h - 100.0) <= _PERCENT_TOL + 1e-3 * h):
            raise BundleError(
                f"{where}: the cycle ends at {percent[-1]:g} %, short of 100 %; either add the 100 % row, or "
                "space the rows uniformly so that the last row plus one step is 100 % (a periodic table)"
            )
    for name, values in channels.items():
        lo, hi = PLAUSIBLE_RANGES[KINEMATICS_TO_WAVEFORM[name]]
        bad = (values < lo) | (values > hi)
        if bad.any():
            i = int(np.argmax(bad))
            raise BundleError(
                f"{_at(where, lines, i)}: column {name!r} = {values[i]:g} lies outside the plausible "
                f"{lo:g}..{hi:g}; "
                "check the unit in the column name and the column order"
            )


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------


class _Table(NamedTuple):
    header: list[str]
    rows: list[list[str]]
    lines: list[int]


def _read_table(path: Path) -> _Table:
    """Header and rows (with their line numbers) of a comma-separated file; ``#`` lines are comments."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise BundleError(f"{path}: cannot read the file ({exc}); check that it is a UTF-8 CSV file") from None
    header: list[str] | None = None
    rows: list[list[str]] = []
    lines: list[int] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in next(csv.reader([raw]))]
        if header is None:
            header = cells
            dup = sorted({h for h in header if header.count(h) > 1})
            if dup:
                raise BundleError(f"{path}, line {number}: the header repeats the column(s) {', '.join(dup)}")
            if any(not h for h in header):
                raise BundleError(f"{path}, line {number}: the header has an empty column name")
            continue
        if len(cells) != len(header):
            raise BundleError(
                f"{path}, line {number}: {len(cells)} cells but the header has {len(header)} columns; "
                "make every row as long as the header"
            )
        rows.append(cells)
        lines.append(number)
    if header is None or not rows:
        raise BundleError(f"{path}: no header row and data rows; write a header line, then one row per sample")
    return _Table(header, rows, lines)


def _column(table: _Table, name: str, path: Path) -> np.ndarray:
    """Column ``name`` as floats; an empty, NaN or non-numeric cell is refused with its line."""
    j = table.header.index(name)
    out = np.empty(len(table.rows))
    for i, row in enumerate(table.rows):
        cell = row[j]
        if not cell:
            raise BundleError(
                f"{path}, line {table.lines[i]}, column {name!r}: empty cell; fill in the value or drop the row"
            )
        try:
            v = float(cell)
        except ValueError:
            raise BundleError(
                f"{path}, line {table.lines[i]}, column {name!r}: {cell!r} is not a number"
            ) from None
        if not math.isfinite(v):
            raise BundleError(
                f"{path}, line {table.lines[i]}, column {name!r}: {cell!r} is NaN or infinite; fill in the "
                "value or drop the row"
            )
        out[i] = v
    return out


def _kinematics_columns(table: _Table, path: Path, extra: Sequence[str] = ()) -> tuple[str, list[str]]:
    """Check the header of a kinematics CSV; return its phase column and its channel columns."""
    first = table.header[0]
    if first not in _PHASE_COLUMNS:
        raise BundleError(
            f"{path}: the first column is {first!r}; it must be the phase, 'percent' [% of cycle] or 'time_s' [s]"
        )
    channels = []
    for name in table.header[1:]:
        if name in extra:
            continue
        if name not in KINEMATICS_COLUMNS:
            allowed = list(KINEMATICS_COLUMNS) + list(extra)
            raise BundleError(
                f"{path}: unknown column {name!r}; {_did_you_mean(name, allowed)} (allowed after the phase "
                "column: "
                f"{', '.join(allowed)}; units are part of the names)"
            )
        channels.append(name)
    missing = [c for c in REQUIRED_KINEMATICS_COLUMNS + tuple(extra) if c not in table.header]
    if missing:
        raise BundleError(f"{path}: missing column(s) {', '.join(missing)}")
    return first, channels


def _cycle_from(
    table: _Table, rows: slice, phase: str, channels: Sequence[str], frequency_Hz: float, path: Path, where: str
) -> MeasuredCycle:
    lines = table.lines[rows]
    values = {name: _column(table, name, path)[rows] for name in channels}
    p = _column(table, phase, path)[rows]
    if phase == "time_s":
        p = (p - p[0]) * frequency_Hz * 100.0
    _check_cycle(p, values, where, lines)
    return MeasuredCycle(percent=p, channels=values, source=where)


def _read_kinematics(path: Path, frequency_Hz: float) -> MeasuredCycle:
    table = _read_table(path)
    phase, channels = _kinematics_columns(table, path)
    return _cycle_from(table, slice(None), phase, channels, frequency_Hz, path, str(path))


def _read_kinematics_intervals(path: Path, frequency_Hz: float, test_cycles: float):
    table = _read_table(path)
    phase, channels = _kinematics_columns(table, path, extra=(_INTERVAL_COLUMN,))
    ends = _column(table, _INTERVAL_COLUMN, path)
    # group the rows first, so that a split or unordered interval is reported as such (and not as the
    # incomplete cycle its first part would be)
    groups: list[tuple[float, int, int]] = []  # (end [cycles], first row, one past the last row)
    start = 0
    seen: dict[float, int] = {}
    for i in range(1, len(ends) + 1):
        if i < len(ends) and ends[i] == ends[start]:
            continue
        end = float(ends[start])
        line = table.lines[start]
        if end in seen:
            raise BundleError(
                f"{path}, line {line}: the rows of interval_end_cycles = {end:g} are split (they also start at "
                f"line {seen[end]}); keep each interval's rows together"
            )
        if groups and end < groups[-1][0]:
            raise BundleError(
                f"{path}, line {line}: interval_end_cycles = {end:g} comes after {groups[-1][0]:g}; order the "
                "intervals by increasing cycles"
            )
        if not 0 < end <= test_cycles * _CYCLES_SLACK:
            raise BundleError(
                f"{path}, line {line}: interval_end_cycles = {end:g} lies outside 0..{test_cycles:g} cycles "
                "(manifest [test] cycles); write plain cycle counts"
            )
        seen[end] = line
        groups.append((end, start, i))
        start = i
    out: list[tuple[float, MeasuredCycle]] = []
    for end, first, stop in groups:
        where = f"{path} (interval_end_cycles = {end:g})"
        out.append((end, _cycle_from(table, slice(first, stop), phase, channels, frequency_Hz, path, where)))
    return tuple(out)


def _read_gravimetry(path: Path, test: TestInfo) -> GravimetryTable:
    table = _read_table(path)
    missing = [c for c in GRAVIMETRY_COLUMNS if c not in table.header]
    if missing:
        raise BundleError(
            f"{path}: missing column(s) {', '.join(missing)}; the gravimetry table is long format with the "
            f"columns {', '.join(GRAVIMETRY_COLUMNS)} (one weighing per row)"
        )
    unknown = [c for c in table.header if c not in GRAVIMETRY_COLUMNS]
    if unknown:
        raise BundleError(
            f"{path}: unknown column(s) {', '.join(unknown)}; "
            + "; ".join(f"{c}: {_did_you_mean(c, GRAVIMETRY_COLUMNS)}" for c in unknown)
        )
    cycles = _column(table, "cycles", path)
    mass = _column(table, "mass_mg", path)
    js = table.header.index("specimen")
    specimens = [row[js] for row in table.rows]
    listed = test.wear_specimens + test.soak_controls
    per: dict[str, list[int]] = {s: [] for s in listed}
    for i, (s, c, m) in enumerate(zip(specimens, cycles, mass, strict=True)):
        line = table.lines[i]
        if s not in per:
            raise BundleError(
                f"{path}, line {line}: specimen {s!r} is not listed in {MANIFEST_NAME} [test] wear_specimens or "
                f"soak_controls ({', '.join(listed)}); add it there or correct the name"
            )
        if c < 0:
            raise BundleError(f"{path}, line {line}: cycles = {c:g} is negative")
        if not MASS_RANGE_MG[0] <= m <= MASS_RANGE_MG[1]:
            raise BundleError(
                f"{path}, line {line}: mass_mg = {m:g} lies outside {MASS_RANGE_MG[0]:g}..{MASS_RANGE_MG[1]:g} "
                "mg; "
                "an inlay weighs grams: write the mass in milligrams (negative masses are impossible)"
            )
        rows = per[s]
        if rows:
            prev = rows[-1]
            if c == cycles[prev]:
                raise BundleError(
                    f"{path}, line {line}: specimen {s} is weighed twice at {c:g} cycles (also line "
                    f"{table.lines[prev]}); keep one weighing per specimen and time (or their mean)"
                )
            if c < cycles[prev]:
                raise BundleError(
                    f"{path}, line {line}: the cycles of specimen {s} are not increasing ({c:g} after "
                    f"{cycles[prev]:g} "
                    f"on line {table.lines[prev]}); sort each specimen's rows by cycles"
                )
        rows.append(i)
    for s in listed:
        if not per[s]:
            kind = "wear_specimens" if s in test.wear_specimens else "soak_controls"
            raise BundleError(
                f"{path}: no weighings of specimen {s}, which {MANIFEST_NAME} [test] {kind} lists; add its rows "
                "or "
                "remove it from the manifest"
            )
        first = per[s][0]
        if cycles[first] != 0.0:
            raise BundleError(
                f"{path}, line {table.lines[first]}: the first weighing of specimen {s} is at {cycles[first]:g} "
                "cycles; every specimen must be weighed at 0 cycles (before the test) as the reference"
            )
    times = {s: cycles[per[s]] for s in listed}
    reference = times[test.wear_specimens[0]]
    union = np.unique(np.concatenate([times[s] for s in test.wear_specimens]))
    for s in test.soak_controls:
        absent = np.setdiff1d(union, times[s])
        if absent.size:
            raise BundleError(
                f"{path}: soak control {s} is not weighed at {', '.join(f'{c:g}' for c in absent)} cycles, when "
                "the "
                "wear specimens are; the fluid-uptake correction needs every soak control at every measurement"
            )
    for s in listed:
        if not np.array_equal(times[s], reference):
            other = np.setxor1d(times[s], reference)
            raise BundleError(
                f"{path}: specimen {s} is weighed at different times than {test.wear_specimens[0]} (they differ "
                "at "
                f"{', '.join(f'{c:g}' for c in other)} cycles); weigh all specimens at the same times"
            )
    if reference[-1] > test.cycles * _CYCLES_SLACK:
        raise BundleError(
            f"{path}: weighings run to {reference[-1]:g} cycles, past the test length {test.cycles:g} "
            f"({MANIFEST_NAME} [test] cycles); write plain cycle counts and check the manifest"
        )
    n_late = int(np.sum(reference >= REGRESSION_START_CYCLES))
    if n_late < _MIN_WEIGHINGS_AFTER_START:
        raise BundleError(
            f"{path}: only {n_late} weighing time(s) at or after {REGRESSION_START_CYCLES:g} cycles; the "
            "wear-rate "
            f"regression needs at least {_MIN_WEIGHINGS_AFTER_START} (are the cycles in millions? write plain "
            "counts)"
        )
    return GravimetryTable(
        cycles=reference,
        masses_mg={s: mass[per[s]] for s in listed},
        wear_specimens=test.wear_specimens,
        soak_controls=test.soak_controls,
        source=str(path),
    )


def _read_deviation(path: Path) -> DeviationMap:
    table = _read_table(path)
    if sorted(table.header) != sorted(DEVIATION_COLUMNS):
        missing = [c for c in DEVIATION_COLUMNS if c not in table.header]
        unknown = [c for c in table.header if c not in DEVIATION_COLUMNS]
        raise BundleError(
            f"{path}: the columns must be exactly {', '.join(DEVIATION_COLUMNS)} (model tibial frame)"
            + (f"; missing: {', '.join(missing)}" if missing else "")
            + (f"; unknown: {', '.join(unknown)}" if unknown else "")
        )
    x, y, d = (_column(table, c, path) for c in DEVIATION_COLUMNS)
    big = np.abs(d) > _MAX_DEVIATION_MM
    if big.any():
        i = int(np.argmax(big))
        raise BundleError(
            f"{path}, line {table.lines[i]}: deviation_mm = {d[i]:g} exceeds {_MAX_DEVIATION_MM:g} mm; is it in "
            "micrometres? write millimetres"
        )
    return DeviationMap(x, y, d)


def _take(table: Any, allowed: Sequence[str], where: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise BundleError(f"{where} must be a table, got {type(table).__name__}")
    for key in table:
        if key not in allowed:
            raise BundleError(f"{where}: unknown key {key!r}; {_did_you_mean(key, allowed)}")
    return table


def _bundle_file(root: Path, value: Any, where: str) -> Path:
    if not isinstance(value, str) or not value:
        raise BundleError(f"{where} must be a file path relative to the bundle folder, got {value!r}")
    rel = Path(value)
    if rel.is_absolute():
        raise BundleError(
            f"{where} = {value!r} is absolute; give it relative to the bundle folder so the bundle moves as a "
            "whole"
        )
    path = root / rel
    if root.resolve() not in path.resolve().parents:
        raise BundleError(f"{where} = {value!r} points outside the bundle folder {root}; copy the file into it")
    if not path.is_file():
        raise BundleError(f"{where}: the file {path} does not exist; add it to the bundle or correct the path")
    return path


def load_bundle(path: str | os.PathLike, *, check_config: bool = True) -> Bundle:
    """Read and validate the bundle folder ``path``.

    Checks the manifest (tables, keys, types, ranges), that every named file exists, the kinematics CSVs
    (columns, NaN, phase coverage, plausible values), the gravimetry table (specimens, times, masses),
    the deviation map and (with ``check_config``) the warpwear config. Scan files are only checked to
    exist; :func:`warpwear.diagnose.scans.load_bundle_scans` reads them and checks their size.

    Units: see the module docstring. Raises :class:`~warpwear.errors.BundleError` naming the file, the
    line or key, and what to change.
    """
    root = Path(path)
    if not root.is_dir():
        raise BundleError(f"bundle folder {root} does not exist or is not a folder")
    mpath = root / MANIFEST_NAME
    if not mpath.is_file():
        raise BundleError(f"{root}: no {MANIFEST_NAME}; a bundle folder needs a manifest (see the README)")
    try:
        manifest = tomllib.loads(mpath.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise BundleError(f"{mpath}: cannot read the manifest ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise BundleError(f"{mpath}: not valid TOML ({exc})") from None
    w = str(mpath)
    for key in manifest:
        if key not in _MANIFEST_TABLES:
            raise BundleError(f"{w}: unknown top-level table [{key}]; {_did_you_mean(key, _MANIFEST_TABLES)}")
    for key in ("bundle", "test", "files"):
        if key not in manifest:
            raise BundleError(f"{w}: missing the table [{key}]")
    b = _take(manifest["bundle"], _BUNDLE_KEYS, f"{w} [bundle]")
    if "synthetic" not in b:
        raise BundleError(
            f"{w} [bundle]: the key synthetic is required; write synthetic = true for generated data, false for "
            "measured data"
        )
    if not isinstance(b["synthetic"], bool):
        raise BundleError(f"{w} [bundle] synthetic = {b['synthetic']!r} must be true or false (a TOML boolean)")
    for key in ("name", "description"):
        if key in b and not isinstance(b[key], str):
            raise BundleError(f"{w} [bundle] {key} must be text, got {b[key]!r}")

    t = _take(manifest["test"], _TEST_KEYS, f"{w} [test]")
    absent = [k for k in _TEST_KEYS if k not in t]
    if absent:
        raise BundleError(f"{w} [test]: missing key(s) {', '.join(absent)}")
    try:
        test = TestInfo(**t)
    except BundleError as exc:
        raise BundleError(f"{w}: {exc}") from None

    u = _take(manifest.get("uncertainty", {}), _UNCERTAINTY_KEYS, f"{w} [uncertainty]")
    try:
        uncertainty = Uncertainty(**u)
    except BundleError as exc:
        raise BundleError(f"{w}: {exc}") from None

    f = _take(manifest["files"], _FILES_KEYS, f"{w} [files]")
    absent = [k for k in _FILES_REQUIRED if k not in f]
    if absent:
        raise BundleError(f"{w} [files]: missing key(s) {', '.join(absent)}")
    files = {k: _bundle_file(root, f[k], f"{w} [files] {k}") for k in f if k != "scans"}
    scans: dict[str, tuple[Path, Path]] = {}
    scan_table = _take(f.get("scans", {}), test.wear_specimens, f"{w} [files.scans] (keys are wear specimens)")
    for spec, pair in scan_table.items():
        pair = _take(pair, ("before", "after"), f"{w} [files.scans.{spec}]")
        for key in ("before", "after"):
            if key not in pair:
                raise BundleError(f"{w} [files.scans.{spec}]: missing key {key}")
        scans[spec] = (
            _bundle_file(root, pair["before"], f"{w} [files.scans.{spec}] before"),
            _bundle_file(root, pair["after"], f"{w} [files.scans.{spec}] after"),
        )

    if check_config:
        from ..config import load_config

        try:
            load_config(files["config"])
        except WarpwearError as exc:
            raise BundleError(f"{files['config']}: not a valid warpwear config: {exc}") from None

    kin = _read_kinematics(files["kinematics"], test.frequency_Hz)
    intervals = ()
    if "kinematics_intervals" in files:
        intervals = _read_kinematics_intervals(files["kinematics_intervals"], test.frequency_Hz, test.cycles)
        names = set(kin.channels)
        for end, cyc in intervals:
            if set(cyc.channels) != names:
                raise BundleError(
                    f"{files['kinematics_intervals']}: interval {end:g} has channels {sorted(cyc.channels)} but "
                    f"{files['kinematics']} has {sorted(names)}; give both the same columns"
                )
    grav = _read_gravimetry(files["gravimetry"], test)
    dev = _read_deviation(files["deviation_map"]) if "deviation_map" in files else None
    return Bundle(
        path=root,
        name=b.get("name", root.name),
        synthetic=b["synthetic"],
        description=b.get("description", ""),
        test=test,
        config_path=files["config"],
        kinematics=kin,
        kinematics_intervals=intervals,
        gravimetry=grav,
        scans=scans,
        deviation_map=dev,
        uncertainty=uncertainty,
    )


def check_scan_matches(points: np.ndarray, expected_extent_mm: Sequence[float], *, where: str = "scan") -> None:
    """Refuse a scan whose size does not match the implant's inlay.

    ``expected_extent_mm`` is the inlay's extent (dx, dy) [mm] in the tibial frame. As a scan may lie in
    any pose, the two largest extents of ``points`` (P, 3) [mm] along their principal axes (0.1 to 99.9 %
    quantiles, so stray points do not count) are compared with the sorted expected extents; more than
    :data:`SCAN_EXTENT_TOLERANCE` (20 %) off in either means scans of another implant (or other units),
    and :class:`~warpwear.errors.BundleError` says which.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise BundleError(f"{where}: needs at least 4 points of shape (P, 3), got {pts.shape}")
    expected = np.sort(np.asarray(expected_extent_mm, dtype=np.float64).ravel())[::-1]
    if expected.shape != (2,) or not np.all(expected > 0):
        raise BundleError(
            f"expected_extent_mm must be two positive lengths (dx, dy) [mm], got {expected_extent_mm!r}"
        )
    c = pts - pts.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    proj = c @ vecs[:, ::-1]
    lo, hi = np.quantile(proj[:, :2], [0.001, 0.999], axis=0)
    extent = hi - lo
    ratio = extent / expected
    if np.any(np.abs(ratio - 1.0) > SCAN_EXTENT_TOLERANCE):
        hint = ""
        r = float(np.mean(ratio))
        for factor, unit in ((1e-3, "m"), (1 / 25.4, "inch"), (1e3, "um"), (0.1, "cm")):
            if abs(r / factor - 1.0) < SCAN_EXTENT_TOLERANCE:
                hint = f"; the scan looks like it is in {unit}: convert it to mm"
        raise BundleError(
            f"{where}: the scan measures {extent[0]:.1f} x {extent[1]:.1f} mm along its principal axes but the "
            f"implant's inlay is {expected[0]:.1f} x {expected[1]:.1f} mm (more than "
            f"{SCAN_EXTENT_TOLERANCE:.0%} off): scans of another implant{hint or ', or not in mm'}"
        )


# --------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------


def manifest_dict(
    *,
    name: str,
    synthetic: bool,
    test: TestInfo,
    files: Mapping[str, Any],
    description: str = "",
    uncertainty: Uncertainty | None = None,
) -> dict[str, Any]:
    """The manifest as a TOML-ready dictionary. ``files`` is the ``[files]`` table (paths relative to the
    bundle folder; ``scans`` maps a wear specimen to ``{"before": ..., "after": ...}``)."""
    if not isinstance(synthetic, bool):
        raise BundleError(f"synthetic must be True or False, got {synthetic!r}")
    _take(dict(files), _FILES_KEYS, "manifest [files]")
    out: dict[str, Any] = {
        "bundle": {"name": name, "synthetic": synthetic, "description": description},
        "test": {
            "frequency_Hz": test.frequency_Hz,
            "density_g_per_cm3": test.density_g_per_cm3,
            "cycles": test.cycles,
            "wear_specimens": list(test.wear_specimens),
            "soak_controls": list(test.soak_controls),
        },
        "files": {k: (dict(v) if k == "scans" else str(v)) for k, v in files.items() if v is not None},
    }
    if "scans" in out["files"]:
        out["files"]["scans"] = {
            s: {k: str(p) for k, p in pair.items()} for s, pair in out["files"]["scans"].items()
        }
        if not out["files"]["scans"]:
            del out["files"]["scans"]
    if uncertainty is not None:
        out["uncertainty"] = {
            "balance_mg": uncertainty.balance_mg,
            "scanner_mm": uncertainty.scanner_mm,
            "kinematics": dict(uncertainty.kinematics),
        }
    return out


def write_manifest(folder: str | os.PathLike, **kwargs: Any) -> Path:
    """Write ``folder/manifest.toml`` atomically; keyword arguments as :func:`manifest_dict`. Returns its path."""
    return write_toml(Path(folder) / MANIFEST_NAME, manifest_dict(**kwargs))


def _csv_text(columns: Mapping[str, Sequence[Any]], comment: str = "") -> str:
    buf = io.StringIO()
    if comment:
        for line in comment.splitlines():
            buf.write(f"# {line}\n")
    writer = csv.writer(buf, lineterminator="\n")
    names = list(columns)
    writer.writerow(names)
    cols = []
    for n in names:
        a = np.asarray(columns[n])
        cols.append([repr(float(v)) if a.dtype.kind in "fiu" else str(v) for v in a.tolist()])
    writer.writerows(zip(*cols, strict=True))
    return buf.getvalue()


def _cycle_columns(cycle: MeasuredCycle) -> dict[str, np.ndarray]:
    cols = {"percent": cycle.percent}
    cols.update({c: cycle.channels[c] for c in KINEMATICS_COLUMNS if c in cycle.channels})
    return cols


def write_kinematics_csv(path: str | os.PathLike, cycle: MeasuredCycle, *, comment: str = "") -> Path:
    """Write a measured mean cycle as ``percent, flexion_deg, axial_force_N, ap_mm, ie_deg[, ...]`` (lossless)."""
    return atomic_write_text(path, _csv_text(_cycle_columns(cycle), comment))


def write_kinematics_intervals_csv(
    path: str | os.PathLike, intervals: Sequence[tuple[float, MeasuredCycle]], *, comment: str = ""
) -> Path:
    """Write one mean cycle per measurement interval, stacked, with the ``interval_end_cycles`` column [cycles]."""
    if not intervals:
        raise BundleError("write_kinematics_intervals_csv needs at least one interval")
    parts = []
    for end, cyc in intervals:
        cols = _cycle_columns(cyc)
        cols[_INTERVAL_COLUMN] = np.full(len(cyc.percent), float(end))
        parts.append(cols)
    names = list(parts[0])
    stacked = {n: np.concatenate([p[n] for p in parts]) for n in names}
    return atomic_write_text(path, _csv_text(stacked, comment))


def write_gravimetry_csv(path: str | os.PathLike, table: GravimetryTable, *, comment: str = "") -> Path:
    """Write the weighings in long format ``cycles, specimen, mass_mg``, ordered by time then specimen."""
    cyc, spec, mass = [], [], []
    for i, c in enumerate(table.cycles):
        for s in table.specimens:
            cyc.append(float(c))
            spec.append(s)
            mass.append(float(table.masses_mg[s][i]))
    return atomic_write_text(
        path, _csv_text({"cycles": np.array(cyc), "specimen": np.array(spec), "mass_mg": np.array(mass)}, comment)
    )


def write_deviation_csv(path: str | os.PathLike, deviation: DeviationMap, *, comment: str = "") -> Path:
    """Write a deviation map as ``x_mm, y_mm, deviation_mm`` (model tibial frame, positive = surface down)."""
    d = DeviationMap(*(np.asarray(a, dtype=np.float64).ravel() for a in deviation))
    return atomic_write_text(path, _csv_text(dict(zip(DEVIATION_COLUMNS, d, strict=True)), comment))


ScanSource = Any  # a path, a trimesh.Trimesh / trimesh.PointCloud, or a warpwear.diagnose.scans.ScanData


def _write_scan(dest: Path, scan: ScanSource) -> None:
    import trimesh

    if isinstance(scan, (str, os.PathLike)):
        shutil.copyfile(scan, dest)
        return
    if isinstance(scan, (trimesh.Trimesh, trimesh.PointCloud)):
        geometry = scan
    elif hasattr(scan, "points") and hasattr(scan, "faces"):
        if scan.faces is not None:
            geometry = trimesh.Trimesh(scan.points, scan.faces, process=False)
        else:
            geometry = trimesh.PointCloud(scan.points)
    else:
        raise BundleError(
            f"cannot write a scan of type {type(scan).__name__}; give a path, a trimesh or a ScanData"
        )
    dest.write_bytes(geometry.export(file_type=dest.suffix.lstrip(".").lower()))


def write_bundle(
    path: str | os.PathLike,
    *,
    name: str,
    synthetic: bool,
    test: TestInfo,
    config: Any,
    kinematics: MeasuredCycle,
    gravimetry: GravimetryTable,
    description: str = "",
    kinematics_intervals: Sequence[tuple[float, MeasuredCycle]] = (),
    scans: Mapping[str, tuple[ScanSource, ScanSource]] | None = None,
    deviation_map: DeviationMap | None = None,
    uncertainty: Uncertainty | None = None,
    scan_format: str = "ply",
    keep_previous: bool = True,
    validate: bool = True,
    extra: Callable[[Path], None] | None = None,
) -> Path:
    """Write a whole bundle to the folder ``path`` atomically; return ``path``.

    ``config`` is a :class:`warpwear.config.Config`, a TOML-like mapping or the path of a TOML file (copied).
    ``scans`` maps a wear specimen to its (before, after) scans, each a file path (copied), a trimesh mesh or
    point cloud, or a :class:`~warpwear.diagnose.scans.ScanData`; they are written as
    ``scans/<specimen>_before.<scan_format>``. Everything goes into a temporary folder next to ``path``
    which, with ``validate``, is read back with :func:`load_bundle` before it is renamed to ``path``: a
    bundle that would not load is never published (the :class:`~warpwear.errors.BundleError` propagates).
    An existing ``path`` is kept as ``path.previous-<stamp>`` unless ``keep_previous`` is false.
    ``extra(folder)`` may add files (e.g. a README) before the check. Units: see the module docstring.
    """
    if gravimetry.wear_specimens != test.wear_specimens or gravimetry.soak_controls != test.soak_controls:
        raise BundleError("the gravimetry table's specimens differ from test.wear_specimens / test.soak_controls")
    with result_folder(path, keep_previous=keep_previous) as tmp:
        files: dict[str, Any] = {
            "config": "config.toml",
            "kinematics": "kinematics.csv",
            "gravimetry": "gravimetry.csv",
        }
        if isinstance(config, (str, os.PathLike)):
            shutil.copyfile(config, tmp / "config.toml")
        elif isinstance(config, Mapping):
            write_toml(tmp / "config.toml", config)
        else:
            write_toml(tmp / "config.toml", config.to_dict())
        write_kinematics_csv(tmp / files["kinematics"], kinematics)
        write_gravimetry_csv(tmp / files["gravimetry"], gravimetry)
        if kinematics_intervals:
            files["kinematics_intervals"] = "kinematics_intervals.csv"
            write_kinematics_intervals_csv(tmp / files["kinematics_intervals"], kinematics_intervals)
        if deviation_map is not None:
            files["deviation_map"] = "deviation.csv"
            write_deviation_csv(tmp / files["deviation_map"], deviation_map)
        if scans:
            (tmp / "scans").mkdir()
            table = {}
            for spec, (before, after) in scans.items():
                entry = {}
                for key, scan in (("before", before), ("after", after)):
                    suffix = Path(scan).suffix if isinstance(scan, (str, os.PathLike)) else f".{scan_format}"
                    rel = f"scans/{spec}_{key}{suffix}"
                    _write_scan(tmp / rel, scan)
                    entry[key] = rel
                table[spec] = entry
            files["scans"] = table
        write_manifest(
            tmp,
            name=name,
            synthetic=synthetic,
            description=description,
            test=test,
            files=files,
            uncertainty=uncertainty if uncertainty is not None else Uncertainty(),
        )
        if extra is not None:
            extra(tmp)
        if validate:
            load_bundle(tmp)
    return Path(path)
