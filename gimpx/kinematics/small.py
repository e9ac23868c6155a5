"""Kinematics strategies: small strain (the default) and the choice of finite strain.

A kinematics strategy turns the grid increment of a load step into the points' trial response
(stress, tangent, state, and the current gradients and volumes the internal force uses). The
scene chooses one (``Scene(kinematics=...)`` or the ``finite_strain`` effect); terms never
test which one runs.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import numba, use_compiled
from gimpx.errors import GimpxError
from gimpx.terms.base import Iterate, PointResponse, StepData, Term

Array = npt.NDArray[np.float64]


def pad3(a: Array) -> Array:
    """Embed (N, d, d) tensors in (N, 3, 3) with zeros (plane strain / uniaxial)."""
    out = np.zeros((a.shape[0], 3, 3))
    d = a.shape[1]
    out[:, :d, :d] = a
    return out


def small_strain_numpy(strain_n: Array, grad: Array) -> Array:
    """The total small strain eps_n + sym(grad), embedded in 3 x 3 (numpy reference).

    Args:
        strain_n: the strain at the start of the step (N, 3, 3).
        grad: the increment's gradient at the points (N, d, d).

    Returns:
        (N, 3, 3).
    """
    return strain_n + pad3(0.5 * (grad + grad.transpose(0, 2, 1)))


def small_strain(strain_n: Array, grad: Array, compiled: bool | None = None) -> Array:
    """:func:`small_strain_numpy` in one compiled pass for large problems.

    Args:
        strain_n, grad: as :func:`small_strain_numpy`.
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size (:func:`gimpx.dispatch.use_compiled`).

    Returns:
        (N, 3, 3).
    """
    if not use_compiled(grad.shape[0], compiled):
        return small_strain_numpy(strain_n, grad)
    out = np.empty((grad.shape[0], 3, 3))
    _small_strain(np.ascontiguousarray(strain_n, dtype=float),
                  np.ascontiguousarray(grad, dtype=float), out)
    return out


def deformation_update_numpy(grad: Array, F_n: Array) -> Array:
    """The deformation gradient after the increment, F = (I + grad) F_n, grad embedded in
    3 x 3 (numpy reference).

    Args:
        grad: the increment's gradient at the points (N, d, d).
        F_n: the deformation gradient at the start of the step (N, 3, 3).

    Returns:
        (N, 3, 3).
    """
    return np.einsum("pij,pjk->pik", pad3(grad) + np.eye(3), F_n)


def deformation_update(grad: Array, F_n: Array, compiled: bool | None = None) -> Array:
    """:func:`deformation_update_numpy` in one compiled pass for large problems.

    Args:
        grad, F_n: as :func:`deformation_update_numpy`.
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size (:func:`gimpx.dispatch.use_compiled`).

    Returns:
        (N, 3, 3).
    """
    if not use_compiled(grad.shape[0], compiled):
        return deformation_update_numpy(grad, F_n)
    out = np.empty((grad.shape[0], 3, 3))
    _deformation_update(np.ascontiguousarray(grad, dtype=float),
                        np.ascontiguousarray(F_n, dtype=float), out)
    return out


class StandardOperator:
    """The GIMP strain operator: eps = sym(sum_a du_a (x) G_a), force and stiffness by the
    compiled kernels (eqs 13-14)."""

    name = "standard"

    def strain(self, step: StepData, grad: Array) -> tuple[Array, int, dict]:
        """Trial total strain (N, 3, 3), the dimension the material law sees, extras."""
        return small_strain(step.points.strain, grad), step.grid.dim, {}

    def finite_strain(self) -> StandardOperator | None:
        """The operator a finite-strain run uses in place of this one (None: there is none).
        The standard operator is the same at finite strain (current gradients, volumes)."""
        return self

    def finite_update(self, material, step: StepData, grad: Array, regularisation=None):
        """The Hencky update of the step's points (finite strain) and the operator's extras,
        each material of the scene on its own points (:func:`gimpx.materials.dispatch.
        by_material`).

        Args:
            material: the scene's material (or :class:`gimpx.MaterialSet`).
            step: the step's data.
            grad: the increment's gradient at the points w.r.t. the configuration at the
                start of the step (N, d, d).
            regularisation: the nonlocal input of a regularised point law
                (:class:`gimpx.materials.base.Nonlocal`), or None.

        Returns:
            (:class:`gimpx.kinematics.hencky.FiniteStrainResponse`, extras dict).
        """
        from gimpx.kinematics.hencky import hencky_update
        from gimpx.materials.base import Nonlocal
        from gimpx.materials.dispatch import by_material

        points, dim = step.points, step.grid.dim
        if regularisation is None:
            return by_material(material, points.material, hencky_update, grad,
                               step.stencil.gradients, points.F, points.be, points.volume,
                               points.state, dim=dim), {}
        modulus = regularisation.modulus

        def update(one, g, g_n, F_n, be_n, v_n, state, kappa_bar):
            return hencky_update(one, g, g_n, F_n, be_n, v_n, state, dim,
                                 regularisation=Nonlocal(kappa_bar, modulus))

        return by_material(material, points.material, update, grad, step.stencil.gradients,
                           points.F, points.be, points.volume, points.state,
                           regularisation.kappa_bar), {}

    def force(self, step: StepData, trial) -> Array:
        """The nodal internal force (n_nodes, d), fused over the points."""
        return step.assembler.internal_force(trial.gradients, trial.stress, trial.volume)

    def stiffness(self, step: StepData, trial):
        """The displacement block summed onto the node pairs (PairBlocks)."""
        return step.assembler.group_stiffness(trial.gradients, trial.tangent, trial.volume)


class SmallStrain:
    """Small strain: the points stay the quadrature points of their stencils; the strain is
    the sum of the step increments' symmetric gradients (eps = eps_n + sym grad du)."""

    name = "small"
    finite = False

    def evaluate(self, law, operator, step: StepData, it: Iterate):
        """The points' trial response to the iterate (a PointResponse)."""
        points = step.points
        grad = step.stencil.gradient(it.du)
        strain, law_dim, extras = operator.strain(step, grad)
        response = law(strain, points.state, law_dim, step, it)
        # (F only for the commit: PointResponse.resolved_F forms it once)
        return PointResponse(response.stress, response.tangent, step.stencil.gradients,
                             points.volume, response.state, strain, None, None,
                             extras={**extras, **response.extras},
                             deformation=partial(deformation_update, grad, points.F))


