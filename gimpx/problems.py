"""Validation problems with closed-form references, shared by the demos, tests and benchmarks.

Each builder returns the scene and, separately, the numbers its reference needs: a
:class:`Problem` ``(scene, parameters)`` (nothing is attached to the scene). The run and
measure helpers of a problem read those parameters. The last section holds what the demos
share for output (printing on rank 0, gathering points, the result files with their
provenance: revision, command, machine, threads, date).

Every helper runs in serial and under ``mpiexec -n N``: collective calls (``Solver.advance``,
:func:`gathered`, :func:`rank_sum`) run on every rank; post-processing that reads particle
arrays uses the gathered points on rank 0.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gimpx._dolfinx import MPI
from gimpx.analytical import elastica_tip
from gimpx.errors import ConvergenceError, GimpxError
from gimpx.gradient import GradientPlasticity
from gimpx.grid import BackgroundGrid
from gimpx.kinematics import FiniteStrain
from gimpx.materials import LinearElastic, VonMises
from gimpx.materials.base import Material
from gimpx.parallel import gather_points, global_count
from gimpx.points import MaterialPoints
from gimpx.scene import Loading, PreparedScene, Scene
from gimpx.solver import Solver, SolverSettings, convergence_rate
from gimpx.terms import Dirichlet, GhostPenalty, Gravity, ParticleDisplacement, PointLoad

COMM = MPI.COMM_WORLD


@dataclass(frozen=True)
class Problem:
    """A scene and the parameters of its closed-form reference.

    Attributes:
        scene: the scene, ready to validate and run.
        parameters: the numbers the reference and the measurements need (names per builder).
    """

    scene: Scene
    parameters: dict[str, Any] = field(default_factory=dict)


# -- the column under self-weight ---------------------------------------------------------------
def column_problem(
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
) -> Problem:
    """An elastic column (nu = 0) of height l0 under self-weight, one cell wide, on a grid
    that extends ``headroom`` cells above it; rollers on the sides and the base.

    The Cauchy stress is sigma_yy = -rho g (l0 - Y) with Y the initial height of a point.

    Args:
        dim: 1, 2 or 3.
        cells: cells over the height l0 (the cell size is l0 / cells in every direction).
        points_per_cell: per direction.
        scheme: "mpm", "ugimp" or "cpgimp".
        steps: equal load steps.
        E: Young's modulus (nu = 0).
        height: l0.
        density: rho.
        g: the magnitude of gravity.
        headroom: empty cells above the column.

    Returns:
        The scene and ``{"height", "density", "g"}`` (the arguments of
        :func:`column_stress_exact`).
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
    return Problem(scene, {"height": height, "density": density, "g": g})


def self_weight_column(*args: Any, **kwargs: Any) -> Scene:
    """The scene of :func:`column_problem` (same arguments), for runs that need no
    reference."""
    return column_problem(*args, **kwargs).scene


def column_stress_exact(points: MaterialPoints, height: float, density: float, g: float):
    """sigma_yy = -rho0 g (l0 - Y) at each point (exact at small and large strain).

    Returns:
        (N,) array, one value per point.
    """
    return -density * g * (height - points.x0[:, points.dim - 1])


def column_error(target: Problem | Scene | PreparedScene | MaterialPoints,
                 height: float | None = None,
                 density: float | None = None, g: float | None = None) -> float:
    """Volume-weighted error of sigma_yy normalised by rho g l0 (the usual column measure).

    Args:
        target: a :class:`Problem` of :func:`column_problem` (its parameters are used), or a
            Scene, its prepared run (``solver.scene``) or MaterialPoints with ``height``,
            ``density`` and ``g`` given. For a scene the sums are over the points of every
            rank.

    Raises:
        GimpxError: a Scene or points without the three parameters.
    """
    comm = None
    if isinstance(target, Problem):
        height, density, g = (target.parameters[k] for k in ("height", "density", "g"))
        target = target.scene
    if None in (height, density, g):
        raise GimpxError("column_error needs height, density and g: pass the Problem of "
                         "column_problem(...) or give the three numbers.")
    if isinstance(target, Scene | PreparedScene):
        comm = target.grid.comm
        target = target.points
    points = target
    d = points.dim - 1
    exact = column_stress_exact(points, height, density, g)
    err = np.abs(points.stress[:, d, d] - exact)
    sums = np.array([np.sum(err * points.volume), np.sum(points.volume)])
    if comm is not None and comm.size > 1:
        sums = comm.allreduce(sums)  # over the points of every rank
    return float(sums[0] / sums[1] / (density * g * height))


# -- the 1D softening bar with gradient plasticity ------------------------------------------------
def softening_bar_problem(
    cells: int,
    points_per_cell: int = 4,
    gradient: bool = False,
    length: float = 10.0,
    E: float = 1000.0,
    sigma_y: float = 1.0,
    sigma_y_weak: float = 0.9,
    hardening: float = -50.0,
    weak_width: float = 1.0,
    end_displacement: float = 0.0125,
    steps: int = 25,
    scheme: str = "ugimp",
    modulus: float | None = None,
    offset: float = 0.0,
    move_points: bool = False,
) -> Problem:
    """A 1D bar (uniaxial stress) fixed at x = 0 and compressed by a prescribed displacement at
    x = L, with a weak zone of width ``weak_width`` centred at L/2 + ``offset`` (lower
    sigma_y) and linear softening. With ``gradient`` the gradient-plasticity effect is on,
    with the c whose 1D plastic zone is exactly the weak zone
    (:meth:`GradientPlasticity.from_band_width`, coupling ``modulus``).

    Args:
        cells: grid cells along the bar.
        points_per_cell: points per cell.
        gradient: add the gradient effect.
        length, E, sigma_y, sigma_y_weak, hardening, weak_width: the bar.
        end_displacement: the end shortening at the last step.
        steps: load steps.
        scheme: the GIMP scheme.
        modulus: the coupling modulus H_chi (None: the default).
        offset: the weak zone's shift from the middle of the bar.
        move_points: whether the points move (updated Lagrangian).

    Returns:
        The scene and ``{"length", "E", "sigma_y_weak", "H", "w", "end_displacement",
        "centre"}`` (``w`` the effective width of :func:`softening_bar_stress`: the weak
        width for the local model, :meth:`GradientPlasticity.effective_width` with the
        gradient effect).
    """
    grid = BackgroundGrid.box([0.0], [length], [cells])
    points = MaterialPoints.seed(grid, points_per_cell, 0.0)
    material = VonMises(E, 0.0, sigma_y, hardening=hardening)
    points.state = material.initial_state(points.count)
    centre = 0.5 * length + offset
    weak = np.abs(points.x[:, 0] - centre) < 0.5 * weak_width
    points.state["sigma_y0"][weak] = sigma_y_weak
    effects = [Dirichlet(0, 0.0, "fixed"),
               Dirichlet(0, length, "displacement", components=[0], value=-end_displacement,
                         name="end")]
    width = weak_width
    if gradient:
        term = GradientPlasticity.from_band_width(weak_width, hardening, modulus)
        effects.append(term)
        width = term.effective_width(hardening)
    scene = Scene(grid=grid, points=points, material=material, effects=effects, scheme=scheme,
                  move_points=move_points, loading=Loading(steps=steps), name="softening_bar")
    return Problem(scene, {"length": length, "E": E, "sigma_y_weak": sigma_y_weak,
                           "H": hardening, "w": width,
                           "end_displacement": end_displacement, "centre": centre})


def softening_bar(*args: Any, **kwargs: Any) -> Scene:
    """The scene of :func:`softening_bar_problem` (same arguments)."""
    return softening_bar_problem(*args, **kwargs).scene


