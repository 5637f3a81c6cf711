"""Plausibility of the inputs: values that look like another unit, values outside the bounds that run,
and a femoral origin away from the condyles' axis. Each check refuses with the unit or the value the
user probably meant, and each can be turned off in ``[checks]`` for a value that is unusual on purpose.

* :func:`check_config_units` (on the TOML table, before the dataclasses are built): a modulus in GPa, an
  implant length in metres or centimetres, a tibial width in metres. The waveform's values (flexion in
  radians, an axial force in kN, an AP displacement in metres) are checked by
  :func:`warpwear.waveforms.validate_table`.
* :func:`check_setup` (on the built setup): friction, modulus, loads and positions against
  :data:`TESTED_BOUNDS`, the bounds over which ``tests/test_bounds.py`` (smoke size) and
  ``studies/bounds_sweep.py`` (full size) run a whole 5-million-cycle job of the built-in implant.
  Outside them ``warpwear run`` refuses a built-in implant, with the reason; other jobs, the Python API
  (a study that explores where the model fails) and a user's implant (its own bounds are unknown) get a
  warning. And, for a user's femur, the distance of ``femur_origin`` from
  the sagittal axis of the distal condyles (a femur flexing about the wrong axis runs, with wrong AP
  motion: 10 mm off gives +23 % AP range), found with the flexion axis the seating fits to the condyles.

Units: mm, N, N m, MPa, deg.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, MeshError

__all__ = ["Bound", "TESTED_BOUNDS", "check_bounds", "check_config_units", "check_setup"]

log = logging.getLogger("warpwear")

_OFF_UNITS = "if the value is meant, set [checks] units = false"
_OFF_BOUNDS = "to run anyway, set [checks] tested_bounds = false"


@dataclass(frozen=True)
class Bound:
    """A tested range of one input and why it ends there."""

    what: str
    """The key or channel, as the user writes it."""
    low: float
    high: float
    unit: str
    control: str | None
    """``"force"`` or ``"displacement"``: the AP control mode under which the range was tested (None: both)."""
    why: str
    """What happens beyond it (measured by studies/bounds_sweep.py)."""


def _position_bounds() -> list[Bound]:
    """``[implant.position]`` offsets: the built-in implant under ISO 14243-1 sits close to its rim at
    toe-off and under ISO 14243-3 close to its posterior rim at 20 % (AP prescribed to -5.2 mm), so an inlay
    offset of a millimetre or a degree more than these makes Newton fail or the femur ride over the rim
    (the configuration accepts +-15 mm and +-20 deg: what a position study may ask, not what runs)."""
    why_fc = "Newton fails or the femur rides over the rim beyond it under ISO 14243-1 (2 mm, 2 deg, -5 deg IE)"
    why_dc = "beyond it the ISO 14243-3 AP motion puts half the force on the posterior rim (a posterior offset, +1 deg slope)"
    rows = [
        ("ap_mm", "mm", (-1.0, 1.0), (0.0, 3.0)),
        ("ml_mm", "mm", (-1.0, 1.0), (-1.0, 1.0)),
        ("ie_deg", "deg", (-3.0, 3.0), (-3.0, 5.0)),
        ("slope_deg", "deg", (-1.0, 1.0), (-1.0, 0.0)),
    ]
    out = []
    for name, unit, fc, dc in rows:
        out.append(Bound(f"[implant.position] {name}", *fc, unit, "force", why_fc))
        out.append(Bound(f"[implant.position] {name}", *dc, unit, "displacement", why_dc))
    return out


#: The bounds over which a whole 5-million-cycle job of the built-in implant runs (ISO 14243-1 force
#: control, ISO 14243-3 displacement control; tests/test_bounds.py at smoke size, studies/bounds_sweep.py
#: at full size). Keys: (quantity, AP control mode).
TESTED_BOUNDS: dict[tuple[str, str], Bound] = {
    b.what + "|" + (b.control or "any"): b
    for b in (
        Bound(
            "[contact] friction_coefficient",
            0.0,
            0.06,
            "",
            "force",
            "under force control the friction of the flexion's sliding drags the tibia (rollback) on top of "
            "the applied AP force: at 0.08 the femur of the built-in implant reaches the posterior rim at "
            "toe-off and Newton fails at wear step 3, at 0.1 it rides over the rim in the first cycle "
            "(CoCr on UHMWPE in serum: 0.02-0.08, lead)",
        ),
        Bound(
            "[contact] friction_coefficient",
            0.0,
            0.3,
            "",
            "displacement",
            "tested to 0.3 (AP and IE prescribed: the friction cannot drag the femur to the rim)",
        ),
        Bound(
            "[contact] elastic_modulus_MPa",
            100.0,
            550.0,
            "MPa",
            None,
            "above it the stiffer foundation concentrates the load near the rim: under ISO 14243-3 the femur "
            "rides over the rim at wear step 23 at 600 MPa and at step 12 at 700 MPa, under ISO 14243-1 Newton "
            "fails at toe-off at 1500 MPa (UHMWPE: 500-1200 MPa, lead; the default 463 MPa is Bei and "
            "Fregly's)",
        ),
        Bound(
            "peak axial force",
            2300.0,
            5000.0,
            "N",
            "force",
            "below it the dishes no longer hold the ISO 14243-1 AP force: at 2000 N Newton fails at toe-off, "
            "at 1500 N the femur rides out of the dishes",
        ),
        Bound(
            "peak axial force",
            2300.0,
            5000.0,
            "N",
            "displacement",
            "at 1000 N the prescribed AP motion puts the femur on the rim at 20 % of the cycle",
        ),
        Bound(
            "largest AP force",
            0.0,
            305.0,
            "N",
            "force",
            "1.5 x the ISO 14243-1 AP force (400 N) rides the femur over the rim at toe-off",
        ),
        Bound(
            "largest IE torque",
            0.0,
            6.9,
            "N m",
            "force",
            "1.5 x the ISO 14243-1 IE torque (9 N m) makes Newton fail at 52 % of the cycle",
        ),
        Bound(
            "largest AP displacement",
            0.0,
            5.5,
            "mm",
            "displacement",
            "the ISO 14243-3 AP motion scaled to 6 mm puts 50 % of the force on the rim of the built-in "
            "implant at 25 % of the cycle (ISO 14243-3: 5.2 mm)",
        ),
        Bound("largest IE rotation", 0.0, 12.0, "deg", "displacement", "tested to 12 deg (ISO 14243-3: 5.7 deg)"),
        *_position_bounds(),
    )
}


# --------------------------------------------------------------------------------------------------
# Units, on the TOML table
# --------------------------------------------------------------------------------------------------


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _metres_or_cm(key: str, value: float, default: float, table: str) -> None:
    if not (_number(value) and value > 0 and default > 0):
        return
    # centimetres only for dimensions of the implant's size (a small fillet or thickness may be meant)
    for factor, unit in ((1000.0, "metres"), (10.0, "centimetres")):
        if unit == "centimetres" and default < 10.0:
            continue
        if value < default / 4 and 0.4 * default <= value * factor <= 2.5 * default:
            raise ConfigError(
                f"[{table}] {key} = {value:g} looks like {unit} ({value:g} {unit[0] if unit == 'metres' else 'cm'} = "
                f"{value * factor:g} mm; the default is {default:g} mm): give millimetres, {key} = "
                f"{value * factor:g}; {_OFF_UNITS}"
            )


def check_config_units(data: dict) -> None:
    """Refuse values of a configuration table that look like another unit (see the module docstring)."""
    from .geometry.design import ImplantParams

    contact = data.get("contact") if isinstance(data.get("contact"), dict) else {}
    e = contact.get("elastic_modulus_MPa")
    if _number(e) and 0 < e < 20:
        raise ConfigError(
            f"[contact] elastic_modulus_MPa = {e:g} looks like GPa (UHMWPE: about 0.5-1.2 GPa): give MPa, "
            f"elastic_modulus_MPa = {e * 1000:g}; {_OFF_UNITS}"
        )
    implant = data.get("implant") if isinstance(data.get("implant"), dict) else {}
    builtin = implant.get("builtin") if isinstance(implant.get("builtin"), dict) else {}
    defaults = {f.name: f.default for f in dataclasses.fields(ImplantParams)}
    for key, value in builtin.items():
        if key.endswith("_mm") and isinstance(defaults.get(key), float):
            _metres_or_cm(key, value, defaults[key], "implant.builtin")
    for key in ("inlay_resolution_mm", "femur_resolution_mm"):
        _metres_or_cm(
            key, implant.get(key), {"inlay_resolution_mm": 0.9, "femur_resolution_mm": 0.5}[key], "implant"
        )
    loading = data.get("loading") if isinstance(data.get("loading"), dict) else {}
    params = loading.get("parameters") if isinstance(loading.get("parameters"), dict) else {}
    for key, value in params.items():
        if key.endswith("width_mm"):
            _metres_or_cm(key, value, 74.0, "loading.parameters")
        if key.endswith("_N") and "axial" in key and _number(value) and 0 < value < 20:
            raise ConfigError(
                f"[loading.parameters] {key} = {value:g} looks like kN (ISO 14243: a peak of 2600 N): give newtons, "
                f"{key} = {value * 1000:g}; {_OFF_UNITS}"
            )


# --------------------------------------------------------------------------------------------------
# Bounds and the femoral axis, on the built setup
# --------------------------------------------------------------------------------------------------


def _quantities(s) -> dict[str, float]:
    bc, c = s.bc, s.config.contact
    out = {
        "[contact] friction_coefficient": c.friction_coefficient,
        "[contact] elastic_modulus_MPa": c.elastic_modulus_MPa,
        "peak axial force": float(np.max(bc.axial_force_N)),
    }
    position = getattr(s.config.implant, "position", None)
    for name in ("ap_mm", "ml_mm", "ie_deg", "slope_deg"):
        if position is not None:
            out[f"[implant.position] {name}"] = float(getattr(position, name))
    ap, ie = np.abs(bc.targets["ap"]), np.abs(bc.targets["ie"])
    if bc.modes["ap"] == "force":
        out["largest AP force"] = float(ap.max())
    else:
        out["largest AP displacement"] = float(ap.max())
    if bc.modes["ie"] == "force":
        out["largest IE torque"] = float(ie.max())
    else:
        out["largest IE rotation"] = float(ie.max())
    return out


def check_bounds(s, *, refuse: bool = False) -> None:
    """Friction, modulus, loads and positions of a setup against :data:`TESTED_BOUNDS`. Outside them: with
    ``refuse`` (``warpwear run`` of the built-in implant, the 5-Mc job the bounds are about) a
    :class:`~warpwear.errors.ConfigError` with the reason; otherwise (a contact cycle, a sensitivity, a
    user's implant whose own bounds are unknown) a warning in the log, and the job goes on."""
    control = s.bc.modes["ap"]
    refuse = refuse and s.config.implant.kind == "builtin"
    for name, value in _quantities(s).items():
        b = TESTED_BOUNDS.get(f"{name}|{control}") or TESTED_BOUNDS.get(f"{name}|any")
        if b is None or b.low <= value <= b.high:
            continue
        unit = f" {b.unit}" if b.unit else ""
        msg = (
            f"{name} = {value:.4g}{unit} is outside [{b.low:g}, {b.high:g}]{unit}, the range over which a "
            f"5-million-cycle job of the built-in implant runs under {control} control: {b.why}"
        )
        if refuse:
            raise ConfigError(f"{msg}; {_OFF_BOUNDS}")
        log.warning(
            "%s (warning only: %s)", msg, "a user implant" if s.config.implant.kind == "mesh" else "not a wear run"
        )


def _file_coordinates(frame, point_mm: np.ndarray) -> list[float]:
    """``point_mm`` (a part's frame, mm) back in the coordinates and units of its file (``frame``: the
    part's :class:`~warpwear.geometry.mesh_io.MeshFrame`), rounded to 0.01 as a value to type in the
    configuration (``+ 0.0``: no ``-0.0``)."""
    return [round(float(c), 2) + 0.0 for c in np.linalg.solve(frame.transform(), np.append(point_mm, 1.0))[:3]]


def _check_femur_origin(s) -> None:
    """Refuse a declared ``femur_origin`` away from the flexion axis that the seating fits to the condyles
    (:func:`warpwear.geometry.placement.fit_flexion_axis`, in the implant's report)."""
    cfg = s.config.implant
    report = getattr(s.implant, "report", {}) or {}
    axis, frame = report.get("flexion_axis"), report.get("femur_frame")
    if axis is None or frame is None:
        return
    mid = np.asarray(axis.midpoint_mm, dtype=float)  # in the femoral frame: the origin is (0, 0, 0)
    off = float(np.hypot(mid[0], mid[2]))
    if off <= s.config.checks.femur_origin_tolerance_mm:
        return
    fitted = _file_coordinates(frame, mid)
    raise MeshError(
        f"[implant] femur_origin = {list(frame.origin)} is {off:.1f} mm from the flexion axis fitted to the "
        f"condyles of {cfg.femur_file} (its midpoint is at {fitted} in file coordinates and units): the femur "
        "would flex about another axis and roll over the inlay (10 mm off gives +23 % AP range, issue 11). Set "
        f"femur_origin = {fitted}, or leave it out to have it fitted; for a design whose condyles fit no one "
        "axis, raise [checks] femur_origin_tolerance_mm"
    )


def _check_inlay_origin(s) -> None:
    """Refuse a declared ``inlay_origin`` away from the midpoint of the two dish minima (the tibial origin
    the seating would find, :func:`warpwear.geometry.placement.dish_minima`): the tibia would rotate and
    carry the axial force about another point (an 8 mm medial offset runs silently otherwise)."""
    cfg = s.config.implant
    report = getattr(s.implant, "report", {}) or {}
    minima, frame = report.get("dish_minima_mm"), report.get("inlay_frame")
    if cfg.inlay_origin is None or minima is None or frame is None:
        return
    mid = np.asarray(minima, dtype=float).mean(axis=0)  # in the tibial frame: the origin is (0, 0, 0)
    off = float(np.linalg.norm(mid))
    if off <= s.config.checks.inlay_origin_tolerance_mm:
        return
    found = _file_coordinates(frame, mid)
    raise MeshError(
        f"[implant] inlay_origin = {list(frame.origin)} is {off:.1f} mm (AP {mid[0]:+.1f}, ML {mid[1]:+.1f}, "
        f"vertical {mid[2]:+.1f} mm) from the midpoint of the two dish minima of {cfg.inlay_file} (at {found} in "
        "file coordinates and units), where warpwear puts the tibial origin: the tibia would rotate and take "
        f"its loads about another point. Set inlay_origin = {found}, or "
        "leave it out to have it found; for a design whose tibial origin is meant elsewhere, raise [checks] "
        "inlay_origin_tolerance_mm"
    )


def check_setup(s, *, bounds: str | None = "warn", femur: bool = True) -> None:
    """The checks of a built :class:`~warpwear.build.Setup` that ``[checks]`` enables: the tested bounds
    (``bounds``: ``"warn"``, ``"refuse"`` or ``None``, see :func:`check_bounds`) and the femoral axis of a
    user's femur (with ``femur``)."""
    if bounds and s.config.checks.tested_bounds:
        check_bounds(s, refuse=bounds == "refuse")
    if femur and s.config.implant.kind == "mesh":
        _check_femur_origin(s)
        _check_inlay_origin(s)
