"""C1 cubic Hermite field on the background grid: the plastic multiplier of gradient plasticity.

Seed sec. 3.2: the plastic multiplier increment at a material point is Delta gamma = h^T
Delta Lambda (eq 27) with {h} Hermite shape functions, and the gradient term of K_lambda_lambda
(eq 32) needs {p}, their Laplacians. C1 continuity across cells is what makes the Laplacian
meaningful (de Borst and Muehlhaus 1992).

1D: the cubic Hermite functions of a cell of length h, local coordinate xi = (x - x_left)/h:

    H0 = 1 - 3 xi^2 + 2 xi^3,   H1 = h (xi - 2 xi^2 + xi^3),      (value / slope, left node)
    H2 = 3 xi^2 - 2 xi^3,       H3 = h (-xi^2 + xi^3),            (value / slope, right node)

with slope dofs the physical derivative d/dx. 2D/3D: their tensor products, the
Bogner-Fox-Schmit (BFS) element: 2^d dofs per vertex, the value and the mixed physical
derivatives (u, u_x, u_y, u_xy in 2D; u, u_x, u_y, u_z, u_xy, u_xz, u_yz, u_xyz in 3D), 4^d per
cell. Because every dof is a physical derivative shared by the cells of a vertex, the field is
C1 across cell faces by construction.

:class:`HermiteSpace` carries these dofs in a DOLFINx function space built from a
``basix`` custom element (point evaluations of the physical derivatives at the vertices, identity
map), so the multiplier is an ordinary ``dolfinx.fem.Function`` with DOLFINx's index map.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import basix
import basix.ufl
import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI, dolfinx
from gimpx.errors import GimpxError
from gimpx.grid import BackgroundGrid

#: physical axes differentiated by each per-vertex dof kind, in dof order
KIND_AXES: dict[int, tuple[tuple[int, ...], ...]] = {
    1: ((), (0,)),
    2: ((), (0,), (1,), (0, 1)),
    3: ((), (0,), (1,), (2,), (0, 1), (0, 2), (1, 2), (0, 1, 2)),
}
#: names of the per-vertex dof kinds, in dof order
KIND_NAMES: dict[int, tuple[str, ...]] = {
    d: tuple("u" + ("_" + "".join("xyz"[a] for a in axes) if axes else "") for axes in kinds)
    for d, kinds in KIND_AXES.items()
}

_BASIX_CELLS = {
    1: basix.CellType.interval,
    2: basix.CellType.quadrilateral,
    3: basix.CellType.hexahedron,
}


# -- 1D cubic Hermite ---------------------------------------------------------------------------
def hermite_1d(xi: npt.NDArray, h: float) -> tuple[npt.NDArray, npt.NDArray, npt.NDArray]:
    """Cubic Hermite functions of a cell of length ``h`` at local coordinates ``xi`` (N,).

    Returns values, d/dx and d2/dx2 (each (N, 4)), columns ordered value-left, slope-left,
    value-right, slope-right; slope dofs are physical derivatives (module docstring).
    """
    xi = np.asarray(xi, dtype=float)
    x2 = xi * xi
    x3 = x2 * xi
    one = np.ones_like(xi)
    values = np.stack(
        [1.0 - 3.0 * x2 + 2.0 * x3, h * (xi - 2.0 * x2 + x3), 3.0 * x2 - 2.0 * x3, h * (x3 - x2)],
        axis=-1,
    )
    d1 = np.stack(
        [
            (6.0 * x2 - 6.0 * xi) / h,
            one - 4.0 * xi + 3.0 * x2,
            (6.0 * xi - 6.0 * x2) / h,
            3.0 * x2 - 2.0 * xi,
        ],
        axis=-1,
    )
    d2 = np.stack(
        [
            (12.0 * xi - 6.0) / h**2,
            (6.0 * xi - 4.0) / h,
            (6.0 - 12.0 * xi) / h**2,
            (6.0 * xi - 2.0) / h,
        ],
        axis=-1,
    )
    return values, d1, d2


# -- tensor product (BFS) -------------------------------------------------------------------------
def cell_vertex_offsets(dim: int) -> npt.NDArray[np.int64]:
    """Lattice offsets (2^d, d) of a cell's vertices from its lower corner, axis 0 fastest."""
    k = np.arange(2**dim)
    return np.stack([(k >> a) & 1 for a in range(dim)], axis=-1).astype(np.int64)


