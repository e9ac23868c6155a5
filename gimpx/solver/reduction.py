"""Solving in a reduced set of displacement dofs: u = T u_r (a discrete extension).

Terms may express some displacement dofs by others (:class:`gimpx.terms.base.DofMap`):
u_s = sum_k w_sk u_k. With T the square matrix of the step's layout that is the identity on
every other row and holds the weights on the mapped rows (zero on their diagonal), Newton
solves

    (T^T K T + D_s) a_r = -T^T r,        a = T a_r,

where D_s puts ones on the mapped rows (their reduced unknowns are zero). T^T moves the
residual of a mapped dof onto the dofs it is expressed by (T^T T^T = T^T: a reduced vector has
zero mapped rows); the reactions are read from the reduced residual, so the nodal force
balance stays complete. PETSc forms T^T K T with MatPtAP.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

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

    def _matrix(self, template) -> PETSc.Mat:
        asm = self.asm
        n_u = asm.n_owned_nodes * asm.dim
        r0, r1 = template.getOwnershipRange()
        n_rows = r1 - r0
        owned = self.rows < n_u
        mapped = np.full(n_rows, -1, dtype=np.int64)
        mapped[self.rows[owned]] = np.flatnonzero(owned)
        width = self.sources.shape[1]
        counts = np.where(mapped >= 0, width, 1)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        indices = np.empty(indptr[-1], dtype=PETSc.IntType)
        values = np.empty(indptr[-1])
        identity = mapped < 0
        starts = indptr[:-1]
        global_rows = np.arange(r0, r1, dtype=PETSc.IntType)
        global_rows[:n_u] = asm.global_dofs[:n_u]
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
        """T^T K T with ones on the diagonal of the mapped rows (a new matrix)."""
        reduced = K.PtAP(self.T)
        reduced.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        for row in self.owned_rows:
            reduced.setValue(int(row), int(row), 1.0, addv=PETSc.InsertMode.ADD_VALUES)
        reduced.assemble()
        return reduced

    def destroy(self) -> None:
        self.T.destroy()
