"""The unique node-pair pattern of GIMP stencils on the lattice, and the numbering of a
monolithic system of several fields on DOLFINx's index maps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx.assembly.kernels import pair_stiffness, sum_pairs
from gimpx.basis.gimp import stencil_offsets
from gimpx.errors import GimpxError
from gimpx.grid import BackgroundGrid


def combined_numbering(comm, index_maps, block_sizes):
    """Global indices of a monolithic system of several fields on one process layout: each rank
    owns one contiguous range holding its owned dofs of every field in turn. Returns, per field,
    the global index of each local (owned + ghost) dof, and the local/global sizes."""
    owned = [im.size_local * bs for im, bs in zip(index_maps, block_sizes, strict=True)]
    total_owned = sum(owned)
    offset = comm.exscan(total_owned) or 0
    all_offsets = np.array(comm.allgather(offset))
    all_owned = np.array(comm.allgather(owned))  # (ranks, fields)
    rank = comm.rank
    out = []
    for f, (im, bs) in enumerate(zip(index_maps, block_sizes, strict=True)):
        n_local = im.size_local + im.num_ghosts
        starts = np.array(comm.allgather(im.local_range[0]))
        owners = np.concatenate([np.full(im.size_local, rank), im.owners]).astype(np.int64)
        g = im.local_to_global(np.arange(n_local, dtype=np.int32)).astype(np.int64)
        before = all_owned[:, :f].sum(axis=1)  # dofs of earlier fields on each owner
        base = all_offsets[owners] + before[owners] + (g - starts[owners]) * bs
        out.append((base[:, None] + np.arange(bs)).ravel())
    n_global = comm.allreduce(total_owned)
    return out, total_owned, n_global



@dataclass
class PairBlocks:
    """The displacement block already summed onto the unique node pairs (n_pairs, d, d), in
    place in the matrix's COO values (what :meth:`StencilAssembler.group_stiffness` returns);
    valid until the next call of ``group_stiffness`` (``generation`` tells)."""

    values: npt.NDArray[np.float64]
    generation: int


class NodePairPattern:
    """The unique node couplings of the stencil groups, found by lattice arithmetic.

    Two nodes couple when some group's stencil holds both; their lattice offset is then one of
    the (2w - 1)^d differences of stencil offsets. Each node is marked with the differences it
    couples through and the marks are numbered row by row, so that ``position[g, a, b]`` says
    where the (a, b) node block of group g lands among the unique pairs (``rows``, ``cols``:
    lattice indices). PETSc then receives each nonzero once instead of once per group.
    ``slabs`` orders the groups for the compiled kernels (two phases without write conflicts).
    """

    def __init__(self, grid: BackgroundGrid, starts: npt.NDArray[np.int64],
                 widths: list[int]) -> None:
        nodes_per_axis = grid.nodes_per_axis
        start_ijk = np.stack(np.unravel_index(starts, tuple(nodes_per_axis[::-1]))[::-1], -1)
        offsets = stencil_offsets(widths)  # (nn, d)
        nn = offsets.shape[0]
        deltas = offsets[None, :, :] - offsets[:, None, :]  # (a, b, d): o_b - o_a
        unique, pair_delta = np.unique(deltas.reshape(-1, grid.dim), axis=0, return_inverse=True)
        pair_delta = pair_delta.reshape(nn, nn)
        stride = np.cumprod(np.r_[1, nodes_per_axis[:-1]])
        flat_delta = unique @ stride
        by_delta = np.argsort(flat_delta)  # a row's pairs in increasing column
        flat_delta = flat_delta[by_delta]
        pair_delta = np.argsort(by_delta)[pair_delta]
        node_of = grid.lattice_flat(start_ijk[:, None, :] + offsets[None, :, :])  # (G, nn)
        # mark[n, t]: lattice node first + n couples to lattice node first + n + flat_delta[t].
        # Pairs are numbered row by row in lattice order, so that the blocks of neighbouring
        # groups (the kernels' order) lie next to each other in memory.
        first = int(node_of.min(initial=0))
        row_key = node_of - first
        mark = np.zeros((int(row_key.max(initial=-1)) + 1, flat_delta.size), dtype=bool)
        mark[row_key[:, :, None], pair_delta[None, :, :]] = True
        number = np.cumsum(mark.ravel(), dtype=np.int64).reshape(mark.shape) - 1
        self.position = number[row_key[:, :, None], pair_delta[None, :, :]]
        if number.size < 2**31:  # half the memory traffic in the kernels
            self.position = self.position.astype(np.int32)
        del number, row_key
        row_idx, t_idx = np.nonzero(mark)
        self.rows = row_idx + first
        self.cols = self.rows + flat_delta[t_idx]
        self.size = int(row_idx.size)
        # slabs of groups along the slowest lattice axis, ``widths[-1] - 1`` start layers thick:
        # two slabs of the same parity share no node, so each parity runs its slabs in parallel.
        # Slab s (even) also zeroes the pairs whose rows lie in lattice layers [s t, (s + 2) t),
        # which are all its groups touch; the even slabs' ranges cover every pair.
        if starts.size > 1 and np.any(np.diff(starts) <= 0):
            raise GimpxError("NodePairPattern needs the group start nodes in increasing order "
                             "(sort the groups by their first stencil node).")
        thick = max(widths[-1] - 1, 1)
        slab_of_group = start_ijk[:, -1] // thick
        row_layer = self.rows // int(stride[-1])
        n_slabs = int(row_layer.max(initial=0)) // thick + 2
        ids = np.arange(n_slabs + 1)
        group_ptr = np.searchsorted(slab_of_group, ids)
        zero_ptr = np.searchsorted(row_layer, np.minimum(ids + 2, n_slabs + 1) * thick)
        zero_lo = np.searchsorted(row_layer, ids[:-1] * thick)
        even = ids[:-1] % 2 == 0
        self.slabs = np.stack([group_ptr[:-1], group_ptr[1:], np.where(even, zero_lo, 0),
                               np.where(even, zero_ptr[:-1], 0)], axis=-1).astype(np.int64)

    def sum_blocks(self, k_groups: npt.NDArray[np.float64], dim: int,
                   out: npt.NDArray[np.float64] | None = None,
                   compiled: bool | None = None) -> npt.NDArray[np.float64]:
        """Group matrices (G, nn*d, nn*d) summed onto the unique pairs: (n_pairs, d, d)."""
        out = np.empty((self.size, dim, dim)) if out is None else out
        return sum_pairs(k_groups, self.position, self.slabs, out, compiled)

    def stiffness(self, gradients, tangent, volume, order, starts,
                  out: npt.NDArray[np.float64] | None = None,
                  compiled: bool | None = None) -> npt.NDArray[np.float64]:
        """The particle stiffness (eq 14) of the groups (``order`` split at ``starts``) summed
        straight onto the unique pairs: (n_pairs, d, d)
        (:func:`gimpx.assembly.kernels.pair_stiffness`)."""
        d = gradients.shape[2]
        out = np.empty((self.size, d, d)) if out is None else out
        return pair_stiffness(gradients, tangent, volume, order, starts, self.position,
                              self.slabs, out, compiled)
