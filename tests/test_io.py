"""Tests of the generic result writers: atomic files, result folders, VTU/PVD output and figures."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import warpwear.io as wio
from warpwear.io import files as wfiles

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _leftovers(folder: Path) -> list[str]:
    """Names of temporary files or folders that a writer left in ``folder``."""
    return sorted(p.name for p in folder.iterdir() if ".tmp-" in p.name or p.name.startswith(".old"))


def _grid(nx: int = 6, ny: int = 8):
    """A flat (x, y) grid of the inlay's size [mm] and its triangles."""
    x, y = np.meshgrid(np.linspace(-20.0, 20.0, nx), np.linspace(-35.0, 35.0, ny), indexing="ij")
    pts = np.column_stack([x.ravel(), y.ravel()])
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tri = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return pts, tri


# --------------------------------------------------------------------------------------------------
# result_folder
# --------------------------------------------------------------------------------------------------


def test_result_folder_appears_complete_on_success(tmp_path):
    """Publish every file of the block under the final name and leave no temporary folder."""
    final = tmp_path / "run"
    with wio.result_folder(final) as tmp:
        assert tmp.parent == final.parent and tmp.name.startswith(".run.tmp-")
        assert not final.exists()
        wio.write_json(tmp / "summary.json", {"wear_mm3": 1.5})
        (tmp / "sub").mkdir()
        (tmp / "sub" / "raw.bin").write_bytes(b"\x00\x01")
    assert sorted(p.relative_to(final).as_posix() for p in final.rglob("*")) == [
        "sub",
        "sub/raw.bin",
        "summary.json",
    ]
    assert json.loads((final / "summary.json").read_text()) == {"wear_mm3": 1.5}
    assert _leftovers(tmp_path) == []


def test_result_folder_exception_leaves_nothing(tmp_path):
    """Remove the temporary folder on an exception, propagate it and create nothing named final."""
    final = tmp_path / "run"
    with pytest.raises(RuntimeError, match="solver diverged"):
        with wio.result_folder(final) as tmp:
            (tmp / "partial.csv").write_text("a\n1\n")
            raise RuntimeError("solver diverged")
    assert list(tmp_path.iterdir()) == []


def test_result_folder_exception_keeps_existing_final(tmp_path):
    """Leave an existing final folder untouched when the block fails."""
    final = tmp_path / "run"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with wio.result_folder(final) as tmp:
            (tmp / "new.txt").write_text("new")
            raise KeyboardInterrupt
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    assert (final / "old.txt").read_text() == "old" and not (final / "new.txt").exists()


def test_result_folder_preserves_previous(tmp_path):
    """Rename an existing final to final.previous-<stamp> with its content, twice without a clash."""
    final = tmp_path / "run"
    final.mkdir()
    (final / "a.txt").write_text("first")
    for text in ("second", "third"):
        with wio.result_folder(final) as tmp:
            (tmp / "a.txt").write_text(text)
    assert (final / "a.txt").read_text() == "third"
    previous = sorted(tmp_path.glob("run.previous-*"))
    assert len(previous) == 2
    assert sorted((p / "a.txt").read_text() for p in previous) == ["first", "second"]
    stamp = previous[0].name.removeprefix("run.previous-")
    assert len(stamp) == 15 and stamp[8] == "-" and stamp.replace("-", "").isdigit()
    assert _leftovers(tmp_path) == []


def test_result_folder_keep_previous_false_replaces(tmp_path):
    """Delete the old final with keep_previous=False and leave only the new one."""
    final = tmp_path / "run"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with wio.result_folder(final, keep_previous=False) as tmp:
        (tmp / "new.txt").write_text("new")
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    assert [p.name for p in final.iterdir()] == ["new.txt"]


def test_result_folder_failed_rename_restores_old_and_keeps_new(tmp_path, monkeypatch):
    """Put the old final back and keep the new results if the final rename fails."""
    final = tmp_path / "run"
    final.mkdir()
    (final / "old.txt").write_text("old")
    real_rename = os.rename

    def rename(src, dst):
        if Path(dst) == final and ".tmp-" in Path(src).name:
            raise OSError(errno.EXDEV, "simulated failure")
        return real_rename(src, dst)

    monkeypatch.setattr(wfiles.os, "rename", rename)
    with pytest.raises(OSError, match="kept in"):
        with wio.result_folder(final) as tmp:
            (tmp / "new.txt").write_text("new")
    monkeypatch.undo()
    assert (final / "old.txt").read_text() == "old"
    assert (tmp / "new.txt").read_text() == "new"


# --------------------------------------------------------------------------------------------------
# Atomic writes
# --------------------------------------------------------------------------------------------------


