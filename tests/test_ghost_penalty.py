"""Small cuts: the ghost penalty keeps the stiffness well conditioned (Sticko 2020, Coombs 2023)."""

import numpy as np
import pytest

import gimpx
from gimpx.problems import self_weight_column
from gimpx.solver import Solver
from gimpx.terms.ghost import face_jump_matrix


def test_face_jump_vanishes_for_fields_linear_across_the_face():
    for dim, axis in ((2, 0), (2, 1), (3, 0), (3, 2)):
        spacing = np.array([0.5, 0.25, 2.0])[:dim]
        M = face_jump_matrix(spacing, axis)
        widths = [3 if a == axis else 2 for a in range(dim)]
        k = np.arange(M.shape[0])
        ijk = np.stack([(k // int(np.prod(widths[:a]))) % widths[a] for a in range(dim)], -1)
        x = ijk * spacing
        linear = 1.0 + x @ np.arange(1, dim + 1)
        assert abs(linear @ M @ linear) < 1e-12 * np.abs(M).max()
        kink = np.abs(x[:, axis] - spacing[axis])  # slope jumps by 2 across the face
        area = np.prod([spacing[a] for a in range(dim) if a != axis])
        assert kink @ M @ kink == pytest.approx(4.0 * area, rel=1e-12)


def column_with_a_sliver(delta: float, ghost: bool, cells: int = 10):
    """Unit-modulus column (no weight) whose top cell holds a layer of points covering the
    fraction delta of it, loaded by a point load on the top layer."""
    scene = self_weight_column(2, cells)
    h = 10.0 / cells
    base = scene.points.select(scene.points.x[:, 1] < 10.0 - h)
    y = 10.0 - h + 0.5 * delta * h
    sliver = gimpx.MaterialPoints(
        x=[[0.25 * h, y], [0.75 * h, y]], half_width=[[0.25 * h, 0.5 * delta * h]] * 2,
        volume=0.5 * h * delta * h, mass=0.0)
    scene.points = gimpx.MaterialPoints.concatenate([base, sliver])
    scene.points.mass[:] = 0.0
    scene.material = gimpx.LinearElastic(1.0, 0.0)
    scene.effects[0] = gimpx.PointLoad([0.0, -1.0], ids=[scene.points.count - 1])
    if ghost:
        scene.effects.append(gimpx.GhostPenalty())
    else:  # no stabilisation at all (not the default extension of small supports)
        scene.small_supports = "drop"
    return scene


def condition_number_and_stress(scene):
    from gimpx.solver.newton import LinearSolver

    conditions = []
    original = LinearSolver.solve

    def spy(self, asm, matrix, dofs, remaining, rows, *args):
        copy = matrix.copy()
        copy.zeroRowsColumns(rows, 1.0)
        s = np.linalg.svd(copy.convert("dense").getDenseArray(), compute_uv=False)
        conditions.append(s.max() / s.min())
        return original(self, asm, matrix, dofs, remaining, rows, *args)

    LinearSolver.solve = spy
    try:
        solver = Solver(scene.validate())
        solver.run()
    finally:
        LinearSolver.solve = original
    return conditions[0], float(np.mean(solver.points.stress[:, 1, 1]))


def test_ghost_penalty_bounds_the_condition_number_of_small_cuts():
    """Without the penalty the condition number grows like 1/delta (measured 1.8e2 at 1e-1,
    1.6e3 at 1e-2) until the slivers' nodes fall below the activity threshold (support < 1e-8
    of the best node's) and are dropped with their load (the mean stress then changes by 27%);
    with it the condition number stays below 2e2 for delta from 1 to 1e-8 and the mean stress
    changes by less than 1% (measured 0.1%)."""
    deltas = [1.0, 1e-1, 1e-2, 1e-4, 1e-6, 1e-8]
    plain = [condition_number_and_stress(column_with_a_sliver(d, False)) for d in deltas[:4]]
    stabilised = [condition_number_and_stress(column_with_a_sliver(d, True)) for d in deltas]
    rate = np.log(plain[2][0] / plain[1][0]) / np.log(deltas[2] / deltas[1])
    assert rate == pytest.approx(-1.0, abs=0.15)
    assert abs(plain[3][1] / plain[0][1] - 1) > 0.1  # the dropped sliver took its load along
    conditions = np.array([c for c, _ in stabilised])
    assert conditions.max() < 2.0 * conditions[0]
    stresses = np.array([s for _, s in stabilised])
    assert np.abs(stresses / stresses[0] - 1).max() < 0.01
    assert abs(stabilised[0][1] / plain[0][1] - 1) < 1e-3  # a full cell: the penalty is inert


def test_ghost_penalty_is_consistent_for_linear_fields(rng):
    """K_gp u = 0 for any nodal field u linear in x: the penalty adds no force to a uniform
    strain state, so the patch test is unaffected."""
    from gimpx.assembly import StencilAssembler

    for dim in (2, 3):
        grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, [4] * dim)
        upper = [1.0] * (dim - 1) + [0.6]  # the top layer of cells is half filled
        points = gimpx.MaterialPoints.seed(grid, 2, 0.0, box=([0.0] * dim, upper))
        material = gimpx.LinearElastic(1e3, 0.3)
        stencil = gimpx.build_stencil(grid, points, "ugimp")
        blocks = gimpx.GhostPenalty(1.0).blocks(grid, points, stencil, material)
        assert blocks[0].shape[0] > 0
        asm = StencilAssembler(grid, stencil, extra=blocks)
        x = grid.space.tabulate_dof_coordinates()[:, :dim]
        A = rng.uniform(-1, 1, (dim, dim))
        force = asm.extra_force(x @ A.T + rng.uniform(-1, 1, dim))
        kink = np.zeros_like(x)
        kink[:, 0] = np.abs(x[:, dim - 1] - 0.5)
        assert np.abs(force).max() < 1e-10 * np.abs(asm.extra_force(kink)).max()
        asm.destroy()


def test_ghost_penalty_checks_gamma():
    scene = column_with_a_sliver(1.0, True)
    scene.effects[-1].gamma = -1.0
    with pytest.raises(gimpx.GimpxError, match="gamma must be finite and >= 0"):
        scene.validate()
