"""The unique node-pair pattern of GIMP stencils on the lattice, and the numbering of a
monolithic system of several fields on DOLFINx's index maps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx.assembly.kernels import pair_stiffness, sum_pairs
from gimpx.basis.gimp import stencil_offsets
from gimpx.dispatch import numba, use_compiled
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
    """The displacement block already summed onto the unique node pairs, in place: the pair
    blocks (n_pairs, d, d) in the matrix's COO values, or (one process, the CSR matrix) the
    CSR values themselves (``values`` is then None). What
    :meth:`StencilAssembler.group_stiffness` returns; valid until the next call of
    ``group_stiffness`` (``generation`` tells)."""

    values: npt.NDArray[np.float64] | None
    generation: int
    #: the CSR values the blocks were written into, and the pairs' places in them
    #: (:func:`csr_pattern`), or None
    csr: tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64]] | None = (
        None)

    def add(self, blocks: npt.NDArray[np.float64]) -> None:
        """Add pair blocks (n_pairs, d, d) (e.g. a coupling summed onto the pairs with
        :meth:`NodePairPattern.sum_blocks`) to these.

        Args:
            blocks: (n_pairs, d, d).
        """
        if self.csr is None:
            self.values += blocks
            return
        values, base, row_length = self.csr
        pairs_to_csr(blocks, base, row_length, values, add=True)


class NodePairPattern:
    """The unique node couplings of the stencil groups, found by lattice arithmetic.

    Two nodes couple when some group's stencil holds both; their lattice offset is then one of
    the (2w - 1)^d differences of stencil offsets. Each node is marked with the differences it
    couples through and the marks are numbered row by row, so that ``position[g, a, b]`` says
    where the (a, b) node block of group g lands among the unique pairs (``rows``, ``cols``:
    lattice indices). PETSc then receives each nonzero once instead of once per group.
    ``slabs`` orders the groups for the compiled kernels (two phases without write conflicts).

    Args:
        grid: the background grid.
        starts: the flat lattice index of each group's first stencil node (G,), increasing.
        widths: the stencil width per axis.
        diagonal: also hold the pair (n, n) of every lattice node, in a group's stencil or
            not (the CSR matrix of :func:`csr_pattern` then needs no other entry).
        compiled: force the compiled marking (True) or its numpy reference (False);
            None chooses by size (:func:`mark_pairs`).
        active: per group the stencil nodes some point of it weighs, as bits (G,)
            (:attr:`gimpx.stencil.Stencil.active` or-ed over the group); only their pairs
            are marked, the others get position -1. None: every node.
    """

    def __init__(self, grid: BackgroundGrid, starts: npt.NDArray[np.int64],
                 widths: list[int], diagonal: bool = False,
                 compiled: bool | None = None,
                 active: npt.NDArray[np.int64] | None = None) -> None:
        nodes_per_axis = grid.nodes_per_axis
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
        # (G, nn): the flat index is linear in the lattice position, and every stencil node
        # lies in the lattice
        node_of = np.asarray(starts, dtype=np.int64)[:, None] + offsets @ stride
        # mark[n, t]: lattice node first + n couples to lattice node first + n + flat_delta[t].
        # Pairs are numbered row by row in lattice order, so that the blocks of neighbouring
        # groups (the kernels' order) lie next to each other in memory. With ``diagonal``
        # the rows span the whole lattice and every node couples to itself (delta 0).
        n_lattice = int(np.prod(nodes_per_axis))
        first = 0 if diagonal else int(node_of.min(initial=0))
        n_rows = n_lattice if diagonal else int(node_of.max(initial=-1)) + 1 - first
        zero = int(np.searchsorted(flat_delta, 0)) if diagonal else -1
        self.position, self.row_start, self.delta_index = mark_pairs(
            node_of - first, pair_delta, n_rows, flat_delta.size, zero, compiled, active)
        #: the lattice row of row_start[0], and the lattice offset of each delta index
        self.first, self.flat_delta = first, flat_delta
        self.size = int(self.delta_index.size)
        self._rows: npt.NDArray[np.int64] | None = None
        # slabs of groups along the slowest lattice axis, ``widths[-1] - 1`` start layers thick:
        # the groups of slab s touch lattice layers [s t, (s + 2) t), so slabs two or more apart
        # share no node (the kernels run them in parallel: gimpx.assembly.kernels.slab_runs).
        if starts.size > 1 and np.any(np.diff(starts) <= 0):
            raise GimpxError("NodePairPattern needs the group start nodes in increasing order "
                             "(sort the groups by their first stencil node).")
        thick = max(widths[-1] - 1, 1)
        layer = int(stride[-1])
        slab_of_group = np.asarray(starts, dtype=np.int64) // layer // thick
        last_row = first + n_rows - 1 if self.size else 0  # (the last stencil row: a bound)
        n_slabs = last_row // layer // thick + 2
        ids = np.arange(n_slabs + 1)
        group_ptr = np.searchsorted(slab_of_group, ids)
        #: each slab's group range (S, 2)
        self.slabs = np.stack([group_ptr[:-1], group_ptr[1:]], axis=-1).astype(np.int64)

    @property
    def rows(self) -> npt.NDArray[np.int64]:
        """The lattice row of each pair (P,), in increasing order (formed on first use: the
        CSR matrix of lattice rows is built from ``row_start`` alone)."""
        if self._rows is None:
            self._rows = self.first + np.repeat(np.arange(self.row_start.size - 1),
                                                np.diff(self.row_start))
        return self._rows

    @property
    def cols(self) -> npt.NDArray[np.int64]:
        """The lattice column of each pair (P,): its row plus its delta's offset."""
        return self.rows + self.flat_delta[self.delta_index]

    def sum_blocks(self, k_groups: npt.NDArray[np.float64], dim: int,
                   out: npt.NDArray[np.float64] | None = None,
                   compiled: bool | None = None) -> npt.NDArray[np.float64]:
        """Group matrices (G, nn*d, nn*d) summed onto the unique pairs: (n_pairs, d, d)."""
        out = np.empty((self.size, dim, dim)) if out is None else out
        return sum_pairs(k_groups, self.position, self.slabs, out, compiled)

    def stiffness(self, gradients, tangent, volume, order, starts,
                  out: npt.NDArray[np.float64] | None = None,
                  compiled: bool | None = None, csr=None) -> npt.NDArray[np.float64]:
        """The particle stiffness (eq 14) of the groups (``order`` split at ``starts``) summed
        straight onto the unique pairs: (n_pairs, d, d), or with ``csr`` = (base,
        row_length) (:func:`csr_pattern`) into the CSR values ``out``
        (:func:`gimpx.assembly.kernels.pair_stiffness`)."""
        d = gradients.shape[2]
        out = np.empty((self.size, d, d)) if out is None else out
        return pair_stiffness(gradients, tangent, volume, order, starts, self.position,
                              self.slabs, out, compiled, csr)


