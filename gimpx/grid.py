"""The background grid: a uniform, axis-aligned DOLFINx mesh seen as a lattice of vertices.

Point location is arithmetic on the lattice (no search). The displacement lives in DOLFINx's
vector P1 Lagrange space on the mesh; ``node_of_lattice`` maps a lattice vertex to the local
node (dof block) of that space, so PETSc sees DOLFINx's own index map, owned and ghost dofs.

In parallel the grid is split into blocks of cells, one per rank (:func:`block_owners`), and
each rank also holds ``ghost_layers`` layers of its neighbours' cells, face, edge and vertex
neighbours alike, through DOLFINx's own ghosting (a custom cell partitioner): a GIMP stencil
reaches the vertices of the cells next to a particle's cell, so those vertices must be in the
rank's index map.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI, dolfinx
from gimpx.errors import GimpxError, as_float, as_int, as_vector

# peak memory of BackgroundGrid.box per cell, by dimension: VmHWM - VmRSS measured on 1e6-cell
# serial grids (1D 230 B, 2D 420 B, 3D 1000 B per cell), rounded up
GRID_BYTES_PER_CELL = {1: 300, 2: 500, 3: 1200}

_CELL_TYPES = {
    1: dolfinx.mesh.CellType.interval,
    2: dolfinx.mesh.CellType.quadrilateral,
    3: dolfinx.mesh.CellType.hexahedron,
}


@dataclass
class BackgroundGrid:
    """A uniform axis-aligned grid over a DOLFINx mesh (interval, quadrilateral, hexahedron).

    Build one with :meth:`box` or wrap your own mesh with :meth:`from_mesh` (checked to be
    uniform and axis-aligned).

    Attributes:
        mesh: the DOLFINx mesh.
        lower: the lower corner (d,).
        spacing: the cell size h per axis (d,).
        cells: cells per axis (d,).
        space: the vector P1 space of the displacement (DOLFINx).
        node_of_lattice: local node of each flat lattice vertex (-1 where this rank has none).
        cell_owner: the rank owning each flat lattice cell.
        ghost_layers: cells around a rank's block it holds as ghosts (MPI).
    """

    mesh: dolfinx.mesh.Mesh
    lower: npt.NDArray[np.float64]
    spacing: npt.NDArray[np.float64]
    cells: npt.NDArray[np.int64]
    space: dolfinx.fem.FunctionSpace = field(repr=False)
    node_of_lattice: npt.NDArray[np.int64] = field(repr=False)
    cell_owner: npt.NDArray[np.int32] = field(repr=False, default=None)  # type: ignore
    ghost_layers: int = 0

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def box(
        cls,
        lower: Sequence[float],
        upper: Sequence[float],
        cells: Sequence[int],
        comm: MPI.Comm = MPI.COMM_WORLD,
        ghost_layers: int = 1,
        cell_weights: npt.NDArray[np.float64] | None = None,
    ) -> BackgroundGrid:
        """A grid of ``cells`` (per axis) over the box [lower, upper], in 1, 2 or 3 dimensions.

        In parallel each rank owns a block of cells and holds ``ghost_layers`` layers of cells
        around it (1 suffices while particle domains stay within half a cell of their cell;
        stretched cpGIMP domains under finite strain may need 2 or more).

        Args:
            lower: the lower corner (d,).
            upper: the upper corner (d,).
            cells: cells per axis (d,).
            comm: the communicator.
            ghost_layers: layers of ghost cells around each rank's block.
            cell_weights: one weight per cell, axis 0 fastest (e.g. its particle count), to
                balance the blocks by weight instead of by cell count.

        Returns:
            The grid.

        Raises:
            GimpxError: bad corners or cells, or a grid too large for the machine's memory.
        """
        lower = as_vector(lower, "grid lower")
        upper = as_vector(upper, "grid upper")
        try:
            counts = [as_int(c, "grid cells", 1) for c in as_vector(cells, "grid cells")]
        except GimpxError:
            raise GimpxError(f"grid cells must be positive integers (got {cells!r}).") from None
        check_grid_size(counts, comm)
        cells = np.array(counts, dtype=np.int64)
        dim = lower.size
        if dim not in (1, 2, 3) or upper.size != dim or cells.size != dim:
            raise GimpxError(
                f"grid lower, upper and cells must all have 1, 2 or 3 entries "
                f"(got {lower.size}, {upper.size}, {cells.size})."
            )
        if np.any(upper <= lower):
            raise GimpxError(f"grid upper {upper.tolist()} must exceed lower {lower.tolist()}.")
        if np.any(cells < 1) or not np.all(np.equal(np.mod(cells, 1), 0)):
            raise GimpxError(f"grid cells must be positive integers (got {cells.tolist()}).")
        cells = cells.astype(np.int64)
        try:
            ghost_layers = as_int(ghost_layers, "grid ghost_layers", 1)
        except GimpxError:
            raise GimpxError(
                f"grid ghost_layers must be a positive integer (got {ghost_layers!r})."
            ) from None
        if comm.size > 1:
            owners = block_owners(cells, comm.size, cell_weights)
            mesh = _partitioned_lattice_mesh(comm, lower, upper, cells, ghost_layers, owners)
            return cls.from_mesh(mesh, ghost_layers=ghost_layers)
        if dim == 1:
            mesh = dolfinx.mesh.create_interval(comm, int(cells[0]), [lower[0], upper[0]])
        elif dim == 2:
            mesh = dolfinx.mesh.create_rectangle(
                comm, [lower, upper], cells.tolist(), _CELL_TYPES[2]
            )
        else:
            mesh = dolfinx.mesh.create_box(comm, [lower, upper], cells.tolist(), _CELL_TYPES[3])
        return cls.from_mesh(mesh)

    @classmethod
    def from_mesh(cls, mesh: dolfinx.mesh.Mesh, rtol: float = 1e-9,
                  ghost_layers: int = 0) -> BackgroundGrid:
        """Wrap a DOLFINx mesh, checking that it is a uniform axis-aligned grid.

        Args:
            mesh: an interval, quadrilateral or hexahedron mesh.
            rtol: relative tolerance of the uniformity check.
            ghost_layers: layers of neighbour cells each rank holds (0 for a mesh partitioned
                without ghosts; only matters in parallel, for the error messages).

        Returns:
            The grid.

        Raises:
            GimpxError: another cell type, or a mesh that is not a uniform lattice.
        """
        dim = mesh.topology.dim
        if _CELL_TYPES.get(dim) != mesh.topology.cell_type:
            raise GimpxError(
                f"gimpx needs an interval, quadrilateral or hexahedron mesh; got "
                f"{mesh.topology.cell_type.name} in {dim}D. Build the grid with "
                "BackgroundGrid.box or dolfinx.mesh.create_rectangle/create_box with "
                "CellType.quadrilateral/hexahedron."
            )
        if mesh.geometry.cmaps[0].degree != 1:
            raise GimpxError("the background mesh must have affine (degree 1) geometry.")
        comm = mesh.comm
        x = mesh.geometry.x[:, :dim]
        lower = _allreduce(comm, x.min(axis=0) if x.size else np.full(dim, np.inf), MPI.MIN)
        upper = _allreduce(comm, x.max(axis=0) if x.size else np.full(dim, -np.inf), MPI.MAX)
        extent = upper - lower
        cell_x = x[mesh.geometry.dofmaps[0]]  # (cells, vertices, dim)
        cmin, cmax = cell_x.min(axis=1), cell_x.max(axis=1)
        size = cmax - cmin
        h_local = size.max(axis=0) if size.size else np.zeros(dim)
        spacing = _allreduce(comm, h_local, MPI.MAX)
        tol = rtol * extent.max()
        on_corner = np.minimum(np.abs(cell_x - cmin[:, None]), np.abs(cell_x - cmax[:, None]))
        if np.any(on_corner > tol) or np.any(np.abs(size - spacing) > tol):
            raise GimpxError(
                "the background mesh is not a uniform axis-aligned grid (rotated, distorted or "
                "graded cells found). gimpx locates points by lattice arithmetic and needs "
                "equal, axis-aligned cells: use BackgroundGrid.box(lower, upper, cells)."
            )
        cells = np.rint(extent / spacing).astype(np.int64)
        n_cells = comm.allreduce(mesh.topology.index_map(dim).size_local, op=MPI.SUM)
        if int(np.prod(cells)) != n_cells or np.any(np.abs(cells * spacing - extent) > tol):
            raise GimpxError(
                f"the background mesh has {n_cells} cells but its bounding box holds "
                f"{cells.tolist()} cells of size {spacing.tolist()}: it is not a full "
                "rectangular lattice. Use BackgroundGrid.box(lower, upper, cells)."
            )
        space = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (dim,)))
        node_x = space.tabulate_dof_coordinates()[:, :dim]
        ijk = np.rint((node_x - lower) / spacing).astype(np.int64)
        node_of_lattice = np.full(int(np.prod(cells + 1)), -1, dtype=np.int64)
        node_of_lattice[flat_index(ijk, cells + 1)] = np.arange(node_x.shape[0])
        # the owner of every cell of the lattice (by the cell's lattice index)
        n_owned = mesh.topology.index_map(dim).size_local
        owned_x = cell_x[:n_owned].mean(axis=1) if n_owned else np.zeros((0, dim))
        owned_flat = flat_index(np.floor((owned_x - lower) / spacing).astype(np.int64), cells)
        cell_owner = np.zeros(int(np.prod(cells)), dtype=np.int32)
        if comm.size > 1:
            flat_parts = comm.allgather(owned_flat)
            for rank, part in enumerate(flat_parts):
                cell_owner[part] = rank
        return cls(mesh, lower, spacing, cells, space, node_of_lattice, cell_owner,
                   int(ghost_layers) if comm.size > 1 else 0)

    # -- geometry -----------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return int(self.lower.size)

    @property
    def upper(self) -> npt.NDArray[np.float64]:
        return self.lower + self.cells * self.spacing

    @property
    def nodes_per_axis(self) -> npt.NDArray[np.int64]:
        return self.cells + 1

    @property
    def comm(self) -> MPI.Comm:
        return self.mesh.comm

    def to_grid_units(self, x: npt.NDArray) -> npt.NDArray:
        """Positions in cell units, s = (x - lower) / h per axis.

        Args:
            x: positions (N, d).

        Returns:
            (N, d) positions in cells from the lower corner.
        """
        return (x - self.lower) / self.spacing

    def cell_of(self, x: npt.NDArray) -> npt.NDArray[np.int64]:
        """The cell holding each point (a point on a face goes to the cell above it; on the
        upper boundary, to the last cell).

        Args:
            x: positions (N, d).

        Returns:
            Lattice indices of the cells (N, d).
        """
        ijk = np.floor(self.to_grid_units(x)).astype(np.int64)
        return np.clip(ijk, 0, self.cells - 1)

    def node_sum(self, values: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Node values summed over the ranks that share each node (ghost contributions added to
        the owner, then copied back): the global sum.

        Args:
            values: values per local node (n_nodes,) or (n_nodes, k).

        Returns:
            The summed values, of the same shape (the input itself in serial).
        """
        if self.comm.size == 1:
            return values
        imap = self.space.dofmap.index_map
        bs = 1 if values.ndim == 1 else int(values.shape[1])
        vector = dolfinx.la.vector(imap, bs)
        vector.array[:] = values.ravel()
        vector.scatter_reverse(dolfinx.la.InsertMode.add)
        vector.scatter_forward()
        return vector.array.reshape(values.shape).copy()

    def flat_cell_of(self, x: npt.NDArray) -> npt.NDArray[np.int64]:
        """The flat lattice index (axis 0 fastest) of the cell holding each point.

        Args:
            x: positions (N, d).

        Returns:
            Flat cell indices (N,).
        """
        return flat_index(self.cell_of(x), self.cells)

    def owner_of(self, x: npt.NDArray) -> npt.NDArray[np.int32]:
        """The rank owning the cell that holds each point.

        Args:
            x: positions (N, d).

        Returns:
            Ranks (N,) (all 0 in serial).
        """
        return self.cell_owner[self.flat_cell_of(x)]

    def lattice_flat(self, ijk: npt.NDArray) -> npt.NDArray[np.int64]:
        """Flat lattice vertex indices, axis 0 fastest.

        Args:
            ijk: vertex lattice indices (..., d).

        Returns:
            Flat indices (...).
        """
        return flat_index(ijk, self.nodes_per_axis)

    def lattice_coordinates(self, flat: npt.NDArray) -> npt.NDArray[np.float64]:
        """The coordinates of lattice vertices.

        Args:
            flat: flat vertex indices (n,).

        Returns:
            Coordinates (n, d).
        """
        ijk = np.stack(np.unravel_index(flat, tuple(self.nodes_per_axis[::-1]))[::-1], axis=-1)
        return self.lower + ijk * self.spacing

    def plane_lattice_nodes(self, axis: int, position: float) -> npt.NDArray[np.int64]:
        """The lattice vertices on the grid plane x[axis] = position.

        Args:
            axis: the plane's normal axis.
            position: its coordinate (a grid plane: lower + k h).

        Returns:
            Flat vertex indices (n,).

        Raises:
            GimpxError: the axis does not exist or the position is not a grid plane.
        """
        if not 0 <= axis < self.dim:
            raise GimpxError(f"axis {axis} does not exist on a {self.dim}D grid.")
        position = as_float(position, f"the grid plane position x[{axis}]")
        s = (position - self.lower[axis]) / self.spacing[axis]
        k = int(np.rint(s))
        if abs(s - k) > 1e-9 or not 0 <= k <= self.cells[axis]:
            planes = self.lower[axis] + self.spacing[axis] * np.array([0, self.cells[axis]])
            raise GimpxError(
                f"x[{axis}] = {position} is not a grid plane: planes lie at "
                f"{self.lower[axis]} + k*{self.spacing[axis]} for k = 0..{self.cells[axis]} "
                f"(from {planes[0]} to {planes[1]})."
            )
        ranges = [np.arange(n) for n in self.nodes_per_axis]
        ranges[axis] = np.array([k])
        mesh_ijk = np.stack(np.meshgrid(*ranges, indexing="ij"), axis=-1).reshape(-1, self.dim)
        return self.lattice_flat(mesh_ijk)


