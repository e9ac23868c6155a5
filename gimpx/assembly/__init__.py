"""Assembly: the lattice node-pair pattern (:mod:`~gimpx.assembly.pattern`), the PETSc matrix
and vectors of a load step (:mod:`~gimpx.assembly.system`), and the compiled kernels beside
their numpy references (:mod:`~gimpx.assembly.kernels`)."""

from gimpx.assembly.kernels import particle_force, particle_stiffness
from gimpx.assembly.pattern import NodePairPattern, PairBlocks, combined_numbering
from gimpx.assembly.system import StencilAssembler

__all__ = [
    "NodePairPattern",
    "PairBlocks",
    "StencilAssembler",
    "combined_numbering",
    "particle_force",
    "particle_stiffness",
]
