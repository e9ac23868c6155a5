"""The node-pair pattern by lattice arithmetic and its CSR matrix: the compiled kernels equal
their numpy references, and the CSR matrix holds exactly the dof pairs some point couples."""

import numpy as np
import pytest

import gimpx
from gimpx._dolfinx import PETSc
from gimpx.assembly import StencilAssembler, particle_stiffness
from gimpx.assembly import pattern as pattern_module
from gimpx.assembly.pattern import (
    NodePairPattern,
    csr_pattern,
    group_order,
    lattice_csr,
    mark_pairs,
    pairs_to_csr,
)

pytest.importorskip("numba")

CASES = [([9], "mpm", 0.3), ([7, 6], "mpm", 0.3), ([7, 6], "ugimp", 0.24),
         ([3, 9], "ugimp", 0.6), ([4, 3, 4], "mpm", 0.3), ([4, 3, 4], "ugimp", 0.3)]


def random_points(rng, grid, n, max_half_width):
    dim = grid.dim
    hw = rng.uniform(0.01, max_half_width, (n, dim)) * grid.spacing
    x = grid.lower + rng.uniform(0, 1, (n, dim)) * (grid.upper - grid.lower)
    return gimpx.MaterialPoints(x=x, half_width=hw, volume=rng.uniform(0.5, 1, n), mass=1.0)


def setup(rng, cells, scheme, max_half_width, n=300):
    dim = len(cells)
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, cells)
    points = random_points(rng, grid, n, max_half_width)
    return grid, points, gimpx.build_stencil(grid, points, scheme)


def starts_of(stencil):
    return np.unique(stencil.lattice[:, 0])


@pytest.mark.parametrize("cells, scheme, max_half_width", CASES)
def test_compiled_pattern_equals_the_numpy_reference(rng, cells, scheme, max_half_width):
    grid, _, stencil = setup(rng, cells, scheme, max_half_width)
    for diagonal in (False, True):
        fast = NodePairPattern(grid, starts_of(stencil), stencil.widths, diagonal, True)
        slow = NodePairPattern(grid, starts_of(stencil), stencil.widths, diagonal, False)
        np.testing.assert_array_equal(fast.position, slow.position)
        np.testing.assert_array_equal(fast.rows, slow.rows)
        np.testing.assert_array_equal(fast.cols, slow.cols)
        np.testing.assert_array_equal(fast.slabs, slow.slabs)
    n_nodes = grid.node_of_lattice.size
    d = grid.dim
    fast = csr_pattern(slow.rows, slow.cols, grid.node_of_lattice, d, n_nodes, True)
    slow_csr = csr_pattern(slow.rows, slow.cols, grid.node_of_lattice, d, n_nodes, False)
    for a, b in zip(fast, slow_csr, strict=True):
        np.testing.assert_array_equal(a, b)
    # with the lattice's own rows (the serial CSR matrix): from the pairs' deltas alone
    identity = np.arange(n_nodes)
    expect = csr_pattern(slow.rows, slow.cols, identity, d, n_nodes, False)
    for compiled in (True, False):
        for a, b in zip(lattice_csr(slow, d, compiled), expect, strict=True):
            np.testing.assert_array_equal(a, b)
    values = rng.standard_normal((slow.size, d, d))
    out_fast = pairs_to_csr(values, fast[2], fast[3], np.zeros(fast[1].size), True)
    out_slow = pairs_to_csr(values, fast[2], fast[3], np.zeros(fast[1].size), False)
    np.testing.assert_array_equal(out_fast, out_slow)
    for compiled in (True, False):  # adding onto the values
        added = pairs_to_csr(2.0 * values, fast[2], fast[3], out_slow.copy(), compiled, add=True)
        np.testing.assert_allclose(added, 3.0 * out_slow, rtol=1e-15, atol=0)


