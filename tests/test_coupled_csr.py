"""The CSR matrix of the coupled [u, multiplier] system on one process, and the constant
blocks in the CSR matrix of the displacement: each equals the plain sum of the point blocks
(an independent dense reference), as PETSc's COO assembly does, and the compiled scatter
equals its numpy reference."""

import numpy as np
import pytest

import gimpx
from gimpx._dolfinx import PETSc
from gimpx.assembly import StencilAssembler, particle_stiffness
from gimpx.assembly import pattern as pattern_module
from gimpx.assembly.pattern import coupled_pairs, scatter_coupled, scatter_coupled_numpy
from gimpx.basis.hermite import HermiteSpace
from gimpx.errors import GimpxError
from gimpx.gradient.kernels import coupled_blocks, grouped_coupled

pytest.importorskip("numba")

CASES = [([8], "mpm"), ([8], "ugimp"), ([5, 4], "mpm"), ([5, 4], "ugimp"), ([6, 3], "cpgimp"),
         ([3, 2, 3], "mpm"), ([3, 3, 2], "ugimp")]


def random_points(rng, grid, n, box_fraction=1.0):
    """Points with random domains inside the lower ``box_fraction`` of the grid (the cells
    above stay empty)."""
    dim = grid.dim
    hw = rng.uniform(0.02, 0.3, (n, dim)) * grid.spacing
    upper = grid.lower + box_fraction * (grid.upper - grid.lower)
    x = grid.lower + hw + rng.uniform(0, 1, (n, dim)) * (upper - grid.lower - 2 * hw)
    return gimpx.MaterialPoints(x=x, half_width=hw, volume=rng.uniform(0.5, 1, n), mass=1.0)


def point_inputs(rng, n, d):
    """Random point quantities of the coupled blocks (gimpx.gradient.kernels)."""
    return dict(stress_kbar=rng.standard_normal((n, d, d)),
                kappa_strain=rng.standard_normal((n, d, d)),
                kbar_kbar=rng.uniform(0.5, 2.0, n), c=0.7,
                grad_kbar=rng.standard_normal((n, d)), local=rng.standard_normal(n))


def dense_reference(asm, stencil, hermite, points, tangent, inputs, diagonal):
    """The matrix in local dof order (displacements, then multipliers) from the point blocks
    one by one."""
    d = asm.dim
    n_u = asm.n_nodes * d
    size = n_u + asm.n_l
    out = np.zeros((size, size))
    k_uu = particle_stiffness(stencil.gradients, tangent, points.volume)
    k_ul, k_lu, k_ll = coupled_blocks(stencil.gradients, points.volume, hermite.values,
                                      hermite.gradients, **inputs)
    for p in range(points.count):
        u, lam = asm.local_dofs[p], n_u + hermite.dofs[p]
        out[np.ix_(u, u)] += k_uu[p]
        out[np.ix_(u, lam)] += k_ul[p]
        out[np.ix_(lam, u)] += k_lu[p]
        out[np.ix_(lam, lam)] += k_ll[p]
    out[np.diag_indices(size)] += diagonal
    return out


def assemble(asm, stencil, hermite, points, tangent, inputs, diagonal):
    groups, order, starts = asm.coupled_groups(np.arange(points.count))
    blocks = grouped_coupled(stencil.gradients, points.volume, hermite.values,
                             hermite.gradients, inputs["stress_kbar"], inputs["kappa_strain"],
                             inputs["kbar_kbar"], inputs["c"], inputs["grad_kbar"],
                             inputs["local"], order, starts)
    pairs = asm.group_stiffness(stencil.gradients, tangent, points.volume)
    return asm.assemble_matrix(pairs, diagonal, blocks, groups)


