"""Matplotlib figures of a gait cycle and of fields on the inlay surface.

Every function returns a :class:`matplotlib.figure.Figure` and never shows it; :func:`save_figure`
writes one atomically and closes it. If no matplotlib backend has been chosen (by ``MPLBACKEND``,
``matplotlibrc`` or :func:`matplotlib.use`), the non-interactive Agg backend is selected, so the
figures work on a headless machine; a backend the user chose is left alone.

Units: mm, N, MPa, s, deg; axis labels and colorbar labels should say theirs.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .files import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["figure_cycle_2x2", "figure_surface_map", "figure_surface_maps", "save_figure"]

#: Axis labels of the top view of the inlay (see :func:`figure_surface_map`).
ML_LABEL = {"right": "ML [mm] (medial <- -> lateral)", "left": "ML [mm] (lateral <- -> medial)"}
AP_LABEL = "AP [mm] (anterior up)"
CYCLE_LABEL = "Gait cycle [%]"


def _pyplot():
    import matplotlib

    # rcParams._get_backend_or_none is private; where it is missing, do not override anything.
    get_backend = getattr(matplotlib.rcParams, "_get_backend_or_none", None)
    if get_backend is not None and get_backend() is None and "MPLBACKEND" not in os.environ:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------------------------------
# Gait cycle
# --------------------------------------------------------------------------------------------------


def _series_values(series: Mapping, k: int, where: str) -> np.ndarray:
    if "values" not in series:
        raise ValueError(f"{where} has no 'values'")
    v = np.asarray(series["values"], dtype=np.float64)
    if v.shape != (k,):
        label = series.get("label", "")
        raise ValueError(f"{where} ({label!r}) has shape {v.shape}; expected ({k},) like percent")
    return v


def _plot_series(ax, percent, series: Sequence[Mapping], where: str) -> list:
    lines = []
    for j, s in enumerate(series):
        v = _series_values(s, len(percent), f"{where}[{j}]")
        args = (s["style"],) if s.get("style") else ()
        kwargs: dict[str, Any] = {"label": s.get("label", f"series {j}")}
        if s.get("color") is not None:
            kwargs["color"] = s["color"]
        lines += ax.plot(percent, v, *args, **kwargs)
    return lines


def figure_cycle_2x2(percent, panels: Sequence[Mapping]) -> Figure:
    """Plot kinematics and loads over the gait cycle in a 2x2 grid; return the figure.

    Parameters
    ----------
    percent:
        Percent of the cycle of each sample, shape (K,), within 0..100.
    panels:
        Exactly four panels, filled row by row. Each is a mapping with ``"title"``, ``"ylabel"`` and
        ``"series"``, a list of ``{"label": str, "values": (K,) array, "style": optional format string
        such as "--" or "o-", "color": optional}``. Optional ``"series_right"`` (same form) is drawn
        against a twin y axis labelled ``"ylabel_right"``, e.g. a force [N] next to an angle [deg].

    Every panel has the x axis 'Gait cycle [%]' from 0 to 100, a grid and one legend for both of its
    y axes. Colours run on across the two y axes of a panel, so no two series share one.
    """
    plt = _pyplot()
    x = np.asarray(percent, dtype=np.float64)
    if x.ndim != 1 or len(x) < 2:
        raise ValueError(f"percent must have shape (K,) with K >= 2, got {x.shape}")
    panels = list(panels)
    if len(panels) != 4:
        raise ValueError(f"figure_cycle_2x2 needs exactly 4 panels, got {len(panels)}")
    colors = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0", "C1", "C2", "C3"])

    fig, axes = plt.subplots(2, 2, figsize=(11.0, 7.5))
    for i, (ax, panel) in enumerate(zip(axes.flat, panels, strict=True)):
        where = f"panels[{i}]"
        if "series" not in panel:
            raise ValueError(f"{where} has no 'series'")
        ax.set_title(panel.get("title", ""))
        ax.set_ylabel(panel.get("ylabel", ""))
        ax.set_xlabel(CYCLE_LABEL)
        ax.set_xlim(0.0, 100.0)
        ax.set_xticks(np.arange(0, 101, 20))
        ax.grid(True, alpha=0.4)
        lines = _plot_series(ax, x, panel["series"], f"{where}['series']")
        right = panel.get("series_right")
        if right:
            ax2 = ax.twinx()
            n_left = len(panel["series"])
            ax2.set_prop_cycle(color=colors[n_left % len(colors) :] + colors[: n_left % len(colors)])
            lines += _plot_series(ax2, x, right, f"{where}['series_right']")
            ax2.set_ylabel(panel.get("ylabel_right", ""))
        if lines:
            ax.legend(lines, [ln.get_label() for ln in lines], fontsize="small", loc="best")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------------------------------
# Surface maps
# --------------------------------------------------------------------------------------------------


def _triangulation(points_xy, triangles, values=None):
    """Triangulation in plot coordinates (horizontal = tibial y, vertical = tibial x)."""
    from matplotlib.tri import Triangulation

    p = np.asarray(points_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points_xy must have shape (N, 2) holding (x, y) [mm], got {p.shape}")
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles must have shape (T, 3), got {t.shape}")
    t = t.astype(np.int64)
    if t.size and (t.min() < 0 or t.max() >= len(p)):
        raise ValueError(f"triangles index vertices {t.min()}..{t.max()} but there are {len(p)} points")
    return Triangulation(p[:, 1], p[:, 0], t)


def _values(values, n: int, where: str = "values") -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (n,):
        raise ValueError(f"{where} must have one value per point, shape ({n},), got {v.shape}")
    return v


def _limits(fields: Sequence[np.ndarray], vmin, vmax, symmetric: bool) -> tuple[float, float]:
    finite = np.concatenate([f[np.isfinite(f)] for f in fields]) if fields else np.zeros(0)
    lo = float(vmin) if vmin is not None else (float(finite.min()) if finite.size else 0.0)
    hi = float(vmax) if vmax is not None else (float(finite.max()) if finite.size else 1.0)
    if symmetric:
        m = max(abs(lo), abs(hi))
        lo, hi = -m, m
    if hi == lo:
        # A constant field still needs a non-empty colour range.
        pad = 1.0 if hi == 0 else abs(hi) * 1e-3
        if vmin is None:
            lo -= pad
        if vmax is None:
            hi += pad
    return lo, hi


def _draw_surface(
    ax,
    tri,
    values: np.ndarray,
    *,
    title: str,
    cmap,
    vmin: float,
    vmax: float,
    outline_xy,
    annotate_condyles,
    side: str,
):
    # Gouraud shading interpolates within a triangle; one NaN vertex would smear, so such triangles are hidden.
    bad = ~np.isfinite(values)
    if bad.any():
        tri.set_mask(bad[tri.triangles].any(axis=1))
        values = np.where(bad, 0.0, values)
    mappable = ax.tripcolor(tri, values, shading="gouraud", cmap=cmap, vmin=vmin, vmax=vmax)
    if outline_xy is not None:
        o = np.asarray(outline_xy, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != 2:
            raise ValueError(f"outline_xy must have shape (M, 2) holding (x, y) [mm], got {o.shape}")
        ax.plot(o[:, 1], o[:, 0], color="k", lw=1.0)
    ax.set_aspect("equal")
    # Horizontal axis = tibial y, inverted: the view from above with anterior up puts +y (medial of a
    # right knee) on the left, and tick labels stay the frame's own y coordinates.
    if not ax.xaxis_inverted():
        ax.invert_xaxis()
    ax.set_xlabel(ML_LABEL[side])
    ax.set_ylabel(AP_LABEL)
    # The condyle labels sit just above the frame, between it and the title.
    ax.set_title(title, pad=16 if annotate_condyles else 6)
    if annotate_condyles:
        _annotate_condyles(ax, tri.x, side)
    return mappable


def _annotate_condyles(ax, y: np.ndarray, side: str) -> None:
    from matplotlib.transforms import blended_transform_factory

    mid = 0.5 * (y.min() + y.max())
    positive, negative = ("medial", "lateral") if side == "right" else ("lateral", "medial")
    trans = blended_transform_factory(ax.transData, ax.transAxes)
    for text, half in ((positive, y[y > mid]), (negative, y[y < mid])):
        if half.size:
            ax.text(
                float(np.median(half)),
                1.01,
                text,
                transform=trans,
                ha="center",
                va="bottom",
                fontsize="small",
            )


def _panel_size(tri, width: float) -> tuple[float, float]:
    """Figure inches of one map panel whose height follows the AP/ML extent of the inlay (equal aspect)."""
    ml = float(np.ptp(tri.x)) or 1.0
    ap = float(np.ptp(tri.y)) or 1.0
    # Room for title, condyle labels, axis labels and ticks on top of the drawn map.
    return width, width * float(np.clip(ap / ml, 0.25, 4.0)) + 1.3


def _check_side(side: str) -> str:
    if side not in ML_LABEL:
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return side


def figure_surface_map(
    points_xy,
    triangles,
    values,
    *,
    title: str,
    label: str,
    cmap: Any = "viridis",
    vmin: float | None = None,
    vmax: float | None = None,
    outline_xy=None,
    annotate_condyles: bool = True,
    symmetric: bool = False,
    side: str = "right",
) -> Figure:
    """Top view of a field on the inlay surface; return the figure.

    Convention: the view from above (superior) of the tibial frame. ``points_xy[:, 0]`` is tibial
    ``x`` [mm] (anterior), drawn upwards; ``points_xy[:, 1]`` is tibial ``y`` [mm], drawn along the
    horizontal axis *inverted*, so +y (the patient's left: medial for the default right knee) is on
    the left of the page and the tick labels are the frame's own y values. Axis labels are
    'ML [mm] (medial <- -> lateral)' and 'AP [mm] (anterior up)'; ``side="left"`` swaps the words
    medial and lateral for a left knee.

    Parameters
    ----------
    points_xy:
        (x, y) of each surface vertex [mm], shape (N, 2).
    triangles:
        0-based vertex indices, shape (T, 3).
    values:
        Field at each vertex, shape (N,) (e.g. wear depth [mm], pressure [MPa]), drawn with Gouraud
        shading. Triangles with a NaN vertex are left blank.
    title, label:
        Axes title and colorbar label (with its unit).
    cmap, vmin, vmax:
        Colour map and colour limits (default: the finite range of ``values``).
    outline_xy:
        Optional (M, 2) polyline of (x, y) [mm], e.g. the rim of the inlay, drawn in black.
    annotate_condyles:
        Write 'medial' and 'lateral' over the two plateaus (the halves either side of the ML middle).
    symmetric:
        For deviation maps: limits ``-m..m`` with ``m`` the largest of ``|vmin|``, ``|vmax|``, and a
        diverging colour map (``"RdBu_r"`` unless ``cmap`` is given) with white at 0.
    """
    plt = _pyplot()
    _check_side(side)
    tri = _triangulation(points_xy, triangles)
    v = _values(values, len(tri.x))
    if symmetric and cmap == "viridis":
        cmap = "RdBu_r"
    lo, hi = _limits([v], vmin, vmax, symmetric)
    w, h = _panel_size(tri, 5.0)
    fig, ax = plt.subplots(figsize=(w + 1.3, h), layout="constrained")
    mappable = _draw_surface(
        ax,
        tri,
        v,
        title=title,
        cmap=cmap,
        vmin=lo,
        vmax=hi,
        outline_xy=outline_xy,
        annotate_condyles=annotate_condyles,
        side=side,
    )
    fig.colorbar(mappable, ax=ax, label=label)
    return fig


def figure_surface_maps(
    points_xy,
    triangles,
    fields: Sequence,
    titles: Sequence[str],
    *,
    label: str,
    ncols: int = 3,
    shared_scale: bool = True,
    **kw,
) -> Figure:
    """Small multiples of fields on one inlay surface; return the figure.

    Each of ``fields`` (shape (N,) each) is drawn as in :func:`figure_surface_map` (same view
    convention) with its entry of ``titles``, ``ncols`` panels to a row. With ``shared_scale`` all
    panels share one colour range (``vmin``/``vmax`` if given, else the finite range of all fields)
    and one colorbar labelled ``label``, so the panels can be compared by colour; otherwise each
    panel has its own range and colorbar. Other keywords (``cmap``, ``vmin``, ``vmax``,
    ``outline_xy``, ``annotate_condyles``, ``symmetric``, ``side``) are those of
    :func:`figure_surface_map`.
    """
    allowed = {"cmap", "vmin", "vmax", "outline_xy", "annotate_condyles", "symmetric", "side"}
    unknown = set(kw) - allowed
    if unknown:
        raise TypeError(
            f"figure_surface_maps got unexpected keyword(s) {sorted(unknown)}; allowed: {sorted(allowed)}"
        )
    plt = _pyplot()
    fields = list(fields)
    titles = list(titles)
    if not fields:
        raise ValueError("figure_surface_maps needs at least one field")
    if len(titles) != len(fields):
        raise ValueError(f"got {len(fields)} fields but {len(titles)} titles; give one title per field")
    if int(ncols) < 1:
        raise ValueError(f"ncols must be >= 1, got {ncols}")
    side = _check_side(kw.get("side", "right"))
    symmetric = bool(kw.get("symmetric", False))
    cmap = kw.get("cmap", "RdBu_r" if symmetric else "viridis")
    base = _triangulation(points_xy, triangles)
    values = [_values(f, len(base.x), f"fields[{i}]") for i, f in enumerate(fields)]
    ncols = min(int(ncols), len(values))
    nrows = -(-len(values) // ncols)
    if shared_scale:
        shared = _limits(values, kw.get("vmin"), kw.get("vmax"), symmetric)

    w, h = _panel_size(base, 3.6)
    colorbar_w = 1.0 if shared_scale else 1.0 * ncols
    fig = plt.figure(figsize=(w * ncols + colorbar_w, h * nrows), layout="constrained")
    axes, mappables = [], []
    for i, (v, title) in enumerate(zip(values, titles, strict=True)):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        lo, hi = shared if shared_scale else _limits([v], kw.get("vmin"), kw.get("vmax"), symmetric)
        # Each panel gets its own Triangulation: the NaN mask of one field must not blank another.
        from matplotlib.tri import Triangulation

        tri = Triangulation(base.x, base.y, base.triangles)
        m = _draw_surface(
            ax,
            tri,
            v,
            title=title,
            cmap=cmap,
            vmin=lo,
            vmax=hi,
            outline_xy=kw.get("outline_xy"),
            annotate_condyles=kw.get("annotate_condyles", True),
            side=side,
        )
        axes.append(ax)
        mappables.append(m)
        if not shared_scale:
            fig.colorbar(m, ax=ax, label=label)
    if shared_scale:
        fig.colorbar(mappables[0], ax=axes, label=label)
    return fig


# --------------------------------------------------------------------------------------------------
# Saving
# --------------------------------------------------------------------------------------------------


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save ``fig`` atomically (temporary file in the same folder, then :func:`os.replace`) and close it.

    The format follows the suffix of ``path`` (``.png``, ``.pdf``, ``.svg``, ...). The figure is
    closed even if saving fails, so a loop over many figures does not accumulate them; return
    ``path``.
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if not fmt:
        raise ValueError(f"cannot tell the image format of {str(path)!r}: give it a suffix such as .png")
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=fmt)
    finally:
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:
            plt.close(fig)
    return path
