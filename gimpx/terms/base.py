"""The term protocol: how every piece of physics plugs into a gimpx load step.

A scene lists *effects*; each effect is a :class:`Term`, and the material's internal force is
one more term that the scene always has (:class:`gimpx.terms.internal.InternalForce`). The
load-step driver and Newton (:mod:`gimpx.solver`) only ever call the hooks below, in this
order, on every term of the run; they name no physics. A term implements the hooks that apply
to it and inherits the empty defaults for the rest.

Declared once, before the run (:mod:`gimpx.scene.validate`):

* ``check(scene)``: raise :class:`gimpx.GimpxError` for bad parameters or combinations;
* ``kinematics()``: a kinematics strategy (:mod:`gimpx.kinematics`) the term selects, or None;
* ``strain_operator()``: a strain operator for the internal force (B-bar), or None;
* ``point_law(material)``: the constitutive update at the points, when the term owns it
  (gradient plasticity: the stress follows from the strain and the nodal multiplier), or None;
* ``field(grid)``: an extra unknown field (:class:`FieldSpace`, e.g. the Hermite multiplier);
* ``initial_state(n)``: extra per-point state arrays the term carries;
* ``supported_dofs(grid, points, stencil)``: grid dofs the term holds elastically (so the check for
  rigid-body modes counts them);
* ``keeps_small_supports``: True when the term stabilises nodes with a sliver of support, so
  that every supported node stays active.

Per load step (``StepData``: stencil, assembler, load factors):

* ``begin_step(step)``: per-step evaluations (basis values at the points);
* ``constant_blocks(step)``: a constant stiffness (node blocks, matrices) whose force K du is
  added to the residual (the ghost penalty);
* ``tangent_pattern(step)``: dof pairs beyond the stencil pairs that the term's tangent fills
  in every iteration (``Tangent.wide``; B-bar and F-bar over cells or nodes), reserved in the
  matrix;
* ``unit_load(step)``: the external force at load factor 1 (loads scaled by the load factor);
* ``constraints(grid, lam_n, lam)``: prescribed increments of grid dofs (Dirichlet);
* ``pattern_points(step)``: points whose coupled blocks the matrix pattern should hold;
* ``dof_map(step)``: displacement dofs expressed by others (:class:`DofMap`, u = T u_r: the
  extension of nodes with a sliver of support), or None.

Per Newton iteration (``Iterate``: the unknown increments and the points' trial response):

* ``evaluate(step, it)``: the points' response to the iterate (writes ``it.trial``);
* ``residual(step, it, r)``: add contributions to the residual ``r`` (:class:`Residual`);
* ``tangent(step, it, k)``: add blocks to the tangent ``k`` (:class:`Tangent`);
* ``reaction(step, it)``: the force of a term that holds the body without constraints (a
  penalty), reported beside the constraints' reactions;
* ``converged(step, it, rest)``: None when the term's own conditions hold (``rest``: whether
  everything else has converged), else the reason it has not (complementarity: Kuhn-Tucker
  unloading of the gradient model);

On convergence: ``commit(step, it)``; for output: ``outputs()`` (DOLFINx functions) and
``report()`` (numbers for the step's record in summary.json). When a
step fails for good: ``diagnose(step)``, the cause the term detects (it replaces the generic
advice of the error).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError

Array = npt.NDArray[np.float64]


@dataclass
class Constraint:
    """Prescribed displacement increment of one component at lattice vertices.

    Attributes:
        lattice: flat lattice indices of the vertices (n,).
        component: the displacement component (0 .. d-1).
        value: the increment of the step at each vertex (n,).
    """

    lattice: npt.NDArray[np.int64]
    component: int
    value: Array


@dataclass
class DofMap:
    """Displacement dofs expressed by others: u[nodes] = sum_k weights[:, k] u[sources[:, k]]
    for every component (a discrete extension, u = T u_reduced). Newton solves with T^T K T
    and T^T r (:class:`gimpx.solver.reduction.Reduction`); a constrained dof is never mapped.

    Attributes:
        nodes: local nodes whose displacement is expressed by others (n,).
        sources: local nodes each one is expressed by (n, m); never themselves mapped.
        weights: the weights (n, m); each row sums to 1 (a rigid motion is kept).
    """

    nodes: npt.NDArray[np.int64]
    sources: npt.NDArray[np.int64]
    weights: Array


@dataclass
class LawResponse:
    """What a constitutive update at the points returns.

    Attributes:
        stress: Cauchy stress (N, 3, 3).
        tangent: dsigma/deps (N or 1, d, d, d, d), d the dimension the law was called with.
        state: the trial internal state (name -> (N, ...)).
        extras: whatever else the law's term needs later in the iteration.
    """

    stress: Array
    tangent: Array
    state: dict[str, Array]
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class PointResponse:
    """The points' response to a trial iterate (committed only on convergence).

    Attributes:
        stress: Cauchy stress (N, 3, 3).
        tangent: spatial tangent (N or 1, k, k, k, k) (k = d, or 3 for B-bar).
        gradients: basis gradients the internal force uses (N, nn, d) (current ones at
            finite strain).
        volume: point volumes the internal force uses (N,).
        state: trial internal state.
        strain: trial total (small) or elastic logarithmic (finite) strain (N, 3, 3).
        F: trial deformation gradient (N, 3, 3), or None at small strain, where no Newton
            iteration needs it: :meth:`resolved_F` forms it (once) from
            ``deformation``.
        be: trial elastic left Cauchy-Green tensor (N, 3, 3), finite strain only.
        extras: data of the strain operator and of the law (e.g. group-mean gradients).
        deformation: when ``F`` is None, the function that forms it (small strain:
            F = (I + grad du) F_n).
    """

    stress: Array
    tangent: Array
    gradients: Array
    volume: Array
    state: dict[str, Array]
    strain: Array
    F: Array | None
    be: Array | None
    extras: dict[str, Any] = field(default_factory=dict)
    deformation: Callable[[], Array] | None = None

    def resolved_F(self) -> Array:
        """The trial deformation gradient (N, 3, 3): ``F``, formed by ``deformation`` on
        first use."""
        if self.F is None:
            if self.deformation is None:
                raise GimpxError("this point response has neither F nor a way to form it "
                                 "(PointResponse.deformation).")
            self.F = self.deformation()
        return self.F


@dataclass
class FieldSpace:
    """An extra unknown field a term brings: a DOLFINx space and where the points sit in it.

    Attributes:
        name: the field's name (the key of its increment in :attr:`Iterate.fields`).
        space: an object with ``index_map`` (DOLFINx) and ``evaluate(x)`` returning per-point
            basis data with ``dofs`` (N, nh) local dofs of each point's cell.
    """

    name: str
    space: Any


@dataclass
class StepData:
    """What the terms see of one load step, built by the driver before Newton.

    Attributes:
        step: the load-step index (1-based).
        grid: the :class:`gimpx.BackgroundGrid`.
        points: the :class:`gimpx.MaterialPoints` at the start of the step.
        stencil: the :class:`gimpx.Stencil` of the step (GIMP weights and gradients).
        active: active grid nodes (n_nodes,) bool.
        material: the scene's material.
        field_data: per-step evaluations of the extra fields, by field name.
        assembler: the step's :class:`gimpx.assembly.StencilAssembler` (set once built).
        rtol: the relative tolerance of Newton (terms with residuals of their own use it).
        load_factor_start: the load factor at the start of the step.
        load_factor: the load factor at its end (under load control; set before Newton).
    """

    step: int
    grid: Any
    points: Any
    stencil: Any
    active: npt.NDArray[np.bool_]
    material: Any
    field_data: dict[str, Any] = field(default_factory=dict)
    assembler: Any = None
    rtol: float = 1e-9
    load_factor_start: float = 0.0
    load_factor: float = 0.0


@dataclass
class Iterate:
    """The Newton iterate of a load step and the points' response to it.

    Attributes:
        du: grid displacement increment of the step (n_nodes, d), ghosts included.
        fields: increments of the extra fields by name (local arrays, ghosts included).
        iteration: the Newton iteration (0 for the first evaluation).
        trial: the points' trial response (:class:`gimpx.terms.internal.PointResponse`).
    """

    du: Array
    fields: dict[str, Array] = field(default_factory=dict)
    iteration: int = 0
    trial: Any = None


class Residual:
    """The residual of one iteration, accumulated term by term, field by field.

    The displacement part ``u`` (n_nodes, d) starts at zero; each term adds its contribution
    with :meth:`add`. Contributions added with ``scale=True`` (internal and external forces)
    also set the force scale the convergence test is relative to: the largest of their
    norms at the iterate and of the lifting force of the prescribed increments
    (:func:`gimpx.solver.newton.lifting_scale`), which does not vanish for a stress-free
    solution (a rigid motion). The scale is the current iterate's, not the largest seen in
    the step: a wild iterate (a large volumetric strain past collapse) must not loosen the
    test so that a state out of equilibrium passes.
    Each contribution is kept by name in ``parts`` (for inspection; the reactions are the
    whole residual on the constrained dofs). Other fields (``fields[name]``) carry their own
    residual and the term's free dofs (``free[name]``) and, in ``relative[name]``, the norm
    of that residual relative to its own scale (the Newton line search's merit).
    """

    def __init__(self, n_nodes: int, dim: int, norm) -> None:
        self.u = np.zeros((n_nodes, dim))
        self._norm = norm
        self.scales: list[float] = []
        self.parts: dict[str, Array] = {}
        self.fields: dict[str, Array] = {}
        self.free: dict[str, npt.NDArray[np.bool_]] = {}
        self.relative: dict[str, float] = {}

    def add(self, values: Array, name: str, scale: bool = False, sign: float = 1.0) -> None:
        """Add ``sign * values`` (n_nodes, d) to the displacement residual.

        Args:
            values: nodal values (n_nodes, d), ghosts summed.
            name: the contribution's name (kept in :attr:`parts`).
            scale: whether the contribution's norm sets the force scale.
            sign: +1 (a force the grid resists, e.g. internal) or -1 (an applied load).
        """
        self.u = self.u + values if sign > 0 else self.u - values
        self.parts[name] = values
        if scale:
            self.scales.append(self._norm(values))


class Tangent:
    """The tangent of one iteration as the pieces the assembler inserts.

    Attributes:
        displacement: the displacement block (PairBlocks, or group matrices (G, ne, ne)).
        coupled: coupled blocks with a second field: (groups (G,), (K_uf, K_fu, K_ff)).
        wide: values (M,) on the dof pairs of a term's :meth:`Term.tangent_pattern`, or None.
    """

    def __init__(self) -> None:
        self.displacement: Any = None
        self.coupled: tuple[Any, Any] | None = None
        self.wide: Any = None


class Term:
    """A piece of physics of a scene (see the module docstring for the protocol)."""

    name = "term"
    #: the name the results use for this term (reactions of a constraint); None: a default
    label: str | None = None
    #: the term applies external loads (``unit_load``), which the load factor scales
    applies_loads = False
    #: the term stabilises nodes with a sliver of support: keep every supported node active
    keeps_small_supports = False

    # -- declarations -------------------------------------------------------------------------
    def check(self, scene) -> None:  # noqa: B027 - optional hook
        """Refuse bad parameters or combinations (called once, before the run).

        Args:
            scene: the prepared scene (:class:`gimpx.scene.PreparedScene`).

        Raises:
            GimpxError: naming the problem and the fix.
        """

    def begin_run(self, solver) -> None:  # noqa: B027 - optional hook
        """Called once as a solver starts on the prepared scene (a new or a resumed run),
        after the validation and its refusals: e.g. for a warning about how the run will
        behave (:meth:`gimpx.terms.internal.InternalForce.begin_run`). Collective.

        Args:
            solver: the :class:`gimpx.Solver`.
        """

    def kinematics(self):
        """The kinematics strategy this term selects (None: no choice)."""
        return None

    def strain_operator(self):
        """A strain operator for the internal force (None: the standard one)."""
        return None

    def point_law(self, material):
        """The constitutive update at the points when this term owns it.

        Args:
            material: the scene's material.

        Returns:
            A law ``law(strain, state, dim, step, it) -> LawResponse``, or None (the
            material's own update).
        """
        return None

    def field(self, grid) -> FieldSpace | None:
        """The extra unknown field this term brings.

        Args:
            grid: the background grid.

        Returns:
            A :class:`FieldSpace`, or None.
        """
        return None

    def initial_state(self, n: int) -> dict[str, Array]:
        """Extra per-point state this term carries (it travels with the points).

        Args:
            n: the number of points.

        Returns:
            name -> (n, ...) arrays (empty: none).
        """
        return {}

    def supported_dofs(self, grid, points, stencil) -> npt.NDArray[np.int64] | None:
        """Local displacement dofs this term holds elastically (an elastic support such as a
        foundation): the check for rigid-body modes counts them as held.

        Args:
            grid: the background grid.
            points: this rank's points.
            stencil: their stencil.

        Returns:
            Local dof indices (node * d + component), or None.
        """
        return None

    def before_loading(self, solver) -> dict | None:
        """Set the points' initial state before the first load step of a run (not when it
        resumes); the run reports it as step 0 (e.g. the in-situ stress).

        Args:
            solver: the :class:`gimpx.Solver` before its first step.

        Returns:
            None (nothing done), or what step 0 reports: a dict with any of ``iterations``,
            ``residuals``, ``active_nodes``, ``reactions``, ``linear_iterations``.
        """
        return None

    # -- per load step ------------------------------------------------------------------------
    def begin_step(self, step: StepData) -> None:  # noqa: B027 - optional hook
        """Per-step evaluations, after the points are located and weighed (e.g. basis values
        of an extra field, stored in ``step.field_data``).

        Args:
            step: the step's data (stencil, assembler, extra-field data).
        """

    def constant_blocks(self, step: StepData) -> tuple[npt.NDArray, Array] | None:
        """A stiffness constant within the step; gimpx adds it to the matrix and K du to the
        residual.

        Args:
            step: the step's data (stencil, assembler, extra-field data).

        Returns:
            (node blocks (M, m) of local nodes, matrices (M, m d, m d)), or None.
        """
        return None

    def tangent_pattern(self, step: StepData) -> tuple[npt.NDArray, npt.NDArray] | None:
        """Dof pairs beyond the stencil pairs that this term's tangent fills in every
        iteration (``Tangent.wide``), reserved in the step's matrix; unlike
        :meth:`constant_blocks` they add nothing to the residual.

        Args:
            step: the step's data (stencil, points).

        Returns:
            (rows (M,), cols (M,)) of local dofs (node n's component i at n d + i), or None.
        """
        return None

    def unit_load(self, step: StepData) -> Array | None:
        """The external force the load factor scales.

        Args:
            step: the step's data (stencil, assembler, extra-field data).

        Returns:
            (n_nodes, d) nodal forces at load factor 1 on this rank's nodes, or None.
        """
        return None

    def constraints(self, grid, lam_n: float = 0.0, lam: float = 0.0) -> list[Constraint]:
        """The prescribed displacement increments of the step.

        Args:
            grid: the background grid.
            lam_n: the load factor at the start of the step.
            lam: the load factor at its end.

        Returns:
            A list of :class:`Constraint` (empty: none).
        """
        return []

    def pattern_points(self, step: StepData) -> npt.NDArray[np.int64] | None:
        """Points whose coupled blocks the step's matrix pattern should hold from the start
        (the pattern grows if others need them).

        Args:
            step: the step's data (stencil, assembler, extra-field data).

        Returns:
            Point indices, or None.
        """
        return None

    def dof_map(self, step: StepData) -> DofMap | None:
        """Displacement dofs this term expresses by others for the step (u = T u_r; Newton
        solves with T^T K T and T^T r).

        Args:
            step: the step's data (stencil, assembler, extra-field data).

        Returns:
            A :class:`gimpx.solver.reduction.DofMap`, or None.
        """
        return None

    # -- per Newton iteration -----------------------------------------------------------------
    def evaluate(self, step: StepData, it: Iterate) -> None:  # noqa: B027 - optional hook
        """The points' response to the iterate (the internal force writes ``it.trial``).

        Args:
            step: the step's data (stencil, assembler, extra-field data).
            it: the Newton iterate (increments and the points' trial response).
        """

    def residual(self, step: StepData, it: Iterate, r: Residual) -> None:  # noqa: B027
        """Add this term's residual contributions.

        Args:
            step: the step's data (stencil, assembler, extra-field data).
            it: the Newton iterate (increments and the points' trial response).
            r: the residual being assembled (``r.add`` for the displacement part;
                ``r.fields``, ``r.free`` for an extra field).
        """

    def tangent(self, step: StepData, it: Iterate, k: Tangent) -> None:  # noqa: B027
        """Add this term's tangent blocks.

        Args:
            step: the step's data (stencil, assembler, extra-field data).
            it: the Newton iterate (increments and the points' trial response).
            k: the tangent being assembled (``k.displacement``, ``k.coupled``).
        """

    def converged(self, step: StepData, it: Iterate, rest: bool) -> str | None:
        """This term's own convergence conditions (e.g. complementarity).

        Args:
            step: the step's data (stencil, assembler, extra-field data).
            it: the Newton iterate (increments and the points' trial response).
            rest: whether the residual and the constraints have converged.

        Returns:
            None when they hold, else the reason they do not.
        """
        return None

    def commit(self, step: StepData, it: Iterate) -> None:  # noqa: B027 - optional hook
        """Keep the converged iterate (called once, after the points are committed).

        Args:
            step: the step's data (stencil, assembler, extra-field data).
            it: the converged iterate.
        """

    def diagnose(self, step: StepData) -> str | None:
        """Why a step that did not converge may have failed, as far as this term can tell
        (called with the last attempt's data once the cuts are used up).

        Args:
            step: the data of the last attempt.

        Returns:
            The cause, or None.
        """
        return None

    def reaction(self, step: StepData, it: Iterate) -> Array | None:
        """The force a term that holds the body without constraining grid dofs (a penalty on
        particles) exerts on it, summed over this rank's part (gimpx sums over the ranks and
        reports it under :meth:`reaction_label`, beside the constraints' reactions).

        Args:
            step: the step's data.
            it: the converged iterate.

        Returns:
            (d,) the force, or None (the default: no reaction of its own).
        """
        return None

    def reaction_label(self) -> str:
        """The label of this term's reaction in the results."""
        return self.label or self.name

    def outputs(self) -> list:
        """DOLFINx functions this term writes with the grid fields."""
        return []

    def report(self) -> dict[str, float] | None:
        """What this term reports about the last converged step (summary.json's step
        record, under the term's name), or None."""
        return None


#: the name scenes and TOML use for terms they list
Effect = Term
