"""Solving a scene: the load-step driver (:mod:`~gimpx.solver.driver`: steps, cuts, commit,
migration), the generic Newton (:mod:`~gimpx.solver.newton`) and the path controls
(:mod:`~gimpx.solver.control`: load control, indirect displacement control)."""

from gimpx.solver.control import IndirectControl, LoadControl
from gimpx.solver.driver import (
    PhaseTimer,
    Solver,
    SolverSettings,
    StepRecord,
    convergence_rate,
    right_stretch_diagonal,
)
from gimpx.solver.linear import DEFAULT_PETSC_OPTIONS, create_ksp, describe_ksp
from gimpx.solver.newton import LinearSolver, NewtonResult, newton

__all__ = [
    "DEFAULT_PETSC_OPTIONS",
    "IndirectControl",
    "LinearSolver",
    "LoadControl",
    "NewtonResult",
    "PhaseTimer",
    "Solver",
    "SolverSettings",
    "StepRecord",
    "convergence_rate",
    "create_ksp",
    "describe_ksp",
    "newton",
    "right_stretch_diagonal",
]
