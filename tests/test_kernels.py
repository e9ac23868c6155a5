"""The compiled assembly kernels (gimpx.assembly.kernels) equal their numpy references to
round-off."""

import numpy as np
import pytest

import gimpx
import gimpx.assembly.kernels as kernels
from gimpx.assembly import StencilAssembler, particle_stiffness

pytest.importorskip("numba")

RTOL = 1e-12  # relative to the largest entry; measured differences are below 1e-15


def isotropic(dim: int, lam: float = 1.3, mu: float = 0.7):
    """A shared isotropic elastic tangent (1, d, d, d, d)."""
    i = np.eye(dim)
    return (lam * np.einsum("ij,kl->ijkl", i, i) + mu * np.einsum("ik,jl->ijkl", i, i)
            + mu * np.einsum("il,jk->ijkl", i, i))[None]


def von_mises_like(rng, n: int, dim: int):
    """Per-point consistent tangents of J2 plasticity, A - 2 mu beta n (x) n with a unit
    deviatoric n per point: major-symmetric, dense, different at every point."""
    a = np.broadcast_to(isotropic(dim), (n, *(dim,) * 4)).copy()
    s = rng.standard_normal((n, dim, dim))
    s = 0.5 * (s + s.transpose(0, 2, 1))
    if dim > 1:  # (in 1D the stress itself: a deviator vanishes)
        s -= np.trace(s, axis1=1, axis2=2)[:, None, None] / dim * np.eye(dim)
    nrm = s / np.linalg.norm(s, axis=(1, 2))[:, None, None]
    beta = rng.uniform(0.0, 0.9, n)
    return a - 2 * 0.7 * beta[:, None, None, None, None] * np.einsum("pij,pkl->pijkl", nrm, nrm)


def tangents(rng, n: int, dim: int):
    general = rng.uniform(-1, 1, (n, *(dim,) * 4))  # no symmetry at all
    shared_general = rng.uniform(-1, 1, (1, *(dim,) * 4))
    return {"per-point general": general, "per-point von Mises": von_mises_like(rng, n, dim),
            "shared isotropic": isotropic(dim), "shared general": shared_general,
            "per-point, some symmetric": np.where(np.arange(n)[:, None, None, None, None] % 3,
                                                   von_mises_like(rng, n, dim), general)}


def random_points(rng, grid, n: int, max_half_width: float):
    dim = grid.dim
    hw = rng.uniform(0.01, max_half_width, (n, dim)) * grid.spacing
    x = grid.lower + rng.uniform(0, 1, (n, dim)) * (grid.upper - grid.lower)
    return gimpx.MaterialPoints(x=x, half_width=hw, volume=rng.uniform(0.5, 1, n), mass=1.0)


CASES = [([9], "mpm", 0.3), ([9], "ugimp", 0.4), ([7, 6], "mpm", 0.3), ([7, 6], "ugimp", 0.24),
         ([4, 3, 4], "mpm", 0.3), ([4, 3, 4], "ugimp", 0.3), ([3, 9], "ugimp", 0.45)]


