"""A body inside a larger grid: reactions as the full nodal force balance, rigid motions that
converge in one Newton iteration, collapse named as collapse, and the extension of nodes with
a sliver of support (docs/empty_cells.md)."""

from __future__ import annotations

import numpy as np
import pytest

import gimpx
from gimpx.problems import self_weight_column
from gimpx.solver.driver import convergence_rate


@pytest.mark.parametrize("points_per_cell", [1, 2])
def test_base_reaction_of_a_column_is_its_weight(points_per_cell):
    """The base reaction of the self-weight column equals its weight rho g h l0 (the body
    force on the base nodes included; the internal force alone gives (1 - h/(2 l0)) of it)."""
    scene = self_weight_column(2, 20, points_per_cell=points_per_cell)
    col = scene.column
    record = scene.run().history[-1]
    weight = col["density"] * col["g"] * col["height"] * (col["height"] / 20)
    assert abs(record.reactions["roller_y=0"][1] / weight - 1.0) < 1e-10
    assert abs(record.reactions["roller_y=0"][0]) < 1e-10 * weight


# -- rigid motions inside a larger grid ------------------------------------------------------
E_BLOCK = 1e6


def block_in_a_larger_grid(scheme: str, ghost: bool, finite: bool, motion):
    """A 1.25 x 1.25 elastic block (2x2 points per cell, so that the cells along its right and
    top faces are half full) on the plane y = 1 of a 4 x 3.5 grid (h = 0.5); the block's
    vertices on that plane take the prescribed increment ``motion(x, lam_n, lam)``."""
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [4.0, 3.5], [8, 7])
    points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([1.0, 1.0], [2.25, 2.25]))
    effects = [gimpx.Dirichlet(1, 1.0, "displacement", components=[0, 1], increment=motion,
                               within=([0.9, 0.9], [2.3, 1.1]))]
    if ghost:
        effects.append(gimpx.GhostPenalty())
    if finite:
        effects.append(gimpx.FiniteStrain())
    return gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(E_BLOCK, 0.3),
                       effects=effects, scheme=scheme, loading=gimpx.Loading(steps=1))


def translation(x, lam_n, lam):
    return np.tile([0.01, 0.004], (x.shape[0], 1)) * (lam - lam_n)


@pytest.mark.parametrize("finite", [False, True])
@pytest.mark.parametrize("ghost", [False, True])
@pytest.mark.parametrize("scheme", ["mpm", "ugimp", "cpgimp"])
def test_rigid_translation_converges_in_one_iteration(scheme, ghost, finite):
    """A prescribed translation of 0.01 (0.02 h) in one step is a stress-free solution: Newton
    reaches it in one iteration, with stresses below 1e-8 E, and the points move with it."""
    scene = block_in_a_larger_grid(scheme, ghost, finite, translation)
    x0 = scene.points.x.copy()
    solver = scene.run()
    assert solver.history[-1].iterations == 1
    assert np.abs(solver.points.stress).max() < 1e-8 * E_BLOCK
    np.testing.assert_allclose(solver.points.x - x0, np.tile([0.01, 0.004], (x0.shape[0], 1)),
                               atol=1e-12)


CENTRE = np.array([1.625, 1.625])


def rotation(x, lam_n, lam, angle=0.3):
    """The increment of a rigid rotation about the block's centre from angle lam_n to lam
    (times ``angle``), at the current positions x of the vertices."""
    t = angle * (lam - lam_n)
    r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    return (x - CENTRE) @ r.T + CENTRE - x


@pytest.mark.parametrize("ghost", [False, True])
@pytest.mark.parametrize("scheme", ["mpm", "ugimp", "cpgimp"])
def test_rigid_rotation_at_finite_strain_converges_quadratically(scheme, ghost):
    """A rigid rotation by 0.3 rad in one step, prescribed on the block's vertices of one plane:
    Newton converges quadratically (observed order > 1.8) to a stress-free state (below
    1e-8 E) with the points rotated about the centre."""
    scene = block_in_a_larger_grid(scheme, ghost, True, rotation)
    x0 = scene.points.x.copy()
    solver = scene.run()
    record = solver.history[-1]
    assert convergence_rate(record.residuals) > 1.8
    assert np.abs(solver.points.stress).max() < 1e-8 * E_BLOCK
    np.testing.assert_allclose(solver.points.x, rotation(x0, 0.0, 1.0) + x0, atol=1e-10)


# -- collapse named as collapse --------------------------------------------------------------
def compressed_block(factors, **solver):
    """A perfectly plastic von Mises block [0, 1]^2 (2x2 points per cell, h = 0.25) in a 2 x 2
    grid, on rollers at x = 0 and y = 0, pressed by a uniform traction q on its top y = 1:
    plane strain with the sides free, so it collapses homogeneously at q = 2 sigma_y / sqrt 3
    (Tresca = von Mises in plane strain). The traction at load factor 1 is 1.5 times that."""
    sigma_y = np.sqrt(3.0)
    q = 1.5 * 2.0 * sigma_y / np.sqrt(3.0)
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [2.0, 2.0], [8, 8])
    points = gimpx.MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [1.0, 1.0]))
    effects = [gimpx.Dirichlet(0, 0.0, "roller"), gimpx.Dirichlet(1, 0.0, "roller"),
               gimpx.Traction(1, 1.0, [0.0, -q], within=([0.0, 0.9], [1.0, 1.1]))]
    return gimpx.Scene(grid=grid, points=points, material=gimpx.VonMises(1e3, 0.3, sigma_y),
                       effects=effects, loading=gimpx.Loading(factors_=factors),
                       solver=gimpx.SolverSettings(**solver))


def test_collapse_under_load_control_is_named_with_the_last_converged_load_factor():
    """Past the collapse load factor 1/1.5 Newton finds no equilibrium; after the cuts run out
    the error says that the load exceeds the collapse load, gives the last converged load
    factor (within the last cut's increment 0.1 / 2^6 below 2/3) and suggests displacement or
    indirect control."""
    solver = gimpx.Solver(compressed_block([0.5, 0.6, 0.7]))
    with pytest.raises(gimpx.ConvergenceError) as info:
        solver.run()
    message = str(info.value)
    assert "the load exceeds the collapse load" in message
    assert "displacement control" in message and "indirect control" in message
    assert info.value.kind == "collapse"
    assert 2.0 / 3.0 - 0.1 / 64 <= solver.load_factor <= 2.0 / 3.0
    assert f"last converged load factor is {solver.load_factor:g}" in message


def test_a_step_that_only_needs_more_iterations_is_not_called_a_collapse():
    """Below the collapse load with too few Newton iterations allowed: the ordinary advice
    (more steps, more iterations), no collapse."""
    with pytest.raises(gimpx.ConvergenceError) as info:
        compressed_block([0.66], max_iterations=2, max_cuts=1).run()
    assert "collapse" not in str(info.value)
    assert "more max_iterations" in str(info.value)
