"""Gradient elasto-plasticity (seed sec. 3.2, after de Borst & Muehlhaus 1992), in the form
that keeps the Kuhn-Tucker conditions at every point: the micromorphic regularisation.

The model of de Borst & Muehlhaus puts the Laplacian of the plastic multiplier kappa in the
yield function, f = sigma_eq - sigma_y(kappa) + c lap(kappa) <= 0 (c > 0, stress x length^2),
and solves for kappa as a nodal unknown on a C1 Hermite field. Imposing the Kuhn-Tucker
conditions on that field is the difficulty: a finite field cannot be zero exactly where the
points are elastic and free where they are plastic, so the zone snaps to whole vertex patches
and points released from it violate f <= 0.

gimpx therefore carries two multipliers (Forest 2009, "Micromorphic approach for gradient
elasticity, viscoplasticity, and damage", J. Eng. Mech. 135; Anand, Aslan & Chester 2012,
"A large-deformation gradient theory for elastic-plastic materials: strain softening and
regularization of shear bands", Int. J. Plast. 30-31): the local one, kappa, at the points,
and the nonlocal one, kappa_bar, the nodal unknown on the Hermite (BFS) field of
:class:`gimpx.basis.hermite.HermiteSpace`. They are tied by an energy H_chi/2 (kappa -
kappa_bar)^2 and kappa_bar has the gradient energy c/2 |grad kappa_bar|^2, so

    yield (every point):       f = sigma_eq - sigma_y(kappa) - H_chi (kappa - kappa_bar) <= 0,
                               Delta kappa >= 0,  f Delta kappa = 0,
    micro-force balance:       c lap(kappa_bar) = H_chi (kappa_bar - kappa) in the body,
                               grad kappa_bar . n = 0 on its boundary.

Eliminating H_chi (kappa - kappa_bar) = -c lap(kappa_bar) gives f = sigma_eq - sigma_y(kappa) +
c lap(kappa_bar): the yield function of de Borst & Muehlhaus, reached as H_chi grows (kappa -
kappa_bar = O(1/H_chi)). The yield condition is a local return map at each point (the
material's own, with the yield stress shifted by H_chi (kappa - kappa_bar) and the slope H +
H_chi; :class:`gimpx.materials.base.Nonlocal`), so the Kuhn-Tucker conditions hold at every
point to round-off, the plastic zone grows point by point, and any material with one scalar
softening variable plugs in. Only the micro-force balance, a linear elliptic equation, is
weak:

    R_l,b = sum_p v_p (c grad h_b . grad kappa_bar + h_b H_chi (kappa_bar - kappa)) = 0

over all points. Every Hermite dof that some point reaches is free, except the dofs of a
vertex that the points hold so weakly (a point that just crossed into a cell, near its far
corner) that the Gram matrix of its dofs over the points, sum_p v (c grad h_a . grad h_b +
H_chi h_a h_b), has a smallest eigenvalue below :data:`SLIVER` of a full body's (both scaled
by the latter's diagonal): those dofs are fixed for the step (their increment zero), as the
small-support displacement dofs are extended, so that the coupled matrix stays well
conditioned (:meth:`GradientPlasticity._supported`). Cells that
hold a few points only (at a free surface that does not follow the grid) can leave
combinations of their dofs that vanish at every point; the step's increment is therefore
also held by a cell-integral energy of weight :data:`STABILISATION` (a relative 1e-6),
eps/2 int_cell c |grad Delta kappa_bar|^2 over the cells that hold points, which fixes those
combinations at their least-energy values, changes the solution by a relative O(eps) and
leaves a homogeneous one unchanged. In 1D with linear
softening H < 0 the plastic zone is about 2 pi sqrt(-c / H) wide (:meth:`band_width`), exactly
so as H_chi / abs(H) grows; H_chi must exceed -H for the regularisation to hold
(:meth:`GradientPlasticity.check`).

Where the micro-force exceeds a point's strength. At the flanks of a band that has softened
to the residual strength, the micro-force H_chi (kappa_bar - kappa) = c lap(kappa_bar) can
exceed sigma_y(kappa) minus the residual strength: unbounded, the regularised yield stress
sigma_y(kappa) + H_chi (kappa - kappa_bar) would fall below the fully softened material's, to
zero and below, where no stress q >= 0 meets f = 0 (the local problem has no solution). The
regularised yield stress is therefore floored at the residual strength,
r = max(sigma_y(kappa) + H_chi (kappa - kappa_bar), residual_yield)
(:meth:`gimpx.materials.VonMises.regularised_yield_stress`; for the frictional materials the
cohesion, max(c(kappa) + H_chi (kappa - kappa_bar), residual_cohesion):
:meth:`gimpx.materials.DruckerPrager.regularised_cohesion`): a floored point flows at the
residual strength, perfectly plastic, and does not depend on kappa_bar in that step. f = 0 then
holds at every point that flows; the step's report counts the floored points
(``floored_points``) through the material's ``floored_by_regularisation``.

Moving points and large deformation. The points carry kappa (the material's state) and
kappa_bar and grad kappa_bar at the end of the last step (``kappa_nonlocal``,
``grad_kappa_nonlocal``); each load step's Hermite field on the reset grid is the step's
increment, kappa_bar_p = kappa_bar_n,p + h_p^T Delta Lambda. At finite strain the micro-force
balance is integrated over the current configuration (v = det(dF) v_n, grad = dF^-T grad_n)
and the points' grad kappa_bar is pushed forward with the step; the tangent of the coupled
[u, kappa_bar] system is exact (:mod:`gimpx.gradient.kernels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI
from gimpx.errors import GimpxError
from gimpx.gradient.kernels import micro_force, push_forward
from gimpx.kinematics.fbar import FBAR_J
from gimpx.materials.base import Nonlocal
from gimpx.terms.base import FieldSpace, Iterate, LawResponse, Residual, StepData, Tangent, Term

#: the name of the nonlocal field among the step's unknowns
FIELD = "multiplier"
#: the coupling modulus H_chi of a softening material by default: this times abs(H)
MODULUS_FACTOR = 10.0
#: a vertex whose scaled Gram matrix has its smallest eigenvalue below this fraction of a
#: full body's has its Hermite dofs fixed for the step
SLIVER = 1e-5
#: the weight of the cell-integral stabilisation of the step's field (module docstring)
STABILISATION = 1e-6
#: what :meth:`GradientPlasticity.check` asks of a regularised material besides
#: ``hardening_variable`` and ``update(..., regularisation=)`` (docs/extending.md)
REGULARISED_INTERFACE = ("hardening", "E", "strength_scale", "regularised_yield_function",
                         "floored_by_regularisation")
Array = npt.NDArray[np.float64]


def cell_matrices(spacing) -> tuple[Array, Array]:
    """The stiffness A = int grad h grad h^T and mass M = int h h^T of one Hermite cell
    (nh, nh), by 4-point Gauss quadrature per axis (exact for the bicubic products).

    Args:
        spacing: the cell size per axis (d,).

    Returns:
        (A, M).
    """
    from gimpx.basis.hermite import bfs_basis

    spacing = np.asarray(spacing, dtype=float)
    d = spacing.size
    x1, w1 = np.polynomial.legendre.leggauss(4)
    x1, w1 = 0.5 * (x1 + 1.0), 0.5 * w1
    grids = np.meshgrid(*([x1] * d), indexing="ij")
    xi = np.stack([g.ravel() for g in grids], axis=1)
    w = np.prod(np.meshgrid(*([w1] * d), indexing="ij"), axis=0).ravel() * np.prod(spacing)
    values, gradients, _ = bfs_basis(xi, spacing)
    A = np.einsum("q,qbj,qcj->bc", w, gradients, gradients)
    M = np.einsum("q,qb,qc->bc", w, values, values)
    return A, M


def initial_gradient_state(n: int) -> dict[str, Array]:
    """The per-point state of the regularisation: kappa_bar and its gradient at the end of the
    last step.

    Args:
        n: the number of points.

    Returns:
        ``kappa_nonlocal`` (n,) and ``grad_kappa_nonlocal`` (n, 3).
    """
    return {"kappa_nonlocal": np.zeros(n), "grad_kappa_nonlocal": np.zeros((n, 3))}


@dataclass
class KuhnTucker:
    """How well a converged step meets the conditions of the model (module docstring).

    Attributes:
        max_yield_elastic: the largest f / sigma_y0 at the points that did not flow in the
            step (Delta kappa = 0; f <= 0 must hold).
        min_increment: the smallest Delta kappa of the step (>= 0 must hold).
        max_consistency: the largest |f| / sigma_y0 at the points that flowed (f = 0).
        balance: the relative residual of the micro-force balance (the weak condition).
        plastic_points: the number of points that flowed in the step.
        floored_points: points that flowed at the floor of the regularised yield stress,
            where the micro-force H_chi (kappa_bar - kappa) exceeds sigma_y(kappa) minus the
            residual strength (module docstring).
    """

    max_yield_elastic: float
    min_increment: float
    max_consistency: float
    balance: float
    plastic_points: int
    floored_points: int = 0

    def as_dict(self) -> dict[str, float]:
        """The report as plain numbers (summary.json)."""
        return {k: float(v) for k, v in self.__dict__.items()}


class GradientLaw:
    """The point law of a regularised material: the material's return map with the nonlocal
    input of the step's iterate.

    Args:
        term: the :class:`GradientPlasticity` term.
        material: the regularised material.
    """

    def __init__(self, term: GradientPlasticity, material) -> None:
        self.term = term
        self.material = material

    def regularisation(self, step: StepData, it: Iterate, state) -> Nonlocal:
        """The nonlocal input of the iterate at the points (kappa_bar, H_chi)."""
        kbar = self.term.kappa_bar(step, it, state)[0]
        return Nonlocal(kbar, self.term.modulus)

    def __call__(self, strain, state, dim: int, step: StepData, it: Iterate) -> LawResponse:
        """Stress, tangent, trial state and the coupling at the points (small strain)."""
        response = self.material.update(strain, state, dim,
                                        regularisation=self.regularisation(step, it, state))
        return LawResponse(response.stress, response.tangent, response.state,
                           {"coupling": response.coupling})


class GradientPlasticity(Term):
    """Regularise a softening material with the gradient of its hardening variable.

    ``c`` is the gradient coefficient (stress x length^2); with linear softening H < 0 a 1D
    plastic zone is about ``2 pi sqrt(-c/H)`` wide (:meth:`band_width`). ``modulus`` is the
    coupling modulus H_chi (default :data:`MODULUS_FACTOR` abs(H) for softening, else E / 10);
    the model approaches de Borst & Muehlhaus' as H_chi / abs(H) grows (module docstring).
    Needs a material with a ``hardening_variable`` and the regularised return (von Mises,
    Drucker-Prager, Mohr-Coulomb: docs/extending.md lists the interface), small or finite
    strain.

    Args:
        c: the gradient coefficient (stress x length^2), > 0.
        modulus: the coupling modulus H_chi (stress), > 0, or None for the default.
    """

    name = "gradient_plasticity"

    def __init__(self, c: float, modulus: float | None = None) -> None:
        self.c = float(c)
        self.modulus_given = None if modulus is None else float(modulus)
        self.modulus = self.modulus_given
        self.finite = False
        self.report_of_step: KuhnTucker | None = None
        #: per converged sub-step since the last report: the points whose status (flowed,
        #: floored) changed at each iteration, and the balance's relative residual there
        self._passes: list[dict[str, list]] = []

    @staticmethod
    def zone(c: float, hardening: float, modulus: float) -> tuple[float, float]:
        """The 1D plastic zone of linear softening: the wave number k and theta = k a.

        In a bar of uniform stress the zone abs(xi) < a of the model (module docstring) has
        kappa_bar = (sigma - sigma_y0) / H + A cos(k xi) inside, with k^2 = -H H_chi /
        (c (H + H_chi)), and an exponential tail exp(-m (abs(xi) - a)), m^2 = H_chi / c, outside;
        C1 continuity and f = 0 with kappa = 0 at the edge give tan(k a) = -sqrt(-H / (H +
        H_chi)), so theta = pi - arctan(sqrt(-H / (H + H_chi))) (-> pi, a -> pi sqrt(-c / H),
        as H_chi -> infinity).

        Args:
            c: the gradient coefficient.
            hardening: the softening modulus H (< 0).
            modulus: the coupling modulus H_chi (> -H).

        Returns:
            (k, theta).

        Raises:
            GimpxError: H >= 0 or H_chi <= -H.
        """
        if hardening >= 0 or modulus <= -hardening:
            raise GimpxError("a plastic zone of finite width needs softening (H < 0) and a "
                             "coupling modulus H_chi > -H.")
        k = np.sqrt(-hardening * modulus / (c * (hardening + modulus)))
        theta = np.pi - np.arctan(np.sqrt(-hardening / (hardening + modulus)))
        return float(k), float(theta)

    def _modulus_for(self, hardening: float) -> float:
        return (MODULUS_FACTOR * abs(hardening) if self.modulus_given is None
                else self.modulus_given)

    @classmethod
    def from_band_width(cls, width: float, hardening: float,
                        modulus: float | None = None) -> GradientPlasticity:
        """The term whose 1D softening zone is ``width`` wide (:meth:`band_width`).

        Args:
            width: the zone width 2a.
            hardening: the softening modulus H (< 0).
            modulus: the coupling modulus H_chi, or None for the default 10 abs(H).

        Returns:
            The :class:`GradientPlasticity` term.

        Raises:
            GimpxError: H >= 0.
        """
        if hardening >= 0:
            raise GimpxError("a band width follows from softening only (hardening < 0).")
        chi = MODULUS_FACTOR * -hardening if modulus is None else float(modulus)
        k1, theta = cls.zone(1.0, hardening, chi)  # k = k1 / sqrt(c)
        return cls(c=(k1 * width / (2.0 * theta)) ** 2, modulus=modulus)

    def band_width(self, hardening: float) -> float:
        """The width 2a of the 1D plastic zone under linear softening (:meth:`zone`); it tends
        to de Borst & Muehlhaus' 2 pi sqrt(-c / H) as H_chi / abs(H) grows.

        Args:
            hardening: the softening modulus H (< 0).

        Returns:
            The width.
        """
        k, theta = self.zone(self.c, hardening, self._modulus_for(hardening))
        return 2.0 * theta / k

    def effective_width(self, hardening: float) -> float:
        """The length W over which the 1D zone's plastic strain adds up: int kappa dx = W
        (sigma_y0 - sigma) / -H, W = 2 (a - tan(theta) / k) (= 2 pi sqrt(-c / H) in the
        limit), so a bar of length L shortens by u = sigma L / E + W (sigma - sigma_y0) / H.

        Args:
            hardening: the softening modulus H (< 0).

        Returns:
            W.
        """
        k, theta = self.zone(self.c, hardening, self._modulus_for(hardening))
        return 2.0 * (theta - np.tan(theta)) / k

    def default_modulus(self, material) -> float:
        """H_chi for ``material`` when none is given: 10 abs(H) for softening, else E / 10.
        H is the material's ``hardening`` attribute, the slope of its strength (the yield
        stress of von Mises, the cohesion of Drucker-Prager and Mohr-Coulomb) in the hardening
        variable on the linear branch, in the units of H_chi (docs/extending.md).

        Args:
            material: the regularised material.

        Returns:
            The coupling modulus.
        """
        hardening = float(getattr(material, "hardening", 0.0))
        if hardening < 0.0:
            return MODULUS_FACTOR * -hardening
        return 0.1 * float(material.E)

    def check(self, scene) -> None:
        """Refuse bad parameters, a material without a hardening variable, B-bar and too few
        points per cell; choose the coupling modulus.

        Args:
            scene: the prepared scene.

        Raises:
            GimpxError: naming the problem and the fix.
        """
        if not np.isfinite(self.c) or self.c <= 0:
            raise GimpxError(f"gradient_plasticity c must be finite and > 0 (got {self.c}); "
                             "c = 0 is the local model: remove the effect.")
        from gimpx.materials.dispatch import members

        material = scene.material
        if len(members(material)) > 1:
            raise GimpxError(
                "gradient_plasticity regularises the scene's one material; a scene with "
                "several materials is not supported yet: use one material (a weak zone can "
                "be a per-point sigma_y0).")
        material = members(material)[0]
        variable = getattr(material, "hardening_variable", None)
        if variable is None:
            raise GimpxError(
                f"gradient_plasticity regularises a material's scalar hardening variable; "
                f"{type(material).__name__} declares none (hardening_variable). Use "
                "type 'von_mises', 'drucker_prager' or 'mohr_coulomb', or see "
                "docs/extending.md for the interface.")
        missing = [name for name in REGULARISED_INTERFACE if not hasattr(material, name)]
        if missing:
            raise GimpxError(
                f"gradient_plasticity needs the regularised-material interface; "
                f"{type(material).__name__} lacks {', '.join(missing)} (docs/extending.md, "
                "'A material that gradient plasticity can regularise').")
        self.modulus = (self.default_modulus(material) if self.modulus_given is None
                        else self.modulus_given)
        if not np.isfinite(self.modulus) or self.modulus <= 0:
            raise GimpxError(f"gradient_plasticity modulus must be finite and > 0 (got "
                             f"{self.modulus}).")
        hardening = float(getattr(material, "hardening", 0.0))
        if hardening < 0 and self.modulus <= -hardening:
            raise GimpxError(
                f"gradient_plasticity modulus {self.modulus:g} must exceed the softening "
                f"modulus |H| = {-hardening:g}, or the softening is not regularised; leave "
                f"it out (the default is {MODULUS_FACTOR:g} |H|).")
        self.finite = bool(scene.finite_strain)
        grid, points = scene.grid, scene.points
        cells = grid.cell_of(points.x)
        flat = np.ravel_multi_index(tuple(cells.T[::-1]), tuple(grid.cells[::-1]))
        per_cell = np.bincount(flat)
        median = float(np.median(per_cell[per_cell > 0]))
        needed = 3**grid.dim
        if median < needed:
            raise GimpxError(
                f"gradient_plasticity needs at least 3 points per cell per direction ({needed} "
                f"per cell in {grid.dim}D) to integrate the C1 Hermite field, which has "
                f"2^d dofs per vertex; the cells hold {median:g} (median). Seed with "
                "points_per_cell >= 3 (4 in 1D is what the validation uses).")

    # -- the term ----------------------------------------------------------------------------
    def field(self, grid) -> FieldSpace:
        """The Hermite (BFS) field of kappa_bar's step increment on the grid.

        Args:
            grid: the background grid.

        Returns:
            The field's :class:`gimpx.terms.FieldSpace` (name ``"multiplier"``).
        """
        from gimpx.basis.hermite import HermiteSpace

        self.space = HermiteSpace(grid)
        self.increment = self.space.create_function("kappa_bar_increment")
        self._cell_matrices = cell_matrices(grid.spacing)
        return FieldSpace(FIELD, self.space)

    def initial_state(self, n: int) -> dict[str, Array]:
        """kappa_bar and its gradient at ``n`` fresh points (zero).

        Args:
            n: the number of points.

        Returns:
            ``kappa_nonlocal`` (n,), ``grad_kappa_nonlocal`` (n, 3).
        """
        return initial_gradient_state(n)

    def point_law(self, material) -> GradientLaw:
        """The material's return map with the nonlocal input (:class:`GradientLaw`).

        Args:
            material: the regularised material.

        Returns:
            The point law.
        """
        from gimpx.materials.dispatch import members

        self.material = members(material)[0]  # one material (check)
        return GradientLaw(self, self.material)

    def begin_step(self, step: StepData) -> None:
        """Evaluate the Hermite functions at the points.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
        """
        step.field_data[FIELD] = self.space.evaluate(step.points.x)
        self._cell_first = self._first_in_cell(step.field_data[FIELD])
        self._floor_of = None  # (the balance's least scale, :meth:`_floor`)
        self._free = None  # the step's free dofs, from its first residual
        self._kappa_start = np.array(step.points.state[self.material.hardening_variable])
        self._converged = True
        self._balance = 0.0
        self._last = None  # the last evaluated iterate's (trial, kappa_bar): diagnose()
        self._statuses: list = []  # each iteration's (flowed, floored) masks
        self._attempt = {"set_changes": [], "balances": []}

    def pattern_points(self, step: StepData) -> npt.NDArray[np.int64]:
        """Every point couples u and kappa_bar.

        Args:
            step: the step's data.

        Returns:
            All point indices.
        """
        return np.arange(step.points.count)

    def kappa_bar(self, step: StepData, it: Iterate, state) -> tuple[Array, Array]:
        """kappa_bar and its gradient in the configuration at the start of the step, at the
        points, for the iterate: the committed values plus the step's increment.

        Args:
            step: the step's data.
            it: the Newton iterate.
            state: the points' state (``kappa_nonlocal``, ``grad_kappa_nonlocal``).

        Returns:
            kappa_bar (N,) and its gradient (N, d).
        """
        hermite = step.field_data[FIELD]
        d = step.grid.dim
        coefficients = it.fields[FIELD]
        cached = getattr(self, "_increment_of", None)  # (the material's input and the
        # residual of one iterate evaluate the same field: once)
        if (cached is not None and cached[0] is hermite
                and np.array_equal(cached[1], coefficients)):
            dk, grad_dk = cached[2], cached[3]
        else:
            dk, grad_dk = hermite.value_and_gradient(coefficients)
            self._increment_of = (hermite, coefficients.copy(), dk, grad_dk)
        return state["kappa_nonlocal"] + dk, state["grad_kappa_nonlocal"][:, :d] + grad_dk

    def _current(self, step: StepData, it: Iterate):
        """kappa_bar, its gradient and the Hermite gradients in the current configuration
        (finite strain: pushed forward with dF^-T), and the volumes, of the iterate: formed
        once per evaluation of the points (the residual, the tangent and the commit of one
        iterate share them; a new trial response forms them again)."""
        cached = getattr(self, "_values_of", None)
        if cached is not None and cached[0] is it.trial:
            return cached[1]
        values = self._form_current(step, it)
        self._values_of = (it.trial, values)
        return values

    def _form_current(self, step: StepData, it: Iterate):
        """:meth:`_current` without the reuse."""
        hermite = step.field_data[FIELD]
        kbar, grad = self.kappa_bar(step, it, step.points.state)
        grad_h = hermite.gradients
        if self.finite:
            grad, grad_h = push_forward(step.stencil.gradient(it.du), grad, grad_h)
        return kbar, grad, grad_h, it.trial.volume

    def residual(self, step: StepData, it: Iterate, r: Residual) -> None:
        """The micro-force balance R_l,b = sum_p v (c grad h_b . grad kappa_bar + h_b H_chi
        (kappa_bar - kappa)) over all points; the dofs no point reaches are fixed. It has
        converged when norm(R_l) <= rtol norm(S), S_b the larger of the assembled magnitudes
        of its terms (:func:`gimpx.gradient.kernels.micro_force`) and :meth:`_floor`.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
            it: the Newton iterate; its fixed field dofs are set to zero here.
            r: the residual being assembled: gets ``fields["multiplier"]`` and
                ``free["multiplier"]`` (:meth:`_supported`).
        """
        asm, hermite, trial = step.assembler, step.field_data[FIELD], it.trial
        comm = step.grid.comm
        kappa = trial.extras["coupling"].kappa
        kbar, grad, grad_h, volume = self._current(step, it)
        chi, c = self.modulus, self.c
        per_point, size = micro_force(hermite.values, grad_h, grad, kbar, kappa, volume, chi, c)
        first = self._cell_first  # (begin_step)
        increments = it.fields[FIELD][hermite.dofs[first]]  # (cells, nh)
        per_point[first] += increments @ self._stabilisation().T
        r_l = asm.assemble_multiplier(per_point, hermite.dofs)
        if self._free is None:
            self._free = self._supported(step)
        free = self._free
        scale = np.maximum(asm.assemble_multiplier(size, hermite.dofs), self._floor(step))
        r_l[~free] = 0.0
        owned = slice(0, asm.n_l_owned)
        r_norm = np.sqrt(comm.allreduce(float(np.sum(r_l[owned] ** 2))))
        reference = np.sqrt(comm.allreduce(float(np.sum(scale[owned] ** 2))))
        self._balance = r_norm / reference if reference > 0 else 0.0
        self._converged = bool(r_norm <= step.rtol * reference)
        it.fields[FIELD][~free] = 0.0
        r.fields[FIELD] = r_l
        r.free[FIELD] = free
        r.relative[FIELD] = self._balance
        self._last = (trial, kbar)
        self._record_status(trial, kbar, comm, int(getattr(it, 'iteration', 0)))

    def _floor(self, step: StepData) -> Array:
        """The least scale of the micro-force balance at each Hermite dof: the micro-force of
        a multiplier of the material's yield strain, sum_p v H_chi |h_b| sigma_y0 / E (once
        per step, with the volumes at its start). Without it a step that starts to flow by
        round-off (a point exactly at its yield stress) measures its balance against a scale
        of round-off size, which no iteration can meet; with it the balance is
        met once kappa_bar is right to rtol times the yield strain."""
        if self._floor_of is None:
            hermite = step.field_data[FIELD]
            strain = float(self.material.strength_scale) / float(self.material.E)
            self._floor_of = step.assembler.assemble_multiplier(
                step.points.volume[:, None] * np.abs(hermite.values) * self.modulus * strain,
                hermite.dofs)
        return self._floor_of

    def _supported(self, step: StepData) -> npt.NDArray[np.bool_]:
        """The step's free dofs: those of the vertices whose dofs the points hold (module
        docstring). For each vertex the Gram matrix of its 2^d dofs over the points,
        G_ab = sum_p v (c grad h_a . grad h_b + H_chi h_a h_b), is compared with that of a
        vertex inside a full body (from :func:`cell_matrices`), both scaled by the latter's
        diagonal: a vertex whose smallest eigenvalue falls below :data:`SLIVER` of the full
        one's has its dofs fixed for the step. (The columns are summed over the ranks, so
        every rank decides alike on a shared vertex.)"""
        asm, hermite = step.assembler, step.field_data[FIELD]
        nk = self.space.block_size  # dofs per vertex
        volume = step.points.volume[:, None]
        n_cell = hermite.values.shape[1]
        per_vertex = np.arange(n_cell) // nk * nk  # first cell function of each vertex
        columns = []
        for b in range(nk):
            partner = per_vertex + b  # the cell function of kind b at the same vertex
            columns.append(asm.assemble_multiplier(volume * (
                self.c * np.einsum("pkj,pkj->pk", hermite.gradients,
                                   hermite.gradients[:, partner])
                + self.modulus * hermite.values * hermite.values[:, partner]), hermite.dofs))
        lattice = self.space.dofs_of_lattice
        here = np.all(lattice >= 0, axis=1)
        dofs = lattice[here]  # (v, nk)
        gram = np.stack([c[dofs] for c in columns], axis=2)  # (v, nk a, nk b)
        full = self._full_gram()
        scale = 1.0 / np.sqrt(np.diag(full))
        gram = gram * scale[None, :, None] * scale[None, None, :]
        reference = float(np.linalg.eigvalsh(full * scale[:, None] * scale[None, :])[0])
        smallest = np.linalg.eigvalsh(0.5 * (gram + gram.transpose(0, 2, 1)))[:, 0]
        free = np.zeros(columns[0].size, dtype=bool)
        held = smallest >= SLIVER * reference
        free[dofs[held].ravel()] = True
        return free

    def _full_gram(self) -> Array:
        """The Gram matrix of a vertex's dofs inside a full body (nk, nk): the sum over its
        2^d cells of the cell matrices' blocks of that vertex."""
        A, M = self._cell_matrices
        nk = self.space.block_size
        cell = self.c * A + self.modulus * M
        return sum(cell[j * nk:(j + 1) * nk, j * nk:(j + 1) * nk] for j in range(nk))

    def tangent(self, step: StepData, it: Iterate, k: Tangent) -> None:
        """The coupled blocks K_ul, K_lu, K_ll (:mod:`gimpx.gradient.kernels`) summed per
        group of points.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
            it: the Newton iterate.
            k: the tangent being assembled: gets ``coupled`` (groups, blocks).
        """
        from gimpx.gradient.kernels import grouped_coupled

        asm, hermite, trial = step.assembler, step.field_data[FIELD], it.trial
        coupling = trial.extras["coupling"]
        kbar, grad, grad_h, volume = self._current(step, it)
        chi = self.modulus
        groups, order, starts = asm.coupled_groups(np.arange(step.points.count))
        geometric = self.finite
        blocks = grouped_coupled(
            trial.gradients, volume, hermite.values, grad_h, coupling.dstress_dkbar,
            chi * coupling.dkappa_dstrain, chi * (1.0 - coupling.dkappa_dkbar), self.c,
            grad if geometric else None, chi * (kbar - coupling.kappa) if geometric else None,
            order, starts)
        mean_gradients = None if self.finite else trial.extras.get("mean_gradients")
        if mean_gradients is not None:  # B-bar at small strain (F-bar's are its own)
            self._add_bbar_coupling(blocks, trial, mean_gradients, hermite, volume, order,
                                    starts)
        cell_of_group = hermite.cell_index[order[starts[:-1]]]
        _, first = np.unique(cell_of_group, return_index=True)
        blocks[2][first] += self._stabilisation()
        k.coupled = (groups, blocks)

    def _add_bbar_coupling(self, blocks, trial, mean_gradients, hermite, volume, order,
                           starts) -> None:
        """Add B-bar's volumetric part to the coupled blocks (small strain).

        With B-bar the strain is eps_bar = sym(G du) + (Gbar - G) . du I / 3 (3 x 3, its
        out-of-plane part included), so d eps_bar_kl / d u_ai = sym(G)_kl,ai + delta_kl
        (Gbar - G)_ai / 3, and the law sees the 3D strain: its coupling is 3 x 3. The blocks
        of :mod:`gimpx.gradient.kernels` with G take the first term over the in-plane
        components; the second adds

            K_ul[(a,i), b] += v tr(S) / 3 (Gbar - G)_ai h_b,
            K_lu[b, (a,k)] -= v h_b tr(F) / 3 (Gbar - G)_ak,

        with the 3D traces of S = d sigma / d kappa_bar and F = H_chi d kappa / d eps. These
        are the kernels' blocks with the gradients Gbar - G, S -> tr(S) I / 3,
        F -> tr(F) I / 3 and no K_ll (c = 0, a = 0): one more call of the same kernel. For a
        von Mises material both traces vanish (its S and F are deviatoric); for a
        pressure-dependent one (Drucker-Prager, Mohr-Coulomb) they do not.

        Args:
            blocks: (K_ul, K_lu, K_ll) group sums, updated in place.
            trial: the iterate's point response (its ``coupling`` is 3 x 3).
            mean_gradients: the group-mean gradients Gbar (N, nn, d).
            hermite: the step's Hermite values at the points.
            volume: the point volumes (N,).
            order, starts: the coupled groups' point order and splits.
        """
        from gimpx.gradient.kernels import grouped_coupled

        coupling = trial.extras["coupling"]
        n, d = volume.size, trial.gradients.shape[2]
        eye = np.eye(d)[None]
        trace_s = np.trace(coupling.dstress_dkbar, axis1=1, axis2=2) / 3.0
        trace_f = self.modulus * np.trace(coupling.dkappa_dstrain, axis1=1, axis2=2) / 3.0
        if not (np.any(trace_s) or np.any(trace_f)):
            return
        extra = grouped_coupled(
            np.ascontiguousarray(mean_gradients - trial.gradients), volume, hermite.values,
            np.zeros_like(hermite.gradients), trace_s[:, None, None] * eye,
            trace_f[:, None, None] * eye, np.zeros(n), 0.0, None, None, order, starts)
        blocks[0][:] += extra[0]
        blocks[1][:] += extra[1]

    def _stabilisation(self) -> Array:
        """The cell matrix eps c A of the stabilisation (nh, nh)."""
        return STABILISATION * self.c * self._cell_matrices[0]

    @staticmethod
    def _first_in_cell(hermite) -> npt.NDArray[np.int64]:
        """One point of each Hermite cell that holds points (the first)."""
        return np.unique(hermite.cell_index, return_index=True)[1]

    def converged(self, step: StepData, it: Iterate, rest: bool) -> str | None:
        """None when the micro-force balance has converged, else why not.

        Args:
            step: the step's data.
            it: the Newton iterate.
            rest: whether everything else has converged.

        Returns:
            None, or the reason.
        """
        if self._converged:
            return None
        return (f"the micro-force balance of the gradient model (relative residual "
                f"{self._balance:.3e} > rtol {step.rtol:g})")

    def _record_status(self, trial, kbar: Array, comm, iteration: int) -> None:
        """Count the points whose status (flowed in the step, at the floor of the
        regularised yield stress, and where the material declares it, at its residual
        strength: ``at_residual_strength``) differs from the last iteration's: a Newton pass
        with a fixed plastic set is one with no change (the observed order is measured
        there). A line search evaluates an iteration again: its last evaluation is kept."""
        kappa = trial.state[self.material.hardening_variable]
        flowed = kappa - self._kappa_start > 0.0
        floored = flowed & self.material.floored_by_regularisation(trial.state, kbar,
                                                                   self.modulus)
        residual = getattr(self.material, "at_residual_strength", None)
        status = (flowed, floored) if residual is None else (flowed, floored,
                                                             flowed & residual(trial.state))
        statuses, record = self._statuses, self._attempt
        del statuses[iteration:], record["set_changes"][iteration:]
        del record["balances"][iteration:]
        changes = 0
        if iteration and len(statuses) == iteration:
            changes = sum(int(np.count_nonzero(now != before))
                          for now, before in zip(status, statuses[-1], strict=True))
        statuses.append(status)
        record["set_changes"].append(int(comm.allreduce(changes)))
        record["balances"].append(float(self._balance))

    def diagnose(self, step: StepData) -> str | None:
        """What the gradient model can tell of a step whose cuts ran out: the micro-force
        balance at the last iteration and how many of the points that flowed had their
        regularised yield stress at its floor (the residual strength: the micro-force
        exceeds their strength above it, at the flanks of a band that has softened to the
        residual strength, where the rate of the plastic zone's growth jumps).

        Args:
            step: the data of the last attempt.

        Returns:
            The cause, or None before any evaluation.
        """
        if self._last is None:
            return None
        trial, kbar = self._last
        comm = step.grid.comm
        kappa = trial.state[self.material.hardening_variable]
        flowed = kappa - self._kappa_start > 0.0
        floored = flowed & self.material.floored_by_regularisation(trial.state, kbar,
                                                                   self.modulus)
        n_flowed = int(comm.allreduce(int(flowed.sum())))
        n_floored = int(comm.allreduce(int(floored.sum())))
        text = (f"at the last iteration the gradient model's micro-force balance had a "
                f"relative residual of {self._balance:.2e} and {n_flowed} "
                f"point{'' if n_flowed == 1 else 's'} flowed")
        if n_floored:
            text += (f", {n_floored} of them at the floor of the regularised yield stress "
                     "(the band's flanks softened to the residual strength: the plastic set "
                     "and the floored set change from iteration to iteration)")
        return (text + "; try more cuts (solver max_cuts), a finer grid across the band "
                "(5 or more cells per band width)")

    def commit(self, step: StepData, it: Iterate) -> None:
        """Keep kappa_bar and its (pushed-forward) gradient at the points, the step's field
        for the output, and the step's Kuhn-Tucker report (:class:`KuhnTucker`).

        Args:
            step: the step's data.
            it: the converged iterate.
        """
        kbar, grad, _, _ = self._current(step, it)
        points = step.points
        d = step.grid.dim
        state = points.state
        state["kappa_nonlocal"] = kbar
        grad3 = np.zeros((points.count, 3))
        grad3[:, :d] = grad
        state["grad_kappa_nonlocal"] = grad3
        self.increment.x.array[:] = it.fields[FIELD]
        self.report_of_step = self._kuhn_tucker(step, it, kbar)
        self._passes.append(self._attempt)

    def _kuhn_tucker(self, step: StepData, it: Iterate, kbar: Array) -> KuhnTucker:
        """The step's :class:`KuhnTucker` report from the converged trial response."""
        comm = step.grid.comm
        trial = it.trial
        material = self.material
        variable = material.hardening_variable
        kappa = trial.state[variable]
        increment = kappa - self._kappa_start
        stress = trial.stress
        if self.finite:  # Kirchhoff: tau = det(F) sigma, or det(F_bar) sigma with F-bar
            ratio = trial.state.get(FBAR_J)
            ratio = np.linalg.det(trial.F) if ratio is None else ratio
            stress = stress * ratio[:, None, None]
        dim = step.grid.dim
        f = material.regularised_yield_function(stress, trial.state, kbar, self.modulus, dim)
        scale = material.strength_scale
        flowed = increment > 0.0
        floored = flowed & material.floored_by_regularisation(trial.state, kbar, self.modulus)
        elastic_f = f[~flowed].max(initial=-np.inf) / scale
        consistency = np.abs(f[flowed]).max(initial=0.0) / scale
        return KuhnTucker(
            max_yield_elastic=comm.allreduce(float(elastic_f), op=MPI.MAX),
            min_increment=comm.allreduce(float(increment.min(initial=0.0)), op=MPI.MIN),
            max_consistency=comm.allreduce(float(consistency), op=MPI.MAX),
            balance=float(self._balance),
            plastic_points=int(comm.allreduce(int(flowed.sum()))),
            floored_points=int(comm.allreduce(int(floored.sum()))))

    def report(self) -> dict | None:
        """The last converged step's :class:`KuhnTucker` report (summary.json), with the
        Newton record of every sub-step converged since the last report: ``passes``, a list
        of {``set_changes``: the points whose status (flowed, floored) changed at each
        iteration (0 at the first), ``balances``: the micro-force balance's relative
        residual at each iteration}.

        Returns:
            The report as a dict, or None before the first step.
        """
        if self.report_of_step is None:
            return None
        report: dict = self.report_of_step.as_dict()
        report["passes"], self._passes = self._passes, []
        return report

    def outputs(self) -> list:
        """The grid field written with the output.

        Returns:
            ``[kappa_bar_increment]`` (the step's Hermite field, a DOLFINx function).
        """
        return [self.increment]
