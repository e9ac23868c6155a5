"""Linear isotropic elasticity (seed eq 6): sigma = lambda tr(eps) I + 2 mu eps.

From ``gimpx.dispatch.SMALL`` points on the stress is computed by the compiled kernel
:func:`gimpx.materials.kernels.linear_elastic_small` (and the Hencky update by
:func:`gimpx.materials.kernels.hencky_von_mises`); :meth:`LinearElastic.update_elastic_numpy`
is the reference.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import use_compiled
from gimpx.errors import GimpxError
from gimpx.materials.base import Material, MaterialResponse
from gimpx.materials.kernels import linear_elastic_small


def isotropic_tangent(lam: float, mu: float, dim: int) -> npt.NDArray[np.float64]:
    """C_ijkl = lam d_ij d_kl + mu (d_ik d_jl + d_il d_jk), restricted to dim axes (1, d,d,d,d)."""
    eye = np.eye(dim)
    c = (
        lam * np.einsum("ij,kl->ijkl", eye, eye)
        + mu * (np.einsum("ik,jl->ijkl", eye, eye) + np.einsum("il,jk->ijkl", eye, eye))
    )
    return c[None]


class LinearElastic(Material):
    """Isotropic linear elasticity with Young's modulus E and Poisson's ratio nu.

    1D is uniaxial stress (sigma_xx = E eps_xx, lateral strains free); 2D is plane strain.
    Both parameters are required (no default Poisson's ratio: write ``nu = 0.0`` for none).

    Args:
        E: Young's modulus (> 0).
        nu: Poisson's ratio (-1 < nu < 0.5).
    """

    name = "linear_elastic"
    linear = True
    #: True / False forces the compiled kernels or the numpy reference; None chooses by size
    compiled: bool | None = None

    def __init__(self, E: float, nu: float) -> None:
        self.E = float(E)
        self.nu = float(nu)

    def check(self) -> None:
        if not np.isfinite(self.E) or self.E <= 0.0:
            raise GimpxError(f"Young's modulus E must be > 0 (got E = {self.E}).")
        if not np.isfinite(self.nu) or not -1.0 < self.nu < 0.5:
            raise GimpxError(
                f"Poisson's ratio nu must lie in (-1, 0.5) (got nu = {self.nu}); nu = 0.5 is "
                "incompressible and has no finite bulk modulus."
            )

    @property
    def lame(self) -> tuple[float, float]:
        mu = self.E / (2.0 * (1.0 + self.nu))
        lam = self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))
        return lam, mu

    def kernel_parameters(self) -> tuple[float, ...] | None:
        """(E, K, mu, 0, 0, 0) for the compiled kernels (no return map), or None for a
        subclass (which may change the law: it runs the numpy path)."""
        if type(self) is not LinearElastic:
            return None
        lam, mu = self.lame
        return (self.E, lam + 2.0 * mu / 3.0, mu, 0.0, 0.0, 0.0)

    def update_elastic(self, strain, state, dim):
        """Stress (N, 3, 3) and the shared tangent (1, d, d, d, d) of the strain (N, 3, 3).

        Args:
            strain: the trial total strain (N, 3, 3).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.

        Returns:
            A :class:`gimpx.MaterialResponse` (stress, tangent, trial state, elastic strain).
        """
        if self.kernel_parameters() is None or not use_compiled(strain.shape[0], self.compiled):
            return self.update_elastic_numpy(strain, state, dim)
        lam, mu = self.lame
        stress = linear_elastic_small(strain, lam, mu, self.E, dim)
        if dim == 1:
            return MaterialResponse(stress, np.full((1, 1, 1, 1, 1), self.E))
        return MaterialResponse(stress, isotropic_tangent(lam, mu, dim))

    def update_elastic_numpy(self, strain, state, dim):
        """:meth:`update_elastic` in numpy: the reference of the compiled kernel.

        Args:
            strain: the trial total strain (N, 3, 3).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.

        Returns:
            The same :class:`gimpx.MaterialResponse` as :meth:`update_elastic`.
        """
        if dim == 1:
            stress = np.zeros_like(strain)
            stress[:, 0, 0] = self.E * strain[:, 0, 0]
            return MaterialResponse(stress, np.full((1, 1, 1, 1, 1), self.E))
        lam, mu = self.lame
        trace = np.trace(strain, axis1=1, axis2=2)
        stress = 2.0 * mu * strain
        stress[:, [0, 1, 2], [0, 1, 2]] += lam * trace[:, None]
        return MaterialResponse(stress, isotropic_tangent(lam, mu, dim))