@pytest.mark.parametrize("cells, scheme, max_half_width", CASES)
def test_stiffness_straight_into_the_csr_values(rng, cells, scheme, max_half_width):
    """The group stiffness written straight into the CSR values (compiled and numpy, shared
    and per-point tangents) equals the pair blocks placed there by pairs_to_csr, and every
    entry of no pair's block is zero."""
    grid, points, stencil = setup(rng, cells, scheme, max_half_width)
    d, n = grid.dim, points.count
    asm = StencilAssembler(grid, stencil)
    base, length = asm._csr_base, asm._csr_row_length
    iso = np.einsum("ij,kl->ijkl", np.eye(d), np.eye(d)) + np.einsum("ik,jl->ijkl", np.eye(d),
                                                                     np.eye(d))
    for tangent in (iso[None], rng.uniform(-1, 1, (n, d, d, d, d))):
        args = (stencil.gradients, tangent, points.volume, asm.order, asm.group_starts)
        blocks = asm.pairs.stiffness(*args, compiled=False)
        expect = pairs_to_csr(blocks, base, length, np.zeros(asm._csr_values.size), False)
        for compiled in (True, False):
            got = asm.pairs.stiffness(*args, np.full(expect.size, np.nan), compiled,
                                      csr=(base, length))
            assert np.abs(got - expect).max() <= 1e-14 * np.abs(expect).max()
    asm.destroy()


@pytest.mark.parametrize("cells, scheme, max_half_width", CASES)
def test_csr_pattern_holds_exactly_the_coupled_dof_pairs(rng, cells, scheme, max_half_width):
    """Independent reference: the set of (row dof, column dof) of every point's stencil,
    plus every diagonal; each CSR row sorted, each pair's block where ``base`` says."""
    grid, _, stencil = setup(rng, cells, scheme, max_half_width)
    pairs = NodePairPattern(grid, starts_of(stencil), stencil.widths, diagonal=True)
    d, n_nodes = grid.dim, grid.node_of_lattice.size
    for compiled in (True, False):
        indptr, indices, base, length, diag = csr_pattern(
            pairs.rows, pairs.cols, grid.node_of_lattice, d, n_nodes, compiled)
        dofs = (stencil.nodes[:, :, None] * d + np.arange(d)).reshape(len(stencil.nodes), -1)
        expected = {(int(r), int(c)) for row in dofs for r in row for c in row}
        expected |= {(i, i) for i in range(n_nodes * d)}
        got = {(r, int(c)) for r in range(n_nodes * d) for c in indices[indptr[r]:indptr[r + 1]]}
        assert got == expected
        assert all(np.all(np.diff(indices[indptr[r]:indptr[r + 1]]) > 0)
                   for r in range(n_nodes * d))
        np.testing.assert_array_equal(indices[diag], np.arange(n_nodes * d))
        rn = grid.node_of_lattice[pairs.rows]
        cn = grid.node_of_lattice[pairs.cols]
        for i in range(d):
            for j in range(d):
                at = base + i * length + j
                assert np.all(indices[at] == cn * d + j)
                assert np.all((at >= indptr[rn * d + i]) & (at < indptr[rn * d + i + 1]))


