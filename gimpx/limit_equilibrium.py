"""Limit equilibrium of simple slopes: Bishop's simplified method of slices on circles.

A reference for the strength-reduction factor of safety (:mod:`gimpx.safety`), independent of
the material point code. The ground is a simple slope of height H: the crest at y = H for
x <= x_crest, the face down to the toe (x_toe, 0), and a rigid base at y = 0 (the toe at the
base, Griffiths & Lane's depth factor D = 1: no circle goes below it). For a circle
(centre (x_c, y_c), radius R) the sliding mass between its entry and exit points is cut into
n vertical slices of width b, weight W and base inclination alpha; Bishop's simplified
method (Bishop 1955, Geotechnique 5(1)) satisfies moment equilibrium about the centre and
vertical equilibrium of each slice:

    F = sum [c b + W tan(phi)] / m_alpha / sum W sin(alpha),
    m_alpha = cos(alpha) (1 + tan(alpha) tan(phi) / F),

solved by fixed-point iteration; for phi = 0 it is the exact moment balance of the circle.
:func:`bishop_slope` searches the centre and the radius for the smallest F (a grid search,
then Nelder-Mead from the best four).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize

from gimpx.errors import GimpxError

Array = npt.NDArray[np.float64]


def slope_surface(x: npt.ArrayLike, height: float, x_crest: float, x_toe: float) -> Array:
    """The ground surface y(x) of the simple slope (H behind the crest, 0 beyond the toe)."""
    x = np.asarray(x, dtype=float)
    t = np.clip((x - x_crest) / (x_toe - x_crest), 0.0, 1.0) if x_toe > x_crest else \
        (x >= x_crest).astype(float)
    return height * (1.0 - t)


def bishop_circle(centre: tuple[float, float], radius: float, height: float, x_crest: float,
                  x_toe: float, cohesion: float, phi_deg: float, gamma: float,
                  slices: int = 200, x_min: float = 0.0) -> float:
    """Bishop's simplified F of one circle (inf when it cuts no mass, leaves x >= x_min or
    goes below the base).

    Args:
        centre: (x_c, y_c).
        radius: R.
        height, x_crest, x_toe: the slope (see the module docstring).
        cohesion, phi_deg, gamma: c, phi (degrees) and the unit weight.
        slices: the number of slices.
        x_min: the back of the ground (the circle must enter at x >= x_min).

    Returns:
        F.
    """
    xc, yc = centre
    if radius <= 0:
        return np.inf
    x = np.linspace(max(xc - radius, x_min), min(xc + radius, x_toe), 4 * slices + 1)
    base = yc - np.sqrt(np.maximum(radius**2 - (x - xc) ** 2, 0.0))
    inside = base < slope_surface(x, height, x_crest, x_toe)
    if inside.sum() < 3:
        return np.inf
    if inside[0] or inside[-1]:
        return np.inf  # the lower arc does not enter and leave through the surface
    idx = np.flatnonzero(inside)
    a, b = x[idx[0] - 1], x[idx[-1] + 1]
    edges = np.linspace(a, b, slices + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    width = np.diff(edges)
    y_base = yc - np.sqrt(np.maximum(radius**2 - (mid - xc) ** 2, 0.0))
    if y_base.min() < -1e-9 * height:
        return np.inf  # below the rigid base
    thickness = np.maximum(slope_surface(mid, height, x_crest, x_toe) - y_base, 0.0)
    weight = gamma * thickness * width
    # the face looks towards +x: the mass slides towards it, rotating about the centre, and
    # alpha > 0 where the base rises towards the back (x < x_c)
    alpha = np.arcsin(np.clip((xc - mid) / radius, -1.0, 1.0))
    driving = float(np.sum(weight * np.sin(alpha)))
    if driving <= 0.0:
        return np.inf
    tan_phi = np.tan(np.radians(phi_deg))
    F = 1.0
    for _ in range(200):
        m = np.cos(alpha) * (1.0 + np.tan(alpha) * tan_phi / F)
        if np.any(m <= 0.0):
            return np.inf
        new = float(np.sum((cohesion * width + weight * tan_phi) / m) / driving)
        if abs(new - F) < 1e-12 * F:
            return new
        F = new
    return F


def bishop_slope(height: float, run: float, crest: float, cohesion: float, phi_deg: float,
                 gamma: float, slices: int = 200, x_min: float | None = None
                 ) -> tuple[float, tuple[float, float, float]]:
    """The smallest Bishop F over circles of the simple slope.

    The slope: crest at x = crest (y = height), toe at x = crest + run (y = 0), rigid base at
    y = 0, ground from x_min (default 0) on.

    Args:
        height: H.
        run: the horizontal length of the face (2 H for a 2:1 slope; 0 for a vertical cut).
        crest: the crest's x.
        cohesion, phi_deg, gamma: c, phi (degrees) and the unit weight.
        slices: the number of slices of each circle.
        x_min: the back of the ground.

    Returns:
        (F, (x_c, y_c, R)) of the critical circle.

    Raises:
        GimpxError: no circle cuts the slope (bad geometry).
    """
    x_toe = crest + run
    x_min = 0.0 if x_min is None else x_min

    def f(v):
        return bishop_circle((v[0], v[1]), v[2], height, crest, x_toe, cohesion, phi_deg,
                             gamma, slices, x_min)

    grid = []
    for xc in np.linspace(crest - 1.0 * height, x_toe + 2.0 * height, 31):
        for yc in np.linspace(0.5 * height, 4.0 * height, 36):
            toe = np.hypot(xc - x_toe, yc)  # circles through the toe and inside it
            for R in toe * np.linspace(0.5, 1.05, 12):
                grid.append((f((xc, yc, R)), (xc, yc, R)))
    grid = [g for g in grid if np.isfinite(g[0])]
    if not grid:
        raise GimpxError("no circle cuts this slope: check its height, run and crest.")
    grid.sort(key=lambda g: g[0])
    value, circle = grid[0]
    for _, start in grid[:4]:  # Nelder-Mead from the best circles of the grid
        result = minimize(f, np.array(start), method="Nelder-Mead",
                          options={"xatol": 1e-7 * height, "fatol": 1e-10, "maxiter": 4000})
        if result.fun < value:
            value, circle = float(result.fun), tuple(float(v) for v in result.x)
    return float(value), tuple(float(v) for v in circle)  # type: ignore[return-value]
