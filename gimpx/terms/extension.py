"""Extension of small-support nodes onto their interior neighbours (extended B-splines,
Höllig, Reif & Wipper 2001; aggregated finite elements, Badia, Verdugo & Martín 2018).

A grid node whose support sum_p S_vp v_p holds less than ``threshold`` of a full cell's
volume h^d (a node just outside a free surface that a point's domain reaches by a sliver)
makes the stiffness ill-conditioned, and under a plastic tangent its row can become
singular. Instead of a penalty, which adds stiffness, its displacement is expressed by the Q1
(multilinear) extrapolation of the nearest grid cell whose 2^d vertices are all well
supported:

    u_s = sum_{v in cell} N_v(x_s) u_v,

with N_v the cell's Q1 shape functions evaluated at the small node (outside the cell). The
weights sum to one and reproduce every multilinear field, so rigid motions and homogeneous
strains stay exact, and the small node's force is carried by the nodes it is tied to
(T^T r), so nothing is dropped; no stiffness is added, so the limit load of a mechanism is
not raised. Newton solves in the reduced unknowns (:mod:`gimpx.solver.reduction`).
"""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError
from gimpx.grid import flat_index
from gimpx.terms.base import DofMap, StepData, Term

#: relative support below which a small node that cannot be extended is left out
DROP = 1e-8


class SmallSupportExtension(Term):
    """Tie every node with a support below ``threshold`` h^d to the nearest cell of
    well-supported nodes by Q1 extrapolation (see the module docstring).

    Args:
        threshold: the support, as a fraction of a full cell's volume, below which a node is
            extended (default 0.01).
        reach: how many cells away the cell of sources may lie (default 2).
    """

    name = "small_support_extension"
    keeps_small_supports = True

    def __init__(self, threshold: float = 0.01, reach: int = 2,
                 occupied_cells: bool = False) -> None:
        self.threshold = float(threshold)
        self.reach = int(reach)
        self.occupied_cells = bool(occupied_cells)

    def check(self, scene) -> None:
        if not np.isfinite(self.threshold) or not 0.0 < self.threshold < 1.0:
            raise GimpxError("small_support_extension threshold must lie in (0, 1) (got "
                             f"{self.threshold}).")
        if self.reach < 1:
            raise GimpxError(f"small_support_extension reach must be >= 1 (got {self.reach}).")

    def dof_map(self, step: StepData) -> DofMap | None:
        """The small-support nodes of the step and their Q1 extrapolation weights.

        Args:
            step: the step's data.

        Returns:
            A :class:`gimpx.solver.reduction.DofMap`, or None when no node needs it.
        """
        grid = step.grid
        occupied = occupied_vertices(grid, step.points.x) if self.occupied_cells else None
        nodes, sources, weights = small_support_map(
            grid, step.stencil.node_volume, step.active, self.threshold, self.reach, occupied)
        if nodes.size == 0:
            return None
        return DofMap(nodes, sources, weights)


