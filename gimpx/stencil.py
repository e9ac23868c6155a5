"""Particle stencils: the grid nodes each particle's weights reach, their weights and gradients.

Built once per load step from the particle positions and domains at the start of the step
(seed sec. 2.2): locate (arithmetic), weigh (closed form, vectorised), and map to dofs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx.basis.gimp import (
    SCHEMES,
    gimp_weights_1d,
    stencil_offsets,
    stencil_start,
    stencil_width,
    tensor_weights,
)
from gimpx.dispatch import numba, use_compiled
from gimpx.errors import GimpxError
from gimpx.grid import BackgroundGrid
from gimpx.points import MaterialPoints


@dataclass
class Stencil:
    """The grid nodes each particle's weights reach, with the weights and their gradients.

    Attributes:
        scheme: "mpm", "ugimp" or "cpgimp".
        widths: stencil width (nodes) per axis.
        first: the flat lattice index of each point's first stencil node (N,): the key of
            its stencil group.
        lattice_offsets: the flat lattice offset of each stencil node from the first (nn,)
            (``lattice`` = first + lattice_offsets, formed on use).
        active: each point's stencil nodes with a nonzero weight or gradient, bit k for node
            k (N,); -1 (all) for more than 63 nodes. Only their pairs enter the matrix
            pattern: a uGIMP domain inside one cell weighs 2 of its 3 nodes per axis.
        nodes: local node indices (N, nn).
        weights: S_vp (N, nn) (seed eqs 1-5).
        gradients: grad S_vp (N, nn, d).
        node_volume: sum_p S_vp v_p per local node, over all ranks (n_nodes,).
        comm: the grid's communicator.
    """

    scheme: str
    widths: list[int]
    first: npt.NDArray[np.int64]
    lattice_offsets: npt.NDArray[np.int64]
    active: npt.NDArray[np.int64]
    nodes: npt.NDArray[np.int64]
    weights: npt.NDArray[np.float64]
    gradients: npt.NDArray[np.float64]
    node_volume: npt.NDArray[np.float64]  # sum_p S_vp v_p over all ranks
    comm: object = None

    @property
    def lattice(self) -> npt.NDArray[np.int64]:
        """The flat lattice indices of each point's stencil nodes (N, nn), formed on use
        (the solver needs only ``first``; storing them all would write N nn more integers
        per load step)."""
        return self.first[:, None] + self.lattice_offsets[None, :]

    @property
    def nodes_per_point(self) -> int:
        return int(self.nodes.shape[1])

    def active_nodes(self, rtol: float = 1e-8) -> npt.NDArray[np.bool_]:
        """Local nodes with particle support (sum_p S_vp v_p > rtol * max): the active grid.

        Args:
            rtol: the relative support below which a node is inactive.

        Returns:
            (n_nodes,) bool.

        Without stabilisation a node whose support holds a sliver of material below ``rtol``
        (1e-8) of the best-supported node's is left out, with the little load it carries: its
        row would make the stiffness singular to the Newton tolerance. With the ghost penalty
        every supported node is kept (rtol = 0)."""
        scale = self.node_volume.max(initial=0.0)
        if self.comm is not None and self.comm.size > 1:
            from gimpx._dolfinx import MPI

            scale = self.comm.allreduce(float(scale), op=MPI.MAX)
        return self.node_volume > rtol * scale

    def interpolate(self, nodal: npt.NDArray) -> npt.NDArray:
        """Values at the points of a nodal field, u_p = sum_v S_vp u_v (seed eq 8).

        Args:
            nodal: the field at the local nodes (n_nodes, k).

        Returns:
            (N, k) values at the points.
        """
        return np.einsum("pa,pak->pk", self.weights, nodal[self.nodes])

    def gradient(self, nodal: npt.NDArray, compiled: bool | None = None) -> npt.NDArray:
        """Gradients at the points of a nodal field, sum_v u_v (x) grad S_vp (seed eq 9).

        Args:
            nodal: the field at the local nodes (n_nodes, k).
            compiled: the compiled pass over the points (True), the numpy reference
                :func:`point_gradient_numpy` (False), or by size (None).

        Returns:
            (N, k, d) gradients at the points.
        """
        return point_gradient(self.gradients, self.nodes, nodal, compiled)


def point_gradient_numpy(gradients: npt.NDArray[np.float64], nodes: npt.NDArray[np.int64],
                         nodal: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The gradient at the points of a nodal field (numpy reference):
    g[p, k, j] = sum_a u[nodes[p, a], k] dS_a/dx_j (seed eq 9).

    Args:
        gradients: the basis gradients at the points (N, nn, d).
        nodes: the local stencil nodes (N, nn).
        nodal: the field at the local nodes (n_nodes, k).

    Returns:
        (N, k, d).
    """
    return np.einsum("paj,pak->pkj", gradients, nodal[nodes])