@pytest.mark.parametrize("cells, scheme, max_half_width", CASES)
def test_compiled_kernels_equal_the_numpy_references(rng, monkeypatch, cells, scheme,
                                                     max_half_width):
    monkeypatch.setattr(kernels, "PARALLEL", 0)  # all of numba's threads, however small
    dim = len(cells)
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, cells)
    n = 400
    points = random_points(rng, grid, n, max_half_width)
    stencil = gimpx.build_stencil(grid, points, scheme)
    asm = StencilAssembler(grid, stencil)
    pairs, g, v = asm.pairs, stencil.gradients, points.volume
    for name, tangent in tangents(rng, n, dim).items():
        fast = pairs.stiffness(g, tangent, v, asm.order, asm.group_starts, compiled=True)
        slow = pairs.stiffness(g, tangent, v, asm.order, asm.group_starts, compiled=False)
        assert np.abs(fast - slow).max() <= RTOL * np.abs(slow).max(), name
        groups = kernels.grouped_stiffness_numpy(g, tangent, v, asm.order, asm.group_starts)
        fast = pairs.sum_blocks(groups, dim, compiled=True)
        assert np.abs(fast - slow).max() <= RTOL * np.abs(slow).max(), name
    stress = rng.standard_normal((n, 3, 3))
    fast = kernels.particle_force(g, stress, v, compiled=True)
    slow = kernels.particle_force(g, stress, v, compiled=False)
    assert np.abs(fast - slow).max() <= RTOL * np.abs(slow).max()
    n_dofs = asm.n_nodes * dim
    fast = kernels.dof_vector(slow, asm.local_dofs, n_dofs, compiled=True)
    slow = kernels.dof_vector(slow, asm.local_dofs, n_dofs, compiled=False)
    assert np.abs(fast - slow).max() <= RTOL * np.abs(slow).max()
    fast = kernels.force_vector(g, stress, v, asm.local_dofs, n_dofs, compiled=True)
    assert np.abs(fast - slow).max() <= RTOL * np.abs(slow).max()
    fast = kernels.force_vector(g, stress, v, asm.local_dofs, n_dofs, compiled=False)
    assert np.abs(fast - slow).max() <= RTOL * np.abs(slow).max()
    for compiled in (True, False):  # the stencil nodes in place of their dofs
        fast = kernels.force_vector(g, stress, v, stencil.nodes, n_dofs, compiled=compiled)
        assert np.abs(fast - slow).max() <= RTOL * np.abs(slow).max()
    asm.destroy()


@pytest.mark.parametrize("dim, scheme", [(2, "mpm"), (2, "ugimp"), (3, "ugimp")])
def test_compiled_assembly_gives_the_particle_sum(rng, monkeypatch, dim, scheme):
    """Through the assembler on the compiled path (many slabs, both threads): the matrix is the
    plain sum of the particle matrices (eq 14) and the residual the plain nodal sum (eq 13)."""
    monkeypatch.setattr(kernels, "SMALL", 0)
    monkeypatch.setattr(kernels, "PARALLEL", 0)
    cells = [24, 20] if dim == 2 else [5, 4, 6]
    grid = gimpx.BackgroundGrid.box([0.0] * dim, [1.0] * dim, cells)
    n = 3000 if dim == 2 else 1000
    points = random_points(rng, grid, n, 0.3)
    stencil = gimpx.build_stencil(grid, points, scheme)
    asm = StencilAssembler(grid, stencil)
    assert asm.pairs.slabs.shape[0] >= 4
    diagonal = np.zeros(asm.n_owned_nodes * dim)
    ix = asm.local_dofs
    for name, tangent in tangents(rng, n, dim).items():
        if name.startswith("shared general"):
            continue
        k = particle_stiffness(stencil.gradients, tangent, points.volume)
        n_dofs = asm.n_nodes * dim
        flat = (ix[:, :, None] * n_dofs + ix[:, None, :]).ravel()
        reference = np.bincount(flat, weights=k.ravel(), minlength=n_dofs**2)
        reference = reference.reshape(n_dofs, n_dofs)
        matrix = asm.assemble_matrix(asm.group_stiffness(stencil.gradients, tangent,
                                                         points.volume), diagonal)
        matrix.assemble()
        dense = asm.local_dense(matrix)
        assert np.abs(dense - reference).max() <= RTOL * np.abs(reference).max(), name
    stress = rng.standard_normal((n, 3, 3))
    f = kernels.particle_force_numpy(stencil.gradients, stress, points.volume)
    reference = np.zeros(asm.n_nodes * dim)
    np.add.at(reference, ix, f)
    fast = asm.assemble_vector(gimpx.assembly.particle_force(stencil.gradients, stress,
                                                             points.volume))
    assert np.abs(fast.ravel() - reference).max() <= RTOL * np.abs(reference).max()
    fused = asm.internal_force(stencil.gradients, stress, points.volume)
    assert np.abs(fused.ravel() - reference).max() <= RTOL * np.abs(reference).max()
    asm.destroy()


def test_shared_tangent_entries_find_the_symmetry():
    index, value, sym = kernels.shared_tangent_entries(isotropic(3))
    assert sym and index.shape == (21, 4) and np.all(value != 0)
    a = isotropic(2).copy()
    a[0, 0, 1, 1, 1] += 0.1  # A_0111 != A_1101
    assert not kernels.shared_tangent_entries(a)[2]