def test_atomic_write_bytes_replaces_content(tmp_path):
    """Replace the content, create parent folders and leave no temporary file."""
    path = tmp_path / "deep" / "f.bin"
    assert wio.atomic_write_bytes(path, b"one") == path
    wio.atomic_write_bytes(path, b"two")
    assert path.read_bytes() == b"two"
    assert _leftovers(path.parent) == []


def test_atomic_write_keeps_permissions(tmp_path):
    """Keep the permission bits of the file that is replaced."""
    path = tmp_path / "f.txt"
    path.write_text("old")
    os.chmod(path, 0o640)
    wio.atomic_write_text(path, "new")
    assert (path.stat().st_mode & 0o777) == 0o640


def test_atomic_write_failure_mid_write_keeps_old_content(tmp_path, monkeypatch):
    """Keep the old content and leave no temporary file when the disk fills mid-write."""
    path = tmp_path / "f.txt"
    path.write_text("old content")
    real_write = os.write

    def half_then_fail(fd, data):
        real_write(fd, bytes(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(wfiles.os, "write", half_then_fail)
        with pytest.raises(OSError, match="No space"):
            wio.atomic_write_text(path, "new content that does not fit")
    assert path.read_text() == "old content"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]


@pytest.mark.parametrize("step", ["fsync", "replace"])
def test_atomic_write_failure_before_commit_keeps_old_content(tmp_path, monkeypatch, step):
    """Keep the old content and leave no temporary file when fsync or the rename fails."""
    path = tmp_path / "f.json"
    wio.write_json(path, {"a": 1})

    def fail(*args):
        raise OSError(errno.EIO, f"{step} failed")

    with monkeypatch.context() as m:
        m.setattr(wfiles.os, step, fail)
        with pytest.raises(OSError, match=f"{step} failed"):
            wio.write_json(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]


# --------------------------------------------------------------------------------------------------
# JSON, TOML, CSV
# --------------------------------------------------------------------------------------------------


def test_write_json_converts_numpy_and_nan(tmp_path):
    """Convert numpy arrays and scalars, write NaN and inf as null, sort keys and indent by 2."""

    @dataclasses.dataclass(frozen=True)
    class Cfg:
        load_N: float
        path: Path

    obj = {
        "z_array": np.array([[1.0, np.nan], [3.0, 4.0]]),
        "a_int": np.int64(7),
        "b_float": np.float32(0.5),
        "c_bool": np.bool_(True),
        "d_nan": float("nan"),
        "e_inf": np.inf,
        "f_tuple": (1, 2),
        "g_cfg": Cfg(2600.0, Path("a/b.stl")),
        "h_int_keys": {np.int64(3): "x"},
    }
    path = wio.write_json(tmp_path / "r.json", obj)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text and text.endswith("\n")
    assert text.splitlines()[1].startswith('  "a_int"')
    back = json.loads(text)
    assert back == {
        "a_int": 7,
        "b_float": 0.5,
        "c_bool": True,
        "d_nan": None,
        "e_inf": None,
        "f_tuple": [1, 2],
        "g_cfg": {"load_N": 2600.0, "path": "a/b.stl"},
        "h_int_keys": {"3": "x"},
        "z_array": [[1.0, None], [3.0, 4.0]],
    }
    assert list(back) == sorted(back)


def test_write_json_unserialisable_raises_before_writing(tmp_path):
    """Raise a TypeError naming the key and leave the old file when an object cannot be written."""
    path = wio.write_json(tmp_path / "r.json", {"ok": 1})
    with pytest.raises(TypeError, match=r"\['bad'\]"):
        wio.write_json(path, {"bad": object()})
    assert json.loads(path.read_text()) == {"ok": 1}


def test_write_toml_round_trips(tmp_path):
    """Round-trip through tomllib with numpy types, tuples, paths converted and None dropped."""
    obj = {
        "name": "iso14243",
        "cycles": np.int64(5_000_000),
        "friction": np.float64(0.04),
        "enabled": np.bool_(False),
        "mesh": Path("meshes/inlay.stl"),
        "optional": None,
        "solver": {"tolerances": (1e-6, 1e-9), "grid": np.arange(3), "note": None},
        "cases": [{"load_N": 2600.0}, {"load_N": 3000.0}],
    }
    path = wio.write_toml(tmp_path / "config.toml", obj)
    back = tomllib.loads(path.read_text())
    assert back == {
        "name": "iso14243",
        "cycles": 5_000_000,
        "friction": 0.04,
        "enabled": False,
        "mesh": "meshes/inlay.stl",
        "solver": {"tolerances": [1e-6, 1e-9], "grid": [0, 1, 2]},
        "cases": [{"load_N": 2600.0}, {"load_N": 3000.0}],
    }
    with pytest.raises(TypeError, match="mapping"):
        wio.write_toml(tmp_path / "x.toml", [1, 2])
    with pytest.raises(ValueError, match="null"):
        wio.write_toml(tmp_path / "x.toml", {"a": [1, None]})
    assert not (tmp_path / "x.toml").exists()


def test_csv_round_trip(tmp_path):
    """Read back the columns of write_csv in order, ints and bools as floats, NaN kept."""
    rng = np.random.default_rng(0)
    cols = {
        "percent": np.linspace(0.0, 100.0, 11),
        "axial_force_N": rng.uniform(100.0, 3000.0, 11),
        "increment": np.arange(11),
        "in_contact": np.arange(11) % 2 == 0,
        "pressure_MPa": np.r_[np.nan, rng.normal(size=10)],
    }
    path = wio.write_csv(tmp_path / "cycle.csv", cols)
    assert path.read_text().splitlines()[0] == "percent,axial_force_N,increment,in_contact,pressure_MPa"
    back = wio.read_csv_columns(path)
    assert list(back) == list(cols)
    for name, values in cols.items():
        assert back[name].dtype == np.float64
        np.testing.assert_allclose(back[name], values.astype(float), rtol=1e-5, equal_nan=True)
    exact = wio.read_csv_columns(wio.write_csv(tmp_path / "exact.csv", cols, float_format="%.17g"))
    np.testing.assert_array_equal(exact["axial_force_N"], cols["axial_force_N"])


def test_csv_mismatched_lengths_raise(tmp_path):
    """Raise a ValueError naming the short column and write nothing."""
    with pytest.raises(ValueError, match="'ap_mm' has 3 rows but column 'percent' has 4"):
        wio.write_csv(tmp_path / "bad.csv", {"percent": np.arange(4.0), "ap_mm": np.zeros(3)})
    with pytest.raises(ValueError, match="1-D"):
        wio.write_csv(tmp_path / "bad.csv", {"xyz": np.zeros((4, 3))})
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------------
# VTU / PVD
# --------------------------------------------------------------------------------------------------


def _surface():
    pts2, tri = _grid(5, 7)
    pts = np.column_stack([pts2, 0.01 * pts2[:, 0] ** 2])
    return pts, tri


def test_write_surface_vtu_reads_back(tmp_path):
    """Read back with meshio the same points, triangles, point and cell data in float64."""
    import meshio

    pts, tri = _surface()
    depth = np.linspace(0.0, 0.2, len(pts))
    velocity = np.column_stack([pts[:, 1], -pts[:, 0], np.zeros(len(pts))])
    area = np.arange(len(tri), dtype=np.float64)
    path = wio.write_surface_vtu(
        tmp_path / "s.vtu",
        pts,
        tri,
        {"wear_depth_mm": depth, "velocity_mm_per_s": velocity},
        cell_data={"area_mm2": area},
    )
    mesh = meshio.read(path)
    np.testing.assert_array_equal(mesh.points, pts)
    assert [c.type for c in mesh.cells] == ["triangle"]
    np.testing.assert_array_equal(mesh.cells[0].data, tri)
    assert mesh.point_data["wear_depth_mm"].dtype == np.float64
    np.testing.assert_array_equal(mesh.point_data["wear_depth_mm"], depth)
    np.testing.assert_array_equal(mesh.point_data["velocity_mm_per_s"], velocity)
    np.testing.assert_array_equal(mesh.cell_data["area_mm2"][0], area)
    assert _leftovers(tmp_path) == []


def test_write_surface_vtu_rejects_bad_shapes(tmp_path):
    """Raise a ValueError for a field of the wrong length or an index beyond the points."""
    pts, tri = _surface()
    with pytest.raises(ValueError, match="'p_MPa'"):
        wio.write_surface_vtu(tmp_path / "s.vtu", pts, tri, {"p_MPa": np.zeros(len(pts) - 1)})
    with pytest.raises(ValueError, match="0-based"):
        wio.write_surface_vtu(tmp_path / "s.vtu", pts, tri + 1, {})
    assert list(tmp_path.iterdir()) == []


def test_write_surface_vtu_failure_keeps_old_file(tmp_path, monkeypatch):
    """Keep the old VTU and leave no temporary file when meshio fails half-way."""
    import meshio

    pts, tri = _surface()
    path = wio.write_surface_vtu(tmp_path / "s.vtu", pts, tri, {"a": np.ones(len(pts))})
    before = path.read_bytes()

    def broken_write(filename, *args, **kwargs):
        Path(filename).write_bytes(b"<VTKFile trunc")
        raise RuntimeError("meshio crashed")

    monkeypatch.setattr(meshio, "write", broken_write)
    with pytest.raises(RuntimeError, match="meshio crashed"):
        wio.write_surface_vtu(path, pts, tri, {"a": np.zeros(len(pts))})
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.vtu"]


def test_write_vtu_series_pvd_lists_steps(tmp_path):
    """List every step with its time in the .pvd; the files exist and hold that step's data."""
    import meshio

    pts, tri = _surface()
    times = [0.0, 0.5, 1.25]
    steps = [{"wear_depth_mm": np.full(len(pts), k * 0.01)} for k in range(3)]
    pvd = wio.write_vtu_series(tmp_path / "series", "wear", pts, tri, steps, times)
    assert pvd == tmp_path / "series" / "wear.pvd"
    root = ET.parse(pvd).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    datasets = root.findall("./Collection/DataSet")
    assert [d.get("file") for d in datasets] == ["wear_0000.vtu", "wear_0001.vtu", "wear_0002.vtu"]
    assert [float(d.get("timestep")) for d in datasets] == times
    for k, d in enumerate(datasets):
        mesh = meshio.read(pvd.parent / d.get("file"))
        np.testing.assert_array_equal(mesh.point_data["wear_depth_mm"], steps[k]["wear_depth_mm"])
        np.testing.assert_array_equal(mesh.points, pts)


def test_write_vtu_series_points_per_step_move_surface(tmp_path):
    """Write the points of each step when points_per_step is given (a worn, lowered surface)."""
    import meshio

    pts, tri = _surface()
    depth = [np.zeros(len(pts)), np.linspace(0.0, 0.1, len(pts))]
    moved = [pts - np.column_stack([np.zeros((len(pts), 2)), d]) for d in depth]
    pvd = wio.write_vtu_series(
        tmp_path, "worn", pts, tri, [{"wear_depth_mm": d} for d in depth], [0.0, 1.0], points_per_step=moved
    )
    for k in range(2):
        mesh = meshio.read(pvd.parent / f"worn_{k:04d}.vtu")
        np.testing.assert_array_equal(mesh.points, moved[k])
        np.testing.assert_array_equal(mesh.cells[0].data, tri)
    assert not np.array_equal(moved[0], moved[1])


def test_write_vtu_series_validates_times(tmp_path):
    """Raise for a time count that differs from the steps or times that do not increase."""
    pts, tri = _surface()
    steps = [{"a": np.zeros(len(pts))}] * 2
    with pytest.raises(ValueError, match="one time per step"):
        wio.write_vtu_series(tmp_path, "s", pts, tri, steps, [0.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        wio.write_vtu_series(tmp_path, "s", pts, tri, steps, [1.0, 1.0])
    with pytest.raises(ValueError, match="points_per_step"):
        wio.write_vtu_series(tmp_path, "s", pts, tri, steps, [0.0, 1.0], points_per_step=[pts])


# --------------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------------


def _panels(k: int):
    p = np.linspace(0.0, 100.0, k)
    s = np.sin(2 * np.pi * p / 100.0)
    return [
        {"title": "Flexion", "ylabel": "Flexion [deg]", "series": [{"label": "flexion", "values": 30 * s}]},
        {
            "title": "Axial force",
            "ylabel": "Force [N]",
            "series": [{"label": "axial", "values": 2600 * s**2}, {"label": "ref", "values": s, "style": "--"}],
        },
        {
            "title": "AP",
            "ylabel": "AP [mm]",
            "series": [{"label": "ap", "values": s}],
            "ylabel_right": "AP force [N]",
            "series_right": [{"label": "ap force", "values": 100 * s}],
        },
        {"title": "IE", "ylabel": "IE [deg]", "series": [{"label": "ie", "values": 5 * s}]},
    ]


def test_figure_cycle_2x2_panels(tmp_path):
    """Draw four panels with the given titles, a cycle axis 0..100 and a legend on every panel."""
    import matplotlib.pyplot as plt

    k = 51
    fig = wio.figure_cycle_2x2(np.linspace(0.0, 100.0, k), _panels(k))
    main_axes = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in main_axes] == ["Flexion", "Axial force", "AP", "IE"]
    assert len(fig.axes) == 5  # four panels and the twin axis of "AP"
    for ax in main_axes:
        assert ax.get_xlabel() == "Gait cycle [%]"
        assert ax.get_xlim() == (0.0, 100.0)
        assert ax.get_legend() is not None
    assert [t.get_text() for t in main_axes[2].get_legend().get_texts()] == ["ap", "ap force"]
    twin = next(ax for ax in fig.axes if ax not in main_axes)
    assert twin.get_ylabel() == "AP force [N]"
    assert main_axes[1].get_lines()[1].get_linestyle() == "--"
    # The right-axis series does not repeat the colour of the left one.
    assert twin.get_lines()[0].get_color() != main_axes[2].get_lines()[0].get_color()
    path = wio.save_figure(fig, tmp_path / "cycle.png")
    assert path.read_bytes()[:8] == PNG_SIGNATURE and path.stat().st_size > 1000
    assert not plt.fignum_exists(fig.number)
    assert _leftovers(tmp_path) == []


def test_figure_cycle_2x2_rejects_bad_input():
    """Raise for a number of panels other than four and for series of the wrong length."""
    with pytest.raises(ValueError, match="exactly 4"):
        wio.figure_cycle_2x2(np.linspace(0, 100, 5), _panels(5)[:3])
    with pytest.raises(ValueError, match="shape"):
        wio.figure_cycle_2x2(np.linspace(0, 100, 6), _panels(5))


def test_figure_surface_map_colorbar_and_limits(tmp_path):
    """Add a colorbar whose limits are vmin and vmax, with the ML axis inverted and labelled."""
    pts, tri = _grid()
    values = np.hypot(pts[:, 0], pts[:, 1] - 17.5)
    values[0] = np.nan
    outline = np.array([[-20, -35], [20, -35], [20, 35], [-20, 35], [-20, -35]], dtype=float)
    fig = wio.figure_surface_map(
        pts, tri, values, title="Wear depth", label="Wear depth [mm]", vmin=0.0, vmax=40.0, outline_xy=outline
    )
    ax = fig.axes[0]
    mappable = ax.collections[0]
    assert mappable.colorbar is not None
    assert mappable.get_clim() == (0.0, 40.0)
    assert mappable.colorbar.ax.get_ylabel() == "Wear depth [mm]"
    assert ax.get_title() == "Wear depth"
    assert ax.get_xlabel() == "ML [mm] (medial <- -> lateral)" and ax.get_ylabel() == "AP [mm] (anterior up)"
    assert ax.xaxis_inverted() and ax.get_aspect() == 1.0
    # Medial (+y for a right knee) lies on the left of the page.
    texts = {t.get_text(): t.get_position()[0] for t in ax.texts}
    assert texts["medial"] > 0 > texts["lateral"]
    path = wio.save_figure(fig, tmp_path / "maps" / "wear.png", dpi=80)
    assert path.read_bytes()[:8] == PNG_SIGNATURE


def test_figure_surface_map_symmetric_is_centred():
    """Centre a deviation map at zero with a diverging colour map."""
    pts, tri = _grid()
    values = pts[:, 0] * 0.01 + 0.1
    fig = wio.figure_surface_map(
        pts, tri, values, title="Deviation", label="Deviation [mm]", symmetric=True, annotate_condyles=False
    )
    mappable = fig.axes[0].collections[0]
    lo, hi = mappable.get_clim()
    assert lo == -hi and hi == pytest.approx(0.3)
    assert mappable.get_cmap().name == "RdBu_r"
    assert len(fig.axes[0].texts) == 0
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_figure_surface_maps_shared_colorbar(tmp_path):
    """Draw one panel per field with one shared colorbar spanning all of their values."""
    pts, tri = _grid()
    fields = [pts[:, 0] * s for s in (0.1, 0.2, 0.3, 0.4)]
    titles = ["1 Mc", "2 Mc", "3 Mc", "4 Mc"]
    fig = wio.figure_surface_maps(pts, tri, fields, titles, label="Wear depth [mm]", ncols=3)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == titles
    assert len(fig.axes) == 5  # four panels, one colorbar
    clims = {ax.collections[0].get_clim() for ax in panels}
    assert clims == {(-8.0, 8.0)}
    path = wio.save_figure(fig, tmp_path / "maps.png", dpi=60)
    assert path.read_bytes()[:8] == PNG_SIGNATURE

    fig = wio.figure_surface_maps(pts, tri, fields[:2], titles[:2], label="x", shared_scale=False)
    assert len(fig.axes) == 4  # two panels, two colorbars
    assert fig.axes[0].collections[0].get_clim() == pytest.approx((-2.0, 2.0))
    wio.save_figure(fig, tmp_path / "maps.pdf")
    assert (tmp_path / "maps.pdf").read_bytes()[:5] == b"%PDF-"
