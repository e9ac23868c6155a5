"""gimpx.plot: field names against hand-computed values, and off-screen pictures."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

pyvista = pytest.importorskip("pyvista")

from gimpx.errors import GimpxError  # noqa: E402
from gimpx.grid import BackgroundGrid  # noqa: E402
from gimpx.io import point_arrays, write_vtp  # noqa: E402
from gimpx.plot import field_names, field_values, plot_points, points_polydata  # noqa: E402
from gimpx.points import MaterialPoints  # noqa: E402


def _three_points() -> MaterialPoints:
    """Point 0: uniaxial stress 6; point 1: pure shear 2; point 2: hydrostatic -3."""
    pts = MaterialPoints(x=[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], half_width=0.25,
                         volume=[0.5, 0.25, 0.125], mass=1.0)
    pts.x = pts.x + np.array([[3.0, 4.0], [0.0, -1.0], [0.0, 0.0]])  # displacements
    pts.stress[0, 0, 0] = 6.0
    pts.stress[1, 0, 1] = pts.stress[1, 1, 0] = 2.0
    pts.stress[2] = -3.0 * np.eye(3)
    pts.F[0, 0, 1] = 0.7  # not symmetric: F_xy = F[0, 1]
    pts.state = {"eq_plastic_strain": np.array([0.0, 0.01, 0.02])}
    return pts


def test_field_values_by_name():
    pts = _three_points()
    arrays = point_arrays(pts)
    np.testing.assert_allclose(field_values(arrays, "stress_xx"), [6.0, 0.0, -3.0])
    np.testing.assert_allclose(field_values(arrays, "stress_xy"), [0.0, 2.0, 0.0])
    np.testing.assert_allclose(field_values(arrays, "stress_yy"), [0.0, 0.0, -3.0])
    np.testing.assert_allclose(field_values(arrays, "F_xy"), [0.7, 0.0, 0.0])
    np.testing.assert_allclose(field_values(arrays, "F_yx"), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(field_values(arrays, "displacement_x"), [3.0, 0.0, 0.0])
    np.testing.assert_allclose(field_values(arrays, "displacement_y"), [4.0, -1.0, 0.0])
    np.testing.assert_allclose(field_values(arrays, "displacement_magnitude"), [5.0, 1.0, 0.0])
    np.testing.assert_allclose(field_values(arrays, "volume"), [0.5, 0.25, 0.125])
    np.testing.assert_allclose(field_values(arrays, "eq_plastic_strain"), [0.0, 0.01, 0.02])
    # sqrt(3 J2): uniaxial s -> |s|; pure shear tau -> sqrt(3) tau; hydrostatic -> 0
    np.testing.assert_allclose(field_values(arrays, "von_mises"), [6.0, 2.0 * np.sqrt(3), 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(field_values(arrays, "pressure"), [-2.0, 0.0, 3.0])
    np.testing.assert_allclose(field_values(arrays, "half_width_y"), [0.25, 0.25, 0.25])
    # MaterialPoints directly gives the same
    np.testing.assert_allclose(field_values(pts, "stress_xy"), [0.0, 2.0, 0.0])


def test_von_mises_general_stress():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 3, 3))
    s = a + a.transpose(0, 2, 1)
    expected = np.sqrt(0.5 * ((s[:, 0, 0] - s[:, 1, 1]) ** 2 + (s[:, 1, 1] - s[:, 2, 2]) ** 2
                              + (s[:, 2, 2] - s[:, 0, 0]) ** 2)
                       + 3.0 * (s[:, 0, 1] ** 2 + s[:, 1, 2] ** 2 + s[:, 2, 0] ** 2))
    np.testing.assert_allclose(field_values({"stress": s.reshape(-1, 9)}, "von_mises"),
                               expected, rtol=1e-12)


def test_unknown_field_lists_valid_names():
    arrays = point_arrays(_three_points())
    for bad in ("stres_yy", "stress_yq", "displacement_w", "nothing"):
        with pytest.raises(GimpxError, match=f"unknown field '{bad}'") as info:
            field_values(arrays, bad)
        message = str(info.value)
        assert "stress_yy" in message and "von_mises" in message and "volume" in message
    assert "displacement_magnitude" in field_names(arrays)


def test_points_polydata_arrays():
    pts = _three_points()
    poly = points_polydata(pts, derived=("von_mises", "stress_xy"))
    assert poly.n_points == 3
    np.testing.assert_allclose(poly.points[:, :2], pts.x)
    assert np.all(poly.points[:, 2] == 0.0)
    assert poly.point_data["stress"].shape == (3, 9)
    assert poly.point_data["displacement"].shape == (3, 3)
    assert poly.point_data["eq_plastic_strain"].shape == (3,)
    np.testing.assert_allclose(poly.point_data["von_mises"], [6.0, 2.0 * np.sqrt(3), 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(poly.point_data["stress_xy"], [0.0, 2.0, 0.0])


def _coloured_fraction(png) -> tuple[float, int]:
    """Share of non-white pixels and the number of distinct colours in a screenshot."""
    reader = pyvista.get_reader(str(png))
    image = reader.read()
    rgb = np.asarray(image.point_data[image.point_data.keys()[0]])[:, :3].astype(int)
    coloured = np.any(rgb < 235, axis=1)
    return float(coloured.mean()), len(np.unique(rgb[coloured], axis=0))


def test_plot_points_2d_screenshot_is_filled(tmp_path):
    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [5, 5])
    pts = MaterialPoints.seed(grid, 2, 1.0)
    pts.stress[:, 1, 1] = -(1.0 - pts.x[:, 1])
    png = tmp_path / "two_d.png"
    plotter = plot_points(pts, "stress_yy", screenshot=png, title="2D", show_grid=grid,
                          window_size=(400, 400))
    assert isinstance(plotter, pyvista.Plotter)
    plotter.close()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fraction, colours = _coloured_fraction(png)
    # the unit square is fitted in 75% of the width: 0.75^2 = 0.56 of the window plus the bar
    # (0.60 measured); points drawn at a fixed few pixels cover under 0.05
    assert fraction > 0.5
    assert colours > 5  # coloured by the field, not one flat colour
    # small points on request leave the picture mostly empty
    plot_points(pts, "stress_yy", screenshot=tmp_path / "small.png", point_size=2,
                window_size=(400, 400)).close()
    assert _coloured_fraction(tmp_path / "small.png")[0] < 0.15


def test_plot_points_3d_and_from_vtp(tmp_path):
    grid = BackgroundGrid.box([0.0, 0.0, 0.0], [1.0, 1.0, 2.0], [2, 2, 4])
    pts = MaterialPoints.seed(grid, 1, 1.0)
    pts.stress[:, 2, 2] = -pts.x[:, 2]
    vtp = tmp_path / "three_d.vtp"
    write_vtp(vtp, pts.x, point_arrays(pts))
    for source, name in ((pts, "a.png"), (vtp, "b.png")):
        png = tmp_path / name
        plot_points(source, "von_mises", screenshot=png, show_grid=grid,
                    window_size=(300, 300)).close()
        assert png.stat().st_size > 1000
        fraction, colours = _coloured_fraction(png)
        assert fraction > 0.2 and colours > 5  # 0.31 measured; 2-pixel points give 0.03
    with pytest.raises(GimpxError, match="unknown field"):
        plot_points(vtp, "connectivity")
    with pytest.raises(GimpxError, match="no such file"):
        plot_points(tmp_path / "missing.vtp")


def test_plot_points_reads_every_piece_of_the_last_step(tmp_path):
    from gimpx.io import write_pvd, write_pvtp
    from gimpx.plot import _load

    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [4, 4])
    pts = MaterialPoints.seed(grid, 2, 1.0)
    arrays = point_arrays(pts)
    halves = np.array_split(np.arange(pts.count), 2)
    names = []
    for r, part in enumerate(halves):  # the pieces of two MPI ranks
        names.append(f"step_00002_r{r}.vtp")
        write_vtp(tmp_path / names[-1], pts.x[part], {k: v[part] for k, v in arrays.items()})
    write_vtp(tmp_path / "step_00001.vtp", pts.x[:3], {k: v[:3] for k, v in arrays.items()})
    write_pvtp(tmp_path / "step_00002.pvtp", names, arrays)
    write_pvd(tmp_path / "particles.pvd", [(1.0, "step_00001.vtp"),
                                           (2.0, names[0]), (2.0, names[1])])
    for source in ("particles.pvd", "step_00002.pvtp"):
        x, loaded, dim = _load(tmp_path / source)
        assert dim == 2
        np.testing.assert_array_equal(np.sort(loaded["id"]), np.sort(pts.ids))
        np.testing.assert_array_equal(x[np.argsort(loaded["id"]), :2],
                                      pts.x[np.argsort(pts.ids)])
    plot_points(tmp_path / "particles.pvd", "stress_yy", screenshot=tmp_path / "p.png",
                window_size=(200, 200)).close()
    assert (tmp_path / "p.png").stat().st_size > 500


def test_import_without_pyvista_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyvista", None)
    monkeypatch.delitem(sys.modules, "gimpx.plot")
    with pytest.raises(ImportError, match=r"pip install 'gimpx\[viz\]'"):
        importlib.import_module("gimpx.plot")