def softening_bar_stress(u, length, E, sigma_y_weak, H, w):
    """Exact |sigma| for end shortening u of the bar whose plastic zone is the weak zone:
    elastic sigma = E u / L up to sigma_y_weak, then from u = sigma L/E + w (sigma -
    sigma_y_weak)/H, with w the zone's effective width
    (:meth:`gimpx.GradientPlasticity.effective_width`)."""
    u = np.asarray(u, dtype=float)
    elastic = E * u / length
    softening = (u + w * sigma_y_weak / H) / (length / E + w / H)
    return np.where(elastic <= sigma_y_weak, elastic, softening)


def softening_bar_kappa(x, sigma, centre, sigma_y_weak, H, k, theta):
    """Exact plastic strain profile of the zone |xi| < a = theta / k (xi = x - centre):
    kappa = (sigma_y_weak - sigma) / -H (1 + cos(k xi) / |cos(theta)|)
    (:meth:`gimpx.GradientPlasticity.zone`; de Borst & Muehlhaus' A (1 + cos(2 pi xi / w))
    in the limit theta -> pi)."""
    A = (sigma - sigma_y_weak) / H
    xi = np.asarray(x) - centre
    return np.where(np.abs(xi) < theta / k, A * (1 + np.cos(k * xi) / abs(np.cos(theta))),
                    0.0)


# -- plane-strain compression of a von Mises block (demos/compression_block.py) -----------------
#: load factors = delta / delta_y: a bracket of first yield at 1 -+ 1e-7, then the plastic branch
BLOCK_FACTORS = (0.5, 1.0 - 1e-7, 1.0 + 1e-7, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0,
                 32.0, 40.0)
BLOCK_TOP = "platen"  # the name of the platen condition: its reaction is reported under it


def first_yield_stress(sigma_y: float, nu: float) -> float:
    """|sigma_yy| at first yield in plane strain with sigma_xx = 0: sigma_y/sqrt(1-nu+nu^2)."""
    return sigma_y / np.sqrt(1.0 - nu + nu * nu)


def limit_stress(sigma_y: float) -> float:
    """Perfectly plastic plane-strain limit |sigma_yy| = 2 sigma_y / sqrt(3)."""
    return 2.0 * sigma_y / np.sqrt(3.0)


def first_yield_displacement(E: float, nu: float, sigma_y: float, height: float) -> float:
    """Platen displacement at first yield: H (1 - nu^2) |sigma_yy|_fy / E."""
    return height * (1.0 - nu * nu) * first_yield_stress(sigma_y, nu) / E


def hardening_slope(E: float, nu: float, hardening: float) -> float:
    """Asymptotic d sigma_yy / d eps_yy of the plane-strain plastic branch (linear hardening)."""
    r = (E + 2.0 * nu * hardening) / (2.0 * (E + hardening))
    return 1.0 / ((1.0 - nu * r) / E + (2.0 - r) / (2.0 * hardening))


def uniaxial_hardening_slope(E: float, hardening: float) -> float:
    """Plastic slope of a bar in uniaxial stress: E H / (E + H)."""
    return E * hardening / (E + hardening)


def compression_block(scheme: str = "mpm", E: float = 1e8, nu: float = 0.3,
                      sigma_y: float = 1.0, hardening: float = 0.0,
                      cells: tuple[int, int] = (2, 2), points_per_cell: int = 2,
                      width: float = 1.0, height: float = 1.0,
                      factors=BLOCK_FACTORS) -> Problem:
    """The block on a grid that ends at it; load factor 1 is the first-yield displacement.

    Effects: roller on x = 0, roller on y = 0, the platen on y = height (kind "displacement",
    component 1 only: smooth).

    Returns:
        The scene and ``{"width", "height", "delta_y"}``.
    """
    grid = BackgroundGrid.box([0.0, 0.0], [width, height], list(cells))
    points = MaterialPoints.seed(grid, points_per_cell, 0.0)
    material = VonMises(E, nu, sigma_y, hardening=hardening)
    delta_y = first_yield_displacement(E, nu, sigma_y, height)
    effects = [
        Dirichlet(0, 0.0, "roller"),
        Dirichlet(1, 0.0, "roller"),
        Dirichlet(1, height, "displacement", components=[1], value=-delta_y, name=BLOCK_TOP),
    ]
    scene = Scene(grid=grid, points=points, material=material, effects=effects,
                  scheme=scheme, loading=Loading(factors_=list(factors)),
                  name="compression_block")
    return Problem(scene, {"width": width, "height": height, "delta_y": delta_y})


def hardening_bar(E: float = 1e8, sigma_y: float = 1.0, hardening: float = 1e7,
                  cells: int = 4, factors=(0.5, 1.0, 2.0, 3.0, 4.0)) -> Scene:
    """A 1D bar (uniaxial stress) of length 1, fixed at x = 0, pulled at x = 1; load factor 1
    is the yield displacement sigma_y / E."""
    grid = BackgroundGrid.box([0.0], [1.0], [cells])
    points = MaterialPoints.seed(grid, 2, 0.0)
    effects = [Dirichlet(0, 0.0, "fixed"),
               Dirichlet(0, 1.0, "displacement", components=[0], value=sigma_y / E, name="end")]
    return Scene(grid=grid, points=points,
                 material=VonMises(E, 0.0, sigma_y, hardening=hardening),
                 effects=effects, loading=Loading(factors_=list(factors)),
                 name="bar_hardening")


def run_block(problem: Problem) -> tuple[Solver, dict]:
    """Run :func:`compression_block` step by step (collective).

    Returns:
        The solver and rows, one entry per step: ``factor``, ``reaction_stress`` (|R_y| / W),
        ``residuals``; from the particles (rank 0 only in parallel) ``syy_mean``,
        ``syy_min``, ``syy_max``, ``sxx_max``, ``eq_plastic_strain`` (the largest) and
        ``sigma_eq_mean``.
    """
    scene = problem.scene
    scene.validate()
    solver = Solver(scene)
    width = problem.parameters["width"]
    rows: dict[str, list] = {k: [] for k in ("factor", "reaction_stress", "syy_mean", "syy_min",
                                             "syy_max", "sxx_max", "eq_plastic_strain",
                                             "sigma_eq_mean", "residuals")}
    for k, lam in enumerate(scene.loading.factors(), start=1):
        record = solver.advance(float(lam), k)
        rows["factor"].append(float(lam))
        rows["reaction_stress"].append(-record.reactions[BLOCK_TOP][1] / width)
        rows["residuals"].append(record.residuals)
        p = gathered(solver)  # all the points on rank 0, None on the others
        if p is None:
            continue
        syy = -p.stress[:, 1, 1]
        rows["syy_mean"].append(float(np.sum(syy * p.volume) / np.sum(p.volume)))
        rows["syy_min"].append(float(syy.min()))
        rows["syy_max"].append(float(syy.max()))
        rows["sxx_max"].append(float(np.abs(p.stress[:, 0, 0]).max()))
        rows["eq_plastic_strain"].append(float(p.state["eq_plastic_strain"].max()))
        rows["sigma_eq_mean"].append(float(np.mean(
            scene.material.equivalent_stress(p.stress, 2))))
    return solver, rows


