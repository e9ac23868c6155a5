"""Scenes run on 1, 2 and 3 MPI ranks by tests/test_mpi.py (``mpiexec -n N python THIS OUT``).

Each case runs a scene, gathers the points on rank 0 (sorted by their ids, which survive
migration) and writes their arrays, with the reactions and Newton iteration counts, to
``OUT/CASE.npz``. Run directly: ``mpiexec -n 2 python tests/mpi_cases.py /tmp/out [CASE ...]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from gimpx import Dirichlet, FiniteStrain, Gravity, Loading, Scene, VonMises
from gimpx._dolfinx import MPI
from gimpx.grid import BackgroundGrid
from gimpx.parallel import gather_points
from gimpx.points import MaterialPoints
from gimpx.problems import self_weight_column, softening_bar


def column_finite_strain() -> Scene:
    """A soft cpGIMP column settling ~12% under self-weight: points cross rank boundaries."""
    scene = self_weight_column(2, 12, E=2e4, steps=4, scheme="cpgimp")
    scene.effects.append(FiniteStrain())
    return scene


def column_cg_gamg() -> Scene:
    """The 2D column (uGIMP, 3 steps) solved by CG + GAMG instead of the direct solver."""
    from gimpx.solver import SolverSettings

    scene = self_weight_column(2, 16, steps=3)
    scene.solver = SolverSettings(rtol=1e-10, petsc_options={
        "ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-13})
    return scene


def plastic_block() -> Scene:
    """A von Mises block under gravity with a weak yield stress (plastic flow at the base),
    finite strain, 2 x 2 points per cell: plastic state travels with migrating points."""
    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 2.5], [4, 10])
    points = MaterialPoints.seed(grid, 2, 1.0, box=([0.0, 0.0], [1.0, 2.0]))
    material = VonMises(200.0, 0.3, 1.2, hardening=20.0)
    effects = [Gravity([0.0, -10.0]), Dirichlet(0, 0.0, "roller"), Dirichlet(0, 1.0, "roller"),
               Dirichlet(1, 0.0, "fixed"), FiniteStrain()]
    return Scene(grid=grid, points=points, material=material, effects=effects,
                 scheme="ugimp", loading=Loading(steps=4), name="plastic_block")


def ghost_penalty_empty_rank() -> Scene:
    """A column whose top cell is cut (ghost penalty on its faces), on a grid tall enough that
    with 3 ranks the top rank owns no particle and rank 0 no penalised face."""
    from gimpx import GhostPenalty, LinearElastic

    grid = BackgroundGrid.box([0.0, 0.0], [0.5, 4.5], [1, 9])
    points = MaterialPoints.seed(grid, 4, 80.0, box=([0.0, 0.0], [0.5, 2.3]))
    effects = [Gravity([0.0, -10.0]), Dirichlet(0, 0.0, "roller"), Dirichlet(0, 0.5, "roller"),
               Dirichlet(1, 0.0, "roller"), GhostPenalty()]
    return Scene(grid=grid, points=points, material=LinearElastic(1e6, 0.0), effects=effects,
                 loading=Loading(steps=2), name="ghost_penalty_empty_rank")


def gradient_bar() -> Scene:
    """The 1D gradient-plasticity softening bar past its peak (coupled [u, kappa_bar] system)."""
    return softening_bar(40, points_per_cell=4, gradient=True, steps=10)


def gradient_block() -> Scene:
    """Plane-strain compression of a softening von Mises block with a weak corner and the 2D
    gradient model (C1 Bogner-Fox-Schmit multiplier field across the partition)."""
    from gimpx.gradient import GradientPlasticity

    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 2.0], [6, 12])
    points = MaterialPoints.seed(grid, 3, 0.0)
    material = VonMises(1000.0, 0.3, 1.0, hardening=-50.0)
    points.state = material.initial_state(points.count)
    weak = (points.x[:, 0] < 0.34) & (points.x[:, 1] < 0.34)
    points.state["sigma_y0"][weak] = 0.9
    effects = [Dirichlet(1, 0.0, "roller"), Dirichlet(0, 0.0, "roller"),
               Dirichlet(1, 2.0, "displacement", components=[1], value=-2.6e-3),
               GradientPlasticity.from_band_width(0.6, -50.0)]
    factors = [0.7, 0.8, 0.85, 0.9, 0.95]
    return Scene(grid=grid, points=points, material=material, effects=effects,
                 move_points=False, loading=Loading(factors_=factors), name="gradient_block")


def layers_geostatic() -> Scene:
    """Two materials (elastic rock under Mohr-Coulomb clay), the K0 in-situ stress as step 0
    (its columns of points span the ranks), then a footing pushed into the clay."""
    from gimpx import Geostatic, LinearElastic, MaterialSet, MohrCoulomb

    grid = BackgroundGrid.box([0.0, 0.0], [3.0, 2.5], [6, 5])
    rock = MaterialPoints.seed(grid, 2, 2.0, box=([0.0, 0.0], [3.0, 1.0]), material=0)
    clay = MaterialPoints.seed(grid, 2, 1.6, box=([0.0, 1.0], [3.0, 2.0]), material=1)
    points = MaterialPoints.concatenate([rock, clay])
    material = MaterialSet({"rock": LinearElastic(1e4, 0.3),
                            "clay": MohrCoulomb(2e3, 0.3, 1.0, 25.0, 5.0)})
    effects = [Gravity([0.0, -10.0]), Geostatic(0.6), Dirichlet(0, 0.0, "roller"),
               Dirichlet(0, 3.0, "roller"), Dirichlet(1, 0.0, "fixed"),
               Dirichlet(1, 2.0, "displacement", components=[1], value=-0.03,
                         within=([0.0, 2.0], [1.0, 2.0]))]
    return Scene(grid=grid, points=points, material=material, effects=effects,
                 loading=Loading(steps=3), name="layers_geostatic")


def following_platen() -> Scene:
    """A hardening block at finite strain pushed 1.2 cells by a platen of particles (a
    penalty on their faces, through stencils built on each rank; its reaction summed)."""
    from gimpx.problems import following_platen_block

    return following_platen_block(cells=4, push_cells=1.2, steps=4).scene


CASES = {"column_finite_strain": column_finite_strain, "column_cg_gamg": column_cg_gamg,
         "plastic_block": plastic_block, "ghost_penalty_empty_rank": ghost_penalty_empty_rank,
         "gradient_bar": gradient_bar, "gradient_block": gradient_block,
         "layers_geostatic": layers_geostatic,
         "following_platen": following_platen}


def run_case(name: str, out: Path) -> None:
    comm = MPI.COMM_WORLD
    scene = CASES[name]()
    solver = scene.run()
    points = gather_points(comm, solver.points)
    if comm.rank != 0:
        return
    start_owner = scene.grid.owner_of(points.x0)  # the owner at the start of the run
    arrays = {k: getattr(points, k) for k in MaterialPoints.ARRAYS}
    arrays.update({f"state_{k}": v for k, v in points.state.items()})
    reactions = np.array([np.concatenate([np.ravel(v) for v in h.reactions.values()])
                          for h in solver.history])
    arrays["reactions"] = reactions
    arrays["iterations"] = np.array([h.iterations for h in solver.history])
    arrays["load_factor"] = np.array([h.load_factor for h in solver.history])
    arrays["crossed"] = np.array(int(np.sum(scene.grid.owner_of(points.x) != start_owner)))
    np.savez(out / f"{name}.npz", **arrays)


def main(argv: list[str]) -> None:
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for name in argv[1:] or list(CASES):
        run_case(name, out)


if __name__ == "__main__":
    main(sys.argv[1:])