def _factor_index(dim: int) -> npt.NDArray[np.int64]:
    """For each of the 4^d cell functions (vertex-major, then kind) the 1D Hermite column
    (0..3) used on each axis: 2 * (vertex offset) + (axis differentiated by the kind)."""
    offsets = cell_vertex_offsets(dim)
    kinds = np.array([[a in axes for a in range(dim)] for axes in KIND_AXES[dim]], dtype=np.int64)
    return (2 * offsets[:, None, :] + kinds[None, :, :]).reshape(-1, dim)


def bfs_basis(xi: npt.NDArray, h: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray, npt.NDArray]:
    """Tensor-product Hermite (BFS) functions of a cell at local coordinates ``xi`` (N, d).

    ``h``: the cell size per axis (d,). Returns values (N, 4^d), physical gradients
    (N, 4^d, d) and Laplacians (N, 4^d) (sum of pure second derivatives, the {p} of seed eq 32).
    Cell function k = vertex * 2^d + kind: vertices axis 0 fastest, kinds as :data:`KIND_AXES`.
    """
    xi = np.atleast_2d(np.asarray(xi, dtype=float))
    n, dim = xi.shape
    idx = _factor_index(dim)
    column = idx @ (4 ** np.arange(dim))  # flat outer-product index, axis 0 fastest
    tabs = [hermite_1d(xi[:, a], float(h[a])) for a in range(dim)]

    def product(which: tuple[int, ...]) -> npt.NDArray:
        """Outer product over the axes of 1D tables tabs[a][which[a]], in cell order."""
        out = tabs[0][which[0]]
        for a in range(1, dim):
            out = (tabs[a][which[a]][:, :, None] * out[:, None, :]).reshape(n, -1)
        return np.take(out, column, axis=1)

    values = product((0,) * dim)
    gradients = np.empty((*values.shape, dim))
    laplacians = np.zeros_like(values)
    for j in range(dim):
        gradients[..., j] = product(tuple(1 if a == j else 0 for a in range(dim)))
        laplacians += product(tuple(2 if a == j else 0 for a in range(dim)))
    return values, gradients, laplacians


# -- the DOLFINx space ----------------------------------------------------------------------------
def bfs_element(jacobian: npt.NDArray) -> basix.ufl._ElementBase:
    """The basix custom element whose dofs are physical derivatives on cells with the affine map
    x = x0 + J X (J a scaled signed permutation, ``jacobian`` (d, d), J[p, a] = dx_p/dX_a).

    Dofs at each reference vertex (basix order, axis 0 fastest), in the order of
    :data:`KIND_AXES`: point evaluations of d^|K| u / prod_{p in K} dx_p, written in reference
    derivatives as d/dx_p = (1 / J[p, a(p)]) d/dX_a(p). Polynomial space: full Q3 (identity
    coefficients on basix's degree-3 Legendre set). Identity map: values are not transformed.
    """
    jacobian = np.asarray(jacobian, dtype=float)
    dim = jacobian.shape[0]
    cell = _BASIX_CELLS[dim]
    ref_axis = np.argmax(np.abs(jacobian), axis=1)  # reference axis along physical axis p
    n_derivs = math.comb(2 * dim, dim)  # derivatives of order <= dim in dim variables
    nv = 2**dim
    geometry = basix.geometry(cell)
    topology = basix.topology(cell)
    x: list[list[npt.NDArray]] = [[geometry[v : v + 1].copy() for v in range(nv)]]
    M: list[list[npt.NDArray]] = [[]]
    for _ in range(nv):
        m = np.zeros((nv, 1, 1, n_derivs))
        for k, axes in enumerate(KIND_AXES[dim]):
            alpha = [0] * dim
            coefficient = 1.0
            for p in axes:
                alpha[ref_axis[p]] = 1
                coefficient /= jacobian[p, ref_axis[p]]
            m[k, 0, 0, basix.index(*alpha)] = coefficient
        M[0].append(m)
    for t in range(1, dim + 1):
        x.append([np.zeros((0, dim)) for _ in topology[t]])
        M.append([np.zeros((0, 1, 0, n_derivs)) for _ in topology[t]])
    n_poly = basix.polynomials.dim(basix.PolynomialType.legendre, cell, 3)
    return basix.ufl.custom_element(
        cell,
        [],
        np.eye(n_poly),
        x,
        M,
        dim,
        basix.MapType.identity,
        basix.SobolevSpace.H2,
        False,
        3,
        3,
    )