def measure_block(problem: Problem, rows: dict) -> dict:
    """Relative errors of first yield (stress, displacement) and of the limit, from the
    reaction and from the particles.

    Args:
        problem: the :func:`compression_block` that was run.
        rows: what :func:`run_block` returned for it (on rank 0).

    Returns:
        The first-yield bracket (largest eq_plastic_strain just below and above delta_y), the
        relative errors against :func:`first_yield_stress`, :func:`limit_stress` and
        :func:`first_yield_displacement`, the particle spread and sigma_xx at the limit.
    """
    m = problem.scene.material
    delta_y = problem.parameters["delta_y"]
    f = np.array(rows["factor"])
    s_fy, s_lim = first_yield_stress(m.sigma_y, m.nu), limit_stress(m.sigma_y)
    below = int(np.argmin(np.abs(f - (1.0 - 1e-7))))
    above = int(np.argmin(np.abs(f - (1.0 + 1e-7))))
    elastic = 0  # lambda = 0.5
    # linear elastic branch: the displacement at which sigma_eq reaches sigma_y
    delta_fy = f[elastic] * delta_y * m.sigma_y / rows["sigma_eq_mean"][elastic]
    last = -1
    spread = (rows["syy_max"][last] - rows["syy_min"][last]) / s_lim
    return {
        "first_yield_bracket": [rows["eq_plastic_strain"][below],
                                rows["eq_plastic_strain"][above]],
        "first_yield_reaction_error": rows["reaction_stress"][below] / (f[below] * s_fy) - 1.0,
        "first_yield_particle_error": rows["syy_mean"][below] / (f[below] * s_fy) - 1.0,
        "first_yield_displacement_error": delta_fy / delta_y - 1.0,
        "limit_factor": float(f[last]),
        "limit_reaction_error": rows["reaction_stress"][last] / s_lim - 1.0,
        "limit_particle_error": rows["syy_mean"][last] / s_lim - 1.0,
        "limit_particle_spread": spread,
        "limit_sxx_max": rows["sxx_max"][last] / s_lim,
    }


# -- Prandtl's smooth strip footing (demos/strip_footing.py) -------------------------------------
PRANDTL = 2.0 + np.pi  # q_u / c_u of a strip footing on a weightless Tresca soil
FOOTING = "footing"  # the name of the footing condition: its reaction is reported under it


def strip_footing(cells_per_half_width: int = 4, points_per_cell: int = 1,
                  scheme: str = "ugimp", B: float = 2.0, width: float = 3.0,
                  depth: float = 2.5, E: float = 1e4, nu: float = 0.3, c_u: float = 1.0,
                  settlement: float = 0.006, steps: int = 30, rough: bool = False) -> Problem:
    """Half of a strip footing of width B on a soil block width*B wide and depth*B deep.

    h = (B/2) / cells_per_half_width; the footing settles by ``settlement`` * B over
    ``steps`` equal steps; von Mises with sigma_y = sqrt(3) c_u, perfect plasticity. The exact
    limit pressure is :data:`PRANDTL` c_u.

    Args:
        cells_per_half_width: cells under the half-footing.
        points_per_cell: per direction.
        scheme: "mpm", "ugimp" or "cpgimp".
        B: footing width.
        width, depth: the soil block, in units of B.
        E, nu, c_u: elasticity and undrained strength.
        settlement: the final settlement over B.
        steps: equal load steps.
        rough: also hold u_x = 0 under the footing.

    Returns:
        The scene and ``{"B", "c_u", "settlement", "h"}`` (the settlement in length units).
    """
    h = 0.5 * B / cells_per_half_width
    nx, ny = round(width * B / h), round(depth * B / h)
    lx, ly = nx * h, ny * h
    grid = BackgroundGrid.box([0.0, -ly], [lx, 0.0], [nx, ny])
    points = MaterialPoints.seed(grid, points_per_cell, 0.0)
    material = VonMises(E, nu, np.sqrt(3.0) * c_u)
    s = settlement * B
    if rough:
        footing = Dirichlet(
            1, 0.0, "displacement", components=[0, 1],
            value=lambda x: np.column_stack([np.zeros(len(x)), np.full(len(x), -s)]),
            within=([0.0, 0.0], [0.5 * B, 0.0]), name=FOOTING)
    else:
        footing = Dirichlet(1, 0.0, "displacement", components=[1], value=-s,
                            within=([0.0, 0.0], [0.5 * B, 0.0]), name=FOOTING)
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(0, lx, "roller"),
               Dirichlet(1, -ly, "roller"), footing]
    scene = Scene(grid=grid, points=points, material=material, effects=effects,
                  scheme=scheme, loading=Loading(steps=steps), name="strip_footing")
    return Problem(scene, {"B": B, "c_u": c_u, "settlement": s, "h": h})


def run_footing(problem: Problem) -> tuple[Solver, dict]:
    """Run until the last step or the first step that does not converge (then stop, keeping
    the last converged state).

    Returns:
        The solver and rows: q / c_u against settlement / B, iterations, residuals, the
        failure (None or its cause), time, ``peak`` q / c_u, ``error`` = peak / (2 + pi) - 1,
        points (in parallel ``max_displacement_over_h``, from the particles, on rank 0 only).
    """
    scene = problem.scene
    scene.validate()
    solver = Solver(scene)
    f = problem.parameters
    rows = {"settlement": [0.0], "q": [0.0], "iterations": [], "residuals": [],
            "failure": None}
    t0 = time.perf_counter()
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(lam), k)
            reaction = -record.reactions[FOOTING][1]
            rows["settlement"].append(float(lam) * f["settlement"] / f["B"])
            rows["q"].append(reaction / (0.5 * f["B"]) / f["c_u"])
            rows["iterations"].append(record.iterations)
            rows["residuals"].append(record.residuals)
    except ConvergenceError as exc:
        rows["failure"] = failure_reason(exc)
    rows["time"] = time.perf_counter() - t0
    rows["peak"] = float(max(rows["q"]))
    rows["error"] = rows["peak"] / PRANDTL - 1.0
    rows["points"] = global_count(scene.grid.comm, scene.points)
    p = gathered(solver)  # all the points on rank 0, None on the others
    if p is not None:
        rows["max_displacement_over_h"] = float(np.abs(p.displacement).max() / f["h"])
    return solver, rows


# -- conditions that follow the material (demos/following_platen.py) ----------------------------
FOLLOWING_BLOCK = {"E": 1e3, "nu": 0.3, "sigma_y": 1.0, "hardening": 100.0}


def following_platen_block(cells: int = 10, push_cells: float = 5.0, steps: int = 50,
                           points_per_cell: int = 2, penalty: float = 1e3,
                           scheme: str = "cpgimp", grid_platen: bool = False,
                           material: dict | None = None) -> Problem:
    """A unit hardening von Mises block (finite strain) compressed between smooth platens by
    ``push_cells`` cells: a roller on the base (y = 0) and on the symmetry plane (x = 0),
    and on top a platen of particles (:class:`gimpx.ParticleDisplacement` on the top faces
    of the top row of points, u_y = -delta Y / H, the homogeneous field, so the block's
    vertical stretch is
    l_y = 1 - delta / H) or, with ``grid_platen``, the same motion on the grid plane y = H.
    The grid reaches past the width the block spreads to (l_x ~ 1 / l_y).

    Args:
        cells: cells over the block's height and width (h = 1 / cells).
        push_cells: the platen's travel in cells.
        steps: equal load steps.
        points_per_cell: per direction.
        penalty: the dimensionless penalty beta.
        scheme: "mpm", "ugimp" or "cpgimp".
        grid_platen: the platen on the grid plane instead of on the particles.
        material: E, nu, sigma_y, hardening (default :data:`FOLLOWING_BLOCK`).

    Returns:
        The scene and ``{"width", "height", "delta", "material"}``.
    """
    m = {**FOLLOWING_BLOCK, **(material or {})}
    h = 1.0 / cells
    delta = push_cells * h
    nx = int(np.ceil(1.2 * cells / (1.0 - delta))) + 1
    grid = BackgroundGrid.box([0.0, 0.0], [nx * h, 1.0], [nx, cells])
    points = MaterialPoints.seed(grid, points_per_cell, 0.0, box=([0.0, 0.0], [1.0, 1.0]))
    if grid_platen:
        platen = Dirichlet(1, 1.0, "displacement", components=[1], value=-delta,
                           name=BLOCK_TOP)
    else:
        platen = ParticleDisplacement(
            [1], value=lambda X: -delta * X[:, 1], penalty=penalty, name=BLOCK_TOP, face="+y",
            box=([0.0, 1.0 - 0.5 * h / points_per_cell], [1.0, 1.0]))
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(1, 0.0, "roller"), platen,
               FiniteStrain()]
    material_ = VonMises(m["E"], m["nu"], m["sigma_y"], hardening=m["hardening"])
    scene = Scene(grid=grid, points=points, material=material_, effects=effects,
                  scheme=scheme, loading=Loading(steps=steps), name="following_platen")
    return Problem(scene, {"width": 1.0, "height": 1.0, "delta": delta, "material": m})


