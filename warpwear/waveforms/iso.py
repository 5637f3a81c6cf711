"""ISO 14243-1 (force control) and ISO 14243-3 (displacement control) walking cycles.

The full ISO 14243 tables are not public here. These builders **approximate** them: each curve is a
periodic PCHIP (monotone cubic Hermite) curve through breakpoints. The only published numbers used
are (a) the partial ISO 14243-3 table for 0-14 % of the cycle (embedded below with its provenance),
and (b) the input ranges of Table 1 of the reference paper (ISO 14243-1:2009 force control: flexion 0
to 58 deg, axial 168 to 2600 N, AP force -110 to 265 N, IE moment -6 to 1 N m, expressed, like its Fig. 1,
as loads acting on the articulating surface of the inlay: on the tibia, where the machine applies them,
the AP force is -265 to +110 N and the IE torque -1 to +6 N m; docs/conventions.md gives the evidence).
Every other breakpoint
(the phase of a peak, a valley, the swing values) is a shape assumption recalled from the literature
(a lead) and is listed in :data:`ISO_BREAKPOINTS`. For work that depends on the exact standard, load
the licensed table from a CSV file with :func:`warpwear.waveforms.read_csv`.

PCHIP is used because it never overshoots: between breakpoints the curve is monotone and every local
extremum is a breakpoint, so the stated extremes are hit exactly. It is C1, and made periodic by
wrapping the breakpoints over one period on each side (the derivative at 0 % equals that at 100 %).

Units: percent of cycle, deg, mm, N, N m. Kinematics are tibial motion relative to the femur (anterior,
internal positive); loads are applied to the tibia (anterior, internal positive; axial compressive +).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from warpwear.errors import WaveformError
from warpwear.waveforms.base import Restraints, Waveform

__all__ = [
    "ISO14243_3_PARTIAL_TABLE",
    "ISO_BREAKPOINTS",
    "iso14243_1",
    "iso14243_3",
    "periodic_pchip",
]

# Source: GitHub zulianp/utopia, path utopia_fe/data/wear/iso-14243-3.csv, commit
# 5f448502e3cfb13e5af834093379d4167ced3c4a (2018-10-16 'fixed typo in csv', blob 39036bf8). Column meaning
# from utopia_fe ISO14243_3.cpp (percentage_of_time_cycle, flexion_extension_angle [deg], axial_force [N],
# ap_motion [mm], tibial_int_ext_rotation [deg]). ISO edition (2004 vs 2014) not stated in the source; the
# signs match the 2004 edition; values not checked against the standard. Edits: en-dash minus signs ->
# ASCII '-', duplicated 12 % row removed. Only 0-14 % of the cycle exists in the source.
#: Partial ISO 14243-3 table: columns percent, flexion [deg], axial force [N], tibial AP displacement
#: [mm], tibial IE rotation [deg]; rows 0-14 % of the cycle.
ISO14243_3_PARTIAL_TABLE = np.array(
    [
        # pct, flexion_deg, axial_force_N, ap_displacement_mm, tibial_ie_rotation_deg
        [0, 0.00, 167.6, 0.00, -1.57],
        [1, 0.17, 597.5, -0.04, -1.87],
        [2, 0.69, 1457.4, -0.21, -1.87],
        [3, 1.53, 1887.3, -0.49, -1.70],
        [4, 2.65, 1782.9, -0.84, -1.36],
        [5, 4.00, 1530.9, -1.32, -0.54],
        [6, 5.53, 1278.8, -1.79, -0.26],
        [7, 7.16, 1174.6, -2.24, 0.01],
        [8, 8.84, 1270.1, -2.65, 0.26],
        [9, 10.47, 1530.9, -3.03, 0.49],
        [10, 12.00, 1887.3, -3.36, 0.68],
        [11, 13.35, 2243.6, -3.65, 0.85],
        [12, 14.47, 2504.5, -3.90, 0.99],
        [13, 15.31, 2600.0, -4.11, 1.09],
        [14, 15.83, 2570.0, -4.28, 1.16],
    ]
)
ISO14243_3_PARTIAL_TABLE.setflags(write=False)
_T = ISO14243_3_PARTIAL_TABLE


def _table(column: int, start: int = 0) -> list[tuple[float, float]]:
    return [(float(r[0]), float(r[column])) for r in _T[start:]]


#: Breakpoints (percent, value) of the nominal ISO curves, in canonical units; 100 % is the 0 % value.
#: Rows 0-14 % of flexion, axial, AP and IE are the partial ISO 14243-3 table; the rest are shape
#: assumptions (leads). ``axial_force_N`` has no 0 % row: ISO 14243-1 puts ``axial_min_N`` there (168 N,
#: Table 1 of the paper), ISO 14243-3 the table's 167.6 N.
ISO_BREAKPOINTS: dict[str, list[tuple[float, float]]] = {
    # Table 0-14 %; 16.0 deg at 15 % extrapolates the table's second differences (the stance peak);
    # stance minimum ~5 deg near 40 %; swing peak 58 deg near 73 % (Table 1 maximum).
    "flexion_deg": _table(1) + [(15.0, 16.0), (40.0, 5.0), (73.0, 58.0)],
    # Table 1-14 % (first peak 2600 N at 13 %); mid-stance valley ~1100 N near 30 %; second peak ~2600 N
    # near 45 %; down to the swing minimum by 60 %, constant through swing.
    "axial_force_N": _table(2, start=1) + [(30.0, 1100.0), (45.0, 2600.0)],
    # ISO 14243-1 AP force on the tibia (anterior +): ~0 at heel strike, anterior lobe (+110 N) at 10 %,
    # zero crossing near 20 %, posterior peak (-265 N) at 48 %, 0 from 62 % through swing. The extremes
    # are the standard's (the negated Table 1 of the paper, see docs/conventions.md); the phases are leads.
    "ap_force_N": [(0.0, 0.0), (10.0, 110.0), (20.0, 0.0), (48.0, -265.0), (62.0, 0.0)],
    # ISO 14243-1 IE torque on the tibia (internal +): -1 N m at 12 %, +6 N m at 45 %, 0 from 62 % through
    # swing (extremes as the standard, phases leads).
    "ie_torque_Nm": [(0.0, 0.0), (12.0, -1.0), (45.0, 6.0), (62.0, 0.0)],
    # ISO 14243-3 AP: table to -4.28 mm at 14 %, minimum -5.2 mm at 22 %, 0 from 55 % through swing.
    "ap_displacement_mm": _table(3) + [(22.0, -5.2), (55.0, 0.0)],
    # ISO 14243-3 IE: table (-1.87 deg at 1-2 %, +1.16 deg at 14 %), peak +5.7 deg at 45 %, back to the
    # start value (-1.57 deg) by 75 % and constant through late swing.
    "ie_rotation_deg": _table(4) + [(45.0, 5.7), (75.0, float(_T[0, 4]))],
}

_AXIAL_SWING_START = 60.0  # percent at which the axial force reaches its swing minimum


def periodic_pchip(knots: Sequence[tuple[float, float]], percent) -> np.ndarray:
    """Periodic PCHIP curve through ``knots`` evaluated at ``percent`` (period 100).

    Parameters
    ----------
    knots:
        ``(percent, value)`` pairs, percent strictly increasing within [0, 100); the value at 100 % is
        the value of the first knot continued over the period.
    percent:
        Where to evaluate [% of cycle]; any real values (taken modulo 100).

    Returns
    -------
    Values at ``percent``. Between knots the curve is monotone; each local extremum is a knot, so the
    curve's range is exactly the range of the knot values. C1 everywhere, across 0/100 % included.
    """
    from scipy.interpolate import PchipInterpolator

    k = np.asarray(knots, dtype=np.float64)
    x, y = k[:, 0], k[:, 1]
    if x.size < 2 or np.any(np.diff(x) <= 0) or x[0] < 0 or x[-1] >= 100:
        raise WaveformError(
            f"periodic_pchip: knot percents must be strictly increasing within [0, 100), got {x.tolist()}."
        )
    # Two wrapped knots on each side, so that the derivative estimate at every knot in [0, 100] sees
    # its periodic neighbours.
    n = min(2, x.size)
    xe = np.concatenate([x[-n:] - 100.0, x, x[:n] + 100.0])
    ye = np.concatenate([y[-n:], y, y[:n]])
    return PchipInterpolator(xe, ye)(np.mod(np.asarray(percent, dtype=np.float64), 100.0))


def _grid(points: int, builder: str) -> np.ndarray:
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 22:
        raise WaveformError(
            f"{builder}: points must be an integer >= 22 (the table step must stay within 5 % of the cycle), "
            f"got {points!r}; use 101 for a 1 % table."
        )
    return np.linspace(0.0, 100.0, int(points))


def _pair(value, name: str, builder: str, *, low_le_zero_le_high: bool = False) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise WaveformError(f"{builder}: {name} must be a pair (min, max), got {value!r}.") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise WaveformError(f"{builder}: {name} must be finite with min < max, got {value!r}.")
    if low_le_zero_le_high and not (lo <= 0.0 <= hi):
        raise WaveformError(
            f"{builder}: {name} must straddle zero (min <= 0 <= max; the load is zero in swing), got {value!r}."
        )
    return lo, hi


def _scaled_knots(knots, value_map) -> list[tuple[float, float]]:
    return [(p, value_map(v)) for p, v in knots]


def _with_values(knots, new: dict[float, float]) -> list[tuple[float, float]]:
    """Knots with the value at each percent in ``new`` replaced (the user's amplitudes)."""
    return [(p, new.get(p, v)) for p, v in knots]


def _flexion_knots(flexion_peak_deg: float, builder: str) -> list[tuple[float, float]]:
    knots = ISO_BREAKPOINTS["flexion_deg"]
    stance_peak = max(v for p, v in knots if p < 30.0)
    if not np.isfinite(flexion_peak_deg) or flexion_peak_deg <= stance_peak:
        raise WaveformError(
            f"{builder}: flexion_peak_deg must exceed the stance flexion peak {stance_peak} deg, got "
            f"{flexion_peak_deg!r}."
        )
    return _with_values(knots, {73.0: flexion_peak_deg})


def _axial_knots(axial_min_N: float, axial_peak_N: float, zero_value: float, builder: str):
    """ISO axial breakpoints with swing level ``zero_value``, mapped affinely onto [min, peak]."""
    if not (np.isfinite(axial_min_N) and np.isfinite(axial_peak_N) and 0.0 < axial_min_N < axial_peak_N):
        raise WaveformError(
            f"{builder}: need 0 < axial_min_N < axial_peak_N (compressive axial force), got "
            f"axial_min_N={axial_min_N!r}, axial_peak_N={axial_peak_N!r}."
        )
    nominal_peak = 2600.0
    knots = [(0.0, zero_value)] + ISO_BREAKPOINTS["axial_force_N"] + [(_AXIAL_SWING_START, zero_value)]
    if (axial_min_N, axial_peak_N) == (zero_value, nominal_peak):
        return knots  # exact table values, no round-off from the affine map
    gain = (axial_peak_N - axial_min_N) / (nominal_peak - zero_value)
    return _scaled_knots(knots, lambda v: axial_min_N + (v - zero_value) * gain)


def _offset(tibial_width_mm: float, fraction: float, builder: str) -> float:
    if not (np.isfinite(tibial_width_mm) and tibial_width_mm > 0 and np.isfinite(fraction)):
        raise WaveformError(
            f"{builder}: tibial_width_mm must be positive and axial_force_medial_offset_fraction finite, got "
            f"{tibial_width_mm!r} and {fraction!r}."
        )
    return float(fraction * tibial_width_mm)


#: Where the cycle of :func:`iso14243_1` comes from (its ``Waveform.source``).
_ISO14243_1_SOURCE = (
    "warpwear.waveforms.iso14243_1: approximation of ISO 14243-1:2009, not the standard's table. "
    "Extremes from Table 1 of the reference paper (flexion 0-58 deg, axial 168-2600 N; AP force "
    "-110-265 N and IE torque -6-1 N m on the inlay, applied to the tibia negated: -265-110 N, "
    "-1-6 N m); flexion 0-14 % and axial 1-14 % from the partial ISO 14243-3 "
    "table (zulianp/utopia iso-14243-3.csv @5f44850); other breakpoints are shape assumptions. "
    "Load the exact table with read_csv."
)


def iso14243_1(
    *,
    restraints: Restraints = Restraints(),  # noqa: B008 - frozen, immutable
    tibial_width_mm: float = 74.0,
    axial_force_medial_offset_fraction: float = 0.07,
    flexion_peak_deg: float = 58.0,
    axial_peak_N: float = 2600.0,
    axial_min_N: float = 168.0,
    ap_force_range_N: tuple[float, float] = (-265.0, 110.0),
    ie_torque_range_Nm: tuple[float, float] = (-1.0, 6.0),
    frequency_Hz: float = 1.0,
    points: int = 101,
) -> Waveform:
    """ISO 14243-1 (force-controlled) walking cycle, **approximated** from published breakpoints.

    Not the ISO table (which is not public here). What is published and used exactly:

    * Table 1 of the reference paper (ISO 14243-1:2009): flexion 0 to 58 deg, axial force 168 to 2600 N,
      AP force -110 to 265 N, IE moment -6 to 1 N m. These are the curves' exact extremes. The paper gives
      the AP force and IE moment as loads on the inlay's articulating surface (its Fig. 1 caption): the
      loads this builder applies to the tibia are their negatives, AP -265 to +110 N (posterior peak) and
      IE -1 to +6 N m (internal peak), as the standard states them (a torque of -1 to 6 N m on the tibial
      component in GOST R ISO 14243-1-2012; "negative AP load, positive TR torque" for the 2009 edition in
      Wang et al., PLoS One 2018). Applied with the paper's signs the tibia turns externally, against the
      internal rotation the paper measured (docs/conventions.md).
    * Flexion at 0-14 % and axial force at 1-14 % follow the partial ISO 14243-3 table (a lead: both
      standards are taken to share the flexion and axial waveforms). The axial force at 0 % and in swing
      is ``axial_min_N`` (168 N) rather than the table's 167.6 N.

    Shape assumptions (leads, see :data:`ISO_BREAKPOINTS`): flexion stance peak 16.0 deg at 15 %, stance
    minimum 5 deg at 40 %, swing peak at 73 %, 0 at 100 %; axial valley 1100 N at 30 %, second peak
    2600 N at 45 %, swing minimum from 60 %; AP force on the tibia +110 N at 10 %, 0 at 20 %, -265 N at
    48 %, 0 from 62 %; IE torque on the tibia -1 N m at 12 %, +6 N m at 45 %, 0 from 62 %. A table in the
    paper's convention (loads on the inlay) is turned into this one with :meth:`Waveform.scaled` (factor
    -1 on ``ap_force_N`` and ``ie_torque_Nm``).

    Load the exact standard table instead with :func:`warpwear.waveforms.read_csv`.

    Parameters
    ----------
    restraints:
        Soft-tissue restraint (defaults: cruciate-sacrificing; :meth:`Restraints.iso14243_1_pcl_retaining`
        for PCL-retaining designs).
    tibial_width_mm:
        Tibial component width [mm]; sets the medial offset of the axial force line.
    axial_force_medial_offset_fraction:
        Medial offset of the axial force line as a fraction of the tibial width (0.07: lead).
    flexion_peak_deg:
        Swing flexion peak [deg] at 73 %.
    axial_peak_N, axial_min_N:
        Axial force range [N]; the nominal curve (168 to 2600 N) is mapped affinely onto it.
    ap_force_range_N:
        (posterior peak at 48 %, anterior lobe at 10 %) of the AP force on the tibia [N], anterior +.
    ie_torque_range_Nm:
        (external lobe at 12 %, internal peak at 45 %) of the IE torque on the tibia [N m], internal +.
    frequency_Hz:
        Cycle frequency [Hz] (ISO: 1 +/- 0.1 Hz, lead).
    points:
        Rows of the table, 0 to 100 % inclusive (101: a 1 % step, every breakpoint on a row).

    Returns
    -------
    Waveform with modes ap="force", ie="force", ml="displacement" (0, fixed), vv="force" (0, free) and
    channels flexion_deg, axial_force_N, ap_force_N, ie_torque_Nm, ml_displacement_mm, vv_torque_Nm.
    """
    builder = "iso14243_1"
    percent = _grid(points, builder)
    return _walking_waveform(
        builder,
        percent,
        flexion_peak_deg=flexion_peak_deg,
        axial_range_N=(axial_min_N, axial_peak_N, 168.0),
        ap_ie=_iso1_ap_ie(percent, ap_force_range_N, ie_torque_range_Nm, builder),
        ap_ie_mode="force",
        name="ISO 14243-1 walking (force control, approximated)",
        restraints=restraints,
        offset=(tibial_width_mm, axial_force_medial_offset_fraction),
        frequency_Hz=frequency_Hz,
        source=_ISO14243_1_SOURCE,
    )


def iso14243_3(
    *,
    ap_sign: float = 1.0,
    flexion_peak_deg: float = 58.0,
    axial_peak_N: float = 2600.0,
    axial_min_N: float = 167.6,
    ap_min_mm: float = -5.2,
    ie_peak_deg: float = 5.7,
    restraints: Restraints = Restraints(),  # noqa: B008 - frozen, immutable
    tibial_width_mm: float = 74.0,
    axial_force_medial_offset_fraction: float = 0.07,
    frequency_Hz: float = 1.0,
    points: int = 101,
) -> Waveform:
    """ISO 14243-3 (displacement-controlled) walking cycle, **approximated** from published breakpoints.

    Not the ISO table (which is not public here). What is published and used exactly: the partial
    ISO 14243-3 table for 0-14 % of the cycle (:data:`ISO14243_3_PARTIAL_TABLE`; edition not stated, its
    signs match the 2004 edition), reproduced row for row for flexion, axial force, AP displacement and
    IE rotation (with the defaults and ``ap_sign=1``).

    Shape assumptions beyond 14 % (leads, see :data:`ISO_BREAKPOINTS`): flexion as in
    :func:`iso14243_1` (stance peak 16.0 deg at 15 %, 5 deg at 40 %, ``flexion_peak_deg`` at 73 %, 0 at
    100 %); axial valley 1100 N at 30 %, second peak 2600 N at 45 %, ``axial_min_N`` from 60 % through
    swing; AP minimum ``ap_min_mm`` at 22 %, 0 from 55 % through swing; IE peak ``ie_peak_deg`` at 45 %,
    back to the start value -1.57 deg by 75 %.

    Load the exact standard table instead with :func:`warpwear.waveforms.read_csv`.

    Parameters
    ----------
    ap_sign:
        +1 keeps the table's AP sign (posterior tibial displacement negative in stance); -1 flips the AP
        channel (the edition's sign convention is a lead).
    flexion_peak_deg:
        Swing flexion peak [deg] at 73 %.
    axial_peak_N, axial_min_N:
        Axial force range [N]; the nominal curve (167.6 to 2600 N) is mapped affinely onto it (exact
        table values only with the defaults).
    ap_min_mm:
        Most posterior tibial displacement [mm] at 22 %; at or below the table's -4.28 mm at 14 %.
    ie_peak_deg:
        Peak internal tibial rotation [deg] at 45 %; at least the table's 1.16 deg at 14 %.
    restraints:
        Acts only if ap or ie is switched to force control (:meth:`Waveform.with_modes`).
    tibial_width_mm, axial_force_medial_offset_fraction:
        Medial offset of the axial force line = fraction x width [mm] (0.07: lead).
    frequency_Hz:
        Cycle frequency [Hz].
    points:
        Rows of the table, 0 to 100 % inclusive (101: a 1 % step, every table row and breakpoint kept).

    Returns
    -------
    Waveform with modes ap="displacement", ie="displacement", ml="displacement" (0), vv="force" (0) and
    channels flexion_deg, axial_force_N, ap_displacement_mm, ie_rotation_deg, ml_displacement_mm,
    vv_torque_Nm.
    """
    builder = "iso14243_3"
    percent = _grid(points, builder)
    return _walking_waveform(
        builder,
        percent,
        flexion_peak_deg=flexion_peak_deg,
        axial_range_N=(axial_min_N, axial_peak_N, float(_T[0, 2])),
        ap_ie=_iso3_ap_ie(percent, ap_sign, ap_min_mm, ie_peak_deg, builder),
        ap_ie_mode="displacement",
        name="ISO 14243-3 walking (displacement control, approximated)",
        restraints=restraints,
        offset=(tibial_width_mm, axial_force_medial_offset_fraction),
        frequency_Hz=frequency_Hz,
        source=(
            "warpwear.waveforms.iso14243_3: approximation of ISO 14243-3, not the standard's table. 0-14 % "
            "from the partial ISO 14243-3 table (zulianp/utopia iso-14243-3.csv @5f44850, edition not stated, "
            f"signs as the 2004 edition; ap_sign={float(ap_sign):+g}); beyond 14 % shape assumptions (AP min "
            f"{ap_min_mm:g} mm at 22 %, IE peak {ie_peak_deg:g} deg at 45 %). Load the exact table with read_csv."
        ),
    )


def _iso1_ap_ie(percent: np.ndarray, ap_force_range_N, ie_torque_range_Nm, builder: str) -> dict[str, np.ndarray]:
    """The AP force [N] and IE torque [N m] on the tibia of ISO 14243-1 (force control), their lobes set
    to the (low, high) of each range."""
    ap_lo, ap_hi = _pair(ap_force_range_N, "ap_force_range_N", builder, low_le_zero_le_high=True)
    ie_lo, ie_hi = _pair(ie_torque_range_Nm, "ie_torque_range_Nm", builder, low_le_zero_le_high=True)
    ap_knots = _with_values(ISO_BREAKPOINTS["ap_force_N"], {48.0: ap_lo, 10.0: ap_hi})
    ie_knots = _with_values(ISO_BREAKPOINTS["ie_torque_Nm"], {12.0: ie_lo, 45.0: ie_hi})
    return {"ap_force_N": periodic_pchip(ap_knots, percent), "ie_torque_Nm": periodic_pchip(ie_knots, percent)}


def _iso3_ap_ie(percent: np.ndarray, ap_sign, ap_min_mm, ie_peak_deg, builder: str) -> dict[str, np.ndarray]:
    """The AP displacement [mm] and IE rotation [deg] of the tibia of ISO 14243-3 (displacement control):
    the partial table to 14 %, then the AP minimum ``ap_min_mm`` at 22 % and the IE peak ``ie_peak_deg``
    at 45 %; ``ap_sign`` -1 flips the AP channel."""
    if ap_sign not in (1.0, -1.0):
        raise WaveformError(f"{builder}: ap_sign must be +1 or -1, got {ap_sign!r}.")
    if not (np.isfinite(ap_min_mm) and ap_min_mm <= _T[14, 3]):
        raise WaveformError(
            f"{builder}: ap_min_mm must be at or below the table's {_T[14, 3]} mm at 14 %, got {ap_min_mm!r}."
        )
    if not (np.isfinite(ie_peak_deg) and ie_peak_deg >= _T[14, 4]):
        raise WaveformError(
            f"{builder}: ie_peak_deg must be at least the table's {_T[14, 4]} deg at 14 %, got {ie_peak_deg!r}."
        )
    ap_knots = _with_values(ISO_BREAKPOINTS["ap_displacement_mm"], {22.0: float(ap_min_mm)})
    ie_knots = _with_values(ISO_BREAKPOINTS["ie_rotation_deg"], {45.0: float(ie_peak_deg)})
    return {
        "ap_displacement_mm": float(ap_sign) * periodic_pchip(ap_knots, percent),
        "ie_rotation_deg": periodic_pchip(ie_knots, percent),
    }


def _walking_waveform(
    builder: str,
    percent: np.ndarray,
    *,
    flexion_peak_deg: float,
    axial_range_N: tuple[float, float, float],
    ap_ie: dict[str, np.ndarray],
    ap_ie_mode: str,
    name: str,
    restraints: Restraints,
    offset: tuple[float, float],
    frequency_Hz: float,
    source: str,
) -> Waveform:
    """What the ISO 14243-1 and -3 cycles share: flexion (swing peak ``flexion_peak_deg`` [deg]) and axial
    force (``axial_range_N``: min, peak and the nominal curve's swing level [N]) from :data:`ISO_BREAKPOINTS`,
    the AP and IE channels ``ap_ie`` (both in ``ap_ie_mode`` control), ML displacement 0 (fixed) and VV
    torque 0 (free), and the axial force line's medial offset (``offset``: tibial width [mm], fraction)."""
    axial_min_N, axial_peak_N, zero_value = axial_range_N
    channels = {
        "flexion_deg": periodic_pchip(_flexion_knots(float(flexion_peak_deg), builder), percent),
        "axial_force_N": periodic_pchip(
            _axial_knots(float(axial_min_N), float(axial_peak_N), zero_value, builder), percent
        ),
        **ap_ie,
        "ml_displacement_mm": np.zeros_like(percent),
        "vv_torque_Nm": np.zeros_like(percent),
    }
    return Waveform(
        name=name,
        percent=percent,
        channels=channels,
        modes={"ap": ap_ie_mode, "ml": "displacement", "ie": ap_ie_mode, "vv": "force"},
        restraints=restraints,
        axial_force_ml_offset_mm=_offset(*offset, builder),
        axial_force_ap_offset_mm=0.0,
        frequency_Hz=frequency_Hz,
        source=source,
    )