@dataclass
class HermiteValues:
    """Hermite functions of the cell holding each point: ``dofs`` (N, 4^d) local dof indices
    (-1 where the vertex is not on this process), ``values`` (N, 4^d) = {h} of seed eq 27,
    ``gradients`` (N, 4^d, d), ``laplacians`` (N, 4^d) = {p} of seed eq 32, all physical;
    ``cells`` (N, d) the lattice cell of each point, ``cell_index`` (N,) its flat index
    (axis 0 fastest)."""

    dofs: npt.NDArray[np.int64]
    values: npt.NDArray[np.float64]
    gradients: npt.NDArray[np.float64]
    laplacians: npt.NDArray[np.float64]
    cells: npt.NDArray[np.int64]
    cell_index: npt.NDArray[np.int64] | None = None

    def field(self, coefficients: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray, npt.NDArray]:
        """Value (N,), gradient (N, d) and Laplacian (N,) of the field with local dof values
        ``coefficients`` (e.g. ``function.x.array``) at the points: h^T Lambda (eq 27)."""
        value, gradient = self.value_and_gradient(coefficients)
        c = np.asarray(coefficients)[self.dofs]
        return value, gradient, np.einsum("nk,nk->n", self.laplacians, c)

    def value_and_gradient(self, coefficients: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
        """Value (N,) and gradient (N, d) of the field (:meth:`field` without the Laplacian).

        Args:
            coefficients: the local dof values.

        Returns:
            h^T Lambda (N,) and grad h^T Lambda (N, d).
        """
        if np.any(self.dofs < 0):
            raise GimpxError(
                "some points lie in cells whose vertices are not on this process: evaluate "
                "the Hermite field only at points of the local part of the mesh."
            )
        c = np.asarray(coefficients)[self.dofs]
        return (np.einsum("nk,nk->n", self.values, c),
                np.einsum("nkj,nk->nj", self.gradients, c))


class HermiteSpace:
    """The C1 Hermite (1D) / BFS (2D, 3D) space of the plastic multiplier on a background grid.

    Attributes: ``space`` (DOLFINx FunctionSpace of the custom element, scalar, index-map
    block size 1), ``element`` (its basix.ufl element), ``index_map``, ``block_size`` (2^d dofs
    per lattice vertex), ``kinds`` (dof kind names per vertex), ``dofs_of_lattice``
    (n_lattice_vertices, 2^d) local dof indices (-1 for vertices not on this process),
    ``mesh_cell_of_lattice_cell`` (n_lattice_cells,) local mesh cell of each lattice cell
    (axis 0 fastest; -1 if not on this process), ``jacobian`` (d, d) the common reference ->
    physical cell map. A dof value is the physical derivative it names (scale factor 1).
    """

    def __init__(self, grid: BackgroundGrid) -> None:
        self.grid = grid
        dim = grid.dim
        self.block_size = 2**dim
        self.kinds = KIND_NAMES[dim]
        mesh = grid.mesh
        n_cells = mesh.topology.index_map(dim).size_local + mesh.topology.index_map(dim).num_ghosts
        cell_x = mesh.geometry.x[:, :dim][mesh.geometry.dofmaps[0][:n_cells]]  # (c, 2^d, d)
        self.jacobian = self._common_jacobian(cell_x)
        self.element = bfs_element(self.jacobian)
        self.space = dolfinx.fem.functionspace(mesh, self.element)
        self.index_map = self.space.dofmap.index_map
        entity_dofs = self.space.element.basix_element.entity_dofs[0]
        expected = np.arange(4**dim).reshape(2**dim, 2**dim)
        if not np.array_equal(np.asarray(entity_dofs), expected):  # pragma: no cover
            raise GimpxError(
                f"unexpected vertex dof layout {entity_dofs} of the Hermite element; this "
                "basix version numbers custom element dofs differently from basix 0.11."
            )
        cell_dofs = self.space.dofmap.list[:n_cells].reshape(n_cells, 2**dim, 2**dim)
        ijk = np.rint(grid.to_grid_units(cell_x)).astype(np.int64)
        self.dofs_of_lattice = np.full(
            (int(np.prod(grid.nodes_per_axis)), 2**dim), -1, dtype=np.int64
        )
        self.dofs_of_lattice[grid.lattice_flat(ijk)] = cell_dofs
        self.mesh_cell_of_lattice_cell = np.full(int(np.prod(grid.cells)), -1, dtype=np.int64)
        lattice_cell = np.ravel_multi_index(
            tuple(ijk.min(axis=1).T), tuple(grid.cells), order="F"
        )  # axis 0 fastest
        self.mesh_cell_of_lattice_cell[lattice_cell] = np.arange(n_cells)

    def _common_jacobian(self, cell_x: npt.NDArray) -> npt.NDArray:
        """J[p, a] = dx_p / dX_a of the reference -> physical map, the same on every cell."""
        dim = self.grid.dim
        tol = 1e-9 * float(self.grid.spacing.min())
        local = np.stack([cell_x[:, 1 << a] - cell_x[:, 0] for a in range(dim)], axis=-1)
        comm = self.grid.comm
        gathered = [j for j in comm.allgather(local[:1]) if j.size]
        jacobian = gathered[0][0]
        abs_j = np.abs(jacobian)
        ref_axis = np.argmax(abs_j, axis=1)
        is_permutation = np.array_equal(np.sort(ref_axis), np.arange(dim))
        sizes = abs_j[np.arange(dim), ref_axis]
        if (
            not comm.allreduce(bool(np.all(np.abs(local - jacobian) <= tol)), op=MPI.LAND)
            or not is_permutation
            or np.count_nonzero(abs_j > tol) != dim
            or np.any(np.abs(sizes - self.grid.spacing) > tol)
        ):
            raise GimpxError(
                "the Hermite (BFS) dofs are physical derivatives shared by all cells of a "
                "vertex, which needs every cell of the mesh to map from the reference cell with "
                "the same orientation; this mesh has differently oriented cells. Build the grid "
                "with BackgroundGrid.box (dolfinx.mesh.create_interval/rectangle/box)."
            )
        return jacobian

    # -- evaluation -----------------------------------------------------------------------------
    def evaluate(self, x: npt.NDArray, cells: npt.NDArray | None = None) -> HermiteValues:
        """Hermite functions at points ``x`` (N, d) of the cell holding each point (the cell
        above on a face, the last cell on the upper boundary: BackgroundGrid.cell_of), or of
        the lattice cells ``cells`` (N, d) given (points on their closure)."""
        grid = self.grid
        x = np.asarray(x, dtype=float).reshape(-1, grid.dim)
        tol = 1e-9 * grid.spacing
        if np.any(x < grid.lower - tol) or np.any(x > grid.upper + tol):
            raise GimpxError(
                f"points lie outside the grid [{grid.lower.tolist()}, {grid.upper.tolist()}]; "
                "the Hermite field is defined on the grid only: enlarge the grid."
            )
        if cells is None:
            cells = grid.cell_of(x)
        else:
            cells = np.asarray(cells, dtype=np.int64).reshape(-1, grid.dim)
            if np.any(cells < 0) or np.any(cells >= grid.cells):
                raise GimpxError(f"cell indices must lie in [0, {grid.cells.tolist()}).")
        xi = grid.to_grid_units(x) - cells
        if np.any(xi < -1e-9) or np.any(xi > 1.0 + 1e-9):
            raise GimpxError("points do not lie in the closure of the cells given.")
        values, gradients, laplacians = bfs_basis(xi, grid.spacing)
        vertices = cells[:, None, :] + cell_vertex_offsets(grid.dim)[None, :, :]
        dofs = self.dofs_of_lattice[grid.lattice_flat(vertices)].reshape(x.shape[0], -1)
        flat = np.ravel_multi_index(tuple(cells.T), tuple(grid.cells), order="F")
        return HermiteValues(dofs, values, gradients, laplacians, cells, flat)

    # -- functions ------------------------------------------------------------------------------
    def create_function(self, name: str = "plastic_multiplier") -> dolfinx.fem.Function:
        """A zero DOLFINx Function of the space."""
        return dolfinx.fem.Function(self.space, name=name)

    def interpolate(
        self,
        derivatives: Callable[[npt.NDArray], npt.NDArray],
        out: dolfinx.fem.Function | None = None,
    ) -> dolfinx.fem.Function:
        """Set the dofs of ``out`` (a new Function if None) from ``derivatives(x)``, which gets
        lattice vertex coordinates (M, d) and returns (M, 2^d): the value and the physical
        derivatives in the order of ``kinds``. Exact for fields in Q3 on every cell."""
        if out is None:
            out = self.create_function()
        present = np.flatnonzero(self.dofs_of_lattice[:, 0] >= 0)
        coords = self.grid.lattice_coordinates(present)
        data = np.asarray(derivatives(coords), dtype=float)
        if data.shape != (present.size, self.block_size):
            raise GimpxError(
                f"the derivative function must return shape (M, {self.block_size}) with "
                f"columns {list(self.kinds)}; got {data.shape} for M = {present.size}."
            )
        out.x.array[self.dofs_of_lattice[present]] = data
        return out