# -- the stencil groups ------------------------------------------------------------------------


def group_order(key: npt.NDArray[np.int64], n_keys: int,
                compiled: bool | None = None) -> tuple[npt.NDArray[np.int64],
                                                       npt.NDArray[np.int64]]:
    """The points in group order, stable, and the groups' starts: a group is the points whose
    stencils start at the same lattice node (``key``, in [0, n_keys)); the numpy reference is
    a stable argsort, the compiled kernel a counting sort (one pass to count, one to place).

    Args:
        key: the first stencil node of each point (N,).
        n_keys: an upper bound of the keys (the lattice's node count).
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size.

    Returns:
        ``order`` (N,): the points sorted by key, ties in point order; ``starts`` (G + 1,):
        group g is order[starts[g]:starts[g + 1]] (``[0]`` without points).
    """
    key = np.ascontiguousarray(key, dtype=np.int64)
    n = key.size
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64)
    if not use_compiled(n, compiled):
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        starts = np.r_[0, np.flatnonzero(np.diff(sorted_key)) + 1, n].astype(np.int64)
        return order.astype(np.int64), starts
    order = np.empty(n, dtype=np.int64)
    starts = np.empty(n + 1, dtype=np.int64)
    n_groups = _group_order(key, int(n_keys), order, starts)
    return order, starts[: n_groups + 1].copy()


# -- the pair pattern by lattice arithmetic, and its CSR matrix ----------------------------------


def _position_type(n_rows: int, n_delta: int):
    """int32 pair positions when every pair number fits (half the kernels' memory traffic)."""
    return np.int32 if n_rows * n_delta < 2**31 else np.int64


