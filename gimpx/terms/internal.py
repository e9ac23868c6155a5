"""The internal force of the material: the term every scene has (seed eqs 13-14).

Per iteration the points' response follows from three strategies chosen before the run: the
kinematics (small strain or Hencky finite strain, :mod:`gimpx.kinematics`), the strain
operator (standard, or B-bar) and the point law (the material's own update, or one owned by
another term such as gradient plasticity). The term then adds f_int = sum_p v_p sigma_p G_p
to the residual and the stiffness sum_p v_p G_p A_p G_p to the tangent.
"""

from __future__ import annotations

import logging

import numpy as np

from gimpx._dolfinx import MPI
from gimpx.errors import ConvergenceError
from gimpx.materials.dispatch import by_material
from gimpx.materials.locking import plastic_locking_warning
from gimpx.parallel import points_per_cell
from gimpx.terms.base import Iterate, LawResponse, Residual, StepData, Tangent, Term


class MaterialLaw:
    """The material's own small-strain update: ``material.update(strain, state, dim)``, per
    material on its own points when the scene has several (``step.points.material``,
    :func:`gimpx.materials.dispatch.by_material`)."""

    def __init__(self, material) -> None:
        self.material = material

    def __call__(self, strain, state, dim: int, step: StepData, it: Iterate) -> LawResponse:
        return by_material(self.material, step.points.material, _update, strain, state,
                           dim=dim)


def _update(material, strain, state, dim: int) -> LawResponse:
    """One material's small-strain update as a LawResponse."""
    response = material.update(strain, state, dim)
    return LawResponse(response.stress, response.tangent, response.state)


class InternalForce(Term):
    """The material's internal force and stiffness at the points.

    Args:
        kinematics: a kinematics strategy (``evaluate(law, operator, step, it)``).
        operator: a strain operator (``strain``, ``force``, ``stiffness``).
        law: the point law (``law(strain, state, dim, step, it) -> LawResponse``).
    """

    name = "internal_force"

    def __init__(self, kinematics, operator, law) -> None:
        self.kinematics = kinematics
        self.operator = operator
        self.law = law

    def begin_run(self, solver) -> None:
        """Warn (rank 0) when the material's plastic flow will lock with the run's points per
        cell (:func:`gimpx.materials.plastic_locking_warning`). Collective."""
        relaxed = self.operator.name != "standard"
        averaged = getattr(self.operator, "dilatancy", "local") == "patch"
        per_cell = points_per_cell(solver.grid, solver.points)
        message = plastic_locking_warning(solver.material, relaxed, per_cell, averaged)
        if message is not None and solver.grid.comm.rank == 0:
            logging.getLogger("gimpx").warning(message)

    def evaluate(self, step: StepData, it: Iterate) -> None:
        # (a diverging iterate can overflow in the update: the check below reports it once,
        # as a failed iteration, instead of numpy warnings from the return map)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            trial = self.kinematics.evaluate(self.law, self.operator, step, it)
        finite = np.all(np.isfinite(trial.stress)) and np.all(np.isfinite(trial.tangent))
        finite = finite and all(np.all(np.isfinite(v)) for v in trial.state.values())
        comm = step.grid.comm
        if comm.size > 1:
            finite = comm.allreduce(bool(finite), op=MPI.LAND)
        if not finite:
            raise ConvergenceError("the material update returned NaN or Inf (stress, tangent "
                                   "or internal state)")
        it.trial = trial

    def residual(self, step: StepData, it: Iterate, r: Residual) -> None:
        r.add(self.operator.force(step, it.trial), self.name, scale=True)

    def tangent(self, step: StepData, it: Iterate, k: Tangent) -> None:
        k.displacement = self.operator.stiffness(step, it.trial)
        wide = getattr(self.operator, "wide_stiffness", None)
        if wide is not None:
            k.wide = wide(step, it.trial)

    def tangent_pattern(self, step: StepData):
        """The strain operator's dof pairs beyond the stencil pairs (B-bar and F-bar over the
        cell or nodal patch), or None."""
        pattern = getattr(self.operator, "tangent_pattern", None)
        return pattern(step) if pattern is not None else None
