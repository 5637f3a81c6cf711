"""The figures a wear study is cited by, per condyle, and the warnings that say when a result is suspect.

Per wear step (:func:`step_metrics`): the wear volume of each condyle, the deepest wear and where it is,
the largest fraction of the contact force carried within ``rim_band_mm`` of the rim (the edge of the
articulating surface) and the smallest share of the contact force carried by either condyle (lift-off).
Over a run (:func:`run_warnings`): a warning for each limit of :class:`~warpwear.wear.state.RunParams`
that a step crossed, with the worst step, in the words a reviewer would use.

The warning limits and their sources:

* ``pressure_warning_MPa = 34``: the contact pressure at which the polyethylene starts to yield under the
  surface, ``sigma_y / 0.62``. ``sigma_y = 21 MPa``: ISO 5834-2 sets a minimum tensile stress at yield of
  implant-grade UHMWPE (clause 7.4, read); the 21 MPa of its Table 1 for type 1 material is a lead (the
  table was not retrieved). 0.62: the largest von Mises stress under a Hertzian circular contact is
  about 0.62 times its peak pressure (Johnson, Contact Mechanics, 1985; lead: recalled). Retrievals tie
  contact stress above yield to pitting and delamination (Collier et al., Clin Orthop 1991, abstract:
  "contact stress in several noncongruent designs was found to exceed the yield strength of
  polyethylene", read). The elastic foundation over-predicts peak pressure by up to 30 % against FE
  (Halloran et al. 2005, INPUTS.md), so the warning is conservative.
* ``rim_load_warning_fraction = 0.10`` of the contact force within ``rim_band_mm = 2`` mm of the rim:
  edge loading (a stated limit, lead). The solver stops the run at ``[solver] edge_load_limit`` (50 %).
* ``liftoff_warning_fraction = 0.02``: a condyle carrying less than 2 % of the contact force has lifted
  off (stated limit, lead).

Units: mm, mm^3, N, MPa.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CONDYLES",
    "condyle_volumes",
    "deepest_point",
    "rim_load_fraction",
    "condyle_shares",
    "step_metrics",
    "run_warnings",
    "warning_kinds",
]

#: Condyle names in the order of :attr:`InlaySurface.condyle` (0 lateral, 1 medial).
CONDYLES = ("lateral", "medial")


def condyle_volumes(areas: np.ndarray, depth_mm: np.ndarray, condyle: np.ndarray) -> tuple[float, float]:
    """Volume [mm^3] of a depth field (N,) [mm] on the lateral and the medial plateau.

    The two are the same sum as ``areas @ depth_mm`` split by the condyle label, so they add up to the
    total to round-off.
    """
    per_node = np.asarray(areas) * np.asarray(depth_mm)
    medial = np.asarray(condyle) == 1
    return float(per_node[~medial].sum()), float(per_node[medial].sum())


def deepest_point(points: np.ndarray, depth_mm: np.ndarray, condyle: np.ndarray) -> dict:
    """The node of largest depth: ``depth_mm``, its ``x_mm``, ``y_mm`` (tibial frame, anterior and left
    +) and its ``condyle`` name."""
    i = int(np.argmax(depth_mm))
    return {
        "depth_mm": float(depth_mm[i]),
        "x_mm": float(points[i, 0]),
        "y_mm": float(points[i, 1]),
        "condyle": CONDYLES[int(condyle[i])],
    }


def _normal_load(fields) -> np.ndarray:
    """Magnitude of the normal contact force of every node and increment [N], (K, N)."""
    f = np.asarray(fields.normal_force_N)
    return np.sqrt(f[..., 0] ** 2 + f[..., 1] ** 2 + f[..., 2] ** 2)  # 3x faster than einsum (21 ms a step)


def rim_load_fraction(fields, inlay, band_mm: float, load: np.ndarray | None = None) -> np.ndarray:
    """Fraction of the normal contact force carried by nodes within ``band_mm`` of the rim (the edge of
    the articulating surface, :attr:`InlaySurface.edge_distance`), per increment (K,). ``load``: the
    nodal normal loads (K, N) [N] if already computed."""
    load = _normal_load(fields) if load is None else load
    near = np.asarray(inlay.edge_distance) <= band_mm
    total = load.sum(axis=1)
    return np.where(total > 0, load[:, near].sum(axis=1) / np.maximum(total, 1e-300), 0.0)


def condyle_shares(fields, inlay, load: np.ndarray | None = None) -> np.ndarray:
    """Share of the normal contact force carried by the lateral and the medial condyle, (K, 2)."""
    load = _normal_load(fields) if load is None else load
    medial = np.asarray(inlay.condyle) == 1
    parts = np.stack([load[:, ~medial].sum(axis=1), load[:, medial].sum(axis=1)], axis=1)
    total = parts.sum(axis=1, keepdims=True)
    return np.where(total > 0, parts / np.maximum(total, 1e-300), 0.5)


def step_metrics(cycle, base_inlay, wear_mm: np.ndarray, rim_band_mm: float) -> dict:
    """The per-step figures of :class:`~warpwear.wear.state.StepRecord` from the contact cycle of the
    step and the wear depth (N,) [mm] at its end (on the original surface ``base_inlay``)."""
    lateral, medial = condyle_volumes(base_inlay.areas, wear_mm, base_inlay.condyle)
    deep = deepest_point(base_inlay.points, wear_mm, base_inlay.condyle)
    load = _normal_load(cycle.fields)
    shares = condyle_shares(cycle.fields, cycle.inlay, load)
    medial_nodes = np.asarray(cycle.inlay.condyle) == 1
    peak = np.asarray(cycle.fields.pressure_MPa).max(axis=0)
    return {
        "wear_volume_lateral_mm3": lateral,
        "wear_volume_medial_mm3": medial,
        "max_wear_x_mm": deep["x_mm"],
        "max_wear_y_mm": deep["y_mm"],
        "max_wear_condyle": deep["condyle"],
        "peak_pressure_lateral_MPa": float(peak[~medial_nodes].max(initial=0.0)),
        "peak_pressure_medial_MPa": float(peak[medial_nodes].max(initial=0.0)),
        "rim_load_fraction": float(rim_load_fraction(cycle.fields, cycle.inlay, rim_band_mm, load).max()),
        "min_condyle_load_fraction": float(shares.min()),
    }


def _worst(history, key: str, largest: bool = True):
    values = np.array([getattr(r, key) for r in history], dtype=float)
    if np.all(np.isnan(values)):  # records of a checkpoint written before the figure existed
        return float("nan"), history[-1].step
    i = int(np.nanargmax(values) if largest else np.nanargmin(values))
    return float(values[i]), history[i].step


def run_warnings(history: list, run) -> list[str]:
    """One sentence per warning limit of ``run`` (:class:`RunParams`) that a step of ``history`` crossed;
    empty when the run is clean."""
    return list(warning_kinds(history, run).values())


def warning_kinds(history: list, run) -> dict[str, str]:
    """Kind (``"pressure"``, ``"edge_loading"``, ``"liftoff"``) -> sentence of :func:`run_warnings`."""
    out: dict[str, str] = {}
    if not history:
        return out
    p, step = _worst(history, "peak_pressure_MPa")
    if p > run.pressure_warning_MPa:
        out["pressure"] = (
            f"peak contact pressure {p:.1f} MPa (wear step {step}) exceeds the yield-level pressure of UHMWPE, "
            f"{run.pressure_warning_MPa:g} MPa ([run] pressure_warning_MPa): the polyethylene would yield under "
            "the surface, which the elastic foundation does not model; check the component position and the "
            "loading (rim contact, prescribed motion the design cannot follow)"
        )
    f, step = _worst(history, "rim_load_fraction")
    if f > run.rim_load_warning_fraction:
        out["edge_loading"] = (
            f"edge loading: {100 * f:.0f} % of the contact force (wear step {step}) is carried within "
            f"{run.rim_band_mm:g} mm of the rim of the inlay (limit {100 * run.rim_load_warning_fraction:.0f} %, "
            "[run] rim_load_warning_fraction): the wear map and rate of such a run are those of edge contact"
        )
    s, step = _worst(history, "min_condyle_load_fraction", largest=False)
    if s < run.liftoff_warning_fraction:
        out["liftoff"] = (
            f"condylar lift-off: one condyle carries {100 * s:.1f} % of the contact force (wear step {step}; "
            f"limit {100 * run.liftoff_warning_fraction:g} %, [run] liftoff_warning_fraction): the load is on "
            "one plateau"
        )
    return out