def group_masks(active: npt.NDArray[np.int64], order: npt.NDArray[np.int64],
                starts: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """The stencil nodes each group weighs, as bits (G,): the points' ``active`` bits
    (:attr:`gimpx.stencil.Stencil.active`) or-ed over the group (``order`` split at
    ``starts``)."""
    if starts.size < 2:
        return np.zeros(0, dtype=np.int64)
    return np.bitwise_or.reduceat(np.asarray(active, dtype=np.int64)[order], starts[:-1])


def _node_masks(active, g_count: int, nn: int) -> npt.NDArray[np.bool_]:
    """The bits of ``active`` (G,) as (G, nn) bools (every node when None or -1)."""
    if active is None or nn > 63:
        return np.ones((g_count, nn), dtype=bool)
    return ((np.asarray(active, dtype=np.int64)[:, None] >> np.arange(nn)) & 1).astype(bool)


def mark_pairs_numpy(row_key, pair_delta, n_rows: int, n_delta: int, zero: int = -1,
                     active=None):
    """The unique node pairs of the groups, numbered row by row (numpy reference).

    Node ``row_key[g, a]`` (a lattice row, offset to the first) couples to the node
    ``flat_delta[pair_delta[a, b]]`` further on for every group g and stencil nodes a, b:
    mark[r, t] is set for each such (row, delta), the marks are numbered in row-major order,
    and the number of mark (row_key[g, a], pair_delta[a, b]) is the pair of block (a, b).

    Args:
        row_key: the rows of each group's stencil nodes (G, nn).
        pair_delta: the delta of each node pair of a stencil (nn, nn), in [0, n_delta).
        n_rows: the number of rows (every row_key below it).
        n_delta: the number of distinct deltas.
        zero: with zero >= 0, every row also couples through delta ``zero`` (its diagonal).
        active: per group the nodes a, b whose blocks are marked, as bits (G,); None: all.
            The blocks of the other nodes get position -1.

    Returns:
        ``position`` (G, nn, nn) (int32 when the numbers fit); ``row_start`` (n_rows + 1,):
        the first pair of each row (row r's pairs are row_start[r]:row_start[r + 1]); and
        each pair's delta (P,) (int32), in pair order.
    """
    nodes = _node_masks(active, row_key.shape[0], row_key.shape[1])
    both = nodes[:, :, None] & nodes[:, None, :]  # (G, nn, nn)
    rows = np.broadcast_to(row_key[:, :, None], both.shape)
    deltas = np.broadcast_to(pair_delta[None, :, :], both.shape)
    mark = np.zeros((n_rows, n_delta), dtype=bool)
    mark[rows[both], deltas[both]] = True
    if zero >= 0:
        mark[:, zero] = True
    number = np.cumsum(mark.ravel(), dtype=np.int64).reshape(mark.shape) - 1
    position = np.where(both, number[rows, deltas], -1)
    position = position.astype(_position_type(n_rows, n_delta))
    row_start = np.r_[0, np.cumsum(mark.sum(axis=1))].astype(np.int64)
    _, t_idx = np.nonzero(mark)
    return position, row_start, t_idx.astype(np.int32)


def mark_pairs(row_key, pair_delta, n_rows: int, n_delta: int, zero: int = -1,
               compiled: bool | None = None, active=None):
    """:func:`mark_pairs_numpy`, compiled for large problems (the same arrays).

    Args:
        row_key, pair_delta, n_rows, n_delta, zero, active: as :func:`mark_pairs_numpy`.
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size (:func:`gimpx.dispatch.use_compiled`).

    Returns:
        ``position`` (G, nn, nn), the first pair of each row (n_rows + 1,) and each pair's
        delta (P,).
    """
    row_key = np.ascontiguousarray(row_key, dtype=np.int64)
    pair_delta = np.ascontiguousarray(pair_delta, dtype=np.int64)
    if not use_compiled(row_key.shape[0] * 4, compiled):
        return mark_pairs_numpy(row_key, pair_delta, n_rows, n_delta, zero, active)
    g_count, nn = row_key.shape
    if active is None or nn > 63:
        active = np.full(g_count, -1, dtype=np.int64)
    active = np.ascontiguousarray(active, dtype=np.int64)
    kind = _position_type(n_rows, n_delta)
    position = np.empty(row_key.shape + (pair_delta.shape[1],), dtype=kind)
    number = np.empty((n_rows, n_delta), dtype=kind)  # (every pair number fits ``kind``)
    row_start = np.empty(n_rows + 1, dtype=np.int64)
    delta = np.empty(n_rows * n_delta, dtype=np.int32)  # (only the first P pages touched)
    size = _mark_pairs(row_key, pair_delta, zero, active, number, position, row_start, delta)
    return position, row_start, delta[:size]


def csr_pattern_numpy(rows, cols, node_of_lattice, dim: int, n_nodes: int):
    """The CSR matrix of the node pairs in dof numbering (numpy reference).

    Every dof row ``n d + i`` of node n holds the dofs ``c d + j`` of the nodes c that n couples
    to, in increasing order: its pairs (in increasing column node) times the components.
    Pair p's (i, j) entry lies at ``base[p] + i * row_length[p] + j``.

    Args:
        rows, cols: the lattice row and column of each pair (P,); every node needs its
            diagonal pair.
        node_of_lattice: the node of each lattice index.
        dim: the components per node.
        n_nodes: the number of nodes.

    Returns:
        ``indptr`` (n_nodes d + 1,), ``indices`` (P d^2,), ``base`` (P,), ``row_length`` (P,)
        and ``diagonal`` (n_nodes d,): the entry of each dof's diagonal.

    Raises:
        GimpxError: a node without its diagonal pair.
    """
    d = dim
    rn, cn = node_of_lattice[rows], node_of_lattice[cols]
    count = np.bincount(rn, minlength=n_nodes)
    node_ptr = np.r_[0, np.cumsum(count)]
    order = np.lexsort((cn, rn))
    rank = np.empty(rows.size, dtype=np.int64)
    rank[order] = np.arange(rows.size) - node_ptr[rn[order]]
    base = d * d * node_ptr[rn] + d * rank
    row_length = d * count[rn]
    indptr = np.r_[(d * d * node_ptr[:-1, None] + np.arange(d) * d * count[:, None]).ravel(),
                   d * d * rows.size]
    comp = np.arange(d)
    where = base[:, None, None] + comp[:, None] * row_length[:, None, None] + comp
    indices = np.empty(d * d * rows.size, dtype=np.int64)
    indices[where.ravel()] = np.broadcast_to((cn[:, None] * d + comp)[:, None, :],
                                             where.shape).ravel()
    own = np.flatnonzero(rn == cn)
    if np.unique(rn[own]).size != n_nodes:
        raise GimpxError("csr_pattern needs the diagonal pair of every node "
                         "(NodePairPattern(..., diagonal=True)).")
    diagonal = np.empty(n_nodes * d, dtype=np.int64)
    diagonal[(rn[own, None] * d + comp).ravel()] = (base[own, None]
                                                     + comp * (row_length[own, None] + 1)).ravel()
    return indptr, indices, base, row_length, diagonal


def _check_index_range(nonzeros: int) -> None:
    """Raise a GimpxError when a CSR matrix of ``nonzeros`` entries does not fit PETSc's
    indices."""
    from gimpx._dolfinx import PETSc

    if nonzeros >= np.iinfo(PETSc.IntType).max:
        raise GimpxError(f"the matrix has {nonzeros} nonzeros, more than PETSc's "
                         f"{np.dtype(PETSc.IntType).name} indices hold: build PETSc with 64-bit "
                         "indices or run on more MPI processes.")


def csr_pattern(rows, cols, node_of_lattice, dim: int, n_nodes: int,
                compiled: bool | None = None):
    """:func:`csr_pattern_numpy`, compiled for large problems (the same arrays; ``indptr``
    and ``indices`` in PETSc's integer type).

    Args:
        rows, cols, node_of_lattice, dim, n_nodes: as :func:`csr_pattern_numpy`; the
            compiled kernel needs the pairs in row order (as :class:`NodePairPattern`
            numbers them).
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size.

    Returns:
        ``indptr``, ``indices``, ``base``, ``row_length``, ``diagonal``.

    Raises:
        GimpxError: more nonzeros than PETSc's indices hold, pairs out of row order, or a
            node without its diagonal pair.
    """
    from gimpx._dolfinx import PETSc

    rows = np.ascontiguousarray(rows, dtype=np.int64)
    cols = np.ascontiguousarray(cols, dtype=np.int64)
    _check_index_range(dim * dim * rows.size)
    if not use_compiled(rows.size, compiled):
        out = csr_pattern_numpy(rows, cols, node_of_lattice, dim, n_nodes)
        return (out[0].astype(PETSc.IntType), out[1].astype(PETSc.IntType), *out[2:])
    if rows.size > 1 and np.any(rows[1:] < rows[:-1]):
        raise GimpxError("csr_pattern needs the pairs in row order (as NodePairPattern "
                         "numbers them).")
    indptr = np.empty(n_nodes * dim + 1, dtype=PETSc.IntType)
    indices = np.empty(dim * dim * rows.size, dtype=PETSc.IntType)
    # (every place lies below the number of nonzeros, which PETSc's indices hold)
    base = np.empty(rows.size, dtype=PETSc.IntType)
    row_length = np.empty(rows.size, dtype=PETSc.IntType)
    diagonal = np.full(n_nodes * dim, -1, dtype=np.int64)
    node_of_lattice = np.ascontiguousarray(node_of_lattice, dtype=np.int64)
    # the rows in lattice order (the identity): each row's pairs are already in column order
    identity = bool(node_of_lattice.size == n_nodes
                    and np.array_equal(node_of_lattice, np.arange(n_nodes)))
    _csr_pattern(rows, cols, node_of_lattice, identity, dim, n_nodes, indptr, indices, base,
                 row_length, diagonal)
    if np.any(diagonal < 0):
        raise GimpxError("csr_pattern needs the diagonal pair of every node "
                         "(NodePairPattern(..., diagonal=True)).")
    return indptr, indices, base, row_length, diagonal


def lattice_csr(pairs: NodePairPattern, dim: int, compiled: bool | None = None):
    """:func:`csr_pattern` of a pattern whose matrix rows are the lattice's own (node l's
    block at rows l d .. l d + d - 1, every lattice node a node, ``diagonal=True``): from the
    rows' first pairs and the pairs' deltas, in one pass, without the pairs' rows and columns.
    Row r's pairs, in increasing delta, are then in increasing column already, and its
    entries are the pairs' d^2 values in one contiguous piece (the values of the pairs
    p0:p1 of consecutive rows are the CSR values d^2 p0 : d^2 p1).

    Args:
        pairs: a :class:`NodePairPattern` built with ``diagonal=True``.
        dim: the components per node.
        compiled: True / False to force the compiled kernel / the numpy reference
            (:func:`csr_pattern_numpy` of the pairs' rows and columns); None chooses by size.

    Returns:
        ``indptr``, ``indices``, ``base``, ``row_length``, ``diagonal``, as
        :func:`csr_pattern` with the identity ``node_of_lattice``.

    Raises:
        GimpxError: a pattern without the diagonal of every lattice row, or more nonzeros than
            PETSc's indices hold.
    """
    from gimpx._dolfinx import PETSc

    n_rows = pairs.row_start.size - 1
    if pairs.first != 0:
        raise GimpxError("lattice_csr needs a pattern over the whole lattice "
                         "(NodePairPattern(..., diagonal=True)).")
    _check_index_range(dim * dim * pairs.size)
    if not use_compiled(pairs.size, compiled):
        out = csr_pattern_numpy(pairs.rows, pairs.cols, np.arange(n_rows), dim, n_rows)
        return (out[0].astype(PETSc.IntType), out[1].astype(PETSc.IntType),
                out[2].astype(PETSc.IntType), out[3].astype(PETSc.IntType), out[4])
    indptr = np.empty(n_rows * dim + 1, dtype=PETSc.IntType)
    indices = np.empty(dim * dim * pairs.size, dtype=PETSc.IntType)
    base = np.empty(pairs.size, dtype=PETSc.IntType)
    row_length = np.empty(pairs.size, dtype=PETSc.IntType)
    diagonal = np.full(n_rows * dim, -1, dtype=np.int64)
    _lattice_csr(pairs.row_start, pairs.delta_index, pairs.flat_delta.astype(np.int64), dim,
                 indptr, indices, base, row_length, diagonal)
    if np.any(diagonal < 0):
        raise GimpxError("csr_pattern needs the diagonal pair of every node "
                         "(NodePairPattern(..., diagonal=True)).")
    return indptr, indices, base, row_length, diagonal


@dataclass
class CoupledPlaces:
    """Where the node-pair blocks of the monolithic [u, multiplier] system of one process lie
    in the values of its CSR matrix (:func:`coupled_csr`).

    Lattice node n has d displacement rows (n d + i) and ``kinds`` multiplier rows (n_u +
    n kinds + k, n_u = n_lattice d). Pair p = (m, n) of the stencil pattern has a u-u block
    (d, d) at ``uu_base[p] + i uu_length[p] + j``, a u-l block (d, kinds) at ``ul_base[p] +
    i uu_length[p] + k`` and an l-u block (kinds, d) at ``lu_base[p] + k lu_length[p] + j``;
    pair q = (v, w) of the cell-vertex pattern has an l-l block (kinds, kinds) at
    ``ll_base[q] + k ll_length[q] + k'``. ``u_diagonal`` (n_lattice d,) and ``l_diagonal``
    (n_lattice kinds,) are the diagonal entries; ``field_rows`` is the first entry of the
    multiplier rows and ``ul_entries`` the u-l entries of the displacement rows: together
    every entry that a displacement block does not fill.
    """

    uu_base: npt.NDArray[np.int64]
    uu_length: npt.NDArray[np.int64]
    ul_base: npt.NDArray[np.int64]
    lu_base: npt.NDArray[np.int64]
    lu_length: npt.NDArray[np.int64]
    ll_base: npt.NDArray[np.int64]
    ll_length: npt.NDArray[np.int64]
    u_diagonal: npt.NDArray[np.int64]
    l_diagonal: npt.NDArray[np.int64]
    field_rows: int
    ul_entries: npt.NDArray[np.int64]


def _block_places(base, length, n_rows: int, n_cols: int) -> npt.NDArray[np.int64]:
    """The entries (P, n_rows, n_cols) of blocks at ``base`` with row strides ``length``."""
    return (np.asarray(base, dtype=np.int64)[:, None, None]
            + np.arange(n_rows)[:, None] * np.asarray(length, dtype=np.int64)[:, None, None]
            + np.arange(n_cols))


def coupled_csr(pairs: NodePairPattern, cell_pairs: NodePairPattern, dim: int, kinds: int,
                coupled: tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]] | None = None):
    """The CSR matrix of a displacement field (d per lattice node) and a multiplier field
    (``kinds`` per lattice vertex) on one process, rows and columns in lattice order.

    A displacement row of node m holds the displacements of every node that m shares a
    stencil with (``pairs``) and the multipliers of those that are the cell vertices of a point
    whose stencil holds m (``coupled``); a multiplier row of vertex v the displacements of the
    nodes in the stencils of the points of its cells and the multipliers of the vertices that
    share a cell with v (``cell_pairs``). The displacements of a row come first (in
    increasing node), then its multipliers: every row is in increasing column. The cell
    vertices of a point must be stencil nodes of its group, so that the pairs hold every
    coupled block (the caller marks them active). From the rows' first pairs and the pairs'
    deltas, in numpy (O(nnz)).

    Args:
        pairs: the stencil pairs, built with ``diagonal=True``.
        cell_pairs: the cell-vertex pairs (:class:`NodePairPattern` of the cells with points,
            widths 2), built with ``diagonal=True``.
        dim: the displacement components per node.
        kinds: the multiplier dofs per vertex (2^d for the BFS element).
        coupled: the stencil pairs (node, vertex) with a u-l block and those (vertex, node)
            with an l-u block (each an array of pair indices, repeats allowed: the ``ul`` and
            ``lu`` of :func:`coupled_pairs`, -1 ignored); None: every stencil pair has both.

    Returns:
        ``indptr`` and ``indices`` (PETSc's integer type) and the :class:`CoupledPlaces`
        (``ul_base`` and ``lu_base`` -1 on pairs without that block).

    Raises:
        GimpxError: patterns not over the whole lattice (or without every diagonal), or more
            nonzeros than PETSc's indices hold.
    """
    from gimpx._dolfinx import PETSc

    n = pairs.row_start.size - 1
    if pairs.first != 0 or cell_pairs.first != 0 or cell_pairs.row_start.size - 1 != n:
        raise GimpxError("coupled_csr needs both patterns over the whole lattice "
                         "(NodePairPattern(..., diagonal=True)).")
    count_a, count_b = np.diff(pairs.row_start), np.diff(cell_pairs.row_start)
    ra, ca = pairs.rows, pairs.cols
    has = []
    for which in ((None, None) if coupled is None else coupled):
        mask = np.ones(ra.size, dtype=bool)
        if which is not None:
            which = np.asarray(which, dtype=np.int64).ravel()
            mask[:] = False
            mask[which[which >= 0]] = True
        has.append(mask)
    has_ul, has_lu = has

    def rank_in_row(mask):
        """Each pair's place among the pairs of its row with ``mask``, and their count."""
        before = np.r_[0, np.cumsum(mask)]
        return before[:-1] - before[pairs.row_start[ra]], np.diff(before[pairs.row_start])

    t_ul, count_ul = rank_in_row(has_ul)
    t_lu, count_lu = rank_in_row(has_lu)
    u_length = count_a * dim + count_ul * kinds
    l_length = count_lu * dim + count_b * kinds
    lengths = np.concatenate([np.repeat(u_length, dim), np.repeat(l_length, kinds)])
    _check_index_range(int(lengths.sum()))
    indptr = np.r_[0, np.cumsum(lengths)].astype(np.int64)
    nnz, n_u = int(indptr[-1]), n * dim
    start_u, start_l = indptr[np.arange(n) * dim], indptr[n_u + np.arange(n) * kinds]
    ta = np.arange(ra.size) - pairs.row_start[ra]
    rb, cb = cell_pairs.rows, cell_pairs.cols
    tb = np.arange(rb.size) - cell_pairs.row_start[rb]
    uu_base, uu_length = start_u[ra] + ta * dim, u_length[ra]
    ul_base = np.where(has_ul, start_u[ra] + count_a[ra] * dim + t_ul * kinds, -1)
    lu_base = np.where(has_lu, start_l[ra] + t_lu * dim, -1)
    lu_length = l_length[ra]
    ll_base, ll_length = start_l[rb] + count_lu[rb] * dim + tb * kinds, l_length[rb]
    indices = np.full(nnz, -1, dtype=np.int64)
    comp, kind = np.arange(dim), np.arange(kinds)
    u_cols = (ca[:, None] * dim + comp)[:, None, :]
    indices[_block_places(uu_base, uu_length, dim, dim)] = u_cols
    ul = _block_places(ul_base[has_ul], uu_length[has_ul], dim, kinds)
    indices[ul] = (n_u + ca[has_ul, None] * kinds + kind)[:, None, :]
    indices[_block_places(lu_base[has_lu], lu_length[has_lu], kinds, dim)] = u_cols[has_lu]
    indices[_block_places(ll_base, ll_length, kinds, kinds)] = (
        n_u + cb[:, None] * kinds + kind)[:, None, :]
    own_a, own_b = np.flatnonzero(ra == ca), np.flatnonzero(rb == cb)
    if own_a.size != n or own_b.size != n or np.any(indices < 0):
        raise GimpxError("coupled_csr needs the diagonal pair of every lattice node in both "
                         "patterns (NodePairPattern(..., diagonal=True)).")
    u_diagonal = np.empty(n_u, dtype=np.int64)
    u_diagonal[(ra[own_a, None] * dim + comp).ravel()] = (
        uu_base[own_a, None] + comp * (uu_length[own_a, None] + 1)).ravel()
    l_diagonal = np.empty(n * kinds, dtype=np.int64)
    l_diagonal[(rb[own_b, None] * kinds + kind).ravel()] = (
        ll_base[own_b, None] + kind * (ll_length[own_b, None] + 1)).ravel()
    places = CoupledPlaces(uu_base, uu_length, ul_base, lu_base, lu_length, ll_base,
                           ll_length, u_diagonal, l_diagonal, int(indptr[n_u]), ul.ravel())
    return indptr.astype(PETSc.IntType), indices.astype(PETSc.IntType), places