@pytest.mark.parametrize("cells, scheme", CASES)
def test_coupled_csr_matrix_is_the_sum_of_the_point_blocks(rng, cells, scheme):
    """Coupled CSR (the default on one process) and COO give the dense sum of the point
    blocks plus the diagonal, to round-off, also when assembled twice; the CSR rows are in
    increasing column, and the multiplier rows follow the lattice."""
    dim = len(cells)
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, cells)
    points = random_points(rng, grid, 60 * 2**dim, box_fraction=0.7)  # empty cells above
    stencil = gimpx.build_stencil(grid, points, scheme)
    space = HermiteSpace(grid)
    hermite = space.evaluate(points.x)
    d = dim
    tangent = rng.standard_normal((points.count, d, d, d, d))
    inputs = point_inputs(rng, points.count, d)
    for csr in (True, False):
        asm = StencilAssembler(grid, stencil, space, hermite.dofs, csr=csr)
        assert asm.csr == csr
        diagonal = rng.uniform(1.0, 2.0, asm.n_nodes * d + asm.n_l)
        reference = dense_reference(asm, stencil, hermite, points, tangent, inputs, diagonal)
        for _ in range(2):  # the same values again: the same matrix
            matrix = assemble(asm, stencil, hermite, points, tangent, inputs, diagonal)
            dense = asm.local_dense(matrix)
            assert np.abs(dense - reference).max() <= 1e-14 * np.abs(reference).max()
        if csr:
            indptr, indices, _ = matrix.getValuesCSR()
            for r in range(indptr.size - 1):
                row = indices[indptr[r]:indptr[r + 1]]
                assert np.all(np.diff(row) > 0)
            lattice = space.dofs_of_lattice
            np.testing.assert_array_equal(
                asm.l_global[lattice].ravel(), asm.n_nodes * d + np.arange(lattice.size))
            vec = asm.create_vector()
            nodal = rng.standard_normal((asm.n_nodes, d))
            field = rng.standard_normal(asm.n_l)
            asm.pack(vec, nodal, field)
            back, back_field = asm.unpack(vec)
            np.testing.assert_array_equal(back, nodal)
            np.testing.assert_array_equal(back_field, field)
            out = vec.duplicate()
            matrix.mult(vec, out)  # K x in row order is (K x) in local order, permuted
            product, product_field = asm.unpack(out)
            local = reference @ np.concatenate([nodal.ravel(), field])
            np.testing.assert_allclose(np.concatenate([product.ravel(), product_field]),
                                       local, rtol=0, atol=1e-12 * np.abs(local).max())
            for v in (vec, out):
                v.destroy()
        asm.destroy()


def ugimp_with_field(rng, cells, n):
    """A 2D uGIMP step with the Hermite field: (points, stencil, space, Hermite values, the
    coupled CSR assembler)."""
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], cells)
    points = random_points(rng, grid, n)
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    space = HermiteSpace(grid)
    hermite = space.evaluate(points.x)
    asm = StencilAssembler(grid, stencil, space, hermite.dofs)
    assert asm.csr
    return points, stencil, space, hermite, asm


def test_scatter_coupled_compiled_equals_numpy_and_refuses_entries_outside(rng):
    points, _, _, _, asm = ugimp_with_field(rng, [5, 4], 200)
    groups, order, starts = asm.coupled_groups(np.arange(points.count))
    m = groups.size
    blocks = tuple(rng.standard_normal(shape) for shape in
                   ((m, 18, 16), (m, 16, 18), (m, 16, 16)))
    places, pairs = asm._places, asm._coupled_pairs
    # (the blocks of nodes no point of the group weighs are zero, as the kernels give them)
    ul, lu, ll = (p[groups] for p in pairs)
    blocks[0][np.repeat(np.repeat(ul < 0, 2, axis=1), 4, axis=2)] = 0.0
    blocks[1][np.repeat(np.repeat(lu < 0, 4, axis=1), 2, axis=2)] = 0.0
    blocks[2][np.repeat(np.repeat(ll < 0, 4, axis=1), 4, axis=2)] = 0.0
    assert np.any(ul < 0)  # (uGIMP groups weigh 2 or 3 of their 3 nodes per axis)
    values = {}
    for compiled in (True, False):
        out = np.zeros(asm._csr_values.size)
        scatter_coupled(out, places, pairs, blocks, groups, 2, 4, compiled=compiled)
        values[compiled] = out
    np.testing.assert_allclose(values[True], values[False], rtol=0, atol=1e-13)
    cut = tuple(p.copy() for p in pairs)
    cut[2][groups[0], 0, 1] = -1  # an l-l pair the pattern does not hold
    for compiled in (True, False):
        with pytest.raises(GimpxError, match="outside the matrix pattern"):
            scatter_coupled(np.zeros(values[True].size), places, cut, blocks, groups, 2, 4,
                            compiled=compiled)
    zero = (blocks[0], blocks[1], blocks[2].copy())
    zero[2][0, 0:4, 4:8] = 0.0  # zeros on it are not refused
    assert scatter_coupled_numpy(np.zeros(values[True].size), places, cut, zero, groups, 2,
                                 4) == 0
    asm.destroy()


