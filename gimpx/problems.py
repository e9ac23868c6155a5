"""Standard validation problems with analytical solutions (used by demos, tests, benchmarks)."""

from __future__ import annotations

import numpy as np

from gimpx.grid import BackgroundGrid
from gimpx.materials import LinearElastic
from gimpx.points import MaterialPoints
from gimpx.scene import Loading, PreparedScene, Scene
from gimpx.terms import Dirichlet, Gravity


def self_weight_column(
    dim: int = 2,
    cells: int = 10,
    points_per_cell: int = 2,
    scheme: str = "ugimp",
    steps: int = 1,
    E: float = 1e6,
    height: float = 10.0,
    density: float = 80.0,
    g: float = 10.0,
    headroom: int = 2,
) -> Scene:
    """An elastic column (nu = 0) of height l0 under self-weight, one cell wide, on a grid
    that extends ``headroom`` cells above it; rollers on the sides and the base.

    The Cauchy stress is sigma_yy = -rho g (l0 - Y) with Y the initial height of a point.
    """
    h = height / cells
    lower = [0.0] * dim
    upper = [h] * (dim - 1) + [height + headroom * h]
    grid = BackgroundGrid.box(lower, upper, [1] * (dim - 1) + [cells + headroom])
    top = [h] * (dim - 1) + [height]
    points = MaterialPoints.seed(grid, points_per_cell, density, box=(lower, top))
    effects = [Gravity([0.0] * (dim - 1) + [-g])]
    for axis in range(dim - 1):
        effects += [Dirichlet(axis, 0.0, "roller"), Dirichlet(axis, h, "roller")]
    effects.append(Dirichlet(dim - 1, 0.0, "roller"))
    scene = Scene(grid=grid, points=points, material=LinearElastic(E, 0.0), effects=effects,
                  scheme=scheme, loading=Loading(steps=steps), name=f"column_{dim}d")
    scene.column = {"height": height, "density": density, "g": g}  # for column_error
    return scene


def column_stress_exact(points: MaterialPoints, height: float, density: float, g: float):
    """sigma_yy = -rho0 g (l0 - Y) at each point (exact at small and large strain)."""
    return -density * g * (height - points.x0[:, points.dim - 1])


def column_error(scene_or_points, height=None, density=None, g=None) -> float:
    """Volume-weighted error of sigma_yy normalised by rho g l0 (the usual column measure)."""
    if isinstance(scene_or_points, Scene | PreparedScene):
        source = getattr(scene_or_points, "source", scene_or_points)
        c = source.column
        points = scene_or_points.points
        height, density, g = c["height"], c["density"], c["g"]
    else:
        points = scene_or_points
    d = points.dim - 1
    exact = column_stress_exact(points, height, density, g)
    err = np.abs(points.stress[:, d, d] - exact)
    sums = np.array([np.sum(err * points.volume), np.sum(points.volume)])
    if isinstance(scene_or_points, Scene | PreparedScene) and \
            scene_or_points.grid.comm.size > 1:
        sums = scene_or_points.grid.comm.allreduce(sums)  # over the points of every rank
    return float(sums[0] / sums[1] / (density * g * height))


def softening_bar(
    cells: int,
    points_per_cell: int = 4,
    gradient_c: float | None = None,
    length: float = 10.0,
    E: float = 1000.0,
    sigma_y: float = 1.0,
    sigma_y_weak: float = 0.9,
    hardening: float = -50.0,
    weak_width: float = 1.0,
    end_displacement: float = 0.0125,
    steps: int = 25,
    scheme: str = "ugimp",
    gradient_form: str = "gradient",
    plastic_strain: str = "cell",
) -> Scene:
    """A 1D bar (uniaxial stress) fixed at x = 0 and compressed by a prescribed displacement at
    x = L, with a weak zone of width ``weak_width`` in the middle (lower sigma_y) and linear
    softening. With ``gradient_c`` the gradient-plasticity effect is on (points fixed: the
    small-strain theory); ``GradientPlasticity.from_band_width(weak_width, H)`` gives the c for
    which the analytical plastic zone is exactly the weak zone; ``gradient_form`` and
    ``plastic_strain`` are its ``form`` and ``plastic_strain`` options.
    """
    from gimpx.gradient import GradientPlasticity
    from gimpx.materials import VonMises

    grid = BackgroundGrid.box([0.0], [length], [cells])
    points = MaterialPoints.seed(grid, points_per_cell, 0.0)
    material = VonMises(E, 0.0, sigma_y, hardening=hardening)
    points.state = material.initial_state(points.count)
    weak = np.abs(points.x[:, 0] - 0.5 * length) < 0.5 * weak_width
    points.state["sigma_y0"][weak] = sigma_y_weak
    effects = [Dirichlet(0, 0.0, "fixed"),
               Dirichlet(0, length, "displacement", components=[0], value=-end_displacement,
                         name="end")]
    if gradient_c is not None:
        effects.append(GradientPlasticity(gradient_c, gradient_form, plastic_strain))
    scene = Scene(grid=grid, points=points, material=material, effects=effects, scheme=scheme,
                  move_points=False, loading=Loading(steps=steps), name="softening_bar")
    scene.bar = {"length": length, "E": E, "sigma_y_weak": sigma_y_weak, "H": hardening,
                 "w": weak_width, "end_displacement": end_displacement}
    return scene


