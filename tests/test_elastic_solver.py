"""Linear-elastic implicit GIMP (seed eqs 6-14): patch test, columns, convergence, Newton."""

import numpy as np
import pytest
from conftest import column_scene

import gimpx
from gimpx import problems


def column_error(solver):
    """The column measure for column_scene's height, density and g (10, 80, 10)."""
    return problems.column_error(solver.scene, height=10.0, density=80.0, g=10.0)


def tiled_points(rng, grid, n_per_axis):
    """Points anywhere: a random tensor tiling of the whole grid (domains tile it exactly)."""
    edges = []
    for axis in range(grid.dim):
        cuts = np.sort(rng.uniform(grid.lower[axis], grid.upper[axis], n_per_axis - 1))
        edges.append(np.concatenate([[grid.lower[axis]], cuts, [grid.upper[axis]]]))
    centres = [0.5 * (e[1:] + e[:-1]) for e in edges]
    halves = [0.5 * (e[1:] - e[:-1]) for e in edges]
    x = np.stack(np.meshgrid(*centres, indexing="ij"), -1).reshape(-1, grid.dim)
    hw = np.stack(np.meshgrid(*halves, indexing="ij"), -1).reshape(-1, grid.dim)
    return gimpx.MaterialPoints(x=x, half_width=hw, volume=np.prod(2 * hw, axis=1), mass=0.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_patch_test_uniform_strain_reproduced(rng, dim):
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, [4] * dim)
    points = tiled_points(rng, grid, 9 if dim == 2 else 6)
    A = rng.uniform(-1e-3, 1e-3, (dim, dim))
    b = rng.uniform(-1e-3, 1e-3, dim)

    def u(x):
        return x @ A.T + b

    effects = []
    for axis in range(dim):
        for pos in (0.0, 1.0):
            effects.append(gimpx.Dirichlet(axis, pos, "displacement", components=range(dim),
                                           value=u))
    scene = gimpx.Scene(grid=grid, points=points, material=gimpx.LinearElastic(1e3, 0.3),
                        effects=effects, scheme="ugimp")
    solver = scene.run()
    strain = solver.points.strain[:, :dim, :dim]
    exact = 0.5 * (A + A.T)
    assert np.abs(strain - exact).max() < 1e-10 * np.abs(exact).max() + 1e-16
    assert np.abs(solver.points.displacement - u(solver.points.x0)).max() < 1e-12


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_column_stress_matches_self_weight(dim):
    """sigma_yy = -rho g (l0 - Y); uGIMP, 2 points per cell, 10 cells: error h/(4 l0)."""
    solver = column_scene(dim, cells=10).run()
    assert column_error(solver) == pytest.approx(0.025, rel=1e-6)


def test_column_convergence_order_ugimp():
    errors = [column_error(column_scene(2, cells=n).run()) for n in (5, 10, 20, 40)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 1.0) < 0.05), orders  # measured: 1.00 (stress at points)


def test_linear_step_converges_in_one_iteration():
    solver = column_scene(2, cells=10, steps=3).run()
    for record in solver.history:
        assert record.iterations == 1
        assert record.residuals[-1] < 1e-12


def test_cg_gamg_gives_the_direct_solution():
    direct = column_scene(2, cells=10).run()
    scene = column_scene(2, cells=10)
    scene.solver.petsc_options = {"ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-13}
    iterative = scene.run()
    assert np.abs(direct.points.stress - iterative.points.stress).max() < 1e-6


def test_point_load_virtual_work_identity():
    """Point load P at a particle (no gravity): sum_p v_p sigma_yy = -P y_load exactly
    (virtual work with the linear field u = y e_y, which GIMP reproduces)."""
    scene = column_scene(2, cells=4, E=1e3)
    load = gimpx.PointLoad([0.0, -5.0], near=[0.5, 10.0])
    scene.effects[0] = load
    solver = scene.run()
    p = solver.points
    y_load = p.x0[load.selected(p), 1][0]
    total = np.sum(p.stress[:, 1, 1] * p.volume0)  # the volumes the step was solved on
    assert total == pytest.approx(-5.0 * y_load, rel=1e-10)


def test_user_defined_material_runs():
    class TwiceStiff(gimpx.Material):
        linear = True

        def update_elastic(self, strain, state, dim):
            base = gimpx.LinearElastic(2e6, 0.0).update_elastic(strain, state, dim)
            return gimpx.MaterialResponse(base.stress, base.tangent)

    scene = column_scene(2, cells=10)
    scene.material = TwiceStiff()
    solver = scene.run()
    assert column_error(solver) == pytest.approx(0.025, rel=1e-6)
    ref = column_scene(2, cells=10).run()
    assert np.allclose(solver.points.displacement, 0.5 * ref.points.displacement, atol=1e-14)


def test_grid_increment_is_a_dolfinx_function():
    from gimpx._dolfinx import dolfinx

    solver = column_scene(2, cells=10).run()
    assert isinstance(solver.increment, dolfinx.fem.Function)
    u_top = solver.increment.x.array.reshape(-1, 2)[:, 1].min()
    assert u_top < 0  # settlement


class StiffeningElastic(gimpx.Material):
    """A user material outside the package (that of demos/custom_material.py):
    sigma = lam tr(eps) I + 2 mu0 (1 + beta eps:eps) eps, with its exact tangent."""

    linear = False

    def __init__(self, E: float, nu: float, beta: float) -> None:
        self.lam = E * nu / ((1 + nu) * (1 - 2 * nu))
        self.mu0 = E / (2 * (1 + nu))
        self.beta = beta

    def check(self) -> None:
        if self.mu0 <= 0 or self.beta < 0:
            raise gimpx.GimpxError("StiffeningElastic needs E > 0 and beta >= 0.")

    def update_elastic(self, strain, state, dim):
        eye = np.eye(3)
        norm2 = np.einsum("pij,pij->p", strain, strain)
        mu = self.mu0 * (1 + self.beta * norm2)
        stress = (self.lam * np.trace(strain, axis1=1, axis2=2)[:, None, None] * eye
                  + 2 * mu[:, None, None] * strain)
        e = strain[:, :dim, :dim]
        d = np.eye(dim)
        sym = 0.5 * (np.einsum("ik,jl->ijkl", d, d) + np.einsum("il,jk->ijkl", d, d))
        tangent = (self.lam * np.einsum("ij,kl->ijkl", d, d)[None]
                   + 2 * mu[:, None, None, None, None] * sym[None]
                   + 4 * self.mu0 * self.beta * np.einsum("pij,pkl->pijkl", e, e))
        return gimpx.MaterialResponse(stress, tangent)


def test_user_nonlinear_material_converges_quadratically():
    """A user's stiffening material (exact tangent): Newton order >= 1.8 in every step."""
    from gimpx.solver import convergence_rate

    scene = column_scene(2, cells=10, steps=4, E=1e5)
    scene.material = StiffeningElastic(E=1e5, nu=0.0, beta=2e3)
    solver = scene.run()
    for record in solver.history:
        assert record.iterations >= 3
        assert convergence_rate(record.residuals) >= 1.8, record.residuals


def test_traction_on_a_grid_plane_gives_a_uniform_stress():
    """A traction t on the column top (the material's boundary lies on the grid plane y = 10):
    sigma_yy = t at every point, to round-off."""
    scene = column_scene(2, cells=10, E=1e3)
    scene.effects[0] = gimpx.Traction(1, 10.0, [0.0, -3.0])
    solver = scene.run()
    assert np.abs(solver.points.stress[:, 1, 1] + 3.0).max() < 1e-10