def run_following_block(problem: Problem, raise_failure: bool = False) -> tuple[Solver, dict]:
    """Run :func:`following_platen_block` step by step (collective).

    Args:
        problem: the block.
        raise_failure: raise the ConvergenceError of a failed step instead of stopping.

    Returns:
        The solver and rows: ``stretch`` (l_y = 1 - lambda delta / H), ``force`` (the platen
        force per unit undeformed width, positive in compression), ``iterations``,
        ``gap`` (the penalty's largest gap, 0 on the grid plane), ``failure`` (None or the
        cause) and ``time``.
    """
    scene = problem.scene
    scene.validate()
    solver = Solver(scene)
    f = problem.parameters
    rows: dict[str, Any] = {"stretch": [], "force": [], "iterations": [], "gap": [],
                            "failure": None}
    platen = next(e for e in scene.effects if e.reaction_label() == BLOCK_TOP)
    t0 = time.perf_counter()
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(lam), k)
            rows["stretch"].append(1.0 - float(lam) * f["delta"] / f["height"])
            rows["force"].append(-record.reactions[BLOCK_TOP][1] / f["width"])
            rows["iterations"].append(record.iterations)
            rows["gap"].append(float(getattr(platen, "last_gap", 0.0)))
    except ConvergenceError as exc:
        if raise_failure:
            raise
        rows["failure"] = failure_reason(exc)
    rows["time"] = time.perf_counter() - t0
    return solver, rows


def penetrating_footing(cells_per_half_width: int = 4, points_per_cell: int = 2,
                        penetration: float = 1.0, steps: int = 250, rough: bool = True,
                        B: float = 2.0, width: float = 3.0, depth: float = 2.5,
                        headroom: float = 0.75, E: float = 1e4, nu: float = 0.3,
                        c_u: float = 1.0, penalty: float = 1e3,
                        scheme: str = "cpgimp", face: str | None = None,
                        finite_strain: bool = False, line_search: int = 0,
                        predictor: str = "zero", fbar_average: str = "total",
                        patch: str = "group") -> Problem:
    """The strip footing of :func:`strip_footing` pushed by a rigid footing of particles to
    ``penetration`` * B: the soil's top row of points under the half-footing (x < B/2)
    carries a :class:`gimpx.ParticleDisplacement` (u_y = -penetration B times the load
    factor, and u_x = 0 when ``rough``), which follows the points down; the grid reaches
    ``headroom`` B above the surface for the heave. Moving points with B-bar (incremental
    small strain) or, with ``finite_strain``, Hencky finite strain with its counterpart
    F-bar (with one point per cell the perfectly plastic footing stalls at a few percent of
    B). ``face``: where the penalty acts (None: the points' centres; "+y": their top faces).
    ``fbar_average``, ``patch``: the options of B-bar and F-bar (:class:`gimpx.BBar`;
    ``fbar_average`` at finite strain only).
    ``line_search`` and ``predictor``: the solver's settings
    (:class:`gimpx.solver.SolverSettings`); without the line search the run stops near a
    penetration of one cell, where a step starts 25-30 % out of balance after points
    near the footing's edge entered other stencil groups (docs/demos.md).

    Returns:
        The scene and ``{"B", "c_u", "penetration", "h"}`` (the penetration in length units).
    """
    from gimpx.kinematics import BBar

    h = 0.5 * B / cells_per_half_width
    nx, ny, nup = round(width * B / h), round(depth * B / h), round(headroom * B / h)
    lx, ly = nx * h, ny * h
    grid = BackgroundGrid.box([0.0, -ly], [lx, nup * h], [nx, ny + nup])
    points = MaterialPoints.seed(grid, points_per_cell, 0.0, box=([0.0, -ly], [lx, 0.0]))
    s = penetration * B
    footing = ParticleDisplacement(
        [0, 1] if rough else [1], value=[0.0, -s] if rough else [-s], penalty=penalty,
        face=face, box=([0.0, -0.5 * h / points_per_cell], [0.5 * B, 0.0]), name=FOOTING)
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(0, lx, "roller"),
               Dirichlet(1, -ly, "roller"), footing,
               BBar(fbar_average=fbar_average, patch=patch)]
    if finite_strain:
        effects.append(FiniteStrain())
    scene = Scene(grid=grid, points=points, material=VonMises(E, nu, np.sqrt(3.0) * c_u),
                  effects=effects, scheme=scheme, loading=Loading(steps=steps),
                  name="penetrating_footing")
    scene.solver.line_search, scene.solver.predictor = line_search, predictor
    return Problem(scene, {"B": B, "c_u": c_u, "penetration": s, "h": h})


def run_penetrating_footing(problem: Problem) -> tuple[Solver, dict]:
    """Run :func:`penetrating_footing` until the last step or the first failure.

    Returns:
        The solver and rows: ``penetration`` / B, ``q`` / c_u (the footing's reaction over
        the half-width B/2), ``iterations``, ``cuts``, ``failure`` (the last attempt's
        cause, or the error that stopped the run, e.g. a point leaving the grid),
        ``failure_message`` (the whole message, with the causes the solver names),
        ``time``.
    """
    scene = problem.scene
    scene.validate()
    solver = Solver(scene)
    f = problem.parameters
    rows: dict[str, Any] = {"penetration": [0.0], "q": [0.0], "iterations": [], "cuts": [],
                            "failure": None, "failure_message": None}
    t0 = time.perf_counter()
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(lam), k)
            rows["penetration"].append(float(lam) * f["penetration"] / f["B"])
            rows["q"].append(-record.reactions[FOOTING][1] / (0.5 * f["B"]) / f["c_u"])
            rows["iterations"].append(record.iterations)
            rows["cuts"].append(record.cuts)
    except ConvergenceError as exc:
        rows["failure"] = failure_reason(exc)
        rows["failure_message"] = str(exc)
    except GimpxError as exc:  # e.g. a point pushed out of the grid: the run stops there
        rows["failure"] = rows["failure_message"] = str(exc)
    rows["time"] = time.perf_counter() - t0
    return solver, rows


# -- the 1D bar with local softening (demos/softening_bar_local.py) ------------------------------
LOCAL_BAR = {"E": 2e4, "sigma_y": 2.0, "H": -2e4 / 40.0, "length": 1.0, "weak": 0.9}


def post_peak_slope(h: float, E: float = LOCAL_BAR["E"], H: float = LOCAL_BAR["H"],
                    L: float = LOCAL_BAR["length"]) -> float:
    """d sigma / d u past the peak with a softening zone of width h: 1 / (L/E + h/H)."""
    return 1.0 / (L / E + h / H)


def dissipated_energy(h: float, sigma_p: float, sigma_e: float,
                      H: float = LOCAL_BAR["H"]) -> float:
    """Plastic work per unit area in a zone of width h from sigma_p down to sigma_e."""
    return h * (sigma_p**2 - sigma_e**2) / (2.0 * abs(H))


