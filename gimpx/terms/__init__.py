"""Terms: every piece of physics a load step assembles (:mod:`~gimpx.terms.base` holds the
protocol). Loads, Dirichlet constraints, the ghost penalty and the material's internal force
live here; B-bar and finite strain in :mod:`gimpx.kinematics`, gradient plasticity in
:mod:`gimpx.gradient`."""

from gimpx.terms.base import (
    Constraint,
    DofMap,
    Effect,
    FieldSpace,
    Iterate,
    LawResponse,
    PointResponse,
    Residual,
    StepData,
    Tangent,
    Term,
)
from gimpx.terms.dirichlet import Dirichlet, constrained_dofs, reaction_labels
from gimpx.terms.extension import SmallSupportExtension
from gimpx.terms.geostatic import Geostatic
from gimpx.terms.ghost import GhostPenalty
from gimpx.terms.internal import InternalForce, MaterialLaw
from gimpx.terms.loads import Gravity, Load, PointLoad, Traction
from gimpx.terms.particles import ParticleDisplacement, ParticleTraction

__all__ = [
    "Constraint",
    "DofMap",
    "Dirichlet",
    "Effect",
    "FieldSpace",
    "GhostPenalty",
    "Geostatic",
    "Gravity",
    "InternalForce",
    "Iterate",
    "LawResponse",
    "Load",
    "MaterialLaw",
    "ParticleDisplacement",
    "ParticleTraction",
    "PointLoad",
    "PointResponse",
    "Residual",
    "SmallSupportExtension",
    "StepData",
    "Tangent",
    "Term",
    "Traction",
    "constrained_dofs",
    "reaction_labels",
]
