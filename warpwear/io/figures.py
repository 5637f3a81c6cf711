"""Matplotlib figures of a gait cycle, and saving any figure (the maps on the inlay are in :mod:`.maps`).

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

__all__ = ["figure_cycle_2x2", "save_figure", "figure_bytes"]

CYCLE_LABEL = "Gait cycle [%]"
#: The saved area is the drawn area (labels, ticks, legends, colorbars), not the figure's nominal size:
#: a long tick label (a cause name, a parameter) is never cut off at the edge of the image.
_SAVE_AREA = {"bbox_inches": "tight", "pad_inches": 0.08}


def _pyplot():
    import matplotlib

    # rcParams._get_backend_or_none is private; where it is missing, do not override anything.
    get_backend = getattr(matplotlib.rcParams, "_get_backend_or_none", None)
    if get_backend is not None and get_backend() is None and "MPLBACKEND" not in os.environ:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def import_pyplot_in_background():
    """Import pyplot (0.7 s on a 2-core CPU) on a daemon thread, for a job that draws its figures after
    work which leaves the interpreter free (XLA, Warp launches); returns the thread. A later
    :func:`_pyplot` waits on the module's import lock if the thread has not finished."""
    import threading

    thread = threading.Thread(target=_pyplot, name="import pyplot", daemon=True)
    thread.start()
    return thread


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


def figure_cycle_2x2(percent, panels: Sequence[Mapping], *, title: str | None = None) -> Figure:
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

    title:
        Optional title over the four panels (e.g. which cycle of a wear run this is).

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
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------------------------------
# Saving
# --------------------------------------------------------------------------------------------------


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save ``fig`` atomically (temporary file in the same folder, then :func:`os.replace`) and close it.

    The format follows the suffix of ``path`` (``.png``, ``.pdf``, ``.svg``, ...). The image holds
    everything drawn, however the figure was laid out (``bbox_inches="tight"``): axis labels and tick
    labels that stick out of the figure's nominal size are kept, not clipped. The figure is closed even
    if saving fails, so a loop over many figures does not accumulate them; return ``path``.
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if not fmt:
        raise ValueError(f"cannot tell the image format of {str(path)!r}: give it a suffix such as .png")
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=fmt, **_SAVE_AREA)
    finally:
        _close(fig)
    return path


def figure_bytes(fig: Figure, fmt: str = "png", dpi: int = 150) -> bytes:
    """The image of ``fig`` as bytes (``png`` or ``svg``, drawn area as :func:`save_figure` keeps it), and
    close the figure; for embedding in a self-contained HTML report."""
    import io

    buf = io.BytesIO()
    try:
        fig.savefig(buf, dpi=dpi, format=fmt, **_SAVE_AREA)
    finally:
        _close(fig)
    return buf.getvalue()


def _close(fig) -> None:
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)