def coupled_pairs(position, cell_position, stencil_group, cell_group, vertex_slot,
                  cell_slot):
    """The pairs of each coupled group's blocks (:func:`scatter_coupled`).

    Args:
        position: the stencil pattern's ``position`` (G_s, nn, nn).
        cell_position: the cell-vertex pattern's ``position`` (G_c, nv, nv).
        stencil_group, cell_group: each coupled group's stencil group and cell group (G,).
        vertex_slot: the stencil node of each of its cell's vertices (G, nv).
        cell_slot: the node of the cell pattern's stencil of each cell vertex (nv,).

    Returns:
        ``ul`` (G, nn, nv): the pair (stencil node a, vertex j); ``lu`` (G, nv, nn): the pair
        (vertex j, node a); ``ll`` (G, nv, nv): the cell pair (vertex j, vertex j'); -1 where
        the pattern holds none.
    """
    position = np.asarray(position)
    group = np.asarray(stencil_group, dtype=np.int64)[:, None, None]
    nodes = np.arange(position.shape[1])
    slot = np.asarray(vertex_slot, dtype=np.int64)
    # (indexed straight from the pattern: no (G, nn, nn) copy of its positions)
    ul = position[group, nodes[None, :, None], slot[:, None, :]].astype(np.int64)
    lu = position[group, slot[:, :, None], nodes[None, None, :]].astype(np.int64)
    cells = np.asarray(cell_group, dtype=np.int64)[:, None, None]
    slots = np.asarray(cell_slot, dtype=np.int64)
    ll = np.asarray(cell_position)[cells, slots[None, :, None], slots[None, None, :]].astype(
        np.int64)
    return ul, lu, ll