def available_memory() -> int | None:
    """Bytes of memory the machine can give a new allocation (``MemAvailable`` of
    /proc/meminfo, else the free physical pages), or None when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def grid_memory_estimate(cells: Sequence[int]) -> int:
    """Estimated peak bytes of :meth:`BackgroundGrid.box` for ``cells`` (per axis): the mesh,
    the vector P1 space and the lattice maps (:data:`GRID_BYTES_PER_CELL` per cell).

    Args:
        cells: cells per axis (1, 2 or 3 Python ints; any size, no overflow).

    Returns:
        The estimate in bytes.
    """
    per_cell = GRID_BYTES_PER_CELL.get(len(cells), GRID_BYTES_PER_CELL[3])
    return per_cell * math.prod(int(c) for c in cells)


def check_grid_size(cells: Sequence[int], comm: MPI.Comm = MPI.COMM_WORLD,
                    available: int | None = None) -> None:
    """Refuse a grid whose construction would not fit in memory, before DOLFINx allocates it.

    Collective: rank 0 reads the available memory and decides for all ranks (in parallel
    rank 0 builds the whole lattice before it is distributed).

    Args:
        cells: cells per axis (positive Python ints).
        comm: the grid's communicator.
        available: bytes available (default: :func:`available_memory`; no check if unknown).

    Raises:
        GimpxError: the estimate exceeds the available memory, with both and the fix.
    """
    if available is None:
        available = available_memory() if comm.rank == 0 else None
        if comm.size > 1:
            available = comm.bcast(available, root=0)
    if available is None:
        return
    estimate = grid_memory_estimate(cells)
    if estimate > available:
        total = math.prod(int(c) for c in cells)
        fit = max(int(available // GRID_BYTES_PER_CELL.get(len(cells), GRID_BYTES_PER_CELL[3])),
                  1)
        raise GimpxError(
            f"a grid of {[int(c) for c in cells]} cells ({total:.3g} cells) needs about "
            f"{_bytes(estimate)} to build, but this machine has {_bytes(available)} available: "
            f"use fewer cells (at most about {fit:.3g} in total here, i.e. coarser cells or a "
            "smaller grid) or run on a machine with more memory."
        )


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024.0 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} PiB"  # pragma: no cover


def process_grid(cells: npt.NDArray[np.int64], parts: int) -> npt.NDArray[np.int64]:
    """Blocks per axis (product ``parts``) that cut the fewest cell faces: the process grid of
    :func:`block_owners` (like MPI_Dims_create, weighted by the lattice's shape)."""
    dim = cells.size
    best, best_cost = None, np.inf

    def factorisations(n: int, k: int):
        if k == 1:
            yield (n,)
            return
        for f in range(1, n + 1):
            if n % f == 0:
                for rest in factorisations(n // f, k - 1):
                    yield (f, *rest)

    total = float(np.prod(cells))
    for dims in factorisations(parts, dim):
        dims_arr = np.array(dims)
        if np.any(dims_arr > cells):
            continue
        cost = float(np.sum((dims_arr - 1) * total / cells))
        if cost < best_cost:
            best, best_cost = dims_arr, cost
    if best is None:
        raise GimpxError(
            f"a grid of {cells.tolist()} cells cannot be split among {parts} MPI ranks (each "
            "rank needs at least one cell): use fewer ranks or more cells."
        )
    return best


def block_owners(cells: npt.NDArray[np.int64], parts: int,
                 weights: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.int32]:
    """Owning rank of every lattice cell (flat, axis 0 fastest): the lattice cut into
    ``process_grid`` blocks, ranks numbered axis 0 fastest. Without ``weights`` the blocks hold
    equal numbers of cells (within one per axis); with them (one per cell) each axis is cut at
    equal shares of its marginal weight, every block keeping at least one cell."""
    dims = process_grid(cells, parts)
    n = int(np.prod(cells))
    ijk = np.stack(np.unravel_index(np.arange(n), tuple(cells[::-1]))[::-1], axis=-1)
    if weights is None:
        block = ((2 * ijk + 1) * dims) // (2 * cells)  # block sizes differ by at most one
        return flat_index(block, dims).astype(np.int32)
    weights = np.asarray(weights, dtype=float)
    if weights.shape != (n,) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise GimpxError(f"cell_weights must hold {n} finite values >= 0, one per cell.")
    shaped = weights.reshape(tuple(cells[::-1]))
    block = np.empty_like(ijk)
    for axis in range(cells.size):
        others = tuple(a for a in range(cells.size) if a != cells.size - 1 - axis)
        marginal = shaped.sum(axis=others) if others else shaped
        marginal = marginal + 1e-9 * max(float(marginal.sum()), 1.0) / marginal.size
        cumulative = np.cumsum(marginal)
        shares = cumulative[-1] * np.arange(1, dims[axis]) / dims[axis]
        # the first cell of the next block: the first whose weight is mostly past the share
        cuts = np.searchsorted(cumulative - 0.5 * marginal, shares, side="left")
        cuts = np.maximum(cuts, np.arange(1, dims[axis]))  # at least one cell per block
        cuts = np.minimum(cuts, cells[axis] - dims[axis] + np.arange(1, dims[axis]))
        cuts = np.maximum.accumulate(cuts) if cuts.size else cuts
        block[:, axis] = np.searchsorted(cuts, ijk[:, axis], side="right")
    return flat_index(block, dims).astype(np.int32)


def ghost_destinations(cells: npt.NDArray[np.int64], owners: npt.NDArray[np.int32],
                       layers: int) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """Per lattice cell: its owner first, then every other rank owning a cell within
    ``layers`` cells of it (Chebyshev distance), as an adjacency list (data, offsets)."""
    dim = cells.size
    shape = tuple(cells[::-1])  # numpy order: last axis is lattice axis 0
    grid_owner = owners.reshape(shape)
    padded = np.pad(grid_owner, layers, constant_values=-1)
    flat = np.arange(owners.size).reshape(shape)
    pairs = []
    for shift in np.ndindex(*([2 * layers + 1] * dim)):
        window = tuple(slice(s, s + n) for s, n in zip(shift, shape, strict=True))
        neighbour = padded[window]
        keep = (neighbour >= 0) & (neighbour != grid_owner)
        pairs.append(np.stack([flat[keep], neighbour[keep]], axis=-1))
    pairs = np.unique(np.concatenate(pairs), axis=0)
    counts = np.bincount(pairs[:, 0], minlength=owners.size) + 1
    offsets = np.r_[0, np.cumsum(counts)].astype(np.int32)
    data = np.empty(offsets[-1], dtype=np.int32)
    data[offsets[:-1]] = owners
    fill = offsets[:-1] + 1  # next free slot of each cell
    order = np.argsort(pairs[:, 0], kind="stable")
    cell_of_pair = pairs[order, 0]
    rank_in_cell = np.arange(order.size) - np.searchsorted(cell_of_pair, cell_of_pair)
    data[fill[cell_of_pair] + rank_in_cell] = pairs[order, 1]
    return data, offsets


def _partitioned_lattice_mesh(comm: MPI.Comm, lower, upper, cells: npt.NDArray[np.int64],
                              layers: int, owners: npt.NDArray[np.int32]) -> dolfinx.mesh.Mesh:
    """The lattice mesh distributed by :func:`block_owners` with ``layers`` ghost layers.

    Rank 0 builds the cells in lattice order with create_rectangle's vertex order, so the
    partitioner can read each cell's lattice position from its index; every rank gets its
    block plus the ghost cells (DOLFINx builds the index maps)."""
    import basix.ufl
    import ufl

    dim = cells.size
    nodes = cells + 1
    if comm.rank == 0:
        axes = [np.linspace(lower[a], upper[a], int(nodes[a])) for a in range(dim)]
        x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).transpose(
            *range(dim - 1, -1, -1), dim).reshape(-1, dim)
        ijk = np.stack(np.unravel_index(np.arange(int(np.prod(cells))), tuple(cells[::-1]))[::-1],
                       axis=-1)
        corners = np.array(list(np.ndindex(*([2] * dim))))  # last axis fastest
        if dim == 3:
            corners = corners[:, ::-1]  # create_box: axis 0 fastest
        topology = flat_index(ijk[:, None, :] + corners[None, :, :], nodes)
    else:
        x = np.zeros((0, dim))
        topology = np.zeros((0, 2 ** dim), dtype=np.int64)

    def partition(comm_, n_parts, cell_types, local_cells):
        n_local = np.asarray(local_cells[0]).size // (2 ** dim)
        if n_local == 0:
            return dolfinx.graph.adjacencylist(np.zeros(0, np.int32),
                                               np.zeros(1, np.int32))._cpp_object
        data, offsets = ghost_destinations(cells, owners, layers)
        return dolfinx.graph.adjacencylist(data, offsets)._cpp_object

    name = {1: "interval", 2: "quadrilateral", 3: "hexahedron"}[dim]
    element = ufl.Mesh(basix.ufl.element("Lagrange", name, 1, shape=(dim,)))
    return dolfinx.mesh.create_mesh(comm, topology.astype(np.int64), element, x, partition)


def _allreduce(comm, values: npt.NDArray, op) -> npt.NDArray[np.float64]:
    """Element-wise reduction of a small float array over all ranks."""
    out = np.array(values, dtype=np.float64)
    comm.Allreduce(MPI.IN_PLACE, out, op=op)
    return out


def flat_index(ijk: npt.NDArray, nodes_per_axis: npt.NDArray) -> npt.NDArray[np.int64]:
    """Flat index of lattice positions ``ijk`` (..., d) on a lattice of ``nodes_per_axis``
    points per axis (axis 0 fastest): vertices with cells + 1, cells with cells."""
    flat = np.zeros(ijk.shape[:-1], dtype=np.int64)
    stride = 1
    for axis in range(ijk.shape[-1]):
        flat += ijk[..., axis] * stride
        stride *= int(nodes_per_axis[axis])
    return flat
