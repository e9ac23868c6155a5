"""Loads carried by particles: body force (gravity) and point loads, mapped with S_vp."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError, as_int, as_vector
from gimpx.terms.base import StepData, Term


def map_point_forces(stencil, forces: npt.NDArray, n_nodes: int) -> npt.NDArray[np.float64]:
    """Nodal forces f_v = sum_p S_vp f_p (N, dim) -> (n_nodes, dim)."""
    dim = forces.shape[1]
    contrib = stencil.weights[:, :, None] * forces[:, None, :]
    out = np.zeros((n_nodes, dim))
    for i in range(dim):
        out[:, i] = np.bincount(
            stencil.nodes.ravel(), weights=contrib[:, :, i].ravel(), minlength=n_nodes
        )
    return out


class Load(Term):
    """A term that applies external forces proportional to the load factor.

    Subclasses implement ``external_force(grid, points, stencil)``: the nodal force
    (n_nodes, d) at load factor 1.
    """

    applies_loads = True

    def external_force(self, grid, points, stencil) -> npt.NDArray[np.float64]:
        """The nodal force at load factor 1.

        Args:
            grid: the background grid.
            points: the particles at the start of the step.
            stencil: their stencil (S_vp, nodes).

        Returns:
            (n_nodes, d) nodal forces on this rank's nodes (ghosts are summed by gimpx).
        """
        raise NotImplementedError

    def unit_load(self, step: StepData) -> npt.NDArray[np.float64]:
        """The term hook: :meth:`external_force` of the step's points.

        Args:
            step: the step's data.

        Returns:
            (n_nodes, d) nodal forces at load factor 1.
        """
        return self.external_force(step.grid, step.points, step.stencil)


class Gravity(Load):
    """Body force m_p g on every particle (mass is constant, so it follows the particles).

    Args:
        g: the gravitational acceleration (d,), scaled by the load factor.
        dead: act in full in every load step instead (a dead load, not scaled by the load
            factor): the self-weight of ground whose in-situ stress was set before the
            loading (:class:`gimpx.Geostatic` makes the scene's gravity dead).
    """

    name = "gravity"

    def __init__(self, g: Sequence[float], dead: bool = False) -> None:
        self.g = as_vector(g, "gravity g")
        if not isinstance(dead, bool):
            raise GimpxError(f"gravity dead must be true or false (got {dead!r}).")
        self.dead = dead
        self._dead_force: tuple[StepData, npt.NDArray] | None = None

    def unit_load(self, step: StepData) -> npt.NDArray[np.float64] | None:
        """The force the load factor scales: the body force, or None for a dead load.

        Args:
            step: the step's data.

        Returns:
            (n_nodes, d) nodal forces at load factor 1, or None.
        """
        return None if self.dead else super().unit_load(step)

    def residual(self, step: StepData, it, r) -> None:
        """A dead load adds its full force -f_g (ghosts summed) to every residual.

        Args:
            step: the step's data.
            it: the Newton iterate.
            r: the residual being assembled.
        """
        if not self.dead:
            return
        if self._dead_force is None or self._dead_force[0] is not step:
            force = step.assembler.nodal_sum(self.external_force(step.grid, step.points,
                                                                 step.stencil))
            self._dead_force = (step, force)
        r.add(self._dead_force[1], self.name, scale=True, sign=-1.0)

    def check(self, scene) -> None:
        if self.g.size != scene.grid.dim or not np.all(np.isfinite(self.g)):
            raise GimpxError(
                f"gravity g must be a finite vector with {scene.grid.dim} components "
                f"(got {self.g.tolist()})."
            )

    def external_force(self, grid, points, stencil):
        n_nodes = stencil.node_volume.size
        return map_point_forces(stencil, points.mass[:, None] * self.g[None, :], n_nodes)


class PointLoad(Load):
    """A force applied to chosen particles (each gets ``force``), following them.

    Choose the particles by ``ids`` or as the one nearest to ``near`` (reference position).

    Args:
        force: the force on each chosen particle at load factor 1 (d,).
        ids: the ids of the loaded particles, or None.
        near: a reference position (d,): the particle nearest to it is loaded, or None.
    """

    name = "point_load"

    def __init__(
        self,
        force: Sequence[float],
        ids: Sequence[int] | None = None,
        near: Sequence[float] | None = None,
    ) -> None:
        self.force = as_vector(force, "point_load force")
        self.ids = None
        if ids is not None:
            self.ids = np.array([as_int(i, "point_load ids") for i in np.atleast_1d(
                np.asarray(ids, dtype=object))], dtype=np.int64)
        self.near = None if near is None else as_vector(near, "point_load near")

    def check(self, scene) -> None:
        dim = scene.grid.dim
        if self.force.size != dim or not np.all(np.isfinite(self.force)):
            raise GimpxError(f"point_load force must be a finite {dim}-vector.")
        if (self.ids is None) == (self.near is None):
            raise GimpxError("point_load needs exactly one of 'ids' or 'near'.")
        if self.near is not None and self.near.size != dim:
            raise GimpxError(f"point_load 'near' must have {dim} coordinates.")
        if self.ids is not None:
            known = np.isin(self.ids, scene.global_ids)
            if not np.all(known):
                raise GimpxError(f"point_load ids {self.ids[~known].tolist()} do not exist.")

    def selected(self, points, comm=None) -> npt.NDArray[np.bool_]:
        """The loaded points on this rank; ``near`` picks the point nearest to it in the
        reference configuration over all ranks (collective; ties go to the smallest id).

        Args:
            points: this rank's particles.
            comm: the communicator (None in serial).

        Returns:
            (N,) bool.
        """
        if self.ids is not None:
            return np.isin(points.ids, self.ids)
        distance = np.linalg.norm(points.x0 - self.near, axis=1)
        best = (np.inf, -1)
        if points.count:
            k = int(np.argmin(distance))
            best = (float(distance[k]), int(points.ids[k]))
        if comm is not None and comm.size > 1:
            best = min(comm.allgather(best))
        return points.ids == best[1]

    def external_force(self, grid, points, stencil):
        forces = np.zeros((points.count, grid.dim))
        forces[self.selected(points, grid.comm)] = self.force
        return map_point_forces(stencil, forces, stencil.node_volume.size)


class Traction(Load):
    """A uniform traction (force per area, a vector) on a grid plane x[axis] = position, where
    the material's boundary lies on that plane: nodal forces t * int_F N_v dA (the tributary
    area of each plane vertex).

    Args:
        axis: the plane's normal axis.
        position: the plane's coordinate (a grid plane).
        traction: force per unit area (d,) at load factor 1.
        within: (lower, upper) corners limiting it to part of the plane, or None.
    """

    name = "traction"

    def __init__(self, axis: int, position: float, traction: Sequence[float],
                 within: tuple[Sequence[float], Sequence[float]] | None = None) -> None:
        from gimpx.terms.dirichlet import Dirichlet

        self.traction = as_vector(traction, "traction")
        # the plane (and its check) as a Dirichlet plane would select it
        self._plane = Dirichlet(axis, position, "roller", within=within)

    def check(self, scene) -> None:
        if self.traction.size != scene.grid.dim:
            raise GimpxError(f"traction must have {scene.grid.dim} components.")
        self._plane.check(scene)

    def external_force(self, grid, points, stencil):
        lattice = self._plane.lattice_nodes(grid)
        nodes = grid.node_of_lattice[lattice]
        ijk = np.stack(np.unravel_index(lattice, tuple(grid.nodes_per_axis[::-1]))[::-1], -1)
        area = np.ones(lattice.size)
        for a in range(grid.dim):
            if a == self._plane.axis:
                continue
            inner = (ijk[:, a] > 0) & (ijk[:, a] < grid.cells[a])
            area *= grid.spacing[a] * np.where(inner, 1.0, 0.5)
        if self._plane.within is not None:  # the selected part: halve its own edges
            x = grid.lattice_coordinates(lattice)
            for a in range(grid.dim):
                if a == self._plane.axis:
                    continue
                edge = np.isclose(x[:, a], x[:, a].min()) | np.isclose(x[:, a], x[:, a].max())
                interior = (ijk[:, a] > 0) & (ijk[:, a] < grid.cells[a])
                area *= np.where(edge & interior, 0.5, 1.0)
        out = np.zeros((stencil.node_volume.size, grid.dim))
        # owned nodes only: the solver sums nodal forces over the ranks sharing a node
        here = (nodes >= 0) & (nodes < grid.space.dofmap.index_map.size_local)
        np.add.at(out, nodes[here], area[here, None] * self.traction[None, :])
        return out
