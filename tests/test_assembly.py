"""The grouped, deduplicated assembly equals the plain sum of particle matrices (eq 14)."""

import numpy as np
import pytest

import gimpx
from gimpx.assembly import StencilAssembler, particle_stiffness
from gimpx.assembly.kernels import grouped_stiffness_numpy


@pytest.mark.parametrize(
    "cells, max_half_width",
    [([5, 4], 0.24), ([3, 6], 0.6), ([3, 2, 3], 0.3), ([7], 0.4), ([1, 8], 0.2)],
)
def test_grouped_pattern_equals_the_particle_sum(rng, cells, max_half_width):
    dim = len(cells)
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, cells)
    n = 300
    hw = rng.uniform(0.01, max_half_width, (n, dim)) * grid.spacing
    x = grid.lower + rng.uniform(0, 1, (n, dim)) * (grid.upper - grid.lower)
    points = gimpx.MaterialPoints(x=x, half_width=hw, volume=rng.uniform(0.5, 1, n), mass=1.0)
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    tangent = rng.uniform(-1, 1, (n, dim, dim, dim, dim))
    asm = StencilAssembler(grid, stencil)
    k = particle_stiffness(stencil.gradients, tangent, points.volume)
    reference = np.zeros((asm.n_nodes * dim,) * 2)
    for p in range(n):
        reference[np.ix_(asm.local_dofs[p], asm.local_dofs[p])] += k[p]
    diagonal = np.zeros(asm.n_owned_nodes * dim)
    # the group matrices (as the B-bar path gives them), chunked differently ...
    groups = grouped_stiffness_numpy(stencil.gradients, tangent, points.volume, asm.order,
                                     asm.group_starts, chunk=37)
    # ... and the pair blocks written in place by group_stiffness give the particle sum
    for local in (groups, asm.group_stiffness(stencil.gradients, tangent, points.volume)):
        matrix = asm.assemble_matrix(local, diagonal)
        matrix.assemble()
        dense = asm.local_dense(matrix)  # a copy, in local dof order
        assert np.abs(dense - reference).max() < 1e-13 * np.abs(reference).max()
    blocks = asm.group_stiffness(stencil.gradients, tangent, points.volume)
    asm.group_stiffness(stencil.gradients, 2.0 * tangent, points.volume)
    with pytest.raises(gimpx.GimpxError, match="overwritten by a later group_stiffness"):
        asm.assemble_matrix(blocks, diagonal)
    # each nonzero reaches PETSc once
    assert asm.pairs.size == len(set(zip(asm.pairs.rows.tolist(), asm.pairs.cols.tolist(),
                                         strict=True)))
    asm.destroy()
