"""The ``warpwear contact`` job: one cycle of contact mechanics of a configuration, and its results folder.

Files written (the folder appears whole or not at all):

* ``config.toml``: the resolved configuration (every value, defaults included);
* ``summary.json``: headline figures (peak pressure, contact area, residuals, AP and IE ranges, ...);
* ``kinematics.csv``: kinematics and loads per increment;
* ``cycle.png``: 2x2 figure of kinematics and loads over the cycle;
* ``pressure_maps.png`` and ``pressure_<percent>.png``: pressure on the inlay at chosen increments;
* ``pressure.pvd`` + ``pressure_NNNN.vtu``: the same for ParaView (time = percent of the cycle).

Units: mm, N, MPa, N m, deg, s.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .config import Config
from .contact.cycle import ContactCycleResult, contact_model_for, solve_contact_cycle
from .warp_runtime import resolve_device

__all__ = ["run_contact", "write_contact_results", "cycle_columns"]


def run_contact(
    config: Config | None = None, *, out_dir: str | Path | None = None, device: str | None = None, progress=None
) -> ContactCycleResult:
    """Solve one cycle of contact mechanics for ``config`` (default: built-in implant, ISO 14243-1).

    With ``out_dir`` the results folder is written (see the module docstring). ``device`` overrides the
    configuration's (``cpu``, ``cuda:0``).
    """
    t0 = time.perf_counter()
    config = config or Config.default()
    dev = resolve_device(device or config.device)
    implant = config.implant.build()
    bc = config.loading.boundary_conditions()
    model = contact_model_for(implant, config.contact, dev)
    result = solve_contact_cycle(model, bc, config.solver, progress=progress)
    result.extras["implant"] = implant
    result.extras["config"] = config.replace(device=dev)
    result.runtime_s = time.perf_counter() - t0
    if out_dir is not None:
        write_contact_results(result, out_dir)
    return result


def cycle_columns(result: ContactCycleResult) -> dict[str, np.ndarray]:
    """Kinematics and loads per increment, as named CSV columns."""
    kin = result.kinematics
    app = result.applied
    res = result.resultants
    F = result.contact_force_N
    restr = result.restraint
    cols = {
        "percent": result.percent,
        "time_s": np.asarray(result.bc.time_s),
        **kin,
        "applied_axial_force_N": app["axial_force_N"],
        "applied_ap_force_N": app["ap_force_N"],
        "applied_ie_torque_Nm": app["ie_torque_Nm"],
        "contact_axial_force_N": -F[:, 2],
        "contact_ap_force_N": F[:, 0],
        "contact_ml_force_N": F[:, 1],
        "contact_ie_torque_Nm": result.contact_ie_torque_Nm,
        "restraint_ap_force_N": restr["ap_force_N"],
        "restraint_ie_torque_Nm": restr["ie_torque_Nm"],
    }
    for c, name in enumerate(("lateral", "medial")):
        cols[f"{name}_axial_force_N"] = -res.force_N[:, c, 2]
        cols[f"{name}_cop_ap_mm"] = res.centre_of_pressure_mm[:, c, 0]
        cols[f"{name}_cop_ml_mm"] = res.centre_of_pressure_mm[:, c, 1]
        cols[f"{name}_contact_area_mm2"] = res.contact_area_mm2[:, c]
        cols[f"{name}_peak_pressure_MPa"] = res.peak_pressure_MPa[:, c]
    cols["contact_area_mm2"] = result.contact_area_mm2
    cols["peak_pressure_MPa"] = result.peak_pressure_MPa
    cols["force_residual_N"] = np.abs(
        result.solution.residual[:, [j for j, d in enumerate(result.solution.free) if d < 3]]
    ).max(axis=1)
    cols["newton_iteration_converged"] = result.solution.increment_iterations
    return cols


def _map_increments(result: ContactCycleResult, percents) -> list[int]:
    pct = result.percent
    return sorted({int(np.argmin(np.abs(((pct - p) + 50.0) % 100.0 - 50.0))) for p in percents})


def cycle_figure(result: ContactCycleResult):
    """The 2x2 figure of kinematics and loads over the cycle."""
    from .io import figure_cycle_2x2

    kin, app, res = result.kinematics, result.applied, result.resultants
    F = result.contact_force_N
    panels = [
        {
            "title": "Flexion and IE rotation",
            "ylabel": "Angle [deg]",
            "series": [
                {"label": "flexion", "values": kin["flexion_deg"]},
                {"label": "IE (internal +)", "values": kin["ie_deg"]},
                {"label": "VV (varus +)", "values": kin["vv_deg"], "style": ":"},
            ],
        },
        {
            "title": "AP translation of the tibia",
            "ylabel": "AP [mm] (anterior +)",
            "series": [{"label": "AP", "values": kin["ap_mm"]}],
        },
        {
            "title": "Axial force",
            "ylabel": "Force [N]",
            "series": [
                {"label": "applied", "values": app["axial_force_N"], "style": "--"},
                {"label": "contact, total", "values": -F[:, 2]},
                {"label": "medial", "values": -res.force_N[:, 1, 2]},
                {"label": "lateral", "values": -res.force_N[:, 0, 2]},
            ],
        },
        {
            "title": "AP force and IE torque on the tibia",
            "ylabel": "AP force [N]",
            "series": [
                {"label": "AP applied", "values": np.nan_to_num(app["ap_force_N"]), "style": "--"},
                {"label": "AP contact", "values": F[:, 0]},
            ],
            "ylabel_right": "IE torque [N m]",
            "series_right": [
                {"label": "IE applied", "values": np.nan_to_num(app["ie_torque_Nm"]), "style": "--"},
                {"label": "IE contact", "values": result.contact_ie_torque_Nm},
            ],
        },
    ]
    return figure_cycle_2x2(result.percent, panels)


def write_contact_results(result: ContactCycleResult, out_dir: str | Path) -> Path:
    """Write the results folder of a contact cycle (whole or not at all); returns its path."""
    from .io import (
        figure_surface_map,
        figure_surface_maps,
        result_folder,
        save_figure,
        write_csv,
        write_json,
        write_toml,
        write_vtu_series,
    )

    config: Config = result.extras.get("config") or Config.default()
    implant = result.extras.get("implant")
    out = Path(out_dir)
    inlay = result.inlay
    incs = _map_increments(result, config.output.pressure_map_percent)
    with result_folder(out) as tmp:
        write_toml(tmp / "config.toml", config.to_dict())
        summary = result.summary()
        if implant is not None:
            summary["implant"] = implant.description
        write_json(tmp / "summary.json", summary)
        write_csv(tmp / "kinematics.csv", cycle_columns(result))
        if config.output.figures:
            save_figure(cycle_figure(result), tmp / "cycle.png")
            p = result.fields.pressure_MPa
            xy = inlay.points[:, :2]
            outline = implant.outline_xy if implant is not None else None
            vmax = float(max(p[incs].max(), 1e-9))
            titles = [f"{result.percent[k]:.1f} % of the cycle" for k in incs]
            save_figure(
                figure_surface_maps(
                    xy,
                    inlay.triangles,
                    [p[k] for k in incs],
                    titles,
                    label="Contact pressure [MPa]",
                    outline_xy=outline,
                    side=inlay.knee_side,
                    cmap="inferno",
                ),
                tmp / "pressure_maps.png",
            )
            for k, title in zip(incs, titles, strict=True):
                save_figure(
                    figure_surface_map(
                        xy,
                        inlay.triangles,
                        p[k],
                        title=f"Contact pressure, {title}",
                        label="Contact pressure [MPa]",
                        vmin=0.0,
                        vmax=vmax,
                        outline_xy=outline,
                        side=inlay.knee_side,
                        cmap="inferno",
                    ),
                    tmp / f"pressure_{result.percent[k]:05.1f}pct.png",
                )
        if config.output.vtu:
            f = result.fields
            steps = [
                {
                    "pressure_MPa": f.pressure_MPa[k],
                    "penetration_mm": f.penetration_mm[k].clip(-1.0, None),
                    "contact_fraction": f.contact_fraction[k],
                    "slip_mm": f.slip_mm[k],
                    "thickness_mm": inlay.thickness,
                    "condyle": inlay.condyle.astype(float),
                }
                for k in incs
            ]
            write_vtu_series(
                tmp, "pressure", inlay.points, inlay.triangles, steps, [float(result.percent[k]) for k in incs]
            )
    return out