def scatter_coupled_numpy(values, places: CoupledPlaces, pairs, blocks, groups, dim: int,
                          kinds: int) -> int:
    """Add coupled group blocks into the CSR values (numpy reference of
    :func:`scatter_coupled`).

    Args:
        values: the CSR values (nnz,), added to.
        places: the matrix's :class:`CoupledPlaces`.
        pairs: (ul, lu, ll) of :func:`coupled_pairs`.
        blocks: K_ul (M, nn d, nv kinds), K_lu (M, nv kinds, nn d), K_ll (M, nv kinds,
            nv kinds) of the groups ``groups`` (M,).
        groups: the coupled group of each block.
        dim, kinds: the displacement components and multiplier dofs per node.

    Returns:
        The number of nonzero entries on pairs the pattern does not hold (left out).
    """
    ul, lu, ll = (np.asarray(p)[groups] for p in pairs)
    k_ul, k_lu, k_ll = blocks
    m, nn, nv = ul.shape
    outside = 0
    for pair, base, length, rows, cols, block in (
            (ul, places.ul_base, places.uu_length, dim, kinds,
             k_ul.reshape(m, nn, dim, nv, kinds)),
            (lu, places.lu_base, places.lu_length, kinds, dim,
             k_lu.reshape(m, nv, kinds, nn, dim)),
            (ll, places.ll_base, places.ll_length, kinds, kinds,
             k_ll.reshape(m, nv, kinds, nv, kinds))):
        r = np.arange(rows)[None, None, :, None, None]
        c = np.arange(cols)[None, None, None, None, :]
        p = pair[:, :, None, :, None]
        where = np.where(p >= 0, base[np.maximum(p, 0)] + r * length[np.maximum(p, 0)] + c,
                         -1)
        where = np.broadcast_to(where, block.shape)
        here = where >= 0
        outside += int(np.count_nonzero(block[~here]))
        np.add.at(values, where[here], block[here])
    return outside


