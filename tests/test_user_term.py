"""A term written in a user's own file (docs/examples/winkler_foundation.py) plugs into a
scene without editing gimpx: its tangent equals the finite-difference derivative of its
residual, and an elastic column on the foundation settles as the closed form says."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import gimpx
from gimpx.assembly import StencilAssembler
from gimpx.solver.newton import NewtonSystem, assemble_residual
from gimpx.terms import Iterate, StepData

EXAMPLE = Path(__file__).parents[1] / "docs" / "examples" / "winkler_foundation.py"


@pytest.fixture(scope="module")
def winkler():
    spec = importlib.util.spec_from_file_location("winkler_foundation", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_foundation_carries_the_weight_as_the_closed_form_says(winkler):
    """The springs hold the column: their force is its weight, so the base layer (one row of
    points, all at the same height) settles by exactly rho g L / k; the top settles by the
    springs' share plus the column's own compression (closed form of the continuum at the
    top points' height: measured 9.0e-4 of it off with 2 x 2 points per cell and 16 cells)."""
    k, E, L, rho, g = 2.0e4, 1.0e6, 4.0, 20.0, 10.0
    scene, foundation = winkler.column_on_foundation(k=k, E=E, height=L, rho=rho, g=g)
    solver = scene.run()
    p = solver.points
    u = p.state["foundation_u"]
    layer, _ = foundation._springs(p)
    assert layer.size == 2  # one row of 2 points
    np.testing.assert_allclose(u[layer], -rho * g * L / k, rtol=1e-9)
    h = L / 16
    y_b, y_t = h / 4, L - h / 4
    exact = -rho * g * L / k - rho * g / E * (L * (y_t - y_b) - (y_t**2 - y_b**2) / 2)
    top = p.x0[:, 1] > L - h / 2
    assert u[top].mean() == pytest.approx(exact, rel=1e-3)
    assert all(r.iterations == 1 for r in solver.history)  # a linear term: one Newton step


def test_the_foundation_tangent_is_the_derivative_of_its_residual(winkler):
    """Central differences of the term's residual (its committed part plus the constant
    blocks' K du) against K v, at a state with committed displacement."""
    scene, foundation = winkler.column_on_foundation()
    solver = gimpx.Solver(scene.validate())
    solver.advance(0.5, 1)
    grid, points = solver.grid, solver.points
    stencil = gimpx.build_stencil(grid, points, scene.scheme)
    data = StepData(2, grid, points, stencil, stencil.active_nodes(0.0), solver.material)
    blocks = foundation.constant_blocks(data)
    data.assembler = asm = StencilAssembler(grid, stencil, None, None, [blocks])
    system = NewtonSystem(data, np.zeros(0, np.int64), np.zeros(0), np.zeros((asm.n_nodes, 2)))

    def residual(du):
        r = assemble_residual([foundation], data, Iterate(du), system, 0.0,
                              lambda v: asm.owned_norm(v, grid.comm))
        return r.u.ravel()

    ne = asm.local_dofs.shape[1]
    zero = np.zeros((asm.group_starts.size - 1, ne, ne))
    matrix = asm.assemble_matrix(zero, np.zeros(asm.n_owned_nodes * 2))
    K = matrix.convert("dense").getDenseArray()
    rng = np.random.default_rng(7)
    du = rng.uniform(-1e-3, 1e-3, (asm.n_nodes, 2))
    v = rng.uniform(-1.0, 1.0, (asm.n_nodes, 2))
    eps = 1e-6
    fd = (residual(du + eps * v) - residual(du - eps * v)) / (2 * eps)
    assert np.abs(K @ v.ravel()).max() > 0.0
    np.testing.assert_allclose(fd, K @ v.ravel(), rtol=0, atol=1e-9 * np.abs(K).max())
    assert np.any(residual(np.zeros_like(du)) != 0.0)  # the committed part is there
    asm.destroy()


def test_without_the_foundation_the_column_is_free(winkler):
    """The rigid-body check counts the dofs the foundation holds: without it the column
    (rollers on its sides only) is refused as free to translate vertically."""
    scene, foundation = winkler.column_on_foundation()
    scene.effects.remove(foundation)
    with pytest.raises(gimpx.GimpxError, match="translation along y"):
        scene.validate()
