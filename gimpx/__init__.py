"""gimpx: implicit GIMP (generalised interpolation material point method) on FEniCSx/DOLFINx.

DOLFINx supplies the background mesh, the function spaces and their index maps, and PETSc;
gimpx supplies the particles, the GIMP weights on the grid, materials, effects and the
implicit load-step loop.
"""

from gimpx import _dolfinx  # noqa: F401  (clear message when DOLFINx is missing)
from gimpx.errors import ConvergenceError, GimpxError
from gimpx.gradient import GradientPlasticity
from gimpx.grid import BackgroundGrid
from gimpx.kinematics import BBar, FiniteStrain
from gimpx.materials import (
    DruckerPrager,
    LinearElastic,
    Material,
    MaterialResponse,
    MaterialSet,
    MohrCoulomb,
    VonMises,
)
from gimpx.points import MaterialPoints
from gimpx.results import Results, ResultStep, read_results
from gimpx.scene import Loading, OutputSettings, Scene, register_effect, register_material
from gimpx.solver import IndirectControl, Solver, SolverSettings
from gimpx.stencil import Stencil, build_stencil
from gimpx.terms import (
    Dirichlet,
    Effect,
    Geostatic,
    GhostPenalty,
    Gravity,
    ParticleDisplacement,
    ParticleTraction,
    PointLoad,
    SmallSupportExtension,
    Term,
    Traction,
)

__version__ = "0.1.0"

__all__ = [
    "BBar",
    "BackgroundGrid",
    "ConvergenceError",
    "Dirichlet",
    "DruckerPrager",
    "Effect",
    "FiniteStrain",
    "Geostatic",
    "GhostPenalty",
    "GimpxError",
    "GradientPlasticity",
    "Gravity",
    "IndirectControl",
    "LinearElastic",
    "Loading",
    "Material",
    "MaterialPoints",
    "MaterialResponse",
    "MaterialSet",
    "MohrCoulomb",
    "OutputSettings",
    "ParticleDisplacement",
    "ParticleTraction",
    "PointLoad",
    "ResultStep",
    "Results",
    "Scene",
    "SmallSupportExtension",
    "Solver",
    "SolverSettings",
    "Stencil",
    "Term",
    "Traction",
    "VonMises",
    "build_stencil",
    "read_results",
    "register_effect",
    "register_material",
]