@pytest.mark.parametrize("cells, scheme, max_half_width", CASES)
def test_pattern_holds_the_pairs_of_the_weighed_nodes(rng, cells, scheme, max_half_width):
    """Independent reference: per group (the points of one first stencil node) the nodes
    some point of it weighs (a nonzero weight or gradient), every pair of them, plus every
    diagonal: the assembler's CSR matrix holds exactly these dof pairs; the compiled and numpy
    markings with the groups' bits agree, and a group matrix with a nonzero block on a pair
    outside the pattern is refused."""
    grid, _, stencil = setup(rng, cells, scheme, max_half_width)
    d, n_nodes = grid.dim, grid.node_of_lattice.size
    weighed = (stencil.weights != 0) | np.any(stencil.gradients != 0, axis=2)
    groups: dict[int, set] = {}
    for p in range(len(stencil.nodes)):
        groups.setdefault(int(stencil.first[p]), set()).update(
            int(n) for n in stencil.nodes[p][weighed[p]])
    expected = {(n * d + i, c * d + j) for nodes in groups.values() for n in nodes
                for c in nodes for i in range(d) for j in range(d)}
    expected |= {(i, i) for i in range(n_nodes * d)}
    asm = StencilAssembler(grid, stencil)
    indptr, indices, _ = asm.matrix.getValuesCSR()
    rows = np.repeat(np.arange(indptr.size - 1), np.diff(indptr))
    local = np.argsort(asm.global_dofs)  # matrix row -> local dof
    got = {(int(local[r]), int(local[c])) for r, c in zip(rows, indices, strict=True)}
    assert got == expected
    if scheme == "ugimp" and max_half_width < 0.5:  # domains inside one cell weigh 2 of 3
        assert len(expected) < len({(int(r), int(c)) for nodes in stencil.nodes for r in nodes
                                    for c in nodes}) * d * d
    slow = NodePairPattern(grid, np.unique(stencil.first), stencil.widths, True, False,
                           asm.group_active)  # (the same pattern by the numpy marking)
    np.testing.assert_array_equal(asm.pairs.position, slow.position)
    np.testing.assert_array_equal(asm.pairs.row_start, slow.row_start)
    outside = np.argwhere(asm.pairs.position < 0)
    if outside.size:
        g, a, b = outside[0]
        nn = stencil.nodes.shape[1]
        k_groups = np.zeros((asm.pairs.position.shape[0], nn * d, nn * d))
        k_groups[g, a * d, b * d] = 1.0
        for compiled in (True, False):
            with pytest.raises(gimpx.GimpxError, match="leaves out"):
                asm.pairs.sum_blocks(k_groups, d, compiled=compiled)
        # gradients at a node the pattern leaves out (not the stencil's own) are refused
        g, a = np.argwhere(np.diagonal(asm.pairs.position, axis1=1, axis2=2) < 0)[0]
        gradients = stencil.gradients.copy()
        gradients[asm.order[asm.group_starts[g]], a] = 1.0
        tangent = np.ones((1, d, d, d, d))
        for compiled in (True, False):
            with pytest.raises(gimpx.GimpxError, match="outside the matrix pattern|leaves out"):
                asm.pairs.stiffness(gradients, tangent, np.ones(len(gradients)), asm.order,
                                    asm.group_starts, compiled=compiled)
    asm.destroy()


def test_mark_pairs_numbers_marks_row_by_row():
    """A hand-made case: rows 0 and 2 of three, deltas {0, 1}; row 1 only by its diagonal."""
    row_key = np.array([[0, 2]])
    pair_delta = np.array([[0, 1], [1, 0]])
    for compiled in (True, False):
        position, row_start, deltas = mark_pairs(row_key, pair_delta, 3, 2, -1, compiled)
        np.testing.assert_array_equal(row_start, [0, 2, 2, 4])  # rows 0, 0, 2, 2
        np.testing.assert_array_equal(deltas, [0, 1, 0, 1])
        np.testing.assert_array_equal(position, [[[0, 1], [3, 2]]])
        position, row_start, deltas = mark_pairs(row_key, pair_delta, 3, 2, 0, compiled)
        np.testing.assert_array_equal(row_start, [0, 2, 3, 5])  # rows 0, 0, 1, 2, 2
        np.testing.assert_array_equal(deltas, [0, 1, 0, 0, 1])
        np.testing.assert_array_equal(position, [[[0, 1], [4, 3]]])


def test_serial_assembler_builds_the_csr_matrix_with_the_particle_sum(rng, monkeypatch):
    """On one process without constant blocks the matrix is the CSR of the pairs (no COO),
    with the plain sum of the particle matrices (eq 14) plus the added diagonal; its nonzeros
    are exactly the coupled dofs and every diagonal."""
    monkeypatch.setattr(pattern_module, "use_compiled", lambda n, c, small=0: True)
    grid, points, stencil = setup(rng, [6, 5], "ugimp", 0.3, n=200)
    asm = StencilAssembler(grid, stencil)
    assert asm.csr
    d = grid.dim
    tangent = rng.uniform(-1, 1, (points.count, d, d, d, d))
    k = particle_stiffness(stencil.gradients, tangent, points.volume)
    reference = np.zeros((asm.n_nodes * d,) * 2)
    for p in range(points.count):
        reference[np.ix_(asm.local_dofs[p], asm.local_dofs[p])] += k[p]
    diagonal = rng.uniform(1, 2, asm.n_owned_nodes * d)
    reference[np.diag_indices_from(reference)] += diagonal
    for _ in range(2):  # values written again in place
        matrix = asm.assemble_matrix(asm.group_stiffness(stencil.gradients, tangent,
                                                         points.volume), diagonal)
        dense = asm.local_dense(matrix)
        assert np.abs(dense - reference).max() < 1e-13 * np.abs(reference).max()
    assert matrix.getType() == PETSc.Mat.Type.SEQAIJ and matrix.getBlockSize() == d
    assert matrix.getInfo()["nz_used"] == asm.pairs.size * d * d
    asm.destroy()