def local_softening_bar(cells: int, points_per_cell: int = 2, scheme: str = "ugimp",
                        drop: float = 0.95, steps_to_peak: int = 20) -> Problem:
    """The bar of :data:`LOCAL_BAR` on ``cells`` cells (odd, so that a cell holds the centre),
    weak central cell.

    Steps of u_peak / steps_to_peak up to the peak, then equal steps of about that size until
    the closed form gives sigma = (1 - drop) sigma_p (or 3 u_peak when the branch snaps
    back).

    Returns:
        The scene and :data:`LOCAL_BAR` with ``h``, ``sigma_p``, ``u_peak``, ``u_end`` and the
        closed-form post-peak ``slope``.

    Raises:
        GimpxError: an even number of cells.
    """
    if cells % 2 == 0:
        raise GimpxError(f"use an odd number of cells (got {cells}) so that one cell "
                         "holds the centre of the bar.")
    E, SIGMA_Y, H = LOCAL_BAR["E"], LOCAL_BAR["sigma_y"], LOCAL_BAR["H"]
    LENGTH, WEAK = LOCAL_BAR["length"], LOCAL_BAR["weak"]
    grid = BackgroundGrid.box([0.0], [LENGTH], [cells])
    points = MaterialPoints.seed(grid, points_per_cell, 0.0)
    material = VonMises(E, 0.0, SIGMA_Y, hardening=H, residual_yield=0.0)
    h = LENGTH / cells
    points.state = material.initial_state(points.count)
    weak = np.abs(points.x[:, 0] - 0.5 * LENGTH) < 0.5 * h
    points.state["sigma_y0"][weak] = WEAK * SIGMA_Y
    sigma_p = WEAK * SIGMA_Y
    u_peak = sigma_p * LENGTH / E
    slope = post_peak_slope(h)
    u_end = u_peak - drop * sigma_p / slope if slope < 0 else 3.0 * u_peak
    du = u_peak / steps_to_peak
    post = int(np.ceil((u_end - u_peak) / du))
    u = np.concatenate([np.arange(1, steps_to_peak + 1) * du,
                        u_peak + np.arange(1, post + 1) * (u_end - u_peak) / post])
    effects = [Dirichlet(0, 0.0, "fixed"),
               Dirichlet(0, LENGTH, "displacement", components=[0], value=u_end,
                         name="end")]
    scene = Scene(grid=grid, points=points, material=material, effects=effects,
                  scheme=scheme, loading=Loading(factors_=list(u / u_end)),
                  name=f"softening_bar_{cells}")
    return Problem(scene, {**LOCAL_BAR, "h": h, "sigma_p": sigma_p, "u_peak": u_peak,
                           "u_end": u_end, "slope": slope})


def run_local_softening_bar(problem: Problem) -> tuple[Solver, dict]:
    """Run :func:`local_softening_bar` until the end or the first failed step; force (stress)
    against displacement (in parallel the final plastic strain profile, from the particles, is
    on rank 0 only)."""
    scene, bar = problem.scene, problem.parameters
    scene.validate()
    solver = Solver(scene)
    u_end = bar["u_end"]
    rows: dict = {"u": [0.0], "sigma": [0.0], "failure": None}
    try:
        for k, lam in enumerate(scene.loading.factors(), start=1):
            record = solver.advance(float(lam), k)
            rows["u"].append(float(lam) * u_end)
            rows["sigma"].append(record.reactions["end"][0])
    except ConvergenceError:
        rows["failure"] = f"u / u_peak = {solver.load_factor * u_end / bar['u_peak']:.3f}"
    u, s = np.array(rows["u"]), np.array(rows["sigma"])
    peak = int(np.argmax(s))
    rows["peak"] = float(s[peak])
    if len(s) > peak + 2:
        post = slice(peak + 1, len(s))
        rows["slope"] = float(np.polyfit(u[post], s[post], 1)[0])
        work = float(np.sum(0.5 * (s[1:] + s[:-1]) * np.diff(u)))
        rows["dissipated"] = work - s[-1] ** 2 * bar["length"] / (2.0 * bar["E"])
        rows["dissipated_exact"] = dissipated_energy(bar["h"], rows["peak"], s[-1])
    p = gathered(solver)  # all the points on rank 0, None on the others
    if p is None:
        return solver, rows
    x = p.x0[:, 0]
    order = np.argsort(x)
    rows["x"] = x[order].tolist()
    rows["eq_plastic_strain"] = p.state["eq_plastic_strain"][order].tolist()
    rows["plastic_points"] = int(np.count_nonzero(p.state["eq_plastic_strain"]))
    return solver, rows


# -- a shear band in plane-strain compression (demos/shear_band.py) -----------------------------
SHEAR_BAND_GRIDS = (10, 20, 30, 40)  # cells across the width (the height has twice as many)
SHEAR_BAND_WIDTH = 0.3  # w = 2 pi l of the gradient model
SHEAR_BAND_H = -50.0  # softening modulus
SHEAR_BAND_IMPERFECTION = 0.1  # side of the weak square at the corner
SHEAR_BAND_POINTS_PER_CELL = 3
#: top displacements of the steps: elastic to 1.8e-3, then 15 steps of 1.2e-4
SHEAR_BAND_DISPLACEMENTS = tuple(np.round(np.concatenate(
    [[1.8e-3], 1.8e-3 + 1.2e-4 * np.arange(1, 16)]), 10))
SHEAR_BAND_ROWS = (0.3, 0.75)  # the rows of points where the band is measured
SHEAR_BAND_TOP = "platen"  # the name of the platen condition: its reaction is reported under it
#: the large-deformation band of demos/shear_band.py: moving points with finite strain, 3
#: columns of empty cells beyond the free side, softening H = -20 down to 0.3 sigma_y
SHEAR_BAND_LARGE = {"hardening": -20.0, "residual_yield": 0.3, "empty_cells": 3,
                    "move_points": True, "finite_strain": True}


def shear_band_displacements(end: float) -> tuple[float, ...]:
    """Top displacements of the large-deformation band: an elastic step to 1.8e-3, 5 steps
    of 2e-4 over the peak (at about 2.6e-3), then steps of 1e-3 up to ``end``.

    Args:
        end: the last top displacement (>= 2.8e-3; the platen is a grid plane, so with moving
            points it stays below about half a cell of the grid).

    Returns:
        The displacements, increasing.
    """
    tail = np.arange(3.8e-3, end + 1e-9, 1e-3)
    return tuple(float(u) for u in np.round(np.concatenate(
        [[1.8e-3], 1.8e-3 + 2e-4 * np.arange(1, 6), tail]), 10))