class FiniteStrain(Term):
    """Turn on updated-Lagrangian finite strain with Hencky elasticity (multiplicative split).

    Any small-strain material then acts in logarithmic strain space (see
    :func:`gimpx.kinematics.hencky.hencky_update`); gradients and volumes are those of the
    current configuration, and the geometric stiffness is part of the tangent. Listing this
    effect selects the :class:`gimpx.kinematics.hencky.Hencky` strategy.
    """

    name = "finite_strain"

    def check(self, scene) -> None:
        if scene.grid.dim == 1:
            raise GimpxError("finite strain needs a 2D or 3D grid; remove 'finite_strain' in 1D.")

    def kinematics(self):
        from gimpx.kinematics.hencky import Hencky

        return Hencky()


if numba is not None:

    @numba.njit(cache=True)
    def _small_strain(strain_n, grad, out):  # pragma: no cover - compiled
        n, d = grad.shape[0], grad.shape[1]
        for p in range(n):
            for i in range(3):
                for j in range(3):
                    e = strain_n[p, i, j]
                    if i < d and j < d:
                        e += 0.5 * (grad[p, i, j] + grad[p, j, i])
                    out[p, i, j] = e

    @numba.njit(cache=True)
    def _deformation_update(grad, F_n, out):  # pragma: no cover - compiled
        n, d = grad.shape[0], grad.shape[1]
        for p in range(n):
            for i in range(3):
                for k in range(3):
                    f = 0.0  # sum_j (delta_ij + grad_ij) F_jk, in the reference's order
                    for j in range(3):
                        a = 1.0 if i == j else 0.0
                        if i < d and j < d:
                            a += grad[p, i, j]
                        f += a * F_n[p, j, k]
                    out[p, i, k] = f