def test_coupled_pairs_name_the_stencil_nodes_of_the_cell_vertices(rng):
    _, stencil, space, hermite, asm = ugimp_with_field(rng, [4, 4], 80)
    ul, lu, ll = asm._coupled_pairs
    rows, cols = asm.pairs.rows, asm.pairs.cols
    vertex_of_dof = np.empty(space.dofs_of_lattice.size, dtype=np.int64)
    vertex_of_dof[space.dofs_of_lattice] = np.arange(space.dofs_of_lattice.shape[0])[:, None]
    for g, p in enumerate(asm._coupled_first):
        nodes = stencil.lattice[p]
        vertices = vertex_of_dof[hermite.dofs[p, ::4]]
        for a in range(nodes.size):
            for j in range(4):
                # -1: node a is not weighed by the group; a cell vertex always is
                assert (ul[g, a, j] < 0) == (lu[g, j, a] < 0)
                assert ul[g, a, j] >= 0 or nodes[a] not in vertices
                if ul[g, a, j] >= 0:
                    assert (rows[ul[g, a, j]], cols[ul[g, a, j]]) == (nodes[a], vertices[j])
                    assert (rows[lu[g, j, a]], cols[lu[g, j, a]]) == (vertices[j], nodes[a])
        cell_rows, cell_cols = asm.cell_pairs.rows, asm.cell_pairs.cols
        for j in range(4):
            for k in range(4):
                assert (cell_rows[ll[g, j, k]], cell_cols[ll[g, j, k]]) == (vertices[j],
                                                                            vertices[k])
    asm.destroy()


def constant_blocks(rng, grid, stencil, points, far: bool):
    """Constant blocks on the stencil nodes of a few points, or (``far``) on nodes that
    share no stencil."""
    d = grid.dim
    chosen = np.arange(0, points.count, 17)
    if far:
        lattice = np.stack([np.zeros(chosen.size, np.int64),
                            np.full(chosen.size, grid.node_of_lattice.size - 1)], axis=1)
    else:
        # four nodes each point weighs (a face of a point's domain, say)
        weighed = np.argsort(stencil.weights[chosen] <= 0.0, axis=1, kind="stable")[:, :4]
        lattice = np.take_along_axis(stencil.lattice[chosen], weighed, axis=1)
    nodes = grid.node_of_lattice[lattice]
    m = nodes.shape[1]
    matrices = rng.standard_normal((chosen.size, m * d, m * d))
    return nodes, matrices


@pytest.mark.parametrize("far", [False, True])
def test_constant_blocks_enter_the_csr_matrix_when_their_pairs_are_stencil_pairs(rng, far,
                                                                                 monkeypatch):
    """Constant blocks on stencil pairs keep the CSR matrix (the sum equals the dense
    reference, also assembled twice); on other pairs the matrix is PETSc's COO."""
    monkeypatch.setattr(pattern_module, "use_compiled", lambda n, c, small=0: True)
    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [6, 5])
    points = random_points(rng, grid, 200, box_fraction=0.6)
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    nodes, matrices = constant_blocks(rng, grid, stencil, points, far)
    asm = StencilAssembler(grid, stencil, extra=[(nodes, matrices)])
    assert asm.csr == (not far)
    d = grid.dim
    tangent = rng.standard_normal((points.count, d, d, d, d))
    k = particle_stiffness(stencil.gradients, tangent, points.volume)
    reference = np.zeros((asm.n_nodes * d,) * 2)
    for p in range(points.count):
        reference[np.ix_(asm.local_dofs[p], asm.local_dofs[p])] += k[p]
    dofs = (nodes[:, :, None] * d + np.arange(d)).reshape(nodes.shape[0], -1)
    for b in range(nodes.shape[0]):
        reference[np.ix_(dofs[b], dofs[b])] += matrices[b]
    diagonal = rng.uniform(1, 2, asm.n_owned_nodes * d)
    reference[np.diag_indices_from(reference)] += diagonal
    for _ in range(2):
        matrix = asm.assemble_matrix(asm.group_stiffness(stencil.gradients, tangent,
                                                         points.volume), diagonal)
        dense = asm.local_dense(matrix)
        assert np.abs(dense - reference).max() <= 1e-14 * np.abs(reference).max()
    if not far:
        assert matrix.getType() == PETSc.Mat.Type.SEQAIJ
        assert matrix.getInfo()["nz_used"] == asm.pairs.size * d * d
    asm.destroy()


def test_coupled_pairs_of_a_pattern_without_a_vertex_are_minus_one():
    """A cell vertex whose pair the stencil pattern does not hold maps to -1 (the scatter
    then refuses nonzero entries there)."""
    position = np.array([[[0, 1], [2, -1]]], dtype=np.int32)  # one group, two nodes
    cell_position = np.array([[[5, 6], [7, 8]]], dtype=np.int32)
    ul, lu, ll = coupled_pairs(position, cell_position, np.array([0]), np.array([0]),
                               np.array([[0, 1]]), np.arange(2))
    np.testing.assert_array_equal(ul[0], [[0, 1], [2, -1]])
    np.testing.assert_array_equal(lu[0], [[0, 1], [2, -1]])
    np.testing.assert_array_equal(ll[0], [[5, 6], [7, 8]])
