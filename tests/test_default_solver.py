"""The default linear solver follows the size and kind of the system: MUMPS LU below the
measured crossover and for every system not known to be symmetric positive definite, CG + GAMG
with the rigid-body near-nullspace above it; the user's choice always wins; the choice and its
reason are in the run's description."""

import numpy as np
import pytest

import gimpx
import gimpx.solver.linear as linear
from gimpx._dolfinx import MPI
from gimpx.problems import column_error, compression_block, self_weight_column
from gimpx.solver.linear import create_ksp, default_solver, describe_ksp, rigid_body_modes

pytestmark = pytest.mark.usefixtures("global_options")


def test_default_solver_by_size_dimension_and_kind(monkeypatch):
    monkeypatch.setattr(linear, "ITERATIVE_FROM", {1: None, 2: 1000, 3: 500})
    options, why = default_solver(999, 2, True)
    assert options["pc_type"] == "lu" and "below the 2D crossover of 1000" in why
    options, why = default_solver(1000, 2, True)
    assert options == linear.ITERATIVE_PETSC_OPTIONS and "at least the 2D crossover" in why
    assert default_solver(600, 3, True)[0]["pc_type"] == "gamg"
    assert default_solver(10**9, 1, True)[0]["pc_type"] == "lu"
    options, why = default_solver(10**9, 2, False, "material VonMises")
    assert options["pc_type"] == "lu" and "(material VonMises)" in why


def test_a_large_elastic_system_gets_cg_gamg_unless_the_user_chooses(monkeypatch,
                                                                      global_options):
    monkeypatch.setattr(linear, "ITERATIVE_FROM", {1: None, 2: 1000, 3: 500})
    problem = {"dofs": 5000, "dim": 2, "spd": True}
    ksp = create_ksp(MPI.COMM_SELF, {}, problem=problem)
    info = describe_ksp(ksp)
    assert (info["ksp_type"], info["pc_type"], info["rtol"]) == ("cg", "gamg", 1e-10)
    assert ksp.getNormType() == ksp.NormType.UNPRECONDITIONED
    assert info["choice"].startswith("default CG + GAMG")
    ksp = create_ksp(MPI.COMM_SELF, {"pc_type": "jacobi", "ksp_type": "gmres"},
                     problem=problem)
    assert (ksp.getType(), ksp.getPC().getType()) == ("gmres", "jacobi")
    assert describe_ksp(ksp)["choice"] == "the user's options (pc_type set)"
    global_options["gimpx_ksp_type"] = "gmres"  # a Krylov method alone: LU stays the default
    ksp = create_ksp(MPI.COMM_SELF, {}, problem=problem)
    assert (ksp.getType(), ksp.getPC().getType()) == ("gmres", "lu")


def test_rigid_body_modes_span_the_kernel_of_the_free_stiffness(rng):
    """K m = 0 for each mode of an unconstrained elastic stiffness (2D and 3D); the modes
    are orthonormal."""
    from gimpx.assembly import StencilAssembler

    for dim, cells in ((2, [4, 3]), (3, [2, 3, 2])):
        grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0, 1.5, 2.0][:dim], cells)
        points = gimpx.MaterialPoints.seed(grid, 2, 1.0)
        stencil = gimpx.build_stencil(grid, points, "ugimp")
        asm = StencilAssembler(grid, stencil)
        i = np.eye(dim)  # an isotropic elastic tangent (lambda 0.6, mu 0.4)
        tangent = (0.6 * np.einsum("ij,kl->ijkl", i, i) + 0.4 * np.einsum("ik,jl->ijkl", i, i)
                   + 0.4 * np.einsum("il,jk->ijkl", i, i))[None]
        matrix = asm.assemble_matrix(asm.group_stiffness(stencil.gradients, tangent,
                                                         points.volume),
                                     np.zeros(asm.n_owned_nodes * dim))
        template = matrix.createVecRight()
        coordinates = grid.space.tabulate_dof_coordinates()[asm.owned_nodes_in_row_order()]
        space = rigid_body_modes(coordinates, dim, template)
        vectors = space.getVecs()
        assert len(vectors) == dim * (dim + 1) // 2
        gram = np.array([[a.dot(b) for b in vectors] for a in vectors])
        np.testing.assert_allclose(gram, np.eye(len(vectors)), atol=1e-13)
        scale = matrix.norm()
        out = template.duplicate()
        for v in vectors:
            matrix.mult(v, out)
            assert out.norm() < 1e-12 * scale
        asm.destroy()


def test_elastic_column_on_the_default_gamg_meets_the_closed_form(monkeypatch):
    """With the crossover lowered below its size, the elastic column runs on CG + GAMG with
    the near-nullspace set, in one Newton iteration, with the error of the 2-point sampling
    of the linear stress, h / (4 l0) (docs/performance.md, section 1)."""
    monkeypatch.setattr(linear, "ITERATIVE_FROM", {1: None, 2: 10, 3: 10})
    scene = self_weight_column(2, 10, E=1e6)
    solver = gimpx.Solver(scene.validate())
    solver.run()
    info = solver.linear_solver
    assert (info["ksp_type"], info["pc_type"]) == ("cg", "gamg")
    assert "symmetric positive definite" in info["choice"]
    assert solver.history[0].iterations == 1
    assert abs(column_error(solver.scene, 10.0, 80.0, 10.0) - 0.025) < 1e-8
    solver.close()


def test_plastic_and_finite_strain_scenes_keep_mumps(monkeypatch):
    """However large, a von Mises block (an indefinite or non-symmetric tangent may come)
    and a finite-strain column keep the direct solver, and say why."""
    monkeypatch.setattr(linear, "ITERATIVE_FROM", {1: None, 2: 10, 3: 10})
    solver = gimpx.Solver(compression_block("ugimp", E=1e3, cells=(4, 4)).scene.validate())
    info = solver.linear_solver
    assert info["pc_type"] == "lu" and "material VonMises" in info["choice"]
    solver.close()
    scene = self_weight_column(2, 6, E=1e6)
    scene.effects.append(gimpx.FiniteStrain())
    solver = gimpx.Solver(scene.validate())
    info = solver.linear_solver
    assert info["pc_type"] == "lu" and "finite strain" in info["choice"]
    solver.close()