def test_serial_matrix_rows_follow_the_lattice(rng):
    """The CSR matrix numbers node l of the lattice as its l-th node block: global_dofs is
    that permutation of the local dofs, pack and unpack translate it both ways, the row of a
    local dof holds that dof's coefficients, and the nodes in row order are the lattice's."""
    grid, points, stencil = setup(rng, [5, 4], "ugimp", 0.3, n=150)
    asm = StencilAssembler(grid, stencil)
    d = grid.dim
    assert asm.lattice_rows
    lattice = np.empty(asm.n_nodes, dtype=np.int64)
    lattice[grid.node_of_lattice] = np.arange(asm.n_nodes)
    np.testing.assert_array_equal(asm.global_dofs,
                                  (lattice[:, None] * d + np.arange(d)).ravel())
    np.testing.assert_array_equal(asm.owned_nodes_in_row_order(), grid.node_of_lattice)
    nodal = rng.standard_normal((asm.n_nodes, d))
    vec = asm.create_vector()
    asm.pack(vec, nodal)
    np.testing.assert_array_equal(vec.getArray()[asm.global_dofs], nodal.ravel())
    back, field = asm.unpack(vec)
    np.testing.assert_array_equal(back, nodal)
    assert field is None
    tangent = rng.uniform(-1, 1, (points.count, d, d, d, d))
    matrix = asm.assemble_matrix(asm.group_stiffness(stencil.gradients, tangent,
                                                     points.volume),
                                 rng.uniform(1, 2, asm.n_owned_nodes * d))
    out = vec.duplicate()
    matrix.mult(vec, out)  # K u in row order is (K u) in local order, permuted
    local = asm.local_dense(matrix) @ nodal.ravel()
    np.testing.assert_allclose(out.getArray()[asm.global_dofs], local, rtol=0,
                               atol=1e-12 * np.abs(local).max())
    for v in (vec, out):
        v.destroy()
    asm.destroy()


@pytest.mark.parametrize("n, n_keys", [(0, 5), (1, 3), (500, 40), (2000, 7)])
def test_group_order_counting_sort_equals_the_stable_argsort(rng, n, n_keys):
    """The compiled counting sort of the points by their first stencil node gives the stable
    argsort's order and the same group starts."""
    key = rng.integers(0, n_keys, n)
    fast = group_order(key, n_keys, compiled=True)
    slow = group_order(key, n_keys, compiled=False)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)
    if n:
        np.testing.assert_array_equal(slow[0], np.argsort(key, kind="stable"))
        assert slow[1][-1] == n and np.all(np.diff(key[slow[0]][slow[1][:-1]]) > 0)


def test_stencils_of_more_than_63_nodes_keep_every_pair(rng):
    """A 4 x 4 x 4 uGIMP stencil (wide domains) has no bit per node: every point's bits are -1
    and the pattern holds every pair of each group's stencil, as without the bits."""
    grid = gimpx.BackgroundGrid.box([0.0] * 3, [1.0] * 3, [5, 5, 5])
    points = random_points(rng, grid, 200, 0.8)
    points.half_width[:] = 0.8 * grid.spacing
    stencil = gimpx.build_stencil(grid, points, "ugimp")
    assert stencil.nodes.shape[1] == 64 and np.all(stencil.active == -1)
    asm = StencilAssembler(grid, stencil)
    for compiled in (True, False):
        every = NodePairPattern(grid, starts_of(stencil), stencil.widths, True, compiled)
        np.testing.assert_array_equal(asm.pairs.position, every.position)
        np.testing.assert_array_equal(asm.pairs.row_start, every.row_start)
    asm.destroy()