def occupied_vertices(grid, x: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    """Whether each local node is a vertex of an occupied cell (a cell that holds the centre
    of a material point on any rank).

    Args:
        grid: the background grid.
        x: this rank's point positions (N, d).

    Returns:
        (n_nodes,) booleans.
    """
    dim = grid.dim
    corners = np.array(list(itertools.product((0, 1), repeat=dim)))[:, ::-1]
    cells = np.unique(grid.cell_of(np.asarray(x, dtype=float).reshape(-1, dim)), axis=0)
    vertices = (cells[:, None, :] + corners[None, :, :]).reshape(-1, dim)
    local = grid.node_of_lattice[flat_index(vertices, grid.nodes_per_axis)]
    flag = np.zeros(grid.node_of_lattice.max(initial=-1) + 1)
    flag[local[local >= 0]] = 1.0
    return grid.node_sum(flag) > 0.0


def node_lattice(grid) -> npt.NDArray[np.int64]:
    """The lattice position (n_nodes, d) of every local grid node."""
    x = grid.space.tabulate_dof_coordinates()[:, : grid.dim]
    return np.rint((x - grid.lower) / grid.spacing).astype(np.int64)


def small_support_map(grid, node_volume: npt.NDArray[np.float64],
                      active: npt.NDArray[np.bool_], threshold: float, reach: int = 2,
                      occupied: npt.NDArray[np.bool_] | None = None):
    """The small nodes, their sources and Q1 extrapolation weights.

    Args:
        grid: the background grid.
        node_volume: the support sum_p S_vp v_p of every local node (n_nodes,).
        active: the nodes with support (n_nodes,).
        threshold: the fraction of h^d below which an active node is small.
        reach: the largest distance (in cells, per axis) of the cell of sources.
        occupied: when given (n_nodes,), the nodes that are vertices of an occupied cell;
            an active node that is not is small too, whatever its support.

    Returns:
        nodes (n,), sources (n, 2^d) and weights (n, 2^d). A small node without a cell of
        well-supported nodes within ``reach`` keeps its own dofs, unless its support is
        below ``DROP`` of the largest: then its weights are zero (u = 0, the node is left out
        with the sliver of load it carries, as an inactive node).
    """
    dim = grid.dim
    full = float(np.prod(grid.spacing))
    scale = node_volume.max(initial=0.0)
    if grid.comm.size > 1:  # before any return: collective
        from gimpx._dolfinx import MPI

        scale = grid.comm.allreduce(float(scale), op=MPI.MAX)
    small = active & (node_volume < threshold * full)
    if occupied is not None:
        small |= active & ~occupied
    good = active & ~small
    if not small.any():
        empty = np.zeros(0, np.int64)
        return empty, np.zeros((0, 2**dim), np.int64), np.zeros((0, 2**dim))
    ijk = node_lattice(grid)
    corners = np.array(list(itertools.product((0, 1), repeat=dim)))[:, ::-1]  # axis 0 fastest
    lattice_good = np.zeros(int(np.prod(grid.nodes_per_axis)), dtype=bool)
    lattice_good[flat_index(ijk[good], grid.nodes_per_axis)] = True
    offsets = np.array(list(itertools.product(range(-reach, reach), repeat=dim)))
    first_good = int(np.argmax(good)) if good.any() else -1
    out_nodes, out_sources, out_weights = [], [], []
    for node in np.flatnonzero(small):
        p = ijk[node]
        cells = p + offsets  # candidate cells by their lower corner
        inside = np.all((cells >= 0) & (cells < grid.cells), axis=1)
        cells = cells[inside]
        vertices = cells[:, None, :] + corners[None, :, :]  # (nc, 2^d, d)
        ok = np.all(lattice_good[flat_index(vertices, grid.nodes_per_axis)], axis=1)
        if not ok.any():
            if node_volume[node] <= DROP * scale and first_good >= 0:  # u = 0: left out
                out_nodes.append(node)
                out_sources.append(np.full(2**dim, first_good))
                out_weights.append(np.zeros(2**dim))
            continue
        cells, vertices = cells[ok], vertices[ok]
        distance = np.linalg.norm(cells + 0.5 - p, axis=1)
        best = int(np.argmin(distance))
        xi = (p - cells[best]).astype(float)  # the node in the cell's local coordinates
        w = np.prod(np.where(corners == 1, xi, 1.0 - xi), axis=1)
        local = grid.node_of_lattice[flat_index(vertices[best], grid.nodes_per_axis)]
        if np.any(local < 0):  # pragma: no cover - beyond this rank's ghost layer
            continue
        out_nodes.append(node)
        out_sources.append(local)
        out_weights.append(w)
    if not out_nodes:
        empty = np.zeros(0, np.int64)
        return empty, np.zeros((0, 2**dim), np.int64), np.zeros((0, 2**dim))
    return (np.array(out_nodes, np.int64), np.array(out_sources, np.int64),
            np.array(out_weights))