def shear_band_block(cells: int, gradient: bool, width: float = SHEAR_BAND_WIDTH,
                     points_per_cell: int = SHEAR_BAND_POINTS_PER_CELL,
                     displacements=SHEAR_BAND_DISPLACEMENTS,
                     imperfection: float = SHEAR_BAND_IMPERFECTION,
                     hardening: float = SHEAR_BAND_H, empty_cells: int = 0,
                     residual_yield: float = 0.0, move_points: bool = False,
                     finite_strain: bool = False, following_platen: bool = False,
                     material: Material | None = None, rows: int | None = None) -> Problem:
    """The von Mises block W x H = 1 x 2 (E = 1000, nu = 0.3, sigma_y = 1, linear softening)
    on a ``cells`` x 2 ``cells`` grid between smooth platens, with a weak square (sigma_y0 =
    0.9) of side ``imperfection`` at the corner x = y = 0; the load factor scales the top
    displacement ``max(displacements)``. ``gradient``: add the gradient effect of band width
    ``width`` (:meth:`GradientPlasticity.from_band_width`). ``empty_cells`` columns of empty
    cells beyond the free side x = 1 let the material spread (moving points);
    ``residual_yield`` floors the softening; ``finite_strain`` adds the finite-strain effect;
    ``following_platen`` puts the top platen on the top row of particles
    (:class:`gimpx.ParticleDisplacement` at their upper faces) instead of the grid plane y = 2,
    so that it follows the block through large deformation. ``material``: another softening
    material in place of the von Mises one (``hardening`` and ``residual_yield`` are then
    its own): a frictional one (:class:`gimpx.DruckerPrager`, :class:`gimpx.MohrCoulomb`)
    has its weak square's per-point cohesion ``cohesion0`` at 0.9 c0. ``rows``: the cells
    along the height (default 2 ``cells``: square cells); another number makes the cells
    rectangular, h_y / h_x = 2 ``cells`` / ``rows``, and tilts the cells' diagonals away
    from 45 degrees (a check of a band's bias towards them).

    Returns:
        The scene and ``{"band_width", "H", "displacements"}`` (the band width w = 2 pi l is
        the reference of :func:`band_geometry`'s ``width_half``).
    """
    h = 1.0 / cells
    rows = 2 * cells if rows is None else int(rows)
    grid = BackgroundGrid.box([0.0, 0.0], [1.0 + empty_cells * h, 2.0],
                              [cells + empty_cells, rows])
    points = MaterialPoints.seed(grid, points_per_cell, 0.0, box=([0.0, 0.0], [1.0, 2.0]))
    if material is None:
        material = VonMises(E=1000.0, nu=0.3, sigma_y=1.0, hardening=hardening,
                            residual_yield=residual_yield)
    hardening = float(material.hardening)
    points.state = material.initial_state(points.count)
    weak = (points.x[:, 0] < imperfection) & (points.x[:, 1] < imperfection)
    strength = "sigma_y0" if "sigma_y0" in points.state else "cohesion0"
    points.state[strength][weak] *= 0.9
    total = float(max(displacements))
    top = Dirichlet(1, 2.0, "displacement", components=[1], value=-total, name=SHEAR_BAND_TOP)
    if following_platen:
        row = 0.5 * (2.0 / rows) / points_per_cell  # half a point row
        top = ParticleDisplacement([1], value=-total, face="+y", name=SHEAR_BAND_TOP,
                                   box=([0.0, 2.0 - row], [1.0, 2.0]))
    effects = [Dirichlet(1, 0.0, "roller"), Dirichlet(0, 0.0, "roller"), top]
    if gradient:
        effects.append(GradientPlasticity.from_band_width(width, hardening))
    if finite_strain:
        effects.append(FiniteStrain())
    factors = [float(u) / total for u in displacements]
    scene = Scene(grid=grid, points=points, material=material, effects=effects,
                  move_points=move_points, loading=Loading(factors_=factors),
                  name="shear_band")
    return Problem(scene, {"band_width": width, "H": hardening,
                           "displacements": [float(u) for u in displacements]})


def _half_maximum_width(xs: np.ndarray, k: np.ndarray) -> tuple[float, float]:
    """Full width at half maximum of the peak of k(xs) and its midpoint (NaN if the profile
    does not fall below half on both sides)."""
    i = int(np.argmax(k))
    half = 0.5 * k[i]
    if not half > 0:
        return np.nan, np.nan
    lo = i
    while lo > 0 and k[lo - 1] > half:
        lo -= 1
    hi = i
    while hi < k.size - 1 and k[hi + 1] > half:
        hi += 1
    if lo == 0 or hi == k.size - 1:
        return np.nan, np.nan
    left = xs[lo - 1] + (half - k[lo - 1]) / (k[lo] - k[lo - 1]) * (xs[lo] - xs[lo - 1])
    right = xs[hi] + (half - k[hi]) / (k[hi + 1] - k[hi]) * (xs[hi + 1] - xs[hi])
    return right - left, 0.5 * (left + right)


def _support_width(xs: np.ndarray, k: np.ndarray, relative: float = 1e-3) -> float:
    """Extent of the connected part of k > relative * max around the peak, plus one spacing."""
    i = int(np.argmax(k))
    above = k > relative * k[i]
    lo, hi = i, i
    while lo > 0 and above[lo - 1]:
        lo -= 1
    while hi < k.size - 1 and above[hi + 1]:
        hi += 1
    return float(xs[hi] - xs[lo] + (xs[1] - xs[0]))


def band_by_area(x: np.ndarray, volume: np.ndarray, kappa: np.ndarray,
                 level: float = 0.5) -> dict:
    """Angle, length and width of the band of ``kappa`` from the points where it exceeds
    ``level`` times its largest value: the principal axis of those points (their positions
    weighted by volume) gives the direction, their spread along it the length L (sqrt(12)
    times the standard deviation: exact for a uniform strip), and their area over L the width
    normal to the band (the full width at ``level`` of a straight band). A band cut obliquely
    by the body's edges tilts the axis by about a degree. Robust where the row profiles of
    :func:`band_geometry` do not fall below half on both sides (a band as wide as the body,
    or reflected at a boundary).

    Args:
        x: (N, 2) point positions.
        volume: (N,) point volumes (areas in 2D).
        kappa: (N,) the equivalent plastic strain (or its increment).
        level: the fraction of the largest kappa that delimits the band.

    Returns:
        ``angle`` (degrees from the x axis, in [0, 180)), ``length``, ``width``, ``area``.
    """
    inside = kappa >= level * kappa.max(initial=0.0)
    if not kappa.max(initial=0.0) > 0 or inside.sum() < 3:
        return {"angle": np.nan, "length": np.nan, "width": np.nan, "area": 0.0}
    w = volume[inside]
    xs = x[inside]
    centre = (w[:, None] * xs).sum(axis=0) / w.sum()
    d = xs - centre
    cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(axis=0) / w.sum()
    values, vectors = np.linalg.eigh(cov)
    axis = vectors[:, 1]
    length = float(np.sqrt(12.0 * values[1]))  # the length of a uniform strip of that spread
    area = float(w.sum())
    angle = float(np.degrees(np.arctan2(axis[1], axis[0])) % 180.0)
    return {"angle": angle, "length": length, "width": area / length if length > 0 else np.nan,
            "area": area}


def band_geometry(x: np.ndarray, kappa: np.ndarray, rows=SHEAR_BAND_ROWS) -> dict:
    """Angle (degrees from the x axis), centre line x = a + b y and normal widths of the band
    of ``kappa`` from its profiles along the rows of points with rows[0] <= y <= rows[1].

    Args:
        x: (N, 2) point positions (rows of points at equal y).
        kappa: (N,) equivalent plastic strain (or its increment).
        rows: the y range of the rows measured.

    Returns:
        ``angle``, ``intercept`` a, ``slope`` b, ``width_half`` (2 x the mean full width at
        half maximum, times sin(angle): w for the cosine profile of width w),
        ``width_half_spread``, ``width_support`` (the extent of kappa > 1e-3 of the peak plus
        one spacing, normal to the band) and ``rows`` (how many rows had a band); NaN values
        when fewer than 3 rows did.
    """
    ys = np.unique(x[:, 1])
    ys = ys[(ys >= rows[0]) & (ys <= rows[1])]
    centre, fwhm, support, used = [], [], [], []
    for y in ys:
        on_row = np.abs(x[:, 1] - y) < 1e-9
        order = np.argsort(x[on_row, 0])
        xs, k = x[on_row, 0][order], kappa[on_row][order]
        width, mid = _half_maximum_width(xs, k)
        if np.isfinite(width):
            used.append(y)
            centre.append(mid)
            fwhm.append(width)
            support.append(_support_width(xs, k))
    if len(used) < 3:
        return {"angle": np.nan, "intercept": np.nan, "slope": np.nan, "width_half": np.nan,
                "width_support": np.nan, "rows": len(used)}
    b, a = np.polyfit(used, centre, 1)
    theta = float(np.degrees(np.arctan2(1.0, b)))
    s = np.sin(np.radians(theta))
    return {"angle": theta, "intercept": float(a), "slope": float(b),
            "width_half": float(2.0 * np.mean(fwhm) * s),
            "width_half_spread": float(2.0 * np.std(fwhm) * s),
            "width_support": float(np.mean(support) * s), "rows": len(used)}


def normal_profile(x: np.ndarray, kappa: np.ndarray, geometry: dict, rows=SHEAR_BAND_ROWS):
    """Distance from the centre line (normal to the band) and kappa over its row's peak, for
    the points of the measured rows."""
    on = (x[:, 1] >= rows[0]) & (x[:, 1] <= rows[1])
    s = np.sin(np.radians(geometry["angle"]))
    d = (x[on, 0] - geometry["intercept"] - geometry["slope"] * x[on, 1]) * s
    peak = np.zeros(on.sum())
    yv = x[on, 1]
    for y in np.unique(yv):
        row = yv == y
        peak[row] = max(kappa[on][row].max(), 1e-300)
    return d, kappa[on] / peak