def point_gradient(gradients: npt.NDArray[np.float64], nodes: npt.NDArray[np.int64],
                   nodal: npt.NDArray[np.float64],
                   compiled: bool | None = None) -> npt.NDArray[np.float64]:
    """:func:`point_gradient_numpy` in one compiled pass over the points for large problems
    (no (N, nn, k) gather of the nodal values).

    Args:
        gradients, nodes, nodal: as :func:`point_gradient_numpy`.
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size (:func:`gimpx.dispatch.use_compiled`).

    Returns:
        (N, k, d).
    """
    nodal = np.asarray(nodal)
    if nodal.ndim != 2 or not use_compiled(gradients.shape[0], compiled):
        return point_gradient_numpy(gradients, nodes, nodal)
    n, _, d = gradients.shape
    out = np.empty((n, nodal.shape[1], d))
    _point_gradient(np.ascontiguousarray(gradients, dtype=float), np.ascontiguousarray(nodes),
                    np.ascontiguousarray(nodal, dtype=float), out)
    return out


def check_points_in_grid(grid: BackgroundGrid, points: MaterialPoints, step: int | None = None):
    """Raise a GimpxError when a particle centre lies outside the grid (domains are cut to
    the grid, eq 1). Collective: every rank raises when any rank finds one."""
    from gimpx.parallel import collectively

    with collectively(grid.comm):
        _check_points_in_grid(grid, points, step)


def _check_points_in_grid(grid: BackgroundGrid, points: MaterialPoints, step: int | None):
    tol = 1e-12 * grid.spacing
    if use_compiled(points.count, None) and not _count_outside(
            np.ascontiguousarray(points.x, dtype=float), grid.lower - tol, grid.upper + tol):
        return  # (one pass without temporaries; the message is the numpy path's)
    out = np.any((points.x < grid.lower - tol) | (points.x > grid.upper + tol), axis=1)
    out |= ~np.all(np.isfinite(points.x), axis=1)
    if np.any(out):
        when = f" at load step {step}" if step is not None else ""
        first = np.flatnonzero(out)[:3]
        raise GimpxError(
            f"{int(out.sum())} material point(s) (ids {points.ids[first].tolist()}"
            f"{'...' if out.sum() > 3 else ''}) lie outside the background grid{when}, "
            f"which spans {grid.lower.tolist()} to {grid.upper.tolist()}: extend the grid to "
            "cover everywhere the material can move."
        )


