"""Materials evaluated at the particles (vectorised)."""

from gimpx.materials.base import Material, MaterialResponse, locking_warning
from gimpx.materials.linear_elastic import LinearElastic
from gimpx.materials.von_mises import VonMises

__all__ = ["LinearElastic", "Material", "MaterialResponse", "VonMises", "locking_warning"]
