"""The material interface: a small class, vectorised over particles.

A small-strain material maps the total strain at the points to the Cauchy stress and the
tangent d(stress)/d(strain). Subclass :class:`Material` (or just provide the same methods):

* ``check()`` raises :class:`gimpx.GimpxError` for bad parameters;
* ``initial_state(n)`` returns the internal variables, name -> array (n, ...);
* ``update(strain, state, dim)`` returns a :class:`MaterialResponse` for the trial total
  strain (N, 3, 3) (plane strain: zz = 0) from the state committed at the end of the last
  step. The tangent has shape (N or 1, dim, dim, dim, dim): dsigma_ij/deps_kl restricted to the
  grid axes. ``dim`` is 1 (uniaxial stress), 2 (plane strain) or 3;
* ``update_elastic(elastic_strain, state, dim)``: the same from the trial *elastic* strain
  (the return map's input). The finite-strain effect calls it with the trial logarithmic
  elastic strain, which makes any small-strain material a Hencky material.

``plastic`` tells the solver whether the material can be nonlinear: a linear elastic scene is
solved with one Newton iteration per step (plus the convergence check).

Regularisation (gradient plasticity, :class:`gimpx.GradientPlasticity`). A material whose
softening runs through one scalar hardening variable kappa (von Mises: the equivalent plastic
strain) can be regularised. It sets ``hardening_variable`` to the name of kappa in its state
and accepts ``regularisation=`` :class:`Nonlocal` in ``update`` and ``update_elastic``: the
return map then adds the micromorphic term to the yield stress,

    sigma_y(kappa)  ->  sigma_y(kappa) + H_chi (kappa - kappa_bar),

with kappa_bar the nonlocal variable at the points and H_chi the coupling modulus, and the
response carries a :class:`Coupling` (kappa after the return and its derivatives, and the
stress's derivative with respect to kappa_bar). Nothing else is asked of the material; the
gradient term owns the nodal field and its equation (docs/extending.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

LOCKING_NU = 0.49  # Poisson's ratio from which a Q1 grid with several points per cell locks


@dataclass
class Nonlocal:
    """The regularisation input of a return map (module docstring).

    Attributes:
        kappa_bar: the nonlocal hardening variable at the points (N,).
        modulus: the coupling modulus H_chi (> 0, stress units).
    """

    kappa_bar: npt.NDArray[np.float64]
    modulus: float


@dataclass
class Coupling:
    """What a regularised return map adds to its response (module docstring).

    Attributes:
        kappa: the hardening variable after the return (N,).
        dkappa_dstrain: d kappa / d strain (N, d, d), symmetric, for the strain the update
            was called with (total strain in ``update``, the elastic trial strain in
            ``update_elastic``), at fixed kappa_bar.
        dkappa_dkbar: d kappa / d kappa_bar (N,) at fixed strain.
        dstress_dkbar: d stress / d kappa_bar (N, d, d) at fixed strain.
    """

    kappa: npt.NDArray[np.float64]
    dkappa_dstrain: npt.NDArray[np.float64]
    dkappa_dkbar: npt.NDArray[np.float64]
    dstress_dkbar: npt.NDArray[np.float64]


@dataclass
class MaterialResponse:
    """What a material update returns.

    Attributes:
        stress: the stress (N, 3, 3).
        tangent: dsigma/deps (N or 1, d, d, d, d) on the grid axes.
        state: the trial internal state (name -> (N, ...)).
        elastic_strain: the elastic strain after the return map (N, 3, 3), or None when it
            equals the input (elastic).
        coupling: the regularised return's :class:`Coupling` (``regularisation`` given), or None.
    """

    stress: npt.NDArray[np.float64]
    tangent: npt.NDArray[np.float64]
    state: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)
    elastic_strain: npt.NDArray[np.float64] | None = None
    coupling: Coupling | None = None


class Material:
    """Base class of gimpx materials (see the module docstring for the interface)."""

    name = "material"
    linear = False
    #: the state name of the scalar hardening variable a regularisation acts on, or None
    hardening_variable: str | None = None

    def check(self) -> None:
        """Raise GimpxError on invalid parameters."""

    def initial_state(self, n: int) -> dict[str, npt.NDArray[np.float64]]:
        """The internal variables of ``n`` fresh points.

        Args:
            n: the number of points.

        Returns:
            name -> (n, ...) arrays (empty for an elastic material).
        """
        return {}

    def update(
        self, strain: npt.NDArray[np.float64], state: dict[str, npt.NDArray], dim: int
    ) -> MaterialResponse:
        """The response to the trial total strain (small strain).

        Args:
            strain: the trial total strain (N, 3, 3) (plane strain: zz = 0).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.

        Returns:
            A :class:`MaterialResponse`: stress (N, 3, 3), tangent (N or 1, dim, dim, dim,
            dim), the trial state.
        """
        return self.update_elastic(strain, state, dim)

    def update_elastic(
        self, elastic_strain: npt.NDArray[np.float64], state: dict[str, npt.NDArray], dim: int
    ) -> MaterialResponse:
        """The response to the trial elastic strain (the return map).

        Args:
            elastic_strain: the trial elastic strain (N, 3, 3) (the logarithmic one at finite
                strain, where the stress is read as the Kirchhoff stress).
            state: the committed state (never written into).
            dim: 1, 2 or 3 (finite strain calls it with 3).

        Returns:
            A :class:`MaterialResponse` with the elastic strain after the return.
        """
        raise NotImplementedError


def locking_warning(material: object, uses_bbar: bool, points_per_cell: float) -> str | None:
    """The warning for a nearly incompressible material that will lock, or None.

    With several points per cell every point imposes its own volume constraint on the Q1 grid
    (volumetric locking: a much too stiff response) when Poisson's ratio approaches 0.5. The
    B-bar effect relaxes the constraints; one point per cell has no more constraints than the
    grid can carry.

    Args:
        material: the scene's material (its Poisson's ratio is read from ``nu``; a material
            without ``nu`` gets no warning).
        uses_bbar: whether the scene has the ``bbar`` effect.
        points_per_cell: the mean number of material points per occupied cell.

    Returns:
        The message when ``nu >= LOCKING_NU``, B-bar is off and ``points_per_cell > 1``;
        otherwise None.
    """
    nu = getattr(material, "nu", None)
    if nu is None or uses_bbar or not points_per_cell > 1.0:
        return None
    nu = float(nu)
    if not nu >= LOCKING_NU:
        return None
    return (
        f"Poisson's ratio nu = {nu:g} >= {LOCKING_NU:g} (nearly incompressible) with "
        f"{points_per_cell:g} points per cell and no B-bar: the grid locks volumetrically and "
        "the response comes out far too stiff. Add the B-bar effect ([[effects]] type = "
        "\"bbar\"), or seed one point per cell."
    )