def build_stencil(grid: BackgroundGrid, points: MaterialPoints, scheme: str,
                  recycle: Stencil | None = None) -> Stencil:
    """Locate the points and compute their weights and gradients (seed eqs 1-5). Collective
    in parallel (the node volumes are summed over the ranks).

    Args:
        grid: the background grid.
        points: the particles (their centres and domain half-widths).
        scheme: "mpm", "ugimp" or "cpgimp".
        recycle: a stencil that is no longer needed (the last load step's): its arrays of
            the right shapes are handed over and written anew (:func:`_recycled`), so that
            a load step reuses the last step's memory instead of fresh pages, which the
            system faults and zeroes on their first write (1e6 2D uGIMP points: 0.126 s
            for a fresh stencil against 0.095 s recycled, docs/performance.md 3b).
            ``recycle`` keeps empty arrays in their place. None: new arrays.

    Returns:
        The :class:`Stencil` of every point.

    Raises:
        GimpxError: a point outside the grid, or a stencil beyond the ghost layers (MPI).
    """
    from gimpx.parallel import collectively

    check_points_in_grid(grid, points)
    a_max = largest_half_width(points.half_width, grid.spacing)
    if grid.comm.size > 1:  # one stencil width on every rank
        from gimpx._dolfinx import MPI

        a_max = grid.comm.allreduce(a_max, op=MPI.MAX)
    with collectively(grid.comm):  # no collective calls inside
        stencil = _local_stencil(grid, points, scheme, a_max, recycle=recycle)
    stencil.node_volume = grid.node_sum(stencil.node_volume)
    stencil.comm = grid.comm
    return stencil


def largest_half_width(half_width: npt.NDArray[np.float64], spacing: npt.NDArray[np.float64],
                       compiled: bool | None = None) -> float:
    """The largest domain half-width in cells, max_p,i a_pi / h_i (0 without points).

    Args:
        half_width: the domain half-widths (N, d).
        spacing: the cell size per axis (d,).
        compiled: True / False to force the compiled pass / numpy; None chooses by size.

    Returns:
        The maximum (NaN if any ratio is NaN).
    """
    if not use_compiled(half_width.shape[0], compiled):
        return float((half_width / spacing).max(initial=0.0))
    return float(_largest_ratio(np.ascontiguousarray(half_width, dtype=float),
                                np.asarray(spacing, dtype=float)))


def _local_stencil(grid: BackgroundGrid, points: MaterialPoints, scheme: str,
                   a_max: float, compiled: bool | None = None,
                   recycle: Stencil | None = None) -> Stencil:
    """The stencils of this rank's points; ``a_max``: the largest domain half-width in cells
    over all ranks (it sets the stencil width). ``compiled``: the compiled kernel
    (:func:`_weigh`, one pass over the points) or the numpy reference; None: by size.
    ``recycle``: a stencil whose arrays the compiled pass may write into
    (:func:`build_stencil`)."""
    if scheme not in SCHEMES:
        raise GimpxError(f"unknown scheme '{scheme}'; use one of {', '.join(SCHEMES)}.")
    width = stencil_width(scheme, a_max)
    widths = [min(width, int(n) + 1) for n in grid.cells]
    if use_compiled(points.count, compiled):
        return _compiled_stencil(grid, points, scheme, widths, recycle)
    s = grid.to_grid_units(points.x)
    a = points.half_width / grid.spacing
    if scheme != "mpm" and np.any(a <= 0.0):
        raise _not_positive()
    starts, w1, g1 = [], [], []
    for axis in range(grid.dim):
        n_cells = int(grid.cells[axis])
        start = stencil_start(s[:, axis], a[:, axis], scheme, widths[axis], n_cells)
        weight, grad = gimp_weights_1d(
            s[:, axis], a[:, axis], start, widths[axis], scheme, n_cells
        )
        starts.append(start)
        w1.append(weight)
        g1.append(grad / grid.spacing[axis])
    weights, gradients = tensor_weights(w1, g1)
    offsets = stencil_offsets(widths)
    ijk = np.stack(starts, axis=-1)[:, None, :] + offsets[None, :, :]
    lattice = grid.lattice_flat(ijk)
    nodes = grid.node_of_lattice[lattice]
    if np.any(nodes < 0):
        raise _beyond_ghosts(grid)
    n_nodes = grid.space.dofmap.index_map.size_local + grid.space.dofmap.index_map.num_ghosts
    node_volume = np.bincount(
        nodes.ravel(), weights=(weights * points.volume[:, None]).ravel(), minlength=n_nodes
    )
    return Stencil(scheme, widths, lattice[:, 0].copy(), lattice_offsets(grid, widths),
                   active_mask(weights, gradients), nodes, weights, gradients, node_volume)


