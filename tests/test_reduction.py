"""The reduced tangent T^T K T + D_s of the small-support extension (gimpx.solver.reduction):
on one process a fixed sparse map of K's values, checked against PETSc's MatPtAP."""

from __future__ import annotations

import numpy as np
import pytest
from test_gradient_plasticity import step_at

import gimpx
from gimpx import problems
from gimpx._dolfinx import PETSc
from gimpx.gradient.model import FIELD
from gimpx.solver.newton import assemble_tangent, dof_reduction
from gimpx.terms.base import Iterate


def dense(matrix) -> np.ndarray:
    """The matrix's values as a dense array (read from the matrix itself)."""
    n = matrix.getSize()[0]
    everything = np.arange(n, dtype=PETSc.IntType)
    return matrix.getValues(everything, everything)


@pytest.mark.parametrize("gradient", [False, True])
def test_reduced_matrix_is_ptap_plus_the_mapped_diagonal(rng, gradient):
    """With empty cells beside a block of moving points some displacement dofs have a small
    support and are extended from their neighbours: the reduced matrix built by the map of
    K's values equals K.PtAP(T) with ones on the mapped rows' diagonal to round-off, with and
    without the gradient model's coupled field; after K's values change (same pattern) the
    same matrix object holds the new reduced values; a new pattern builds a new map."""
    problem = problems.shear_band_block(
        3, gradient=gradient, width=0.6, hardening=-20.0, displacements=[2.0e-3, 2.6e-3],
        empty_cells=2, residual_yield=0.3, move_points=True, imperfection=0.4)
    solver = gimpx.Solver(problem.scene.validate())
    for k, factor in enumerate(problem.scene.loading.factors(), 1):
        solver.advance(factor, k)
    # move the points a little, so that the domains at the free side reach the nodes
    # beyond the next grid line by a sliver
    solver.points.x[:, 0] += 0.003
    data, asm, system = step_at(solver, 3)
    reduction = dof_reduction(solver.terms, data, system)
    assert reduction is not None and reduction.rows.size > 0
    fields = [FIELD] if gradient else []
    du = rng.uniform(-1, 1, (asm.n_nodes, 2)) * 1e-4
    it = Iterate(du, {FIELD: np.zeros(asm.n_l)} if gradient else {})
    for term in solver.terms:
        term.evaluate(data, it)
    K = assemble_tangent(solver.terms, data, it, system, fields)
    reduced = reduction.matrix(K)
    reference = K.PtAP(reduction.T)
    expected = dense(reference)
    expected[reduction.owned_rows, reduction.owned_rows] += 1.0
    scale = np.abs(expected).max()
    assert np.abs(dense(reduced) - expected).max() < 1e-13 * scale
    K.scale(2.0)
    again = reduction.matrix(K)
    assert again is reduced  # the same matrix: the factorisation's analysis is reused
    twice = 2.0 * dense(reference)
    twice[reduction.owned_rows, reduction.owned_rows] += 1.0
    assert np.abs(dense(again) - twice).max() < 2e-13 * scale
    reduction.release(again)
    assert again.getSize() == reduced.getSize()  # kept, not destroyed
    reference.destroy()
    # another pattern (a new matrix of the same layout with one more entry)
    other = K.duplicate(copy=True)
    other.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
    n = other.getSize()[0]
    row = int(np.setdiff1d(np.arange(n), reduction.owned_rows)[0])
    col = int(np.setdiff1d(np.arange(n), other.getRow(row)[0])[-1])
    other.setValue(row, col, 1.0)
    other.assemble()
    fresh = reduction.matrix(other)
    assert fresh is not reduced
    check = other.PtAP(reduction.T)
    expected = dense(check)
    expected[reduction.owned_rows, reduction.owned_rows] += 1.0
    assert np.abs(dense(fresh) - expected).max() < 2e-13 * scale
    for m in (check, other):
        m.destroy()
    reduction.destroy()
    solver.close()