# -- a cantilever under a dead end load, against the elastica (demos/cantilever.py) -------------
def cantilever_scene(
    cells_through: int = 4,
    points_per_cell: int = 2,
    scheme: str = "cpgimp",
    steps: int = 20,
    k_max: float = 10.0,
    length: float = 10.0,
    thickness: float = 1.0,
    E: float = 1.0e5,
    ghost: float | None = None,
    small_supports: str = "extend",
) -> Problem:
    """The clamped beam on a square grid with ``cells_through`` cells through the thickness.

    ``ghost`` adds the face ghost penalty; ``small_supports`` is the scene's setting for the
    nodes a point's domain reaches by a sliver ("drop": no stabilisation at all).

    The grid spans x in [0, L + 2h] and y in [-9 L/10 (rounded to cells), t + 2h]: the clamp
    is the grid boundary and the bent beam stays inside. The end load P = k_max EI / L^2 is
    shared by the points of the last column.

    Returns:
        The scene and ``{"ids", "X_load", "EI", "P", "k_max", "length", "thickness", "h"}``:
        the loaded ids, their reference abscissa X*, EI, the load P and k_max.
    """
    h = thickness / cells_through
    below = int(np.ceil(0.9 * length / h))
    lower = [0.0, -below * h]
    upper = [length + 2 * h, thickness + 2 * h]
    cells = [int(round((upper[0] - lower[0]) / h)), int(round((upper[1] - lower[1]) / h))]
    grid = BackgroundGrid.box(lower, upper, cells)
    points = MaterialPoints.seed(grid, points_per_cell, 1.0,
                                       box=([0.0, 0.0], [length, thickness]))
    last = np.isclose(points.x0[:, 0], points.x0[:, 0].max())
    ids = points.ids[last]
    EI = E * thickness**3 / 12.0
    P = k_max * EI / length**2
    effects = [
        Dirichlet(0, 0.0, "fixed", within=([0.0, 0.0], [0.0, thickness])),
        PointLoad([0.0, -P / ids.size], ids=ids),
        FiniteStrain(),
    ]
    if ghost is not None:
        effects.append(GhostPenalty(ghost))
    scene = Scene(grid=grid, points=points, material=LinearElastic(E, 0.0),
                        effects=effects, scheme=scheme, loading=Loading(steps=steps),
                        name="cantilever", small_supports=small_supports)
    info = {"ids": ids, "X_load": float(points.x0[last, 0].mean()), "EI": EI, "P": P,
            "k_max": k_max, "length": length, "thickness": thickness, "h": h}
    return Problem(scene, info)


def run_cantilever(**kwargs) -> dict:
    """Run :func:`cantilever_scene` and record the tip after every step with the elastica.

    Returns k (= P L^2 / EI at each step), dv, dh (tip deflections / X*), the elastica's
    dv_ref, dh_ref (for k* = k (X*/L)^2, in units of X*), relative errors, Newton iterations
    and observed orders, cuts, wall time, and ``failed_at`` (the load factor where a step did
    not converge: the last converged k, or None) with the error message. In parallel every
    rank returns the same numbers (the tip is averaged over the loaded points of all ranks).
    """
    problem = cantilever_scene(**kwargs)
    scene, info = problem.scene, problem.parameters
    comm = scene.grid.comm
    x_star, length = info["X_load"], info["length"]
    out = {key: [] for key in ("k", "dv", "dh", "dv_ref", "dh_ref", "iterations", "rates",
                               "cuts")}

    def record(step, n_steps):
        p = scene.points  # this rank's points: they migrate, so select the loaded by id
        loaded = np.isin(p.ids, info["ids"])
        d = rank_sum(comm, (p.x - p.x0)[loaded].sum(axis=0)) / rank_sum(comm, int(loaded.sum()))
        k = step.load_factor * info["k_max"]
        dv_ref, dh_ref, _ = elastica_tip(k * (x_star / length) ** 2)
        out["k"].append(float(k))
        out["dv"].append(float(-d[1] / x_star))
        out["dh"].append(float(-d[0] / x_star))
        out["dv_ref"].append(float(dv_ref))
        out["dh_ref"].append(float(dh_ref))
        out["iterations"].append(step.iterations)
        out["cuts"].append(step.cuts)
        try:
            out["rates"].append(convergence_rate(step.residuals))
        except ValueError:  # fewer than three residuals above round-off
            out["rates"].append(None)

    t0 = time.perf_counter()
    out["failed_at"], out["message"] = None, ""
    try:
        # a trial iterate that crushes a point gives inf/NaN in the tensor logarithm; the
        # solver turns it into a ConvergenceError (and a cut), so the warning is not shown
        with np.errstate(divide="ignore", invalid="ignore"):
            scene.run(progress=record)
    except ConvergenceError as exc:
        out["failed_at"] = out["k"][-1] if out["k"] else 0.0
        out["message"] = str(exc).splitlines()[0]
    out["time"] = time.perf_counter() - t0
    out["dv_error"] = [a / b - 1.0 for a, b in zip(out["dv"], out["dv_ref"], strict=True)]
    out["dh_error"] = [a / b - 1.0 for a, b in zip(out["dh"], out["dh_ref"], strict=True)]
    out.update({k: v for k, v in kwargs.items()})
    out["X_load"], out["points"], out["h"] = x_star, global_count(comm, scene.points), info["h"]
    out["grid_cells"] = scene.grid.cells.tolist()
    out["scene"] = scene
    return out




def incompressible_cantilever(cells_through: int, points_per_cell: int = 2,
                              fbar: bool = True, k: float = 1.0, steps: int = 4,
                              nu: float = 0.499, patch: str = "group") -> dict:
    """The cantilever of :func:`cantilever_scene` (cpGIMP, finite strain, L/t = 10) nearly
    incompressible: Hencky elasticity with Poisson's ratio ``nu``, the end load
    P = k EI' / L^2 of the plane-strain bending stiffness EI' = E t^3 / (12 (1 - nu^2)),
    with the ``bbar`` effect (F-bar, over ``patch``) when ``fbar``; run to the end
    (demos/fbar_locking.py).

    Returns:
        ``cells_through``, ``points_per_cell`` (per cell), ``fbar``, ``points``, ``dv`` (the
        loaded points' mean downward tip deflection over their reference abscissa X*),
        ``dv_elastica`` (the elastica's for k (X*/L)^2) and ``time_s``.
    """
    from gimpx.kinematics import BBar

    problem = cantilever_scene(cells_through, points_per_cell, "cpgimp", steps=steps, k_max=k)
    scene, info = problem.scene, problem.parameters
    scene.material = LinearElastic(scene.material.E, nu)
    load = next(e for e in scene.effects if isinstance(e, PointLoad))
    load.force = load.force / (1.0 - nu**2)
    if fbar:
        scene.effects.append(BBar(patch=patch))
    t0 = time.perf_counter()
    scene.run()
    p = scene.points
    comm = scene.grid.comm
    loaded = np.isin(p.ids, info["ids"])
    tip = rank_sum(comm, (p.x - p.x0)[loaded].sum(axis=0)) / rank_sum(comm, int(loaded.sum()))
    x_star = info["X_load"]
    dv_ref = float(elastica_tip(k * (x_star / info["length"]) ** 2)[0])
    return {"cells_through": cells_through, "points_per_cell": points_per_cell**2,
            "fbar": fbar, "points": global_count(comm, p), "dv": float(-tip[1] / x_star),
            "dv_elastica": dv_ref, "time_s": time.perf_counter() - t0}

# -- output helpers shared by the demos ------------------------------------------------------------
def is_root(comm=COMM) -> bool:
    """True on rank 0 (always in serial)."""
    return comm.rank == 0