def softening_bar_stress(u, length, E, sigma_y_weak, H, w):
    """Exact |sigma| for end shortening u of the bar whose plastic zone is the weak zone of
    width w (gradient plasticity with w = 2 pi sqrt(-c/H)): elastic sigma = E u / L up to
    sigma_y_weak, then from u = sigma L/E + w (sigma - sigma_y_weak)/H."""
    u = np.asarray(u, dtype=float)
    elastic = E * u / length
    softening = (u + w * sigma_y_weak / H) / (length / E + w / H)
    return np.where(elastic <= sigma_y_weak, elastic, softening)


def softening_bar_kappa(x, sigma, length, sigma_y_weak, H, w):
    """Exact plastic strain profile: kappa = A (1 + cos(2 pi (x - L/2)/w)) in the zone,
    A = (sigma - sigma_y_weak)/H."""
    A = (sigma - sigma_y_weak) / H
    xi = np.asarray(x) - 0.5 * length
    return np.where(np.abs(xi) < 0.5 * w, A * (1 + np.cos(2 * np.pi * xi / w)), 0.0)


#: gamma H / c_u of the vertical cut at load factor 1 (beyond its collapse, about 3.8)
CUT_N_MAX = 5.0


def cut_schedule(n_coarse: float = 3.0, d_coarse: float = 0.5, d_fine: float = 0.02,
                 n_end: float = CUT_N_MAX) -> list[float]:
    """Load factors of the vertical cut: steps of d_coarse in gamma H / c_u up to n_coarse,
    then d_fine up to n_end."""
    coarse = np.arange(d_coarse, n_coarse + 1e-9, d_coarse)
    fine = np.arange(n_coarse + d_fine, n_end + 1e-9, d_fine)
    return (np.concatenate([coarse, fine]) / CUT_N_MAX).tolist()


def vertical_cut(cells_per_height: int = 10, points_per_cell: int = 1, empty: int = 0,
                 effects=(), E: float = 1e4, back: float = 2.5, factors=None,
                 scheme: str = "ugimp") -> Scene:
    """A vertical cut of height H = 1 in undrained clay (von Mises, perfect plasticity, plane
    strain, c_u = sigma_y / sqrt 3 = 1, rho = 1) standing on a rough base (fixed on y = 0)
    with a roller at x = 0, the soil [0, back H] x [0, H]; gravity grows with the load factor
    (gamma H / c_u = CUT_N_MAX at 1). ``empty`` cells of the grid lie in front of the face
    and above the top surface (0: the grid ends at both). Classical collapse value
    gamma H / c_u: 3.83 (upper bound), about 3.78 (finite-element limit analysis).

    Args:
        cells_per_height: H / h.
        points_per_cell: points per cell and axis.
        empty: empty cells in front of the face and above the top.
        effects: further effects (stabilisation, B-bar, finite strain).
        E: Young's modulus (nu = 0.3).
        back: the soil's width behind the face, in H.
        factors: the load factors (default :func:`cut_schedule`).
        scheme: the GIMP scheme.
    """
    from gimpx.materials import VonMises

    n = cells_per_height
    h = 1.0 / n
    nx = round(back * n)
    grid = BackgroundGrid.box([0.0, 0.0], [(nx + empty) * h, (n + empty) * h],
                              [nx + empty, n + empty])
    points = MaterialPoints.seed(grid, points_per_cell, 1.0, box=([0.0, 0.0], [nx * h, 1.0]))
    scene = Scene(grid=grid, points=points, material=VonMises(E, 0.3, np.sqrt(3.0)),
                  effects=[Gravity([0.0, -CUT_N_MAX]), Dirichlet(0, 0.0, "roller"),
                           Dirichlet(1, 0.0, "fixed"), *effects], scheme=scheme,
                  loading=Loading(factors_=factors if factors is not None else cut_schedule()),
                  name="vertical_cut")
    scene.cut = {"height": 1.0, "c_u": 1.0, "face": nx * h, "h": h, "n_max": CUT_N_MAX}
    return scene
