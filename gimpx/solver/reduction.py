"""Solving in a reduced set of displacement dofs: u = T u_r (a discrete extension).

Terms may express some displacement dofs by others (:class:`gimpx.terms.base.DofMap`):
u_s = sum_k w_sk u_k. With T the square matrix of the step's layout that is the identity on
every other row and holds the weights on the mapped rows (zero on their diagonal), Newton
solves

    (T^T K T + D_s) a_r = -T^T r,        a = T a_r,

where D_s puts ones on the mapped rows (their reduced unknowns are zero). T^T moves the
residual of a mapped dof onto the dofs it is expressed by (T^T T^T = T^T: a reduced vector has
zero mapped rows); the reactions are read from the reduced residual, so the nodal force
balance stays complete.

On one process T^T K T is a fixed linear map of K's values while K's pattern stays (a load
step): each entry K_ij goes to the entries (p, q) with T_ip T_jq != 0, weighted by their
product. :class:`Reduction` builds that map and the reduced pattern once per pattern of K
(:class:`ReducedPattern`) and then forms each iteration's reduced matrix as one sparse
product with K's values, in a matrix kept for the step, so that the factorisation's analysis
is reused too. Under MPI PETSc forms T^T K T with MatPtAP (a new matrix each time).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import sparse

from gimpx._dolfinx import PETSc


class Reduction:
    """The map u = T u_r of one Newton solve (see the module docstring).

    Args:
        asm: the step's assembler (its layout and global numbering).
        maps: the terms' :class:`gimpx.terms.base.DofMap` of the step.
        constrained: local constrained displacement dofs (never mapped).
        template: a matrix of the step's layout (sizes and communicator of T).
    """

    def __init__(self, asm, maps, constrained: npt.NDArray[np.int64], template) -> None:
        d = asm.dim
        rows, sources, weights = [], [], []
        for m in maps:
            for c in range(d):
                rows.append(m.nodes * d + c)
                sources.append(m.sources * d + c)
                weights.append(m.weights)
        width = max((s.shape[1] for s in sources), default=1)
        if not rows:  # none on this rank: T is the identity here (the build is collective)
            rows, sources, weights = [np.zeros(0, np.int64)], [np.zeros((0, 1), np.int64)], [
                np.zeros((0, 1))]
        pad = [np.pad(s, ((0, 0), (0, width - s.shape[1])), mode="edge") for s in sources]
        wpad = [np.pad(w, ((0, 0), (0, width - w.shape[1]))) for w in weights]
        rows_all = np.concatenate(rows)
        keep = ~np.isin(rows_all, constrained)
        self.rows = rows_all[keep]
        self.sources = np.concatenate(pad)[keep]
        self.weights = np.concatenate(wpad)[keep]
        self.asm = asm
        self._owned = self.rows < asm.n_owned_nodes * d  # each row's owner acts on it
        self.T = self._matrix(template)
        self._pattern: ReducedPattern | None = None

    def _matrix(self, template) -> PETSc.Mat:
        asm = self.asm
        n_u = asm.n_owned_nodes * asm.dim
        r0, r1 = template.getOwnershipRange()
        n_rows = r1 - r0
        owned = self.rows < n_u
        mapped = np.full(n_rows, -1, dtype=np.int64)  # the map of each row, in row order
        mapped[asm.global_dofs[self.rows[owned]] - r0] = np.flatnonzero(owned)
        width = self.sources.shape[1]
        counts = np.where(mapped >= 0, width, 1)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        indices = np.empty(indptr[-1], dtype=PETSc.IntType)
        values = np.empty(indptr[-1])
        identity = mapped < 0
        starts = indptr[:-1]
        global_rows = np.arange(r0, r1, dtype=PETSc.IntType)
        indices[starts[identity]] = global_rows[identity]
        values[starts[identity]] = 1.0
        k = np.flatnonzero(~identity)
        if k.size:
            slots = starts[k][:, None] + np.arange(width)
            indices[slots] = asm.global_dofs[self.sources[mapped[k]]]
            values[slots] = self.weights[mapped[k]]
        self.owned_rows = global_rows[k].astype(PETSc.IntType)
        T = PETSc.Mat().createAIJ(template.getSizes(), comm=template.getComm())
        T.setPreallocationCSR((indptr, indices, values))
        T.assemble()
        return T

    def reduce(self, nodal: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """T^T applied to a nodal force (n_nodes, d): each mapped dof's value moved onto its
        sources with its weights, the mapped dofs zeroed."""
        flat = nodal.ravel().copy()
        moved = np.zeros_like(flat)
        o = self._owned
        np.add.at(moved, self.sources[o], self.weights[o] * flat[self.rows[o]][:, None])
        flat += self.asm.nodal_sum(moved.reshape(nodal.shape)).ravel()  # ghosts summed
        flat[self.rows] = 0.0
        return flat.reshape(nodal.shape)

    def expand(self, nodal: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """T applied to a reduced nodal field (n_nodes, d): the mapped dofs from their
        sources."""
        flat = nodal.ravel().copy()
        o = self._owned
        flat[self.rows[o]] = np.sum(self.weights[o] * flat[self.sources[o]], axis=1)
        if self.asm.comm.size == 1:
            return flat.reshape(nodal.shape)
        vector = self.asm.vector  # owners' values to the ghosts
        vector.array[:] = flat
        vector.scatter_forward()
        return vector.array.reshape(nodal.shape).copy()

    def matrix(self, K: PETSc.Mat) -> PETSc.Mat:
        """T^T K T with ones on the diagonal of the mapped rows. On one process the matrix
        of the :class:`ReducedPattern` of K's pattern, its values refreshed (it belongs to
        this object: :meth:`release` keeps it); under MPI a new matrix (MatPtAP).

        Args:
            K: the assembled tangent of the step's layout.

        Returns:
            The reduced matrix.
        """
        if K.getComm().getSize() > 1:
            reduced = K.PtAP(self.T)
            reduced.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
            for row in self.owned_rows:
                reduced.setValue(int(row), int(row), 1.0, addv=PETSc.InsertMode.ADD_VALUES)
            reduced.assemble()
            return reduced
        indptr, indices, values = K.getValuesCSR()
        pattern = self._pattern
        if pattern is None or not pattern.matches(indptr, indices):
            if pattern is not None:
                pattern.destroy()
            pattern = self._pattern = ReducedPattern(indptr, indices, self.T, self.owned_rows,
                                                     K.getComm())
        return pattern.update(values)

    def release(self, reduced: PETSc.Mat) -> None:
        """Done with a matrix of :meth:`matrix`: destroy it unless this object keeps it."""
        if self._pattern is None or reduced is not self._pattern.matrix:
            reduced.destroy()

    def destroy(self) -> None:
        self.T.destroy()
        if self._pattern is not None:
            self._pattern.destroy()
            self._pattern = None


class ReducedPattern:
    """T^T K T + D_s as a fixed sparse map of the values of K (one process).

    For the pattern of K (CSR ``indptr``, ``indices``) every entry e = (i, j) contributes
    T_ip T_jq K_e to the reduced entry (p, q), for the nonzero T_ip (row i of T: itself for a
    dof that is not mapped, its sources for a mapped one) and T_jq. The reduced pattern is the
    set of those (p, q) and of the mapped rows' diagonals, in CSR order. An entry whose row
    and column are not mapped is its own reduced entry (weight 1: ``plain_entry`` to
    ``plain_slot``); ``map`` (nnz_R, nnz_K) holds the weights of the entries of mapped rows
    or columns (the few that spread), so the reduced values are those plus map @ K_values
    plus 1 on the mapped diagonals. The PETSc matrix works on this object's own CSR arrays.

    Args:
        indptr, indices: K's CSR pattern (global numbering, one process).
        T: the extension matrix (AIJ).
        mapped_rows: the mapped rows (global numbering): the diagonal ones D_s.
        comm: the matrix's communicator (one process).
    """

    def __init__(self, indptr, indices, T: PETSc.Mat, mapped_rows, comm) -> None:
        self.k_indptr, self.k_indices = np.array(indptr), np.array(indices)
        n = indptr.size - 1
        t_ptr, t_col, t_val = T.getValuesCSR()
        t_ptr = t_ptr.astype(np.int64)
        keep = t_val != 0.0  # (T stores the padding of short source lists as zeros)
        kept_before = np.r_[0, np.cumsum(keep)]
        counts = kept_before[t_ptr[1:]] - kept_before[t_ptr[:-1]]
        t_ptr = np.r_[0, np.cumsum(counts)]
        t_col, t_val = t_col[keep].astype(np.int64), t_val[keep]
        rows = np.repeat(np.arange(n), np.diff(indptr))
        cols = np.asarray(indices, dtype=np.int64)
        # an entry between two dofs that are not mapped (T's rows e_i, e_j) is its own
        # reduced entry; only the entries of mapped rows or columns spread
        mapped = np.asarray(mapped_rows, dtype=np.int64)
        identity = np.ones(n, dtype=bool)
        identity[mapped] = False
        plain = identity[rows] & identity[cols]
        spread = np.flatnonzero(~plain)

        def expand(owner, dof):
            """Each (owner, dof) pair repeated over row ``dof`` of T: (owner, which, col,
            weight)."""
            length = counts[dof]
            which = np.repeat(np.arange(dof.size), length)
            offset = np.arange(which.size) - np.repeat(np.cumsum(length) - length, length)
            slot = t_ptr[dof[which]] + offset
            return owner[which], which, t_col[slot], t_val[slot]

        entry, _, p, wp = expand(spread, rows[spread])
        first, which, q, wq = expand(np.arange(entry.size), cols[entry])
        entry, p, weight = entry[first], p[first], wp[first] * wq
        extra, inverse = np.unique(np.concatenate([p * n + q, mapped * n + mapped]),
                                   return_inverse=True)
        # merge the spread entries' keys into the plain ones (in CSR order already)
        plain_entry = np.flatnonzero(plain)
        plain_key = rows[plain_entry] * n + cols[plain_entry]
        at = np.searchsorted(plain_key, extra)
        old = (at < plain_key.size) & (plain_key[np.minimum(at, plain_key.size - 1)] == extra
                                       if plain_key.size else np.zeros(extra.size, bool))
        new = extra[~old]
        plain_slot = np.arange(plain_key.size) + np.searchsorted(new, plain_key)
        new_slot = np.arange(new.size) + np.searchsorted(plain_key, new)
        slot_of_extra = np.empty(extra.size, dtype=np.int64)
        slot_of_extra[old] = plain_slot[at[old]]
        slot_of_extra[~old] = new_slot
        keys = np.empty(plain_key.size + new.size, dtype=np.int64)
        keys[plain_slot], keys[new_slot] = plain_key, new
        slot = slot_of_extra[inverse.ravel()]
        self.indptr = np.r_[0, np.cumsum(np.bincount(keys // n, minlength=n))].astype(
            PETSc.IntType)
        self.indices = (keys % n).astype(PETSc.IntType)
        self.values = np.zeros(keys.size)
        self.plain_slot, self.plain_entry = plain_slot, plain_entry
        self.map = sparse.csr_matrix((weight, (slot[:entry.size], entry)),
                                     shape=(keys.size, rows.size))
        self.constant = np.zeros(keys.size)
        np.add.at(self.constant, slot[entry.size:], 1.0)
        self.matrix = PETSc.Mat().createAIJWithArrays(
            (n, n), (self.indptr, self.indices, self.values), comm=comm)
        self.matrix.setAttr("gimpx_new_pattern", True)  # (gimpx.solver.newton.LinearSolver)

    def matches(self, indptr, indices) -> bool:
        """Whether K's pattern is still the one this map was built for."""
        return (np.array_equal(indptr, self.k_indptr)
                and np.array_equal(indices, self.k_indices))

    def update(self, k_values) -> PETSc.Mat:
        """The reduced matrix of K's values ``k_values`` (nnz_K,), in place."""
        self.values[:] = self.map @ k_values
        self.values += self.constant
        self.values[self.plain_slot] += k_values[self.plain_entry]
        self.matrix.stateIncrease()  # the values changed in place
        return self.matrix

    def destroy(self) -> None:
        self.matrix.destroy()