def active_mask(weights: npt.NDArray[np.float64],
                gradients: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Each point's stencil nodes with a nonzero weight or gradient, as bits (N,): bit k for
    node k; -1 (every node) for stencils of more than 63 nodes (numpy reference of the
    compiled kernels' ``active``).

    Args:
        weights: S_vp (N, nn).
        gradients: grad S_vp (N, nn, d).

    Returns:
        (N,) int64.
    """
    n, nn = weights.shape
    if nn > 63:
        return np.full(n, -1, dtype=np.int64)
    nonzero = (weights != 0.0) | np.any(gradients != 0.0, axis=2)
    return (nonzero.astype(np.int64) << np.arange(nn, dtype=np.int64)).sum(axis=1)


def lattice_offsets(grid: BackgroundGrid, widths: list[int]) -> npt.NDArray[np.int64]:
    """The flat lattice offset of each stencil node from the stencil's first (nn,), axis 0
    fastest (:func:`gimpx.basis.gimp.stencil_offsets`)."""
    stride = np.cumprod(np.r_[1, grid.nodes_per_axis[:-1]]).astype(np.int64)
    return stencil_offsets(widths).astype(np.int64) @ stride


def _not_positive() -> GimpxError:
    """The error of a GIMP point without a positive domain half-width."""
    return GimpxError("GIMP needs positive domain half-widths; use scheme 'mpm' for points.")


def _beyond_ghosts(grid: BackgroundGrid) -> GimpxError:
    """The error of a stencil that reaches nodes this rank does not hold."""
    layers = grid.ghost_layers
    return GimpxError(
        f"a particle stencil reaches grid nodes beyond this rank's {layers} ghost layer(s) "
        "of cells (particle domains larger than the ghost layers, or a mesh partitioned "
        "without ghost cells): build the grid with BackgroundGrid.box(..., ghost_layers="
        f"{layers + 1}) (TOML: grid.ghost_layers = {layers + 1})."
    )


def _recycled(recycle: Stencil | None, name: str, shape: tuple[int, ...],
              dtype) -> npt.NDArray:
    """An array for a new stencil: ``recycle``'s array ``name`` when it has this shape and
    dtype and owns its memory (not a view, which would write through to another array),
    handed over (``recycle`` keeps an empty array of the same trailing shape, so that a
    late read of it fails instead of seeing the new values); else a new empty one.

    Args:
        recycle: the stencil no longer needed, or None.
        name: the attribute (``weights``, ``gradients``, ``nodes``, ``first``, ``active``).
        shape: the new array's shape.
        dtype: its dtype.

    Returns:
        The array, its contents undefined.
    """
    old = None if recycle is None else getattr(recycle, name, None)
    if (isinstance(old, np.ndarray) and old.shape == shape and old.dtype == dtype
            and old.base is None and old.flags.c_contiguous and old.flags.writeable):
        setattr(recycle, name, np.empty((0,) + shape[1:], dtype=dtype))
        return old
    return np.empty(shape, dtype=dtype)


def _compiled_stencil(grid: BackgroundGrid, points: MaterialPoints, scheme: str,
                      widths: list[int], recycle: Stencil | None = None) -> Stencil:
    """The numpy path of :func:`_local_stencil` in one compiled pass over the points
    (:func:`_weigh`): the same grid units s = (x - lower) / h and a = half_width / h, starts,
    weights (eqs 1, 3, 5), gradients (eqs 2, 4), first lattice node and local nodes, and
    node volumes; into ``recycle``'s arrays where they fit (:func:`_recycled`)."""
    n, d = points.x.shape
    nn = int(np.prod(widths))
    n_nodes = grid.space.dofmap.index_map.size_local + grid.space.dofmap.index_map.num_ghosts
    weights = _recycled(recycle, "weights", (n, nn), np.float64)
    gradients = _recycled(recycle, "gradients", (n, nn, d), np.float64)
    first = _recycled(recycle, "first", (n,), np.int64)
    active = _recycled(recycle, "active", (n,), np.int64)
    nodes = _recycled(recycle, "nodes", (n, nn), np.int64)
    node_volume = np.zeros(n_nodes)
    weigh = _weigh_2d if d == 2 else _weigh_3d if d == 3 else _weigh
    missing = weigh(np.ascontiguousarray(points.x, dtype=float),
                     np.ascontiguousarray(points.half_width, dtype=float),
                     np.asarray(grid.lower, dtype=float), scheme == "mpm",
                     np.asarray(widths, dtype=np.int64), np.asarray(grid.cells, dtype=np.int64),
                     np.asarray(grid.spacing, dtype=float),
                     np.asarray(grid.nodes_per_axis, dtype=np.int64),
                     np.ascontiguousarray(grid.node_of_lattice, dtype=np.int64),
                     np.ascontiguousarray(points.volume, dtype=float),
                     weights, gradients, first, active, nodes, node_volume)
    if missing < 0:
        raise _not_positive()
    if missing:
        raise _beyond_ghosts(grid)
    return Stencil(scheme, widths, first, lattice_offsets(grid, widths), active, nodes,
                   weights, gradients, node_volume)


if numba is not None:

    @numba.njit(cache=True)
    def _antiderivative(t):  # pragma: no cover - compiled
        """gimpx.basis.gimp.hat_antiderivative of one value."""
        t = min(max(t, -1.0), 1.0)
        if t < 0.0:
            return 0.5 * (t + 1.0) ** 2
        return 1.0 - 0.5 * (1.0 - t) ** 2

    @numba.njit(cache=True)
    def _hat(t):  # pragma: no cover - compiled
        return max(0.0, 1.0 - abs(t))

    @numba.njit(cache=True)
    def _count_outside(x, lo, hi):  # pragma: no cover - compiled
        """The number of coordinates outside [lo, hi] per axis, or not finite."""
        n, d = x.shape
        count = 0
        for p in range(n):
            for axis in range(d):
                if not (lo[axis] <= x[p, axis] <= hi[axis]) or not np.isfinite(x[p, axis]):
                    count += 1
        return count

    @numba.njit(cache=True)
    def _largest_ratio(half_width, spacing):  # pragma: no cover - compiled
        """max(0, max_p,i half_width[p, i] / spacing[i]), NaN if any ratio is NaN."""
        n, d = half_width.shape
        out = 0.0
        for p in range(n):
            for axis in range(d):
                r = half_width[p, axis] / spacing[axis]
                if r != r:
                    return r
                if r > out:
                    out = r
        return out

    @numba.njit(cache=True, inline="always")
    def _axis_weights(sp, ap, mpm, w, n_cells, h, st, w1, g1):  # pragma: no cover
        """The 1D weights and gradients of one point on one axis, from its stencil start st
        (eqs 1-5, as :func:`_weigh`)."""
        if mpm:
            for k in range(w):
                w1[k] = _hat(sp - (st + k))
                g1[k] = (-1.0 if k == 0 else 1.0) / h
            return
        lo = max(sp - ap, 0.0)
        hi = min(sp + ap, float(n_cells))
        inv = 1.0 / (hi - lo)
        for k in range(w):
            node = st + k
            t_lo, t_hi = lo - node, hi - node
            w1[k] = (_antiderivative(t_hi) - _antiderivative(t_lo)) * inv
            g1[k] = (_hat(t_hi) - _hat(t_lo)) * inv / h

    @numba.njit(cache=True)
    def _weigh_2d(x, half_width, lower, mpm, widths, cells, spacing, nodes_per_axis,
                  node_of_lattice, volume, weights, gradients, first_nodes, active, nodes,
                  node_volume):  # pragma: no cover - compiled
        """:func:`_weigh` for d = 2 with the two axes written out (the generic loops over a
        run-time dimension cost 1.5-1.8x as much at 1e6 points); the same values."""
        n = x.shape[0]
        if not mpm:
            for p in range(n):
                for axis in range(2):
                    if half_width[p, axis] / spacing[axis] <= 0.0:
                        return -1
        wx, wy = widths[0], widths[1]
        w1x, g1x = np.empty(wx), np.empty(wx)
        w1y, g1y = np.empty(wy), np.empty(wy)
        nx = nodes_per_axis[0]
        missing = 0
        for p in range(n):
            # (each axis written out: through _axis_weights this loop costs 1.4x as much)
            hx = spacing[0]
            sp = (x[p, 0] - lower[0]) / hx
            ap = half_width[p, 0] / hx
            first = np.floor(sp) if mpm else np.floor(max(sp - ap, 0.0))
            st0 = min(max(np.int64(first), 0), max(cells[0] + 1 - wx, 0))
            if mpm:
                for k in range(wx):
                    w1x[k] = _hat(sp - (st0 + k))
                    g1x[k] = (-1.0 if k == 0 else 1.0) / hx
            else:
                lo = max(sp - ap, 0.0)
                hi = min(sp + ap, float(cells[0]))
                inv = 1.0 / (hi - lo)
                for k in range(wx):
                    t_lo, t_hi = lo - (st0 + k), hi - (st0 + k)
                    w1x[k] = (_antiderivative(t_hi) - _antiderivative(t_lo)) * inv
                    g1x[k] = (_hat(t_hi) - _hat(t_lo)) * inv / hx
            hy = spacing[1]
            sp = (x[p, 1] - lower[1]) / hy
            ap = half_width[p, 1] / hy
            first = np.floor(sp) if mpm else np.floor(max(sp - ap, 0.0))
            st1 = min(max(np.int64(first), 0), max(cells[1] + 1 - wy, 0))
            if mpm:
                for k in range(wy):
                    w1y[k] = _hat(sp - (st1 + k))
                    g1y[k] = (-1.0 if k == 0 else 1.0) / hy
            else:
                lo = max(sp - ap, 0.0)
                hi = min(sp + ap, float(cells[1]))
                inv = 1.0 / (hi - lo)
                for k in range(wy):
                    t_lo, t_hi = lo - (st1 + k), hi - (st1 + k)
                    w1y[k] = (_antiderivative(t_hi) - _antiderivative(t_lo)) * inv
                    g1y[k] = (_hat(t_hi) - _hat(t_lo)) * inv / hy
            first_node = st0 + st1 * nx
            first_nodes[p] = first_node
            v = volume[p]
            k = 0
            mask = 0
            for j in range(wy):  # (axis 0 fastest, as tensor_weights)
                for i in range(wx):
                    weight = w1x[i] * w1y[j]
                    gx, gy = g1x[i] * w1y[j], w1x[i] * g1y[j]
                    weights[p, k] = weight
                    gradients[p, k, 0] = gx
                    gradients[p, k, 1] = gy
                    if k < 63 and (weight != 0.0 or gx != 0.0 or gy != 0.0):
                        mask |= 1 << k
                    flat = first_node + i + j * nx
                    node = node_of_lattice[flat]
                    nodes[p, k] = node
                    if node < 0:
                        missing += 1
                    else:
                        node_volume[node] += weight * v
                    k += 1
            active[p] = mask if k <= 63 else -1
        return missing

    @numba.njit(cache=True)
    def _weigh_3d(x, half_width, lower, mpm, widths, cells, spacing, nodes_per_axis,
                  node_of_lattice, volume, weights, gradients, first_nodes, active, nodes,
                  node_volume):  # pragma: no cover - compiled
        """:func:`_weigh` for d = 3 with the three axes written out (as :func:`_weigh_2d`)."""
        n = x.shape[0]
        if not mpm:
            for p in range(n):
                for axis in range(3):
                    if half_width[p, axis] / spacing[axis] <= 0.0:
                        return -1
        wx, wy, wz = widths[0], widths[1], widths[2]
        w_max = max(wx, max(wy, wz))
        w1 = np.empty((3, w_max))
        g1 = np.empty((3, w_max))
        st = np.empty(3, dtype=np.int64)
        nx, nxy = nodes_per_axis[0], nodes_per_axis[0] * nodes_per_axis[1]
        missing = 0
        for p in range(n):
            for axis in range(3):
                w = widths[axis]
                sp = (x[p, axis] - lower[axis]) / spacing[axis]
                ap = half_width[p, axis] / spacing[axis]
                first = np.floor(sp) if mpm else np.floor(max(sp - ap, 0.0))
                st[axis] = min(max(np.int64(first), 0), max(cells[axis] + 1 - w, 0))
                _axis_weights(sp, ap, mpm, w, cells[axis], spacing[axis], st[axis],
                              w1[axis], g1[axis])
            first_node = st[0] + st[1] * nx + st[2] * nxy
            first_nodes[p] = first_node
            v = volume[p]
            k = 0
            mask = 0
            for c in range(wz):  # (axis 0 fastest, as tensor_weights)
                wc, gc = w1[2, c], g1[2, c]
                for b in range(wy):
                    wb, gb = w1[1, b], g1[1, b]
                    for a in range(wx):
                        wa = w1[0, a]
                        weight = wa * wb * wc
                        gx, gy, gz = g1[0, a] * wb * wc, wa * gb * wc, wa * wb * gc
                        weights[p, k] = weight
                        gradients[p, k, 0] = gx
                        gradients[p, k, 1] = gy
                        gradients[p, k, 2] = gz
                        if k < 63 and (weight != 0.0 or gx != 0.0 or gy != 0.0
                                       or gz != 0.0):
                            mask |= 1 << k
                        flat = first_node + a + b * nx + c * nxy
                        node = node_of_lattice[flat]
                        nodes[p, k] = node
                        if node < 0:
                            missing += 1
                        else:
                            node_volume[node] += weight * v
                        k += 1
            active[p] = mask if k <= 63 else -1
        return missing

    @numba.njit(cache=True)
    def _weigh(x, half_width, lower, mpm, widths, cells, spacing, nodes_per_axis,
               node_of_lattice, volume, weights, gradients, first_nodes, active, nodes,
               node_volume):  # pragma: no cover - compiled
        """Per point: its grid units s = (x - lower) / h and a = half_width / h, the stencil
        start per axis (:func:`stencil_start`), the 1D weights and
        gradients (:func:`gimp_weights_1d`, divided by the spacing), their tensor products
        (:func:`tensor_weights`, axis 0 fastest), the first lattice node, the local nodes and
        the node volumes sum_p S_vp v_p. Returns the number of stencil nodes this rank does not
        hold, or -1 (nothing computed) when a GIMP point has no positive half-width."""
        n, d = x.shape
        if not mpm:
            for p in range(n):
                for axis in range(d):
                    if half_width[p, axis] / spacing[axis] <= 0.0:
                        return -1
        w_max = 0
        for axis in range(d):
            w_max = max(w_max, widths[axis])
        w1 = np.empty((d, w_max))
        g1 = np.empty((d, w_max))
        start = np.empty(d, dtype=np.int64)
        nn = weights.shape[1]
        missing = 0
        digit = np.empty((nn, d), dtype=np.int64)  # stencil node k's index on each axis
        offset = np.zeros(nn, dtype=np.int64)  # and its lattice offset from the start node
        for k in range(nn):
            rest = k
            stride = 1
            for axis in range(d):
                digit[k, axis] = rest % widths[axis]
                rest //= widths[axis]
                offset[k] += digit[k, axis] * stride
                stride *= nodes_per_axis[axis]
        for p in range(n):
            for axis in range(d):
                w = widths[axis]
                sp = (x[p, axis] - lower[axis]) / spacing[axis]
                ap = half_width[p, axis] / spacing[axis]
                first = np.floor(sp) if mpm else np.floor(max(sp - ap, 0.0))
                last_start = max(cells[axis] + 1 - w, 0)
                st = min(max(np.int64(first), 0), last_start)
                start[axis] = st
                if mpm:
                    for k in range(w):
                        w1[axis, k] = _hat(sp - (st + k))
                        g1[axis, k] = (-1.0 if k == 0 else 1.0) / spacing[axis]
                else:
                    lo = max(sp - ap, 0.0)
                    hi = min(sp + ap, float(cells[axis]))
                    inv = 1.0 / (hi - lo)
                    for k in range(w):
                        node = st + k
                        t_lo, t_hi = lo - node, hi - node
                        w1[axis, k] = (_antiderivative(t_hi) - _antiderivative(t_lo)) * inv
                        g1[axis, k] = (_hat(t_hi) - _hat(t_lo)) * inv / spacing[axis]
            first_node = 0
            stride = 1
            for axis in range(d):
                first_node += start[axis] * stride
                stride *= nodes_per_axis[axis]
            first_nodes[p] = first_node
            mask = 0
            for k in range(nn):
                weight = 1.0
                for axis in range(d):
                    weight *= w1[axis, digit[k, axis]]
                weights[p, k] = weight
                nonzero = weight != 0.0
                for j in range(d):
                    value = 1.0
                    for axis in range(d):
                        i = digit[k, axis]
                        value *= g1[axis, i] if axis == j else w1[axis, i]
                    gradients[p, k, j] = value
                    nonzero = nonzero or value != 0.0
                if k < 63 and nonzero:
                    mask |= 1 << k
                flat = first_node + offset[k]
                node = node_of_lattice[flat]
                nodes[p, k] = node
                if node < 0:
                    missing += 1
                else:
                    node_volume[node] += weight * volume[p]
            active[p] = mask if nn <= 63 else -1
        return missing

    @numba.njit(cache=True)
    def _point_gradient(gradients, nodes, nodal, out):  # pragma: no cover - compiled
        """out[p, k, j] = sum_a nodal[nodes[p, a], k] gradients[p, a, j]; a 2D or 3D vector
        field summed in local scalars, not through ``out`` (a quarter of the time at 1e6 2D
        points, a third to two fifths at 262k 3D points), the same order of additions."""
        n, nn, d = gradients.shape
        m = nodal.shape[1]
        if d == 2 and m == 2:
            for p in range(n):
                g00, g01, g10, g11 = 0.0, 0.0, 0.0, 0.0
                for a in range(nn):
                    node = nodes[p, a]
                    u0, u1 = nodal[node, 0], nodal[node, 1]
                    s0, s1 = gradients[p, a, 0], gradients[p, a, 1]
                    g00 += u0 * s0
                    g01 += u0 * s1
                    g10 += u1 * s0
                    g11 += u1 * s1
                out[p, 0, 0], out[p, 0, 1], out[p, 1, 0], out[p, 1, 1] = g00, g01, g10, g11
            return
        if d == 3 and m == 3:
            for p in range(n):
                g = np.zeros(9)  # (a fixed-size local array: kept in registers)
                for a in range(nn):
                    node = nodes[p, a]
                    for k in range(3):
                        u = nodal[node, k]
                        for j in range(3):
                            g[3 * k + j] += u * gradients[p, a, j]
                for k in range(3):
                    for j in range(3):
                        out[p, k, j] = g[3 * k + j]
            return
        for p in range(n):
            for k in range(m):
                for j in range(d):
                    out[p, k, j] = 0.0
            for a in range(nn):
                node = nodes[p, a]
                for k in range(m):
                    u = nodal[node, k]
                    for j in range(d):
                        out[p, k, j] += u * gradients[p, a, j]