def scatter_coupled(values, places: CoupledPlaces, pairs, blocks, groups, dim: int,
                    kinds: int, compiled: bool | None = None) -> None:
    """Add the coupled blocks of the groups ``groups`` into the CSR values: K_ul at the u-l
    blocks of the pairs (stencil node, cell vertex), K_lu at the l-u blocks, K_ll at the l-l
    blocks of the cell pairs (:class:`CoupledPlaces`), in one pass.

    Args:
        values, places, pairs, blocks, groups, dim, kinds: as :func:`scatter_coupled_numpy`.
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size.

    Raises:
        GimpxError: a nonzero entry on a pair the pattern does not hold.
    """
    groups = np.ascontiguousarray(groups, dtype=np.int64)
    if not use_compiled(groups.size * 4, compiled):
        outside = scatter_coupled_numpy(values, places, pairs, blocks, groups, dim, kinds)
    else:
        outside = _scatter_coupled(
            values, places.ul_base, places.uu_length, places.lu_base, places.lu_length,
            places.ll_base, places.ll_length, pairs[0], pairs[1], pairs[2],
            *(np.ascontiguousarray(b, dtype=float) for b in blocks), groups, dim, kinds)
    if outside:
        raise GimpxError(
            f"{outside} coupled entries lie on node pairs outside the matrix pattern, which "
            "holds the stencil nodes of each group and its cells' vertices: assemble with "
            "the assembler of the stencil and the Hermite values these blocks come from.")


