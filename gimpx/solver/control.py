"""Indirect displacement control (arc-length type): follow softening and snap-back.

Under load control the load factor of each step is given; past a limit point Newton has no
solution. Under indirect displacement control (de Borst 1987) the load factor lambda is an
unknown and each step prescribes instead the increment of a displacement measure that grows
monotonically through the failure, for example the opening across a softening zone:

    delta = sum_k s_k u_{p_k} . e,       Delta delta = c . Delta u = prescribed per step,

with u_p = sum_v S_vp u_v interpolated at chosen material points p_k (signs s_k, component e).
The bordered Newton system [K, -f_hat; c^T, 0] is solved with two solves on the same matrix
(:meth:`IndirectControl.correct`, a hook of :func:`gimpx.solver.newton.newton`): K a = -R,
K b = f_hat, delta_lambda = (Delta delta - c.du - c.a)/(c.b).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI
from gimpx.errors import ConvergenceError, GimpxError
from gimpx.terms.dirichlet import constrained_dofs


class LoadControl:
    """Load control: the path parameter of each step is the load factor; the prescribed
    displacements scale with it."""

    name = "load factor"
    #: the load factor is prescribed: past a limit point (collapse) the step has no solution
    follows_limit_points = False

    def begin(self, grid, terms, load_factor: float, path_n: float, path: float):
        """The load factor of the step's end, its constrained dofs and their increments."""
        dofs, target = constrained_dofs(grid, terms, path_n, path)
        return path, dofs, target

    def prepare(self, step, points, stencil, path_n: float, path: float) -> None:
        """Nothing to prepare under load control."""

    def satisfied(self, step, it, remaining) -> bool:
        """Whether the prescribed increments are reached exactly (on every rank)."""
        return step.grid.comm.allreduce(
            float(np.max(np.abs(remaining), initial=0.0)), op=MPI.MAX) == 0.0

    def correct(self, step, it, system, linear, rhs, solution, a, a_f, lam):
        """No correction: the load factor is given."""
        return a, a_f, lam


@dataclass
class IndirectControl:
    """Control the measure sum_k signs[k] * u(point ids[k])[component] up to ``total``.

    Attributes:
        ids: the ids of the points whose displacement the measure sums.
        signs: one sign (or weight) per point.
        component: the displacement component.
        total: the measure at the end of the loading (the steps divide it equally).
    """

    ids: Sequence[int]
    signs: Sequence[float]
    component: int
    total: float

    def check(self, scene) -> None:
        """Refuse unknown points, a bad component or total, and a scene without loads.

        Args:
            scene: the prepared scene.

        Raises:
            GimpxError: naming the problem and the fix.
        """
        ids = np.asarray(self.ids, dtype=np.int64)
        if ids.size == 0 or len(self.signs) != ids.size:
            raise GimpxError("indirect control needs one sign per point id (and >= 1 point).")
        missing = ~np.isin(ids, scene.global_ids)
        if np.any(missing):
            raise GimpxError(f"indirect control point ids {ids[missing].tolist()} do not exist.")
        if not 0 <= self.component < scene.grid.dim:
            raise GimpxError(f"indirect control component {self.component} is not a grid axis.")
        if not np.isfinite(self.total) or self.total == 0.0:
            raise GimpxError("indirect control 'total' must be finite and nonzero.")
        if not any(e.applies_loads for e in scene.effects):
            raise GimpxError(
                "indirect control scales the external forces by the unknown load factor: the "
                "scene needs a force effect (gravity or point_load)."
            )

    def nodal_vector(self, points, stencil, n_nodes: int, dim: int) -> npt.NDArray:
        """c as a nodal field (n_nodes, dim): sum_k s_k S_v(p_k) on the controlled component.

        Args:
            points: this rank's points.
            stencil: their stencil.
            n_nodes: local nodes.
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.

        Returns:
            (n_nodes, d) the control vector c on this rank's nodes.
        """
        c = np.zeros((n_nodes, dim))
        index = {int(i): k for k, i in enumerate(points.ids)}
        for pid, sign in zip(self.ids, self.signs, strict=True):
            p = index.get(int(pid))
            if p is not None:  # held by this process
                np.add.at(c[:, self.component], stencil.nodes[p], sign * stencil.weights[p])
        return c

    # -- the hooks of Newton (gimpx.solver.newton) --------------------------------------------
    name = "control"
    #: the load factor is an unknown: the path goes through limit points
    follows_limit_points = True

    def begin(self, grid, terms, load_factor: float, path_n: float, path: float):
        """The load factor stays the current one (an unknown of the step); the Dirichlet
        conditions must be homogeneous.

        Args:
            grid: the background grid.
            terms: the run's terms.
            load_factor: the load factor at the start of the step.
            path_n: the path parameter at the start of the step.
            path: the path parameter at its end.

        Returns:
            (load factor, local constrained dofs, their increments).
        """
        dofs, target = constrained_dofs(grid, terms, load_factor, load_factor)
        if np.any(target != 0.0):
            raise GimpxError(
                "indirect control needs homogeneous Dirichlet conditions (fixed, roller or "
                "zero displacement): the controlled measure drives the loading."
            )
        return load_factor, dofs, target

    def prepare(self, step, points, stencil, path_n: float, path: float) -> None:
        """The control vector c of the step (ghosts summed) and the prescribed increment.

        Args:
            step: the step's data.
            points: this rank's points.
            stencil: their stencil.
            path_n: the path parameter at the start of the step.
            path: the path parameter at its end.
        """
        asm = step.assembler
        self._c = asm.nodal_sum(self.nodal_vector(points, stencil, asm.n_nodes, step.grid.dim))
        self._d_path = path - path_n

    def satisfied(self, step, it, remaining) -> bool:
        """Whether c . du equals the prescribed increment of the measure.

        Args:
            step: the step's data.
            it: the Newton iterate.
            remaining: the remaining prescribed increments at the constrained dofs.

        Returns:
            Whether the path constraint holds.
        """
        self._gap = self._d_path - step.assembler.owned_dot(self._c, it.du, step.grid.comm)
        return abs(self._gap) <= 1e-10 * abs(self._d_path)

    def correct(self, step, it, system, linear, rhs, solution, a, a_f, lam):
        """The bordered solve: K b = f_hat on the same factorisation, then the load-factor
        correction that makes c . (du + a + d_lam b) the prescribed increment.

        Args:
            step: the step's data.
            it: the Newton iterate.
            system: the step's constraints, free dofs and unit load.
            linear: the run's linear solver.
            rhs: a work vector of the step's layout.
            solution: a work vector of the step's layout.
            a: the displacement correction of the iteration (n_nodes, d).
            a_f: the extra field's correction, or None.
            lam: the load factor before the correction.

        Returns:
            (a, a_f, load factor) after the correction.
        """
        asm, comm = step.assembler, step.grid.comm
        asm.pack(rhs, np.where(system.free, system.unit_load, 0.0))
        b, b_f = linear.solve_again(asm, rhs, solution)
        cb = asm.owned_dot(self._c, b, comm)
        if cb == 0.0:
            raise ConvergenceError("the controlled measure does not respond "
                                   "to the load (c . K^-1 f = 0)")
        d_lam = (self._gap - asm.owned_dot(self._c, a, comm)) / cb
        a += d_lam * b
        if a_f is not None:
            a_f += d_lam * b_f
        return a, a_f, lam + d_lam
