"""Assembly of particle contributions into PETSc objects on DOLFINx's index map (eqs 13-14).

The COO pattern of a load step (every particle's stencil dofs, the constant blocks of
stabilising terms, the coupled blocks of a second field, and the diagonal of every owned dof)
is given to PETSc once (``setPreallocationCOO``); each Newton iteration only inserts values
(``setValuesCOO``), which PETSc sums, including rows owned by other ranks.

On one process the matrix is instead PETSc's AIJ on gimpx's own CSR arrays
(``createAIJWithArrays``: the exact row lengths and column indices of the node pairs,
:func:`gimpx.assembly.pattern.lattice_csr`, no sorting of COO entries); each Newton iteration
writes the pair blocks into its values in place. With the gradient model's multiplier field it
is the CSR of the coupled node-pair blocks (:func:`gimpx.assembly.pattern.coupled_csr`);
constant blocks on stencil pairs are added into it. Its rows follow the background lattice
(``global_dofs``, ``l_global``: the matrix row of each local dof), not DOLFINx's node order, so
that the pairs of neighbouring stencil groups lie next to each other in its values;
:meth:`StencilAssembler.pack` and :meth:`StencilAssembler.unpack` translate, and
:meth:`StencilAssembler.local_dense` shows a small matrix in local dof order. A term that
reserves dof pairs beyond the stencils, or constant blocks on other node pairs, keep the COO
assembly.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI, PETSc, dolfinx
from gimpx.assembly.kernels import dof_vector, force_vector
from gimpx.assembly.pattern import (
    NodePairPattern,
    PairBlocks,
    combined_numbering,
    coupled_csr,
    coupled_pairs,
    group_masks,
    group_order,
    lattice_csr,
    pairs_to_csr,
    scatter_coupled,
)
from gimpx.errors import GimpxError
from gimpx.grid import BackgroundGrid
from gimpx.stencil import Stencil


class StencilAssembler:
    """The PETSc matrix and vectors of one load step, with the GIMP stencil pattern.

    The unknowns are the grid displacement (DOLFINx's vector P1 index map) and, with gradient
    plasticity, the Hermite multiplier field (its own DOLFINx index map); both share one
    monolithic PETSc layout (:func:`gimpx.assembly.pattern.combined_numbering`). Without a
    multiplier field nothing of it is built. With one, the coupled blocks are summed per group
    of points that share their stencil and their Hermite cell (:meth:`coupled_groups`,
    :func:`gimpx.gradient.kernels.grouped_coupled`). On one process the CSR matrix holds every
    group's blocks (module docstring); the COO pattern holds the groups of ``coupled_points``
    (the points the terms couple) and of the cells around them, and is rebuilt, with the new
    groups and their neighbours added, only when a coupled point falls outside it.

    Args:
        grid: the background grid.
        stencil: the step's stencils.
        hermite: the multiplier's :class:`gimpx.basis.hermite.HermiteSpace`, or None.
        hermite_dofs: the Hermite dofs of each point's cell (N, 4^d), with ``hermite``.
        extra: constant blocks, (node blocks (M, m), matrices (M, m d, m d)) or a list.
        coupled_points: the points whose coupled blocks the COO pattern starts with.
        wide: dof pairs (rows, cols) a term's tangent fills beyond the stencil pairs.
        csr: False to use PETSc's COO assembly also where the CSR matrix serves (a
            reference for tests).
    """

    def __init__(self, grid: BackgroundGrid, stencil: Stencil, hermite=None,
                 hermite_dofs: npt.NDArray[np.int64] | None = None,
                 extra: tuple[npt.NDArray, npt.NDArray] | list | None = None,
                 coupled_points: npt.NDArray[np.int64] | None = None,
                 wide: tuple[npt.NDArray, npt.NDArray] | None = None,
                 csr: bool = True) -> None:
        imap = grid.space.dofmap.index_map
        d = grid.dim
        self.dim = d
        self.comm = grid.comm
        self.index_map = imap
        self.space = grid.space
        self.n_owned_nodes = imap.size_local
        self.n_nodes = imap.size_local + imap.num_ghosts
        n, nn = stencil.nodes.shape
        self.nodes = stencil.nodes
        self._local_dofs: npt.NDArray[np.int64] | None = None
        # particles whose stencils start at the same node share their dofs: one block each
        key = stencil.first
        # (a rank that holds no particles, under MPI: no groups)
        self.order, self.group_starts = group_order(key, int(np.prod(grid.nodes_per_axis)))
        sets = [] if extra is None else [extra] if isinstance(extra, tuple) else list(extra)
        self.hermite = hermite
        complete = bool(self.n_nodes == grid.node_of_lattice.size
                        and np.all(grid.node_of_lattice >= 0))
        #: the matrix is the CSR of the node pairs (one process, every node a lattice node,
        #: no dof pairs reserved beyond the stencils, constant blocks on stencil pairs; with a
        #: multiplier field its blocks too: :func:`gimpx.assembly.pattern.coupled_csr`);
        #: otherwise PETSc's COO assembly
        self.csr = bool(csr and self.comm.size == 1 and wide is None and complete)
        active = stencil.active
        if self.csr and hermite is not None:
            self.csr = bool(np.all(hermite.dofs_of_lattice >= 0))
            if self.csr:  # the cells' vertices join the weighed nodes: their pairs couple
                active, self.csr = self._with_cell_vertices(grid, stencil, hermite,
                                                            hermite_dofs)
        #: dof pairs (rows, cols) of local dofs whose values come with every matrix (a
        #: term's tangent beyond the stencil pairs, :meth:`gimpx.terms.Term.tangent_pattern`)
        self.wide = None if wide is None else (np.asarray(wide[0], dtype=np.int64),
                                               np.asarray(wide[1], dtype=np.int64))
        #: the stencil nodes each group weighs (bits): only their pairs enter the pattern
        self.group_active = group_masks(active, self.order, self.group_starts)
        self.pairs = NodePairPattern(grid, key[self.order[self.group_starts[:-1]]],
                                     stencil.widths, diagonal=self.csr,
                                     active=self.group_active)
        self.node_of_lattice = grid.node_of_lattice
        self._grid = grid
        self._extra_pairs = []  # (CSR) each constant block set's pairs (M, m, m)
        if self.csr and any(nodes.size for nodes, _ in sets):
            self._extra_pairs = self._pairs_of_blocks([n for n, _ in sets if n.size])
            self.csr = self._extra_pairs is not None
            self._extra_pairs = self._extra_pairs or []
        # constant blocks of stabilising effects: (node blocks (M, m), matrices (M, md, md))
        # constant blocks (of stabilising or elastic-support terms): a list of (node blocks
        # (M, m), matrices (M, m d, m d)), each set with its own m
        self.extra_sets: list[tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]] = []
        for nodes, values in sets:
            if nodes.size:
                m = nodes.shape[1]
                dofs = (nodes[:, :, None] * d + np.arange(d)).reshape(-1, m * d)
                self.extra_sets.append((dofs, np.ascontiguousarray(values)))
        self.any_extra = bool(self.extra_sets)
        if self.comm.size > 1:
            self.any_extra = self.comm.allreduce(self.any_extra, op=MPI.LOR)
        maps, sizes = [imap], [d]
        if hermite is not None:
            self.l_map = hermite.index_map
            self.n_l_owned = self.l_map.size_local
            self.n_l = self.l_map.size_local + self.l_map.num_ghosts
            self.hermite_dofs = hermite_dofs
            maps.append(self.l_map)
            sizes.append(1)
            self.l_vector = dolfinx.la.vector(self.l_map, 1)
        numbering, self.n_local_rows, self.n_global_rows = combined_numbering(
            grid.comm, maps, sizes)
        self.global_dofs = numbering[0].astype(PETSc.IntType)
        #: the CSR matrix numbers its rows in lattice order (node block l of lattice node l):
        #: the pairs of neighbouring groups, which the kernels add one after the other, then
        #: lie next to each other in its values (DOLFINx's own node order, chosen for a small
        #: bandwidth, puts them a few hundred rows apart; docs/design.md)
        self.lattice_rows = bool(self.csr and complete)
        if self.lattice_rows:
            lattice_of_node = np.empty(self.n_nodes, dtype=np.int64)
            lattice_of_node[grid.node_of_lattice] = np.arange(self.n_nodes)
            self.global_dofs = (lattice_of_node[:, None] * d + np.arange(d)).ravel().astype(
                PETSc.IntType)
        self.l_global = numbering[1].astype(PETSc.IntType) if hermite is not None else None
        if hermite is not None and self.lattice_rows:
            # the multiplier rows in lattice order too (vertex v's dofs at n_u + v kinds + k)
            lattice = hermite.dofs_of_lattice
            self.l_global = np.empty(self.n_l, dtype=PETSc.IntType)
            self.l_global[lattice] = (self.n_nodes * d + np.arange(lattice.size)).reshape(
                lattice.shape)
        self.vector = dolfinx.la.vector(imap, d)
        self._rhs = PETSc.Vec().createMPI((self.n_local_rows, self.n_global_rows),
                                          comm=grid.comm)
        self.matrix = None
        self.coupled_pattern = np.zeros(0, dtype=np.int64)
        if hermite is not None:
            self._coupled_groups(stencil.first)
            if coupled_points is not None and coupled_points.size and not self.csr:
                self.coupled_pattern = self._reserve(self.coupled_group_of[coupled_points])
        self._create_matrix(self.coupled_pattern)

    @property
    def local_dofs(self) -> npt.NDArray[np.int64]:
        """The stencil dofs of each point, node n's component i at n d + i (N, nn d); formed
        on first use (the internal force and the matrix work on the nodes alone)."""
        if self._local_dofs is None:
            n, nn = self.nodes.shape
            d = self.dim
            self._local_dofs = (self.nodes[:, :, None] * d + np.arange(d)).reshape(n, nn * d)
        return self._local_dofs

    def _with_cell_vertices(self, grid: BackgroundGrid, stencil: Stencil, hermite,
                            hermite_dofs) -> tuple[npt.NDArray[np.int64], bool]:
        """The points' weighed stencil nodes (bits) with the vertices of their Hermite cells
        added, and whether every such vertex is a node of the point's stencil (as it is for
        GIMP stencils, which weigh the vertices of the cell holding the point); keeps each
        point's stencil node of every cell vertex (N, 2^d) for the coupled blocks."""
        d = grid.dim
        nodes_per_axis = np.asarray(grid.nodes_per_axis, dtype=np.int64)
        lattice = hermite.dofs_of_lattice
        vertex_of_dof = np.empty(lattice.size, dtype=np.int64)
        vertex_of_dof[lattice] = np.arange(lattice.shape[0])[:, None]
        lower = vertex_of_dof[np.asarray(hermite_dofs)[:, 0]]  # each point's cell's corner
        self._cell_corner = lower  # (the coupled groups' cells, _create_coupled_csr_matrix)
        cell = np.stack(np.unravel_index(lower, tuple(nodes_per_axis), order="F"), axis=-1)
        start = np.stack(np.unravel_index(stencil.first, tuple(nodes_per_axis), order="F"),
                         axis=-1)
        from gimpx.basis.hermite import cell_vertex_offsets

        widths = np.asarray(stencil.widths, dtype=np.int64)
        offset = (cell - start)[:, None, :] + cell_vertex_offsets(d)[None]  # (N, 2^d, d)
        inside = bool(np.all((offset >= 0) & (offset < widths)))
        stride = np.cumprod(np.r_[1, widths[:-1]])
        self._vertex_slot = offset @ stride  # (N, 2^d)
        nn = int(np.prod(widths))
        if not inside or nn > 63:
            return stencil.active, inside
        bits = np.bitwise_or.reduce(np.left_shift(1, self._vertex_slot), axis=1)
        active = np.asarray(stencil.active, dtype=np.int64)
        return np.where(active == -1, -1, active | bits), inside

    def _pairs_of_blocks(self, node_sets) -> list[npt.NDArray[np.int64]] | None:
        """The stencil pairs of each node block (a list of (M, m, m)), or None when a pair of
        some block is not one of them (the matrix then falls back to COO)."""
        n_lattice = self.node_of_lattice.size
        lattice_of_node = np.empty(n_lattice, dtype=np.int64)
        lattice_of_node[self.node_of_lattice] = np.arange(n_lattice)
        keys = self.pairs.rows * n_lattice + self.pairs.cols  # increasing (row by row)
        if keys.size == 0:
            return None
        out = []
        for nodes in node_sets:
            lat = lattice_of_node[nodes]
            want = (lat[:, :, None] * n_lattice + lat[:, None, :]).ravel()
            where = np.minimum(np.searchsorted(keys, want), keys.size - 1)
            if not np.array_equal(keys[where], want):
                return None
            out.append(where.reshape(lat.shape[0], lat.shape[1], lat.shape[1]))
        return out

    # -- coupled blocks (gradient plasticity) ---------------------------------------------------
    def _coupled_groups(self, start: npt.NDArray[np.int64]) -> None:
        """Group the points that share their displacement stencil (its start node) and their
        Hermite cell: their coupled blocks have the same rows and columns."""
        cell = self.hermite_dofs[:, 0] + 1  # the value dof of the cell's lower vertex (+1: >= 0)
        key = start.astype(np.int64) * (int(cell.max(initial=0)) + 1) + cell
        _, first, self.coupled_group_of = np.unique(key, return_index=True, return_inverse=True)
        self.coupled_group_of = self.coupled_group_of.ravel()
        self._coupled_first = first
        self.coupled_u = self.global_dofs[self.local_dofs[first]]  # (G, ne) global rows
        self.coupled_l_local = self.hermite_dofs[first]  # (G, nh) local multiplier dofs
        self.coupled_l = self.l_global[self.coupled_l_local]  # (G, nh) global rows
        self.coupled_slot = np.full(first.size, -1, dtype=np.int64)

    def _reserve(self, groups: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        """The groups to preallocate when ``groups`` hold plastic points: these, the groups
        sharing a multiplier dof with them (the cells around, where the zone grows next) and
        those already in the pattern, so the pattern is rebuilt rarely within a step."""
        marked = np.zeros(self.n_l, dtype=bool)
        marked[self.coupled_l_local[groups].ravel()] = True
        near = np.flatnonzero(np.any(marked[self.coupled_l_local], axis=1))
        return np.union1d(self.coupled_pattern, near)

    def coupled_groups(self, points: npt.NDArray[np.int64]
                       ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64],
                                  npt.NDArray[np.int64]]:
        """The points of a coupled block sum grouped by their shared dofs
        (:func:`gimpx.gradient.kernels.grouped_coupled`).

        Args:
            points: the points whose coupled blocks are summed (M,).

        Returns:
            The groups (G,), the points in group order (M,) and the group starts (G + 1,).
        """
        g = self.coupled_group_of[points]
        sort = np.argsort(g, kind="stable")
        order, g = points[sort], g[sort]
        first = np.r_[0, np.flatnonzero(np.diff(g)) + 1] if g.size else np.zeros(0, np.int64)
        starts = np.r_[first, g.size].astype(np.int64)
        return g[first], order.astype(np.int64), starts

    # -- matrix -------------------------------------------------------------------------------
    def _create_matrix(self, coupled: npt.NDArray[np.int64]) -> None:
        """COO pattern: every particle's displacement block, the coupled blocks of the groups
        ``coupled`` (:meth:`_coupled_groups`), and the diagonal of every owned row (or the CSR
        matrix of the pairs, :meth:`_create_csr_matrix`)."""
        if self.csr:
            self._create_csr_matrix()
            return
        d = self.dim
        comp = np.arange(d)
        row_nodes = self.node_of_lattice[self.pairs.rows]
        col_nodes = self.node_of_lattice[self.pairs.cols]
        rows = [np.broadcast_to(self.global_dofs[(row_nodes[:, None] * d + comp)][:, :, None],
                                (row_nodes.size, d, d)).ravel()]
        cols = [np.broadcast_to(self.global_dofs[(col_nodes[:, None] * d + comp)][:, None, :],
                                (col_nodes.size, d, d)).ravel()]
        ne = self.nodes.shape[1] * d
        for dofs, _ in self.extra_sets:
            ge = self.global_dofs[dofs]
            m = ge.shape[1]
            rows.append(np.repeat(ge, m, axis=1).ravel())
            cols.append(np.tile(ge, (1, m)).ravel())
        if self.wide is not None:
            rows.append(self.global_dofs[self.wide[0]])
            cols.append(self.global_dofs[self.wide[1]])
        if self.hermite is not None and coupled.size:
            gu, gl = self.coupled_u[coupled], self.coupled_l[coupled]
            nh = gl.shape[1]
            rows += [np.repeat(gu, nh, axis=1).ravel(), np.repeat(gl, ne, axis=1).ravel(),
                     np.repeat(gl, nh, axis=1).ravel()]
            cols += [np.tile(gl, (1, ne)).ravel(), np.tile(gu, (1, nh)).ravel(),
                     np.tile(gl, (1, nh)).ravel()]
        diag = [self.global_dofs[: self.n_owned_nodes * self.dim]]
        if self.hermite is not None:
            diag.append(self.l_global[: self.n_l_owned])
        diag = np.concatenate(diag)
        rows = np.concatenate(rows + [diag])
        cols = np.concatenate(cols + [diag])
        if self.matrix is not None:
            self.matrix.destroy()
        sizes = (self.n_local_rows, self.n_global_rows)
        self.matrix = PETSc.Mat().create(self.comm)
        self.matrix.setSizes((sizes, sizes), bsize=self.dim if self.hermite is None else 1)
        self.matrix.setType(PETSc.Mat.Type.AIJ)
        self.matrix.setPreallocationCOO(rows, cols)
        self._values = np.empty(rows.size)
        if self.hermite is not None:
            self.coupled_pattern = coupled
            self.coupled_slot[:] = -1
            self.coupled_slot[coupled] = np.arange(coupled.size)
            ne, nh = self.coupled_u.shape[1], self.coupled_l.shape[1]
            self._coupled_size = coupled.size * (2 * ne * nh + nh * nh)

    def _create_csr_matrix(self) -> None:
        """The AIJ matrix on the CSR arrays of the node pairs (their diagonals included):
        exact row lengths and column indices, values in ``self._csr_values`` (PETSc uses the
        arrays themselves, :func:`gimpx.assembly.pattern.lattice_csr`); with a multiplier
        field, of the coupled node-pair blocks (:func:`gimpx.assembly.pattern.coupled_csr`).
        The constant blocks' entries are found once (``_csr_extras``)."""
        d = self.dim
        self._csr_finished = None  # the pair generation whose diagonal is in the values
        if self.hermite is not None:
            self._create_coupled_csr_matrix()
        else:  # rows and columns in lattice order (the CSR matrix needs every lattice node)
            (indptr, indices, self._csr_base, self._csr_row_length,
             diagonal) = lattice_csr(self.pairs, d)
        if self.hermite is None:
            #: the diagonal entry of each local dof
            self._csr_diagonal = diagonal[self.global_dofs]
            self._csr_values = np.zeros(indices.size)
            self._csr_arrays = (indptr, indices, self._csr_values)  # PETSc holds no copy
            n = self.n_nodes * d
            self.matrix = PETSc.Mat().createAIJWithArrays((n, n), self._csr_arrays,
                                                          comm=self.comm)
            self.matrix.setBlockSize(d)  # (createAIJWithArrays ignores its bsize): MUMPS, GAMG
        self.matrix.setAttr("gimpx_new_pattern", True)  # (gimpx.solver.newton.LinearSolver)
        self._values = np.empty(self.pairs.size * d * d)
        # the constant blocks' entries: pair (a, b)'s (i, j) of block (a i, b j)
        where, values = [], []
        comp = np.arange(d)
        for pairs, (_, matrices) in zip(self._extra_pairs, self.extra_sets, strict=True):
            m = pairs.shape[1]
            base, length = self._csr_base[pairs], self._csr_row_length[pairs]  # (M, m, m)
            entry = (base[:, :, None, :, None] + comp[:, None, None] * length[:, :, None, :,
                                                                             None]
                     + comp)  # (M, a, i, b, j)
            where.append(entry.reshape(pairs.shape[0], m * d, m * d).ravel())
            values.append(matrices.ravel())
        self._csr_extras = ((np.concatenate(where), np.concatenate(values)) if where
                            else None)
        #: the entries restored before the diagonal is added again (displacement rows)
        touched = self._csr_diagonal[: self.n_nodes * d]
        if self._csr_extras is not None:
            touched = np.union1d(touched, self._csr_extras[0])
        self._csr_touched = touched

    def _create_coupled_csr_matrix(self) -> None:
        """The CSR matrix of the coupled [u, multiplier] system on one process: the stencil
        pairs and the pairs of the vertices of the cells with points
        (:func:`gimpx.assembly.pattern.coupled_csr`), and where each coupled group's blocks
        go (:func:`gimpx.assembly.pattern.coupled_pairs`)."""
        d, nk = self.dim, self.hermite.block_size
        first = self._coupled_first
        cells, cell_group = np.unique(self._cell_corner[first], return_inverse=True)
        self.cell_pairs = NodePairPattern(self._grid, cells, [2] * d, diagonal=True)
        stencil_group = self.point_groups()[first]
        self._coupled_pairs = coupled_pairs(
            self.pairs.position, self.cell_pairs.position, stencil_group,
            cell_group.ravel(), self._vertex_slot[first], np.arange(2**d))
        indptr, indices, self._places = coupled_csr(
            self.pairs, self.cell_pairs, d, nk, self._coupled_pairs[:2])
        self._csr_base, self._csr_row_length = self._places.uu_base, self._places.uu_length
        u_diag = self._places.u_diagonal[self.global_dofs]
        l_diag = self._places.l_diagonal[self.l_global - self.n_nodes * d]
        self._csr_diagonal = np.concatenate([u_diag, l_diag])
        self._csr_values = np.zeros(indices.size)
        self._csr_arrays = (indptr, indices, self._csr_values)  # PETSc holds no copy
        n = self.n_global_rows
        self.matrix = PETSc.Mat().createAIJWithArrays((n, n), self._csr_arrays, comm=self.comm)

    def group_stiffness(self, gradients, tangent, volume) -> PairBlocks:
        """The displacement block (eq 14) summed per stencil group and onto the unique node
        pairs, written in place into the matrix's COO values.

        Args:
            gradients: basis gradients at the points (N, nn, d).
            tangent: dsigma/deps (N or 1, d, d, d, d).
            volume: point volumes (N,).

        Returns:
            A :class:`PairBlocks` for :meth:`assemble_matrix`, valid until the next call.
        """
        d, size = self.dim, self.pairs.size
        self._pair_generation = getattr(self, "_pair_generation", 0) + 1
        if self.csr:  # straight into the CSR values
            places = (self._csr_base, self._csr_row_length)
            self.pairs.stiffness(gradients, tangent, volume, self.order, self.group_starts,
                                 self._csr_values, csr=places)
            self._csr_finished = None  # (the diagonal is to be added to these values)
            return PairBlocks(None, self._pair_generation, (self._csr_values, *places))
        head = self._values[: size * d * d].reshape(size, d, d)
        self.pairs.stiffness(gradients, tangent, volume, self.order, self.group_starts, head)
        return PairBlocks(head, self._pair_generation)

    def point_groups(self) -> npt.NDArray[np.int64]:
        """Each point's stencil group (N,), the index of its block in
        :meth:`group_stiffness`'s group matrices."""
        group = np.empty(self.order.size, dtype=np.int64)
        group[self.order] = np.repeat(np.arange(self.group_starts.size - 1),
                                      np.diff(self.group_starts))
        return group

    def group_mean(self, values: npt.NDArray[np.float64],
                   weights: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """The weighted mean of ``values`` (N, ...) over each point's stencil group, per point."""
        order, starts = self.order, self.group_starts
        w = weights[order].reshape(-1, *([1] * (values.ndim - 1)))
        sums = np.add.reduceat(values[order] * w, starts[:-1], axis=0)
        totals = np.add.reduceat(w, starts[:-1], axis=0)
        mean = sums / totals
        out = np.empty_like(values)
        out[order] = np.repeat(mean, np.diff(starts), axis=0)
        return out

    def assemble_matrix(self, local: PairBlocks | npt.NDArray[np.float64],
                        diagonal: npt.NDArray[np.float64], coupled=None,
                        groups=None, wide: npt.NDArray[np.float64] | None = None
                        ) -> PETSc.Mat:
        """Insert the displacement block (:meth:`group_stiffness`: pair blocks, or group
        matrices (n_groups, ne, ne) that are summed onto the pairs here), the
        coupled blocks of the groups ``groups`` (k_ul, k_lu, k_ll from
        :meth:`coupled_groups`; zeros in the other preallocated groups), the values of the
        reserved dof pairs ``wide`` (the constructor's; zeros when None), and an added
        diagonal over the owned rows. A group outside the pattern rebuilds it."""
        if wide is not None and self.wide is None:
            raise GimpxError("this matrix reserves no dof pairs beyond the stencil pairs: "
                             "build the assembler with wide=(rows, cols).")
        if self.hermite is not None and not self.csr:
            groups = np.zeros(0, np.int64) if groups is None else groups
            rebuild = bool(np.any(self.coupled_slot[groups] < 0))
            if self.comm.size > 1:  # the pattern is collective: rebuild on every rank or none
                rebuild = self.comm.allreduce(rebuild, op=MPI.LOR)
            if rebuild:
                self._create_matrix(self._reserve(groups))
        d, size = self.dim, self.pairs.size
        head = self._values[: size * d * d].reshape(size, d, d)
        if isinstance(local, PairBlocks):
            if local.generation != getattr(self, "_pair_generation", 0):
                raise GimpxError("these pair blocks were overwritten by a later "
                                 "group_stiffness call: assemble each one before the next.")
            if local.csr is not None:  # already in the CSR values: the rest added
                return self._finish_csr(diagonal, coupled, groups, fresh=False)
            if not np.may_share_memory(local.values, self._values):  # the pattern was rebuilt
                head[...] = local.values
        else:
            self.pairs.sum_blocks(local, d, out=head)
        if self.csr:
            pairs_to_csr(head, self._csr_base, self._csr_row_length, self._csr_values)
            return self._finish_csr(diagonal, coupled, groups, fresh=True)
        parts = []
        for _, values in self.extra_sets:
            parts.append(values.ravel())
        if self.wide is not None:
            parts.append(np.zeros(self.wide[0].size) if wide is None else wide)
        if self.hermite is not None and self.coupled_pattern.size:
            slots = self.coupled_slot[groups]
            for block in coupled if coupled is not None else ():
                full = np.zeros((self.coupled_pattern.size, *block.shape[1:]))
                full[slots] = block
                parts.append(full.ravel())
            if coupled is None:
                parts.append(np.zeros(self._coupled_size))
        parts.append(diagonal)
        np.concatenate(parts, out=self._values[size * d * d:])
        self.matrix.setValuesCOO(self._values, addv=PETSc.InsertMode.INSERT_VALUES)
        return self.matrix

    def _finish_csr(self, diagonal, coupled, groups, fresh: bool) -> PETSc.Mat:
        """The CSR values after the displacement pair blocks: the multiplier entries zeroed
        and the coupled blocks added, the diagonal and the constant blocks added. Assembling
        the same pair blocks again gives the same matrix: the displacement entries they touch
        are restored first (``fresh``: the pair blocks were just written)."""
        values = self._csr_values
        generation = getattr(self, "_pair_generation", 0)
        if fresh or self._csr_finished != generation:
            self._csr_touched_base = values[self._csr_touched]
            self._csr_finished = None if fresh else generation
        else:
            values[self._csr_touched] = self._csr_touched_base
        if self.hermite is not None:
            values[self._places.ul_entries] = 0.0
            values[self._places.field_rows:] = 0.0
        values[self._csr_diagonal] += diagonal
        if self._csr_extras is not None:
            np.add.at(values, *self._csr_extras)
        if self.hermite is not None and coupled is not None:
            groups = np.arange(coupled[0].shape[0]) if groups is None else groups
            scatter_coupled(values, self._places, self._coupled_pairs, coupled, groups,
                            self.dim, self.hermite.block_size)
        self.matrix.stateIncrease()  # the values changed in place
        return self.matrix

    # -- vectors ------------------------------------------------------------------------------
    def assemble_vector(self, local: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Sum particle vectors (N, ne) into nodal values (n_nodes, d), ghosts included."""
        values = dof_vector(local, self.local_dofs, self.n_nodes * self.dim)
        return self.nodal_sum(values.reshape(self.n_nodes, self.dim))

    def internal_force(self, gradients, stress, volume) -> npt.NDArray[np.float64]:
        """The nodal internal force (eq 13), ghosts included: ``assemble_vector(particle_force(
        gradients, stress, volume))`` in one compiled pass
        (:func:`gimpx.assembly.kernels.force_vector`)."""
        values = force_vector(gradients, stress, volume, self.nodes,
                              self.n_nodes * self.dim)
        return self.nodal_sum(values.reshape(self.n_nodes, self.dim))

    def nodal_sum(self, nodal: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Add ghost contributions to their owners, then copy owners' values to ghosts."""
        self.vector.array[:] = nodal.ravel()
        self.vector.scatter_reverse(dolfinx.la.InsertMode.add)
        self.vector.scatter_forward()
        return self.vector.array.reshape(self.n_nodes, self.dim).copy()

    def extra_force(self, nodal: npt.NDArray[np.float64]) -> npt.NDArray[np.float64] | None:
        """The constant blocks applied to a nodal field: K_extra u (n_nodes, d), ghosts summed
        (None when no rank has any)."""
        if not self.any_extra:
            return None
        values = np.zeros(self.n_nodes * self.dim)  # none here: other ranks add theirs
        for k, (dofs, matrices) in enumerate(self.extra_sets):
            f = np.einsum("fij,fj->fi", matrices, nodal.ravel()[dofs])
            part = np.bincount(dofs.ravel(), weights=f.ravel(), minlength=values.size)
            values = part if k == 0 else values + part
        return self.nodal_sum(values.reshape(self.n_nodes, self.dim))

    def assemble_multiplier(self, local: npt.NDArray[np.float64],
                            rows: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
        """Sum particle vectors (Np, nh) at Hermite dofs ``rows`` into the multiplier field."""
        values = np.bincount(rows.ravel(), weights=local.ravel(), minlength=self.n_l)
        self.l_vector.array[:] = values
        self.l_vector.scatter_reverse(dolfinx.la.InsertMode.add)
        self.l_vector.scatter_forward()
        return self.l_vector.array.copy()

    def create_vector(self) -> PETSc.Vec:
        return self._rhs.duplicate()

    def pack(self, vec: PETSc.Vec, nodal: npt.NDArray, multiplier: npt.NDArray | None = None):
        """Owned values of the displacement (and multiplier) fields into a monolithic vector."""
        n_u = self.n_owned_nodes * self.dim
        arr = vec.getArray()
        if self.lattice_rows:
            arr[self.global_dofs] = nodal.ravel()
        else:
            arr[:n_u] = nodal.ravel()[:n_u]
        if self.hermite is not None and self.lattice_rows:
            arr[self.l_global] = 0.0 if multiplier is None else multiplier
        elif self.hermite is not None:
            arr[n_u:] = 0.0 if multiplier is None else multiplier[: self.n_l_owned]

    def unpack(self, vec: PETSc.Vec):
        """A monolithic vector as the displacement field (n_nodes, d) and the multiplier field
        (n_l,) (None without one), ghosts updated."""
        arr = vec.getArray(readonly=True)
        n_u = self.n_owned_nodes * self.dim
        self.vector.array[:n_u] = arr[self.global_dofs] if self.lattice_rows else arr[:n_u]
        self.vector.scatter_forward()
        nodal = self.vector.array.reshape(self.n_nodes, self.dim).copy()
        if self.hermite is None:
            return nodal, None
        self.l_vector.array[: self.n_l_owned] = (arr[self.l_global] if self.lattice_rows
                                                 else arr[n_u:])
        self.l_vector.scatter_forward()
        return nodal, self.l_vector.array.copy()

    def local_dense(self, matrix: PETSc.Mat | None = None) -> npt.NDArray[np.float64]:
        """A matrix of this layout (default: the assembled one) as a dense array with rows and
        columns in local dof order (n d + i), on one process: for small problems, to inspect
        or test it (the matrix's own rows follow :attr:`global_dofs`).

        Args:
            matrix: a matrix of this assembler's layout, or None for :attr:`matrix`.

        Returns:
            (n_rows, n_rows): the displacement dofs in local order, then any field's dofs.
        """
        m = self.matrix if matrix is None else matrix
        copy = m.convert("dense", PETSc.Mat())
        dense = copy.getDenseArray().copy()
        copy.destroy()
        if self.lattice_rows:
            order = (self.global_dofs if self.hermite is None
                     else np.concatenate([self.global_dofs, self.l_global]))
            return dense[np.ix_(order, order)]
        return dense

    def owned_nodes_in_row_order(self) -> npt.NDArray[np.int64]:
        """The local node of each node block of this rank's matrix rows, in row order (n_owned,):
        the nodes themselves, or with :attr:`lattice_rows` the lattice's order."""
        if self.lattice_rows:
            return np.asarray(self.node_of_lattice, dtype=np.int64)
        return np.arange(self.n_owned_nodes)

    def owned_norm(self, nodal: npt.NDArray[np.float64], comm) -> float:
        """Euclidean norm over owned dofs (all ranks); inf when the squares overflow (a
        diverging iterate, which Newton reports as an Inf residual)."""
        owned = nodal[: self.n_owned_nodes]
        with np.errstate(over="ignore"):
            return float(np.sqrt(comm.allreduce(float(np.sum(owned * owned)))))

    def owned_dot(self, a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], comm) -> float:
        """Dot product of two nodal fields over owned dofs (all ranks)."""
        n = self.n_owned_nodes
        return float(comm.allreduce(float(np.sum(a[:n] * b[:n]))))

    def destroy(self) -> None:
        """Destroy the PETSc matrix and vector template of the step."""
        self.matrix.destroy()
        self._rhs.destroy()

    close = destroy  # so that ``contextlib.closing(assembler)`` destroys it on every path
