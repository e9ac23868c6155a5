"""PyVista pictures of the material points: fields by name, 2D in the xy view, 3D isometric.

``field_values`` turns a name such as ``"stress_yy"``, ``"displacement_magnitude"`` or
``"von_mises"`` into one value per point, from the arrays of :func:`gimpx.io.point_arrays`
(or a VTP file read back with :func:`gimpx.io.read_vtp_arrays`). ``plot_points`` draws the
points coloured by such a field, sized from the particle spacing so that a body looks filled.
``plot_load_curve`` draws a reaction of ``reactions.csv`` against the load factor (matplotlib).
Without a display (no ``DISPLAY``) rendering is off-screen, which is what screenshots need.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

try:
    import pyvista
except ImportError as exc:  # pragma: no cover - exercised with pyvista hidden
    raise ImportError(
        "gimpx.plot needs PyVista, which is not installed: pip install 'gimpx[viz]'"
    ) from exc

from gimpx.errors import GimpxError
from gimpx.io import parallel_pieces, point_arrays, read_pvd, read_vtp_arrays
from gimpx.points import MaterialPoints
from gimpx.results import Results, component_index, read_reactions_csv

if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
    pyvista.OFF_SCREEN = True
    try:  # VTK warns once that there is no X server before it renders off-screen anyway
        from vtkmodules.vtkCommonCore import vtkLogger

        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
    except ImportError:  # pragma: no cover
        pass

AXES = "xyz"
TENSOR_COMPONENTS = {a + b: 3 * i + j for i, a in enumerate(AXES) for j, b in enumerate(AXES)}
VECTOR_COMPONENTS = {a: i for i, a in enumerate(AXES)}
DERIVED = ("von_mises", "pressure")
NOT_FIELDS = ("connectivity", "offsets")  # the vertex cells of a VTP file, not point data

Arrays = Mapping[str, npt.NDArray]


# -- field names -------------------------------------------------------------------------------
def _as_arrays(source: Any) -> dict[str, npt.NDArray]:
    """Point arrays from MaterialPoints, a PyVista dataset or a name -> array mapping."""
    if isinstance(source, MaterialPoints):
        return point_arrays(source)
    if isinstance(source, pyvista.DataSet):
        return {k: np.asarray(source.point_data[k]) for k in source.point_data.keys()}
    return {k: np.asarray(v) for k, v in source.items() if k not in NOT_FIELDS}


def field_names(arrays: Arrays | MaterialPoints) -> list[str]:
    """Every name :func:`field_values` understands for these arrays."""
    arrays = _as_arrays(arrays)
    names: list[str] = []
    for name, value in arrays.items():
        if value.ndim == 1:
            names.append(name)
        elif value.shape[1] == 9:
            names += [f"{name}_{c}" for c in TENSOR_COMPONENTS]
        elif value.shape[1] == 3:
            names += [f"{name}_{c}" for c in VECTOR_COMPONENTS] + [f"{name}_magnitude"]
        else:
            names += [f"{name}_{i}" for i in range(value.shape[1])] + [f"{name}_magnitude"]
    if "stress" in arrays and arrays["stress"].ndim == 2 and arrays["stress"].shape[1] == 9:
        names += list(DERIVED)
    return names


def von_mises(stress: npt.NDArray) -> npt.NDArray[np.float64]:
    """Von Mises stress sqrt(3 J2), J2 = s:s / 2 with s the deviator, of (N, 9) or (N, 3, 3)."""
    s = np.asarray(stress, dtype=float).reshape(-1, 3, 3)
    dev = s - np.trace(s, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3.0
    j2 = 0.5 * np.einsum("pij,pij->p", dev, dev)
    return np.sqrt(3.0 * np.maximum(j2, 0.0))


def field_values(arrays: Arrays | MaterialPoints, field: str) -> npt.NDArray[np.float64]:
    """One value per point for ``field``.

    Understood: any scalar array (``volume``, ``eq_plastic_strain``, ...); tensor components
    ``<tensor>_<ij>`` with i, j in x, y, z (``stress_yy``, ``stress_xy`` = sigma[0, 1],
    ``F_yx``); vector components ``<vector>_x|y|z`` and ``<vector>_magnitude``
    (``displacement_y``); ``von_mises`` (sqrt(3 J2) of the stress) and ``pressure``
    (-tr(sigma)/3). Unknown names raise GimpxError listing the valid ones.
    """
    arrays = _as_arrays(arrays)
    value = arrays.get(field)
    if value is not None and value.ndim == 1:
        return value.astype(float)
    stress = arrays.get("stress")
    if field in DERIVED and stress is not None and stress.ndim == 2 and stress.shape[1] == 9:
        if field == "von_mises":
            return von_mises(stress)
        return -(stress[:, 0] + stress[:, 4] + stress[:, 8]) / 3.0
    m = re.fullmatch(r"(.+)_([a-z0-9]+)", field)
    if m is not None and m.group(1) in arrays:
        base, part = arrays[m.group(1)], m.group(2)
        if base.ndim == 2:
            if part == "magnitude":
                return np.linalg.norm(base, axis=1)
            if base.shape[1] == 9 and part in TENSOR_COMPONENTS:
                return base[:, TENSOR_COMPONENTS[part]].astype(float)
            if base.shape[1] == 3 and part in VECTOR_COMPONENTS:
                return base[:, VECTOR_COMPONENTS[part]].astype(float)
            if part.isdigit() and int(part) < base.shape[1]:
                return base[:, int(part)].astype(float)
    raise GimpxError(
        f"unknown field '{field}'. Valid fields here: {', '.join(field_names(arrays))}."
    )


# -- PyVista data --------------------------------------------------------------------------------
def _pad3(x: npt.NDArray) -> npt.NDArray[np.float64]:
    x = np.asarray(x, dtype=float).reshape(x.shape[0], -1)
    out = np.zeros((x.shape[0], 3))
    out[:, : x.shape[1]] = x
    return out


def _polydata(x: npt.NDArray, arrays: Arrays, derived: Sequence[str]) -> pyvista.PolyData:
    poly = pyvista.PolyData(_pad3(x))
    for name, value in arrays.items():
        if name != "Points":
            poly.point_data[name] = np.asarray(value)
    for name in derived:
        poly.point_data[name] = field_values(arrays, name)
    return poly


def points_polydata(points: MaterialPoints, derived: Sequence[str] = ()) -> pyvista.PolyData:
    """The points at their current positions with every array of :func:`gimpx.io.point_arrays`
    (vectors with 3 components, 3x3 tensors as 9) and a scalar array for each name in
    ``derived`` (any name :func:`field_values` understands, e.g. "von_mises", "stress_yy")."""
    return _polydata(points.x, point_arrays(points), derived)


def _last_pvd_step(path: Path) -> list[Path]:
    """The file(s) of the last time of a PVD series (one per MPI rank of the run)."""
    try:
        entries = read_pvd(path)
    except (OSError, SyntaxError) as exc:
        raise GimpxError(f"{path}: not a readable PVD collection: {exc}.") from exc
    if not entries:
        raise GimpxError(f"{path}: the collection lists no data sets.")
    last = entries[-1][0]
    return [path.parent / f for t, f in entries if t == last]


def _load(source: MaterialPoints | str | Path) -> tuple[npt.NDArray, dict[str, npt.NDArray], int]:
    """Positions (N, 3), arrays and dimension of MaterialPoints, a .vtp or a .pvd (last step)."""
    if isinstance(source, MaterialPoints):
        return _pad3(source.x), point_arrays(source), source.dim
    path = Path(source)
    if not path.is_file():
        raise GimpxError(f"no such file: {path} (give MaterialPoints, a .vtp or a .pvd file).")
    if path.suffix == ".pvd":
        files = _last_pvd_step(path)
    elif path.suffix == ".pvtp":
        files = parallel_pieces(path)
    else:
        files = [path]
    pieces = [read_vtp_arrays(f) for f in files]
    arrays = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0] if k not in NOT_FIELDS}
    if "Points" not in arrays:
        raise GimpxError(f"{path}: no points found; is it a particle file written by gimpx?")
    x = np.asarray(arrays.pop("Points"), dtype=float).reshape(-1, 3)
    hw = arrays.get("half_width")
    if hw is not None and hw.ndim == 2 and np.any(hw > 0):
        dim = int(np.flatnonzero(np.any(hw > 0, axis=0)).max()) + 1
    else:
        dim = 3 if np.ptp(x[:, 2]) > 0 else (2 if np.ptp(x[:, 1]) > 0 else 1)
    return x, arrays, dim


def particle_spacing(arrays: Arrays, x: npt.NDArray, dim: int) -> float:
    """A typical distance between neighbouring particles: the median domain width 2 l_p, else
    volume^(1/dim), else the bounding box shared out evenly."""
    hw = arrays.get("half_width")
    if hw is not None and hw.ndim == 2:
        width = 2.0 * np.max(hw[:, :dim], axis=1)
        if np.any(width > 0):
            return float(np.median(width[width > 0]))
    volume = arrays.get("volume")
    if volume is not None and np.any(volume > 0):
        return float(np.median(volume[volume > 0]) ** (1.0 / dim))
    extent = np.ptp(x[:, :dim], axis=0) if x.shape[0] > 1 else np.ones(dim)
    extent = extent[extent > 0] if np.any(extent > 0) else np.ones(1)
    return float(np.prod(extent) / max(x.shape[0], 1)) ** (1.0 / extent.size)


def grid_wireframe(grid) -> pyvista.ImageData:
    """The cells of a :class:`gimpx.grid.BackgroundGrid` as a PyVista image (for a wireframe)."""
    dim = grid.dim
    dims, spacing, origin = [1, 1, 1], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]
    for a in range(dim):
        dims[a] = int(grid.cells[a]) + 1
        spacing[a] = float(grid.spacing[a])
        origin[a] = float(grid.lower[a])
    return pyvista.ImageData(dimensions=dims, spacing=spacing, origin=origin)


def _fit_xy(plotter: pyvista.Plotter, window_size: tuple[int, int]) -> None:
    """Fit the bounding box of a 2D view in the left 75% x 85% of the window (the scalar bar
    takes the right), instead of the bounding sphere that VTK fits."""
    xmin, xmax, ymin, ymax = plotter.bounds[:4]
    dx, dy = xmax - xmin, ymax - ymin
    width, height = window_size
    scales = [s for s, d in ((0.75 * width / dx if dx > 0 else 0.0, dx),
                             (0.85 * height / dy if dy > 0 else 0.0, dy)) if d > 0]
    if not scales:
        return
    pixels_per_unit = min(scales)
    camera = plotter.camera
    cx = 0.5 * (xmin + xmax) + 0.1 * width / pixels_per_unit  # content centred at 40% width
    cy = 0.5 * (ymin + ymax)
    distance = camera.distance
    camera.focal_point = (cx, cy, 0.0)
    camera.position = (cx, cy, distance)
    camera.parallel_scale = 0.5 * height / pixels_per_unit
    plotter.reset_camera_clipping_range()


# -- the picture ---------------------------------------------------------------------------------
def plot_points(
    points_or_vtp_path: MaterialPoints | str | Path,
    field: str = "stress_yy",
    screenshot: str | Path | None = None,
    title: str | None = None,
    cmap: str = "viridis",
    point_size: float | None = None,
    show_grid=None,
    window_size: tuple[int, int] = (900, 900),
) -> pyvista.Plotter:
    """Particles coloured by ``field`` (see :func:`field_values`) with a scalar bar.

    ``points_or_vtp_path``: MaterialPoints, a particle .vtp or .pvtp file, or a .pvd series
    (its last step, all ranks' pieces). 2D and 1D scenes are seen along z (xy view), 3D ones
    in an isometric view, both with parallel projection; the point size (pixels) follows from
    the particle spacing and the camera scale so that a body looks filled, unless
    ``point_size`` is given. ``show_grid``: a BackgroundGrid drawn as a wireframe. With
    ``screenshot`` the PNG is written. Returns the plotter (call ``show()`` on a display,
    ``close()`` when done).
    """
    x, arrays, dim = _load(points_or_vtp_path)
    values = field_values(arrays, field)
    poly = _polydata(x, {}, ())
    poly.point_data[field] = values
    if point_size is not None and not point_size > 0:
        raise GimpxError(f"point_size must be > 0 pixels (got {point_size}).")

    off_screen = bool(pyvista.OFF_SCREEN or screenshot is not None)
    plotter = pyvista.Plotter(off_screen=off_screen, window_size=list(window_size))
    plotter.set_background("white")
    actor = plotter.add_mesh(
        poly,
        scalars=field,
        cmap=cmap,
        point_size=1.0,
        render_points_as_spheres=dim == 3,
        style="points",
        scalar_bar_args={
            "title": field,
            "vertical": True,
            "position_x": 0.8,
            "position_y": 0.1,
            "height": 0.8,
            "width": 0.06,
            "color": "black",
            "fmt": "%.3g",
        },
    )
    if show_grid is not None:
        plotter.add_mesh(grid_wireframe(show_grid), style="wireframe", color="gray",
                         line_width=1.0, opacity=0.6)
    if title is not None:
        plotter.add_text(title, position="upper_left", font_size=12, color="black")

    if dim == 3:
        plotter.view_isometric()
    else:
        plotter.view_xy()
    plotter.enable_parallel_projection()
    plotter.reset_camera()
    if dim < 3:
        _fit_xy(plotter, window_size)
    else:
        plotter.camera.zoom(0.85)  # room for the title and the scalar bar

    if point_size is None:
        pixels_per_unit = window_size[1] / (2.0 * plotter.camera.parallel_scale)
        point_size = max(1.0, np.ceil(1.05 * particle_spacing(arrays, x, dim) * pixels_per_unit))
    actor.prop.point_size = float(point_size)

    if screenshot is not None:
        path = Path(screenshot)
        path.parent.mkdir(parents=True, exist_ok=True)
        plotter.screenshot(str(path))
    return plotter


# -- load-displacement curves ------------------------------------------------------------------
def load_curve(
    source: str | Path | Results,
    reaction: str,
    component: str | int = "y",
    x: str = "load_factor",
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The points of a load curve from a run's ``reactions.csv``: ``x`` against the
    ``component`` of reaction ``reaction`` at every step.

    Args:
        source: the output directory, its ``reactions.csv``, or :func:`gimpx.read_results`'
            Results.
        reaction: a reaction name (``dirichlet_3``, ...: the columns ``NAME_x``, ... of the
            table).
        component: "x", "y", "z" or 0, 1, 2.
        x: the abscissa, any column of the table: "load_factor", "path" (the controlled
            measure under indirect control), "step", or another reaction component.

    Returns:
        (x values, reaction values), each (n_steps,).

    Raises:
        GimpxError: unknown reaction, component or column (the message lists the valid ones).
    """
    table = read_reactions_csv(source.directory if isinstance(source, Results) else source)
    names = sorted({c.rsplit("_", 1)[0] for c in table
                    if c not in ("step", "load_factor", "path") and "_" in c})
    if reaction not in names:
        raise GimpxError(f"unknown reaction '{reaction}'; this run has: "
                         f"{', '.join(names) or 'none (no constraints)'}.")
    dim = sum(f"{reaction}_{a}" in table for a in AXES)
    column = f"{reaction}_{AXES[component_index(component, dim)]}"
    if x not in table:
        raise GimpxError(f"unknown x '{x}'; choose a column of reactions.csv: "
                         f"{', '.join(table)}.")
    return table[x], table[column]


def plot_load_curve(
    source: str | Path | Results,
    reaction: str,
    component: str | int = "y",
    x: str = "load_factor",
    png: str | Path | None = None,
    scale: float = 1.0,
    title: str | None = None,
) -> Path:
    """A PNG of a load curve (:func:`load_curve`): ``x`` against ``scale`` times the reaction
    component, one marker per step (matplotlib's Agg canvas, no display needed).

    Args:
        source: the output directory, its ``reactions.csv``, or Results.
        reaction, component, x: as :func:`load_curve`.
        png: the picture; default ``DIR/load_curve_<reaction>_<component>.png`` next to the
            table.
        scale: factor on the reaction (e.g. -1 for the force the body exerts on the support).
        title: the title (default: the reaction and component).

    Returns:
        The path of the PNG.

    Raises:
        GimpxError: as :func:`load_curve`; matplotlib missing.
    """
    xs, ys = load_curve(source, reaction, component, x)
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - exercised with matplotlib hidden
        raise GimpxError("plot_load_curve needs matplotlib: pip install 'gimpx[viz]'.") from exc
    axis = component if isinstance(component, str) else AXES[int(component)]
    if png is None:
        folder = source.directory if isinstance(source, Results) else Path(source)
        folder = folder if folder.is_dir() else folder.parent
        png = folder / f"load_curve_{reaction}_{axis}.png"
    figure = Figure(figsize=(6.0, 4.5), dpi=100)
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    ax.plot(xs, scale * ys, marker="o", markersize=3)
    ax.set_xlabel(x)
    label = f"{reaction}_{axis}" if scale == 1.0 else f"{scale:g} x {reaction}_{axis}"
    ax.set_ylabel(label)
    ax.set_title(title if title is not None else f"reaction {reaction}, component {axis}")
    ax.grid(True, alpha=0.3)
    figure.tight_layout()
    path = Path(png)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path
