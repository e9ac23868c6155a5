"""Materials evaluated at the particles (vectorised)."""

from gimpx.materials.base import (
    Material,
    MaterialResponse,
    locking_warning,
)
from gimpx.materials.dispatch import MaterialSet, by_material
from gimpx.materials.drucker_prager import DruckerPrager
from gimpx.materials.linear_elastic import LinearElastic
from gimpx.materials.locking import plastic_locking_warning
from gimpx.materials.mohr_coulomb import MohrCoulomb
from gimpx.materials.von_mises import VonMises

__all__ = ["DruckerPrager", "LinearElastic", "Material", "MaterialResponse", "MaterialSet",
           "MohrCoulomb", "VonMises", "by_material", "locking_warning",
           "plastic_locking_warning"]
