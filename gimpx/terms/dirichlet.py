"""Dirichlet conditions on grid planes: fixed, roller, or prescribed displacement."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI
from gimpx.errors import GimpxError, as_float, as_int, as_vector
from gimpx.terms.base import Constraint, StepData, Term

KINDS = ("fixed", "roller", "displacement")
LOG = logging.getLogger("gimpx")


class Dirichlet(Term):
    """Constrain grid vertices on the plane x[axis] = position.

    ``kind``: "fixed" (all components 0), "roller" (normal component 0, tangential free) or
    "displacement" (the given ``components`` take ``value``: a number, or a function of the
    vertex coordinates (n, dim) -> (n,) or (n, n_components), at load factor 1; scaled by the
    load factor, which gives displacement control). For motions that are not proportional to
    the load factor (a large rotation) give ``increment(x, lam_n, lam)`` instead: the
    displacement increment of the step at the grid vertices x (n, dim) -> (n, n_components).
    ``within`` = (lower, upper) restricts the condition to the vertices of the plane inside that
    box (a rigid footing, a platen). ``name`` labels the reaction of the condition in the
    results (default: the kind, axis and position, e.g. ``fixed_y=0``).

    Args:
        axis: the plane's normal axis.
        position: the plane's coordinate (a grid plane).
        kind: "fixed", "roller" or "displacement".
        components: the constrained components (displacement; fixed: all when None).
        value: the displacement at load factor 1: a number or a function of the vertex
            coordinates (n, d) -> (n,) or (n, n_components).
        within: (lower, upper) corners limiting the condition to part of the plane.
        increment: the step's increment ``increment(x, lam_n, lam)`` instead of ``value``.
        name: the label of the condition's reaction.
    """

    name = "dirichlet"

    def __init__(
        self,
        axis: int,
        position: float,
        kind: str = "fixed",
        components: Sequence[int] | None = None,
        value: float | Callable = 0.0,
        within: tuple[Sequence[float], Sequence[float]] | None = None,
        increment: Callable | None = None,
        name: str | None = None,
    ) -> None:
        if name is not None and (not isinstance(name, str) or not name):
            raise GimpxError(f"dirichlet name must be a non-empty string (got {name!r}).")
        self.label = name
        self._warned = False  # the warning of commit() is given once
        self.axis = as_int(axis, "dirichlet axis", 0)
        self.position = as_float(position, "dirichlet position")
        self.kind = kind
        self.components = None if components is None else [
            as_int(c, "dirichlet component", 0) for c in np.atleast_1d(
                np.asarray(list(components) if not isinstance(components, int | float)
                           else [components], dtype=object))]
        self.value = value
        self.increment = increment
        if within is not None and (not isinstance(within, list | tuple) or len(within) != 2):
            raise GimpxError(f"dirichlet 'within' must be (lower, upper) (got {within!r}).")
        self.within = None if within is None else tuple(
            as_vector(b, "dirichlet within") for b in within)

    def check(self, scene) -> None:
        dim = scene.grid.dim
        if self.kind not in KINDS:
            raise GimpxError(f"dirichlet kind '{self.kind}' unknown; use one of {KINDS}.")
        if not 0 <= self.axis < dim:
            raise GimpxError(f"dirichlet axis {self.axis} does not exist in {dim}D (0..{dim-1}).")
        for c in self.active_components(dim):
            if not 0 <= c < dim:
                raise GimpxError(f"dirichlet component {c} does not exist in {dim}D.")
        if self.increment is not None and self.kind != "displacement":
            raise GimpxError("dirichlet 'increment' needs kind = 'displacement'.")
        if self.kind == "displacement" and self.components is None:
            raise GimpxError("a 'displacement' dirichlet condition needs 'components'.")
        if not callable(self.value) and not np.isfinite(self.value):
            raise GimpxError(f"dirichlet value must be finite (got {self.value}).")
        if self.within is not None and any(b.size != dim for b in self.within):
            raise GimpxError(f"dirichlet 'within' needs (lower, upper) with {dim} coordinates.")
        if self.lattice_nodes(scene.grid).size == 0:
            raise GimpxError(
                f"dirichlet on x[{self.axis}] = {self.position}: no grid vertex lies in 'within'"
                f" {[b.tolist() for b in self.within]}."
            )

    def lattice_nodes(self, grid):
        """The lattice vertices this condition constrains.

        Args:
            grid: the background grid.

        Returns:
            Flat lattice indices (n,).
        """
        lattice = grid.plane_lattice_nodes(self.axis, self.position)
        if self.within is not None:
            x = grid.lattice_coordinates(lattice)
            tol = 1e-9 * grid.spacing
            inside = np.all((x >= self.within[0] - tol) & (x <= self.within[1] + tol), axis=1)
            lattice = lattice[inside]
        return lattice

    def active_components(self, dim: int) -> list[int]:
        """The constrained displacement components.

        Args:
            dim: the grid's dimension.

        Returns:
            Component indices.
        """
        if self.kind == "fixed":
            return list(range(dim)) if self.components is None else self.components
        if self.kind == "roller":
            return [self.axis]
        return list(self.components or [])

    def constraints(self, grid, lam_n: float = 0.0, lam: float = 0.0) -> list[Constraint]:
        """The prescribed increments from load factor lam_n to lam at the constrained dofs.

        Args:
            grid: the background grid.
            lam_n: the load factor at the start of the step.
            lam: the load factor at its end.

        Returns:
            One :class:`Constraint` per component.
        """
        lattice = self.lattice_nodes(grid)
        components = self.active_components(grid.dim)
        n = (lattice.size, len(components))
        if self.increment is not None:
            value = self._values(self.increment(grid.lattice_coordinates(lattice), lam_n, lam), n)
        elif callable(self.value):
            value = self._values(self.value(grid.lattice_coordinates(lattice)), n) * (lam - lam_n)
        else:
            total = self.value if self.kind == "displacement" else 0.0
            value = np.full(n, float(total) * (lam - lam_n))
        return [Constraint(lattice, c, value[:, i].copy()) for i, c in enumerate(components)]

    @staticmethod
    def _values(value, shape) -> np.ndarray:
        value = np.asarray(value, dtype=float)
        if value.ndim == 1:
            value = np.repeat(value[:, None], shape[1], axis=1)
        if value.shape != shape:
            raise GimpxError(
                f"dirichlet value/increment function must return shape (n,) or (n, {shape[1]})"
                f" for n = {shape[0]} vertices; got {value.shape}."
            )
        return value

    #: below this fraction of a full node's support (h^d) the plane has lost the material; a
    #: node on a flat material surface has 1/2, and 1/8 once the surface is half a cell away
    LOST_SUPPORT = 0.125

    def diagnose(self, step: StepData) -> str | None:
        """A prescribed displacement whose grid plane the material has (nearly) left: the
        nodes of the plane keep little support, so the condition no longer drives the body.

        Args:
            step: the data of the last attempt.

        Returns:
            The cause, or None.
        """
        if self.kind != "displacement":
            return None
        grid = step.grid
        nodes = grid.node_of_lattice[self.lattice_nodes(grid)]
        nodes = nodes[nodes >= 0]
        support = float(step.stencil.node_volume[nodes].max(initial=0.0)) / float(
            np.prod(grid.spacing))
        if grid.comm.size > 1:
            support = grid.comm.allreduce(support, op=MPI.MAX)
        if support >= self.LOST_SUPPORT:
            return None
        return (f"the prescribed displacement '{self.reaction_label()}' sits on the fixed grid "
                f"plane x[{self.axis}] = {self.position:g}, and the material has moved away "
                f"from it (its nodes keep {support:.2g} of a full node's support): conditions "
                "on grid planes stay on the grid and do not follow the material. Keep the "
                "prescribed motion below about half a cell, or load the body by a force "
                "(point_load, traction) instead")

    def commit(self, step: StepData, it) -> None:
        """Warn once (rank 0) when a converged step finds the material leaving the plane of a
        prescribed displacement (:meth:`diagnose`): the run goes on, but the condition no
        longer drives the body as prescribed.

        Args:
            step: the step's data.
            it: the converged iterate.
        """
        if self._warned:
            return
        cause = self.diagnose(step)
        if cause is not None:
            self._warned = True
            if step.grid.comm.rank == 0:
                LOG.warning("step %d: %s.", step.step, cause)

    def reaction_label(self) -> str:
        """The given name, else kind, axis and position (``fixed_y=0``)."""
        return self.label or f"{self.kind}_{'xyz'[self.axis]}={self.position:g}"


def constraint_dofs(grid, term: Term, lam_n: float = 0.0, lam: float = 0.0):
    """Local dofs constrained by one term (on this process) and their increments.

    Args:
        grid: the background grid.
        term: any term (its ``constraints`` hook).
        lam_n, lam: load factors at the start and end of the step.

    Returns:
        Lists of dof arrays and value arrays (one pair per constraint).
    """
    dim = grid.dim
    dofs, values = [], []
    for c in term.constraints(grid, lam_n, lam):
        nodes = grid.node_of_lattice[c.lattice]
        here = nodes >= 0
        dofs.append(nodes[here] * dim + c.component)
        values.append(c.value[here])
    return dofs, values


def constrained_dofs(grid, terms, lam_n: float, lam: float
                     ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Local constrained dofs of all terms and their prescribed increments from lam_n to lam.

    A dof named twice keeps its last value (terms in order).

    Returns:
        dofs (n,) sorted, increments (n,).
    """
    dof_list, value_list = [], []
    for term in terms:
        dofs, values = constraint_dofs(grid, term, lam_n, lam)
        dof_list += dofs
        value_list += values
    if not dof_list:
        return np.zeros(0, np.int64), np.zeros(0)
    dofs = np.concatenate(dof_list)
    values = np.concatenate(value_list)
    unique, last = np.unique(dofs[::-1], return_index=True)
    return unique, values[::-1][last]


def reaction_labels(terms) -> list[tuple[str, Term]]:
    """(label, term) of every constraining term and of every term with a reaction of its own
    (``Term.reaction``: a penalty): its ``label`` when named, else its default label, made
    unique with a suffix when two coincide."""
    out, seen = [], {}
    for term in terms:
        if (type(term).constraints is Term.constraints
                and type(term).reaction is Term.reaction):
            continue
        label = term.reaction_label()
        count = seen.get(label, 0)
        seen[label] = count + 1
        out.append((label if count == 0 else f"{label}_{count + 1}", term))
    return out