def say(*args: Any, comm=COMM, **kwargs: Any) -> None:
    """``print`` on rank 0 only (flushed, so that the lines of a long run show as they come)."""
    if comm.rank == 0:
        print(*args, **kwargs, flush=True)


def gathered(owner: Scene | Solver) -> MaterialPoints | None:
    """All the particles of a Scene or Solver, sorted by id, on rank 0; None on the other
    ranks; the points themselves in serial. Collective: call it on every rank."""
    return gather_points(owner.grid.comm, owner.points)


def gathered_values(comm, ids, values):
    """Per-point ``values`` (one row per id) of every rank on rank 0, in the order of the ids
    (that of :func:`gathered`); None on the other ranks; ``values`` itself in serial.
    Collective. For a quantity that is not a point array, e.g. a state before a step."""
    if comm.size == 1:
        return values
    parts = comm.gather((np.asarray(ids), np.asarray(values)), root=0)
    if comm.rank != 0:
        return None
    order = np.argsort(np.concatenate([p[0] for p in parts]), kind="stable")
    return np.concatenate([p[1] for p in parts])[order]


def rank_sum(comm, value):
    """The sum over the ranks of a number or array (``value`` itself in serial). Collective."""
    return comm.allreduce(value, op=MPI.SUM) if comm.size > 1 else value


def prepare(out: str | Path) -> Path:
    """The output folder (made on every rank: ``exist_ok`` makes that safe)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def failure_reason(exc: Exception) -> str:
    """Why a run stopped: the cause of the last attempt of a ConvergenceError."""
    return getattr(exc, "cause", str(exc))


def save_results(out: Path, name: str, results: dict, comm=COMM) -> None:
    """``out/NAME.json``, written by rank 0."""
    if comm.rank == 0:
        (out / f"{name}.json").write_text(json.dumps(results, indent=1))


def _git(*args: str) -> str | None:
    """The output of ``git ARGS`` in the gimpx checkout, or None without git or checkout."""
    try:
        done = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parents[1],
                              capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def provenance(comm=COMM) -> dict[str, Any]:
    """Where and how a result is computed; call it when the run starts.

    Returns:
        The revision (``git rev-parse HEAD``), whether the code that runs (``gimpx/`` and
        ``demos/``) differed from it (``dirty``), the command line, machine, ranks, numba
        threads and the UTC date.
    """
    status = _git("status", "--porcelain", "--untracked-files=no", "--", "gimpx", "demos")
    try:
        import numba

        numba_threads: int | None = numba.get_num_threads()
    except ImportError:  # pragma: no cover - numba is a dependency
        numba_threads = None
    return {
        "revision": _git("rev-parse", "HEAD"),
        "dirty": None if status is None else bool(status),
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": {"node": platform.node(), "processor": platform.processor(),
                    "cpus": os.cpu_count(), "python": platform.python_version()},
        "ranks": comm.size,
        "threads": {"numba": numba_threads,
                    "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "start": time.perf_counter(),
    }


def write_result(out: Path, result: dict, started: dict[str, Any] | None = None,
                 comm=COMM) -> Path:
    """``out/result.json``: the key numbers of a demo with their :func:`provenance`, written
    by rank 0 (the file the documentation quotes; a committed copy lives in docs/results/).

    Args:
        out: the demo's output folder.
        result: JSON-serialisable numbers.
        started: the :func:`provenance` taken when the run started (default: now), with
            the run's wall time added as ``wall_time_s``.

    Returns:
        The path of the file.
    """
    path = Path(out) / "result.json"
    record = dict(provenance(comm) if started is None else started)
    if "start" in record:
        record["wall_time_s"] = time.perf_counter() - record.pop("start")
    if comm.rank == 0:
        path.write_text(json.dumps({**result, "provenance": record}, indent=1) + "\n")
    return path



def publish(out: Path, result_path: Path, pictures: list[str], images: Path | None = None,
            store: Path | None = None, comm=COMM) -> None:
    """Copy a demo's result file to ``store`` and its pictures (names in ``out``) to the
    folder ``images`` (rank 0; None: not copied).

    Args:
        out: the demo's output folder.
        result_path: its result file (:func:`write_result`).
        pictures: the file names of its pictures in ``out``.
        images: where the pictures go (e.g. docs/images), or None.
        store: where the result file goes (e.g. docs/results/NAME.json), or None.
    """
    if comm.rank != 0:
        return
    if store is not None:
        Path(store).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(result_path, store)
    if images is not None:
        Path(images).mkdir(parents=True, exist_ok=True)
        for name in pictures:
            shutil.copy(Path(out) / name, images)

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
                 scheme: str = "ugimp") -> Problem:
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

    Returns:
        The scene and ``{"height", "c_u", "face", "h", "n_max"}``.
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
    return Problem(scene, {"height": 1.0, "c_u": 1.0, "face": nx * h, "h": h,
                           "n_max": CUT_N_MAX})


# -- a homogeneous slope on a rigid base (demos/slope_safety.py) ----------------------------------
#: Griffiths & Lane (1999), example 1: a 2:1 slope of height H with c' / (gamma H) = 0.05 and
#: phi' = 20 degrees, the crest 1.2 H behind the top of the face, the toe on a rigid base
GL_SLOPE = {"height": 10.0, "run": 20.0, "crest": 12.0, "gamma": 20.0, "c_over_gamma_H": 0.05,
            "phi": 20.0, "E": 1.0e5, "nu": 0.3}


def homogeneous_slope(cells_per_height: int = 10, points_per_cell: int = 1,
                      material: str = "mc", dilation: float | None = None,
                      factors=(0.5, 0.8, 1.0), max_cuts: int = 4) -> Problem:
    """The slope of :data:`GL_SLOPE` under its self-weight (gravity grows with the load
    factor to 1), plane strain, Mohr-Coulomb ("mc") or plane-strain-fitted Drucker-Prager
    ("dp"), associated unless ``dilation`` is given; the base fixed, a roller at the back
    x = 0, the face and the crest free; points seeded below the face (a staircase of cells
    of h = H / cells_per_height), kept as fixed quadrature points (small strain).

    Args:
        cells_per_height: H / h.
        points_per_cell: points per cell and axis.
        material: "mc" or "dp".
        dilation: the dilation angle in degrees (None: the friction angle).
        factors: the load factors of gravity.
        max_cuts: step halvings before a step counts as failed.

    Returns:
        The scene and :data:`GL_SLOPE` with ``h`` and ``cohesion``.
    """
    from gimpx.materials import DruckerPrager, MohrCoulomb

    s = GL_SLOPE
    H, h = s["height"], s["height"] / cells_per_height
    width = s["crest"] + s["run"]
    nx, ny = round(width / h), cells_per_height + 1
    grid = BackgroundGrid.box([0.0, 0.0], [nx * h, ny * h], [nx, ny])

    def below_face(x):
        return x[:, 1] <= H * (1.0 - (x[:, 0] - s["crest"]) / s["run"])

    g = 10.0
    points = MaterialPoints.seed(grid, points_per_cell, s["gamma"] / g,
                                 box=([0.0, 0.0], [width, H]), region=below_face)
    c = s["c_over_gamma_H"] * s["gamma"] * H
    soil = (MohrCoulomb(s["E"], s["nu"], c, s["phi"], dilation) if material == "mc" else
            DruckerPrager(s["E"], s["nu"], c, s["phi"], dilation, match="plane_strain"))
    scene = Scene(grid=grid, points=points, material=soil,
                  effects=[Gravity([0.0, -g]), Dirichlet(0, 0.0, "roller"),
                           Dirichlet(1, 0.0, "fixed")],
                  loading=Loading(factors_=list(factors)), move_points=False,
                  solver=SolverSettings(max_cuts=max_cuts), name=f"slope_{material}")
    return Problem(scene, {**s, "h": h, "cohesion": c})
