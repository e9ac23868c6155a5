"""Face ghost-penalty stabilisation of cut cells (Sticko et al. 2020; Coombs 2023, for MPM).

A grid node whose support holds only a sliver of material makes the implicit stiffness
ill-conditioned: its row scales with the tiny particle volume it sees. The ghost penalty adds,
on every interior face of a cut (partially filled) cell, the jump of the normal derivative of
the displacement increment:

    K_gp = gamma E h sum_F int_F [d u / d n] . [d v / d n] ds,

which vanishes for any field that is linear across the face, so it does not change the
consistency of the Q1 (GIMP) discretisation, while it ties each badly supported node to its
well-supported neighbours. On the regular grid every face of one orientation has the same
local matrix (computed once with Gauss points on the face); gamma = 0.1 by default.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError
from gimpx.grid import flat_index
from gimpx.terms.base import StepData, Term


def face_jump_matrix(spacing: npt.NDArray, axis: int) -> npt.NDArray[np.float64]:
    """int_F [dN/dn][dN/dn]^T ds for the 3 * 2^(d-1) nodes of two cells sharing a face normal
    to ``axis`` (nodes numbered axis 0 fastest over the 3 x 2 x 2 block, 3 along ``axis``)."""
    dim = spacing.size
    widths = [3 if a == axis else 2 for a in range(dim)]
    k = np.arange(int(np.prod(widths)))
    ijk, stride = [], 1
    for w in widths:
        ijk.append((k // stride) % w)
        stride *= w
    ijk = np.stack(ijk, axis=-1)  # (m, d) lattice offsets in the block
    g = np.array([-1.0, 1.0]) / np.sqrt(3.0) * 0.5 + 0.5  # Gauss points on [0, 1]
    tangential = [a for a in range(dim) if a != axis]
    pts = np.stack(np.meshgrid(*([g] * len(tangential)), indexing="ij"), -1).reshape(
        -1, len(tangential)) if tangential else np.zeros((1, 0))
    weight = np.prod([spacing[a] for a in tangential]) / pts.shape[0]
    out = np.zeros((ijk.shape[0], ijk.shape[0]))
    for q in pts:
        jump = np.zeros(ijk.shape[0])
        for side, cell_lo in ((-1.0, 0), (1.0, 1)):  # cell below / above the face
            in_cell = (ijk[:, axis] >= cell_lo) & (ijk[:, axis] <= cell_lo + 1)
            local = ijk[:, axis] - cell_lo  # 0 or 1 inside the cell
            # d/dx_axis of the Q1 function of each node, at the face (local coordinate
            # 1 - cell_lo along axis), times the tangential hats at q
            slope = np.where(local == 1, 1.0, -1.0) / spacing[axis]
            value = np.ones(ijk.shape[0])
            for t, a in enumerate(tangential):
                value *= np.where(ijk[:, a] == 1, q[t], 1.0 - q[t])
            jump += side * np.where(in_cell, slope * value, 0.0)
        out += weight * np.outer(jump, jump)
    return out


class GhostPenalty(Term):
    """Face ghost penalty on the faces of cut cells (see the module docstring).

    Args:
        gamma: the dimensionless coefficient (default 0.1); the stiffness scale is the
            material's Young's modulus E.
    """

    name = "ghost_penalty"
    keeps_small_supports = True

    def __init__(self, gamma: float = 0.1) -> None:
        self.gamma = float(gamma)

    def check(self, scene) -> None:
        if not np.isfinite(self.gamma) or self.gamma < 0:
            raise GimpxError(f"ghost_penalty gamma must be finite and >= 0 (got {self.gamma}).")
        if not hasattr(scene.material, "E"):
            raise GimpxError("ghost_penalty scales with the material's E: this material has "
                             "none (give the material an attribute E).")

    def constant_blocks(self, step: StepData) -> tuple[npt.NDArray, npt.NDArray] | None:
        """The face blocks of the step (:meth:`blocks`).

        Args:
            step: the step's data.

        Returns:
            (node blocks (M, m), matrices (M, m d, m d)), or None when no face is cut.
        """
        nodes, matrices = self.blocks(step.grid, step.points, step.stencil, step.material)
        return (nodes, matrices) if nodes.size else None

    def blocks(self, grid, points, stencil, material) -> tuple[npt.NDArray, npt.NDArray]:
        """The penalty of every interior face of a cut cell.

        Args:
            grid: the background grid.
            points: the particles (their volumes fill the cells).
            stencil: their stencil (the active nodes).
            material: the material (its E scales the penalty).

        Returns:
            Per penalised face its node block (local node indices, (M, m)) and the d-blocked
            matrix (M, m d, m d).
        """
        dim = grid.dim
        n_cells = int(np.prod(grid.cells))
        filled = np.bincount(grid.flat_cell_of(points.x), weights=points.volume,
                             minlength=n_cells)
        comm = grid.comm
        if comm.size > 1:  # every rank needs the fill of its neighbours' cells
            from gimpx._dolfinx import MPI

            comm.Allreduce(MPI.IN_PLACE, filled, op=MPI.SUM)
        fraction = filled / float(np.prod(grid.spacing))
        active_nodes = stencil.active_nodes(0.0)
        node_block, matrices = [], []
        for axis in range(dim):
            local = face_jump_matrix(grid.spacing, axis)
            widths = [3 if a == axis else 2 for a in range(dim)]
            k = np.arange(int(np.prod(widths)))
            offsets, stride = [], 1
            for w in widths:
                offsets.append((k // stride) % w)
                stride *= w
            offsets = np.stack(offsets, axis=-1)
            # faces: pairs (c, c + e_axis) of cells; c indexes the lower cell
            ranges = [np.arange(n - (1 if a == axis else 0)) for a, n in enumerate(grid.cells)]
            lower = np.stack(np.meshgrid(*ranges, indexing="ij"), -1).reshape(-1, dim)
            if lower.size == 0:
                continue
            upper = lower.copy()
            upper[:, axis] += 1
            f_lo = fraction[flat_index(lower, grid.cells)]
            f_hi = fraction[flat_index(upper, grid.cells)]
            cut = ((f_lo > 0) & (f_lo < 1 - 1e-9)) | ((f_hi > 0) & (f_hi < 1 - 1e-9))
            if comm.size > 1:  # each face once: by the owner of its lower cell
                cut &= grid.cell_owner[flat_index(lower, grid.cells)] == comm.rank
            lattice = grid.lattice_flat(lower[cut][:, None, :] + offsets[None, :, :])
            nodes = grid.node_of_lattice[lattice]
            ok = np.all(nodes >= 0, axis=1)
            ok &= np.all(active_nodes[np.where(nodes >= 0, nodes, 0)], axis=1)
            nodes = nodes[ok]
            if nodes.size == 0:
                continue
            scale = self.gamma * material.E * grid.spacing[axis]
            block = np.kron(local, np.eye(dim)) * scale
            node_block.append(nodes)
            matrices.append(np.broadcast_to(block, (nodes.shape[0], *block.shape)))
        if not node_block:
            return np.zeros((0, 0), np.int64), np.zeros((0, 0, 0))
        m = max(b.shape[1] for b in node_block)
        if any(b.shape[1] != m for b in node_block):  # pragma: no cover - same m per axis
            raise RuntimeError("ghost penalty face blocks of unequal size")
        return np.concatenate(node_block), np.concatenate(matrices)