def pairs_to_csr_numpy(values, base, row_length, out,
                       add: bool = False) -> npt.NDArray[np.float64]:
    """Pair blocks written (or added) into the CSR values (numpy reference).

    Args:
        values: the pair blocks (P, d, d).
        base, row_length: the pairs' places (P,) (:func:`csr_pattern`).
        out: the CSR values (P d^2,), overwritten at every pair's entries.
        add: add the blocks to ``out`` instead.

    Returns:
        ``out``, with out[base[p] + i row_length[p] + j] = values[p, i, j] (+= with ``add``).
    """
    d = values.shape[1]
    comp = np.arange(d)
    where = (base[:, None, None] + comp[:, None] * row_length[:, None, None] + comp).ravel()
    if add:  # (every entry once: no repeated indices)
        out[where] += values.ravel()
    else:
        out[where] = values.ravel()
    return out


def pairs_to_csr(values, base, row_length, out, compiled: bool | None = None,
                 add: bool = False) -> npt.NDArray[np.float64]:
    """:func:`pairs_to_csr_numpy`, compiled for large problems.

    Args:
        values, base, row_length, out, add: as :func:`pairs_to_csr_numpy`.
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size.

    Returns:
        ``out``.
    """
    if not use_compiled(values.shape[0], compiled):
        return pairs_to_csr_numpy(values, base, row_length, out, add)
    _pairs_to_csr(np.ascontiguousarray(values, dtype=float), base, row_length, out, add)
    return out


if numba is not None:

    @numba.njit(cache=True)
    def _scatter_coupled(values, ul_base, uu_length, lu_base, lu_length, ll_base, ll_length,
                         ul, lu, ll, k_ul, k_lu, k_ll, groups, dim, kinds
                         ):  # pragma: no cover - compiled
        """:func:`scatter_coupled_numpy` in one pass, each block row's entries written one
        after the other; returns the nonzero entries left out. (The three blocks' loops are
        written out: one helper on block slices took 2.5x the time, 5.1 against 2.0 ns per
        entry on 2293 uGIMP groups.)"""
        nn, nv = ul.shape[1], ul.shape[2]
        outside = 0
        for r in range(groups.size):
            g = groups[r]
            for a in range(nn):
                for j in range(nv):
                    p = ul[g, a, j]
                    if p < 0:
                        for i in range(dim):
                            for k in range(kinds):
                                outside += k_ul[r, a * dim + i, j * kinds + k] != 0.0
                        continue
                    base, length = ul_base[p], uu_length[p]
                    for i in range(dim):
                        at = base + i * length
                        row = a * dim + i
                        for k in range(kinds):
                            values[at + k] += k_ul[r, row, j * kinds + k]
            for j in range(nv):
                for a in range(nn):
                    p = lu[g, j, a]
                    if p < 0:
                        for k in range(kinds):
                            for i in range(dim):
                                outside += k_lu[r, j * kinds + k, a * dim + i] != 0.0
                        continue
                    base, length = lu_base[p], lu_length[p]
                    for k in range(kinds):
                        at = base + k * length
                        row = j * kinds + k
                        for i in range(dim):
                            values[at + i] += k_lu[r, row, a * dim + i]
                for jj in range(nv):
                    q = ll[g, j, jj]
                    if q < 0:
                        for k in range(kinds):
                            for kk in range(kinds):
                                outside += k_ll[r, j * kinds + k, jj * kinds + kk] != 0.0
                        continue
                    base, length = ll_base[q], ll_length[q]
                    for k in range(kinds):
                        at = base + k * length
                        row = j * kinds + k
                        for kk in range(kinds):
                            values[at + kk] += k_ll[r, row, jj * kinds + kk]
        return outside

    @numba.njit(cache=True)
    def _group_order(key, n_keys, order, starts):  # pragma: no cover - compiled
        """Counting sort of the points by key into ``order``; the group starts into
        ``starts``; returns the number of groups (:func:`group_order`)."""
        count = np.zeros(n_keys + 1, dtype=np.int64)
        for p in range(key.size):
            count[key[p] + 1] += 1
        n_groups = 0
        starts[0] = 0
        for k in range(n_keys):
            if count[k + 1] > 0:
                n_groups += 1
                starts[n_groups] = starts[n_groups - 1] + count[k + 1]
            count[k + 1] += count[k]  # (count[k]: the first place of key k)
        for p in range(key.size):
            k = key[p]
            order[count[k]] = p
            count[k] += 1
        return n_groups

    @numba.njit(cache=True)
    def _mark_pairs(row_key, pair_delta, zero, active, number, position, row_start,
                    delta):  # pragma: no cover - compiled
        """number[r, t]: the pair of mark (r, t) (-1: none); position[g, a, b]; the first
        pair of each row and each pair's delta, numbered in the same pass; returns the
        number of pairs (:func:`mark_pairs_numpy`)."""
        n_rows, n_delta = number.shape
        g_count, nn = row_key.shape
        number[:] = -1
        for g in range(g_count):
            mask = active[g]  # (-1: every node, also for more than 63)
            for a in range(nn):
                if mask != -1 and (mask >> a) & 1 == 0:
                    continue
                r = row_key[g, a]
                for b in range(nn):
                    if mask == -1 or (mask >> b) & 1 == 1:
                        number[r, pair_delta[a, b]] = 0
        if zero >= 0:
            for r in range(n_rows):
                number[r, zero] = 0
        size = 0
        for r in range(n_rows):
            row_start[r] = size
            for t in range(n_delta):
                if number[r, t] == 0:
                    number[r, t] = size
                    delta[size] = t
                    size += 1
        row_start[n_rows] = size
        for g in range(g_count):
            mask = active[g]
            for a in range(nn):
                r = row_key[g, a]
                for b in range(nn):
                    if mask == -1 or ((mask >> a) & 1 == 1 and (mask >> b) & 1 == 1):
                        position[g, a, b] = number[r, pair_delta[a, b]]
                    else:
                        position[g, a, b] = -1
        return size

    @numba.njit(cache=True)
    def _csr_pattern(rows, cols, node_of_lattice, identity, d, n_nodes, indptr, indices,
                     base, row_length, diagonal):  # pragma: no cover - compiled
        """:func:`csr_pattern_numpy` for pairs in row order (each lattice row's pairs
        contiguous): row lengths, then per row its column nodes sorted (insertion, a few
        dozen; with ``identity`` the nodes are the lattice's and a row's pairs, in increasing
        delta, are in column order already) and its entries written in one contiguous
        piece."""
        n_pairs = rows.size
        count = np.zeros(n_nodes, dtype=np.int64)
        for p in range(n_pairs):
            count[rows[p] if identity else node_of_lattice[rows[p]]] += 1
        node_ptr = np.zeros(n_nodes + 1, dtype=np.int64)
        for n in range(n_nodes):
            node_ptr[n + 1] = node_ptr[n] + count[n]
            for i in range(d):
                indptr[n * d + i] = d * d * node_ptr[n] + i * d * count[n]
        indptr[n_nodes * d] = d * d * node_ptr[n_nodes]
        column = np.empty(64, dtype=np.int64)
        pair = np.empty(64, dtype=np.int64)
        lo = 0
        while lo < n_pairs:
            hi = lo + 1
            while hi < n_pairs and rows[hi] == rows[lo]:
                hi += 1
            m = hi - lo
            if m > column.size:
                column = np.empty(2 * m, dtype=np.int64)
                pair = np.empty(2 * m, dtype=np.int64)
            if identity:
                for q in range(m):
                    column[q] = cols[lo + q]
                    pair[q] = lo + q
            else:
                for q in range(m):  # insertion by column node
                    c = node_of_lattice[cols[lo + q]]
                    k = q
                    while k > 0 and column[k - 1] > c:
                        column[k] = column[k - 1]
                        pair[k] = pair[k - 1]
                        k -= 1
                    column[k] = c
                    pair[k] = lo + q
            n = rows[lo] if identity else node_of_lattice[rows[lo]]
            start = d * d * node_ptr[n]
            for k in range(m):
                b = start + d * k
                base[pair[k]] = b
                row_length[pair[k]] = d * m
                for i in range(d):
                    for j in range(d):
                        indices[b + i * d * m + j] = column[k] * d + j
                if column[k] == n:
                    for i in range(d):
                        diagonal[n * d + i] = b + i * (d * m + 1)
            lo = hi

    @numba.njit(cache=True)
    def _lattice_csr(row_start, delta_index, flat_delta, d, indptr, indices, base,
                     row_length, diagonal):  # pragma: no cover - compiled
        """:func:`lattice_csr`: per lattice row r its pairs row_start[r]:row_start[r + 1], in
        column order; the d rows of its block written one after the other."""
        n_rows = row_start.size - 1
        for r in range(n_rows):
            lo, hi = row_start[r], row_start[r + 1]
            m = hi - lo
            start = d * d * lo
            for i in range(d):
                indptr[r * d + i] = start + i * d * m
                row = start + i * d * m
                for k in range(m):
                    c = (r + flat_delta[delta_index[lo + k]]) * d
                    for j in range(d):
                        indices[row + d * k + j] = c + j
            for k in range(m):
                p = lo + k
                base[p] = start + d * k
                row_length[p] = d * m
                if flat_delta[delta_index[p]] == 0:
                    for i in range(d):
                        diagonal[r * d + i] = start + d * k + i * (d * m + 1)
        indptr[n_rows * d] = d * d * row_start[n_rows]

    @numba.njit(cache=True)
    def _pairs_to_csr(values, base, row_length, out, add):  # pragma: no cover - compiled
        d = values.shape[1]
        for p in range(values.shape[0]):
            b, m = base[p], row_length[p]
            for i in range(d):
                for j in range(d):
                    if add:
                        out[b + i * m + j] += values[p, i, j]
                    else:
                        out[b + i * m + j] = values[p, i, j]
