"""Gradient elasto-plasticity (seed sec. 3.2, eqs 22-32, after de Borst & Muehlhaus 1992).

The increment of the plastic multiplier is a nodal unknown carried by the C1 Hermite field of
:class:`gimpx.basis.hermite.HermiteSpace`, Delta kappa = h^T Delta Lambda (eq 27), evaluated at
the particles with the ordinary (not convolved) Hermite functions; the displacement strains use
the GIMP gradients (seed, end of sec. 3.2). Here the multiplier is the equivalent plastic
strain kappa (so Delta eps_p = Delta kappa * 3/2 s / sigma_eq), and the yield function
depends on its Laplacian:

    f = sigma_eq(sigma) - sigma_y(kappa) + c lap(kappa)                   (eq 15 with sec. 3.2)

(in 1D: f = |sigma| - sigma_y - h kappa + c kappa''). With c > 0 and softening h < 0 the
plastic zone of a bar has the width w = 2 pi sqrt(-c / h).

For a given strain and Delta kappa the stress follows without a local return map (eq 25):
sigma = sigma_trial - Delta kappa D f_sigma. The weak consistency condition (eqs 24, 26) and
equilibrium (eq 23) give the coupled system (eqs 28-31) whose lambda-lambda block carries the
gradient term (eq 32):

    K_uu = sum v G D G,                 K_ul = -sum v G (D f_s) h^T,
    K_lu = -sum v h (f_s^T D) G,       K_ll = sum v h ((f_s^T D f_s + H) h^T - c p^T),

with D the tangent at fixed Delta kappa (it differs from D^e by the rotation of the radial
return), p = lap(h), and sums over the plastic particles for the lambda blocks. gimpx solves
it monolithically with MUMPS; the right-hand side is (-R_u, -R_l) with R_l = -sum_p v h f.

Two forms of the gradient term (``GradientPlasticity(c, form=...)``): "laplacian" is eq (32)
as written, sum v h c lap(kappa); "gradient" (the default) integrates it by parts,
-sum v c grad h . grad kappa, whose boundary term vanishes because the multiplier dofs on the
zone boundary are fixed (see below): K_ll = sum v h (f_s^T D f_s + H) h^T + c grad h grad h^T,
symmetric. On the softening bar the Laplacian form converges at order 2 in h; the gradient
form keeps the particle-quadrature error of the integration by parts (0.25% of sigma_y with
4 points per cell, falling with the points per cell, not with h); in 2D only the gradient
form gets through the forming of a shear band. The particles carry kappa, grad kappa and
lap kappa.

Plastic strain in the elastic law (``GradientPlasticity(c, plastic_strain=...)``): the GIMP
strain of a point is (nearly) constant over its cell, the cubic multiplier is not. With the
point value ("point") the elastic strain takes the difference E (Delta kappa - its cell mean),
which in the weak consistency condition acts as an extra gradient coefficient of about
E h^2 / 12: the 1D zone responds as if w sqrt(1 + E h^2 / (12 c)) wide (1.12 w at 16 cells per
w). The default "cell" puts the volume mean of Delta kappa over the plastic points of the cell
(:func:`cell_mean`) in the elastic law, Delta eps_p = mean(Delta kappa) m, and keeps the point
value for kappa in sigma_y(kappa): the stress can then be uniform where the strain is, and the
bar matches its closed form to 0.015% (Laplacian form) at 16 cells per w. The blocks change
accordingly: K_ul uses the cell mean of h, and K_ll = sum v h (H h^T + f_s^T D f_s h_mean^T)
+ c grad h grad h^T (``coupled_blocks``).

Plastic set (Kuhn-Tucker, eq 21): an elastic particle becomes plastic in an iteration when its
trial yield function (elastic trial stress, committed kappa, committed plus current lap(kappa))
is positive; a plastic particle stays plastic while the iterations of the step go on (and the
set of the last converged step is where the next one starts). The consistency condition holds
in the weak sense of eq (24), not point by point, so the set is not decided by point values of
f at plastic particles. When Newton has converged, plastic particles whose multiplier is
negative (below -1e-2 of the step's largest, ``UNLOADING``) unload: they leave the set
for the rest of the step and the iterations go on.

Free multiplier dofs: a Hermite dof is free when every particle its function reaches is
plastic; the others are fixed to zero. The field and its gradient then vanish on the boundary
of the plastic zone: the boundary conditions kappa = 0, grad kappa . n = 0 of the gradient
model at the elastic-plastic boundary (de Borst & Muehlhaus 1992). A consequence: a plastic zone
narrower than two cells has no free dof and cannot flow yet; the zone of a well-resolved model
(2 pi l over several cells) is not affected once formed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI
from gimpx.errors import GimpxError
from gimpx.terms.base import FieldSpace, Iterate, LawResponse, Residual, StepData, Tangent, Term

SQRT6 = np.sqrt(6.0)
#: a multiplier below -UNLOADING * its largest value in the step counts as unloading
UNLOADING = 1e-2
#: the name of the multiplier field among the step's unknowns
FIELD = "multiplier"
Array = npt.NDArray[np.float64]


class GradientPlasticity(Term):
    """Regularise von Mises plasticity with the Laplacian of the equivalent plastic strain.

    ``c`` is the gradient coefficient (stress x length^2); for linear softening H < 0 a 1D
    plastic zone is ``2 pi sqrt(-c/H)`` wide (:meth:`band_width`). Needs a
    :class:`gimpx.VonMises` material at small strain. ``form``: "gradient" (the gradient term
    integrated by parts) or "laplacian" (eq 32 as written); ``plastic_strain``: "cell" (the
    cell mean of Delta kappa in the elastic law) or "point" (module docstring).

    Args:
        c: the gradient coefficient (stress x length^2), >= 0.
        form: "gradient" (integrated by parts, the default) or "laplacian".
        plastic_strain: "cell" (default) or "point".
    """

    name = "gradient_plasticity"

    FORMS = ("gradient", "laplacian")
    PLASTIC_STRAINS = ("cell", "point")

    def __init__(self, c: float, form: str = "gradient", plastic_strain: str = "cell") -> None:
        self.c = float(c)
        self.form = form
        self.plastic_strain = plastic_strain

    @classmethod
    def from_band_width(cls, width: float, hardening: float) -> GradientPlasticity:
        """The term whose 1D softening zone is ``width`` wide: c = -H (w / 2 pi)^2.

        Args:
            width: the zone width w.
            hardening: the softening modulus H (< 0).

        Returns:
            The :class:`GradientPlasticity` term.

        Raises:
            GimpxError: H >= 0.
        """
        if hardening >= 0:
            raise GimpxError("a band width follows from softening only (hardening < 0).")
        return cls(c=-hardening * (width / (2 * np.pi)) ** 2)

    def band_width(self, hardening: float) -> float:
        """The 1D zone width w = 2 pi sqrt(-c / H).

        Args:
            hardening: the softening modulus H (< 0).

        Returns:
            The width.
        """
        return float(2 * np.pi * np.sqrt(-self.c / hardening))

    def check(self, scene) -> None:
        """Refuse bad parameters, another material, finite strain and too few points per cell.

        Args:
            scene: the prepared scene.

        Raises:
            GimpxError: naming the problem and the fix.
        """
        from gimpx.materials.von_mises import VonMises

        if not np.isfinite(self.c) or self.c < 0:
            raise GimpxError(f"gradient_plasticity c must be finite and >= 0 (got {self.c}).")
        if self.form not in self.FORMS:
            raise GimpxError(f"gradient_plasticity form '{self.form}' unknown; use one of "
                             f"{self.FORMS}.")
        if self.plastic_strain not in self.PLASTIC_STRAINS:
            raise GimpxError(f"gradient_plasticity plastic_strain '{self.plastic_strain}' "
                             f"unknown; use one of {self.PLASTIC_STRAINS}.")
        if not isinstance(scene.material, VonMises):
            raise GimpxError(
                "gradient_plasticity regularises the von Mises material: use type 'von_mises'."
            )
        if scene.finite_strain:
            raise GimpxError("gradient_plasticity is implemented at small strain only: remove "
                             "'finite_strain' or 'gradient_plasticity'.")
        grid, points = scene.grid, scene.points
        cells = grid.cell_of(points.x)
        flat = np.ravel_multi_index(tuple(cells.T[::-1]), tuple(grid.cells[::-1]))
        per_cell = np.bincount(flat)
        median = float(np.median(per_cell[per_cell > 0]))
        needed = 3**grid.dim
        if median < needed:
            raise GimpxError(
                f"gradient_plasticity needs at least 3 points per cell per direction ({needed} "
                f"per cell in {grid.dim}D) to integrate the C1 multiplier field, which has "
                f"2^d dofs per vertex; the cells hold {median:g} (median). Seed with "
                "points_per_cell >= 3 (4 in 1D is what the validation uses).")

    # -- the term: the multiplier field, its residual, coupled blocks and Kuhn-Tucker --------
    def field(self, grid) -> FieldSpace:
        """The Hermite (BFS) multiplier field on the grid (one per run).

        Args:
            grid: the background grid.

        Returns:
            The field's :class:`gimpx.terms.FieldSpace` (name ``"multiplier"``).
        """
        from gimpx.basis.hermite import HermiteSpace

        self.space = HermiteSpace(grid)
        self.multiplier_increment = self.space.create_function("multiplier_increment")
        return FieldSpace(FIELD, self.space)

    def initial_state(self, n: int) -> dict[str, Array]:
        """The committed lap(kappa) and grad(kappa) of ``n`` fresh points.

        Args:
            n: the number of points.

        Returns:
            ``laplacian_kappa`` (n,), ``grad_kappa`` (n, 3).
        """
        return initial_gradient_state(n)

    def point_law(self, material):
        """The stress follows from the strain and the multiplier (eq 25): this term owns the
        point update.

        Args:
            material: the scene's von Mises material.

        Returns:
            The point law ``law(strain, state, dim, step, it) -> LawResponse``.
        """
        self.material = material
        return self._law

    def begin_step(self, step: StepData) -> None:
        """Evaluate the Hermite functions at the points; the plastic set of the last
        converged step is where this one starts; nobody has unloaded yet.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
        """
        points = step.points
        step.field_data[FIELD] = self.space.evaluate(points.x)
        zone = points.state.get("plastic_zone")
        self._plastic_before = None if zone is None else zone > 0.5
        self._released = np.zeros(points.count, dtype=bool)
        self._converged = True

    def pattern_points(self, step: StepData) -> npt.NDArray[np.int64] | None:
        """The coupled pattern starts from the plastic points of the last converged step.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).

        Returns:
            Point indices, or None before the first plastic step.
        """
        zone = step.points.state.get("plastic_zone")
        return None if zone is None else np.flatnonzero(zone > 0.5)

    def _law(self, strain, state, dim: int, step: StepData, it: Iterate) -> LawResponse:
        """Stress, tangent and state for the strain and the multiplier increment at the points
        (:func:`plastic_set`, :func:`gradient_update`)."""
        hermite = step.field_data[FIELD]
        dkappa, grad_dkappa, lap = hermite.field(it.fields[FIELD])
        plastic = plastic_set(self.material, strain, state, dkappa, lap, self.c, dim,
                              self._plastic_before)
        plastic &= ~self._released
        dk_stress = None  # the elastic law takes the cell mean (module docstring)
        if self.plastic_strain == "cell":
            dk_stress = cell_mean(dkappa, hermite.cell_index, step.points.volume, plastic)
        g = gradient_update(self.material, strain, state, dkappa, lap, plastic, self.c, dim,
                            grad_dkappa, dk_stress)
        g.state["plastic_zone"] = plastic.astype(float)
        return LawResponse(g.stress, g.tangent, g.state, {"gradient": g})

    def residual(self, step: StepData, it: Iterate, r: Residual) -> None:
        """R_l = -sum_p v h f over the plastic particles (eqs 29-30, second row), its free
        dofs and whether it and the plastic set have converged.

        A multiplier dof is free when every particle its function reaches is plastic; the
        others are fixed to zero. So the field and its gradient vanish on the boundary of the
        plastic zone, the boundary conditions of the gradient model (de Borst & Muehlhaus
        1992).

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
            it: the Newton iterate (:class:`gimpx.terms.Iterate`); its fixed multiplier dofs
                are set to zero here.
            r: the residual being assembled: gets ``fields["multiplier"]`` (n_l,) and
                ``free["multiplier"]`` (n_l,) bool.
        """
        asm, hermite, trial = step.assembler, step.field_data[FIELD], it.trial
        comm = step.grid.comm
        g = trial.extras["gradient"]
        plastic = g.plastic
        previous = self._plastic_before if it.iteration else None
        p = np.flatnonzero(plastic)
        weights = trial.volume[p][:, None] * hermite.values[p]
        if self.form == "gradient":
            # integrated by parts: -sum v (h f_local - c grad h . grad kappa); the boundary term
            # vanishes because h and its gradient are zero on the zone boundary (fixed dofs)
            d = step.grid.dim
            grad_kappa = g.state["grad_kappa"][p, :d]
            local = (-weights * g.local_yield[p][:, None]
                     + self.c * trial.volume[p][:, None]
                     * np.einsum("pbj,pj->pb", hermite.gradients[p], grad_kappa))
        else:
            local = -weights * g.yield_value[p][:, None]
        r_l = asm.assemble_multiplier(local, hermite.dofs[p])
        ones = np.ones(hermite.dofs.shape)
        seen_plastic = asm.assemble_multiplier(ones[p], hermite.dofs[p]) > 0.0
        seen_elastic = asm.assemble_multiplier(ones[~plastic], hermite.dofs[~plastic]) > 0.0
        free = seen_plastic & ~seen_elastic
        r_l[~free] = 0.0
        yield_stress = self.material.yield_stress(step.points.state["eq_plastic_strain"][p],
                                                  step.points.state["sigma_y0"][p])
        scale = asm.assemble_multiplier(np.abs(weights) * yield_stress[:, None],
                                        hermite.dofs[p])
        owned = slice(0, asm.n_l_owned)
        r_norm = np.sqrt(comm.allreduce(float(np.sum(r_l[owned] ** 2))))
        reference = np.sqrt(comm.allreduce(float(np.sum(scale[owned] ** 2))))
        same_set = previous is not None and np.array_equal(previous, plastic)
        same_set = comm.allreduce(int(same_set), op=MPI.MIN) == 1
        self._converged = bool(same_set and r_norm <= step.rtol * max(reference, 1e-300))
        self._plastic_before = plastic
        it.fields[FIELD][~free] = 0.0  # fixed multiplier dofs
        r.fields[FIELD] = r_l
        r.free[FIELD] = free

    def tangent(self, step: StepData, it: Iterate, k: Tangent) -> None:
        """The coupled blocks K_ul, K_lu, K_ll (eqs 30-32) summed per group of points.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
            it: the Newton iterate (:class:`gimpx.terms.Iterate`).
            k: the tangent being assembled: gets ``coupled`` (groups, blocks).
        """
        asm, hermite, trial = step.assembler, step.field_data[FIELD], it.trial
        g = trial.extras["gradient"]
        h_mean = None
        if self.plastic_strain == "cell":
            h_mean = cell_mean(hermite.values, hermite.cell_index, trial.volume, g.plastic)
        k.coupled = asm.coupled_group_blocks(
            np.flatnonzero(g.plastic), trial.gradients, trial.volume, hermite.values,
            hermite.laplacians, g.stress_kappa, g.yield_strain, g.yield_kappa, self.c,
            hermite.gradients if self.form == "gradient" else None, h_mean,
            g.yield_kappa_mean)

    def converged(self, step: StepData, it: Iterate, rest: bool) -> str | None:
        """Kuhn-Tucker (eq 21) once everything else has converged: plastic points whose
        multiplier went negative unload; they leave the plastic set for the rest of the step
        and Newton goes on.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
            it: the Newton iterate (:class:`gimpx.terms.Iterate`).
            rest: whether the residual and the constraints have converged.

        Returns:
            None when the multiplier residual, the plastic set and Kuhn-Tucker hold; else why
            not.
        """
        if not self._converged:
            return "the plastic set of the gradient model still changing"
        if not rest:
            return None
        comm = step.grid.comm
        dk = step.field_data[FIELD].field(it.fields[FIELD])[0]
        dk_max = comm.allreduce(float(dk.max(initial=0.0)), op=MPI.MAX)
        unloading = it.trial.extras["gradient"].plastic & (
            dk < -UNLOADING * max(dk_max, 0.0))
        unloading &= dk < -1e-14
        if comm.allreduce(int(unloading.sum())) > 0:
            self._released |= unloading
            self._converged = False
            return "the plastic set of the gradient model still changing"
        return None

    def commit(self, step: StepData, it: Iterate) -> None:
        """Keep the step's multiplier increment for the output.

        Args:
            step: the step's data (:class:`gimpx.terms.StepData`).
            it: the converged iterate.
        """
        self.multiplier_increment.x.array[:] = it.fields[FIELD]

    def outputs(self) -> list:
        """The grid field written with the output.

        Returns:
            ``[multiplier_increment]`` (a DOLFINx function on the Hermite space).
        """
        return [self.multiplier_increment]


@dataclass
class GradientResponse:
    """The particle update for given strain and multiplier field (all points)."""

    stress: Array  # (N, 3, 3)
    tangent: Array  # (N, d, d, d, d): dsigma/deps at fixed Delta kappa
    stress_kappa: Array  # (N, d, d): dsigma/dDelta kappa (0 where elastic)
    yield_value: Array  # (N,): f with Delta kappa at plastic points (0 elsewhere)
    yield_strain: Array  # (N, d, d): df/deps
    yield_kappa: Array  # (N,): df/dDelta kappa
    plastic: npt.NDArray[np.bool_]
    state: dict[str, Array]
    strain: Array
    local_yield: Array | None = None  # (N,): f without the gradient term (plastic points)
    #: (N,): df/d(cell mean of Delta kappa) when the stress uses the cell mean (else zeros)
    yield_kappa_mean: Array | None = None


def initial_gradient_state(n: int) -> dict[str, Array]:
    """The extra particle state of gradient plasticity: the committed lap(kappa)."""
    return {"laplacian_kappa": np.zeros(n), "grad_kappa": np.zeros((n, 3))}


def plastic_set(material, strain, state, dkappa, lap_dkappa, c: float, dim: int,
                previous=None, band: float = 1e-9, unload: float = 1e-12
                ) -> npt.NDArray[np.bool_]:
    """The particles where the multiplier acts in this iteration (see the module docstring):
    plastic particles stay plastic while their multiplier is not negative (below -``unload``),
    elastic ones yield when their trial yield function exceeds ``band`` sigma_y."""
    q_tr, *_ = _trial(material, strain, state, dim)
    kappa_n = state["eq_plastic_strain"]
    sigma_y = material.yield_stress(kappa_n, state["sigma_y0"])
    lap = state["laplacian_kappa"] + lap_dkappa
    yields = q_tr - sigma_y + c * lap > band * np.maximum(sigma_y, material.sigma_y)
    if previous is None:
        return yields
    return previous | yields


def cell_mean(values: Array, cell: npt.NDArray[np.int64], volume: Array,
              plastic: npt.NDArray[np.bool_]) -> Array:
    """The volume mean of ``values`` (N,) or (N, k) over the plastic points of each point's
    cell, at the plastic points (zero at the elastic ones): the projection of the multiplier
    onto the cellwise constants, the space of the GIMP strains of a cell."""
    w = np.where(plastic, volume, 0.0)
    n_cells = int(cell.max(initial=-1)) + 1
    total = np.bincount(cell, weights=w, minlength=n_cells)
    scale = np.where(plastic, 1.0 / np.where(total > 0, total, 1.0)[cell], 0.0)
    columns = values.reshape(values.shape[0], -1)
    out = np.empty_like(columns)
    for k in range(columns.shape[1]):
        out[:, k] = np.bincount(cell, weights=w * columns[:, k], minlength=n_cells)[cell]
    return (out * scale[:, None]).reshape(values.shape)


def _trial(material, strain, state, dim):
    eps_e = strain - state["plastic_strain"]
    if dim == 1:
        sig = material.E * eps_e[:, 0, 0]
        return np.abs(sig), sig, None, None
    K, mu = material.bulk_modulus, material.shear_modulus
    tr = np.trace(eps_e, axis1=1, axis2=2)
    s = 2 * mu * eps_e
    s[:, [0, 1, 2], [0, 1, 2]] -= (2 * mu / 3) * tr[:, None]
    norm = np.sqrt(np.einsum("pij,pij->p", s, s))
    return np.sqrt(1.5) * norm, s, norm, K * tr


def gradient_update(
    material, strain: Array, state: dict[str, Array], dkappa: Array, lap_dkappa: Array,
    plastic: npt.NDArray[np.bool_], c: float, dim: int, grad_dkappa: Array | None = None,
    dkappa_stress: Array | None = None,
) -> GradientResponse:
    """Stress and derivatives at the points for trial strain and multiplier increment
    (eqs 22, 25 and the yield function with the gradient term); ``plastic`` selects the points
    where the multiplier acts. ``dkappa_stress``: the increment of the plastic strain in the
    elastic law, when it differs from the point value ``dkappa`` that sets kappa (the cell mean
    of :func:`cell_mean`; module docstring); ``stress_kappa`` and ``yield_kappa_mean`` are then
    derivatives with respect to it and ``yield_kappa`` the one with respect to ``dkappa``."""
    n = strain.shape[0]
    q_tr, s_tr, norm, pressure = _trial(material, strain, state, dim)
    kappa_n = state["eq_plastic_strain"]
    dk_point = np.where(plastic, dkappa, 0.0)
    projected = dkappa_stress is not None
    dk = np.where(plastic, dkappa_stress, 0.0) if projected else dk_point  # in the elastic law
    kappa = kappa_n + dk_point
    sigma_y = material.yield_stress(kappa, state["sigma_y0"])
    floored = material.hardening * kappa + state["sigma_y0"] < material.residual_yield
    h_loc = np.where(floored, 0.0, material.hardening)
    lap = state["laplacian_kappa"] + np.where(plastic, lap_dkappa, 0.0)
    stress = np.zeros((n, 3, 3))
    stress_kappa = np.zeros((n, dim, dim))
    yield_strain = np.zeros((n, dim, dim))
    plastic_strain = state["plastic_strain"].copy()
    if dim == 1:
        E = material.E
        sign = np.where(s_tr >= 0, 1.0, -1.0)
        stress[:, 0, 0] = s_tr - E * dk * sign
        tangent = np.full((n, 1, 1, 1, 1), E)
        stress_kappa[:, 0, 0] = np.where(plastic, -E * sign, 0.0)
        yield_strain[:, 0, 0] = np.where(plastic, E * sign, 0.0)
        q = q_tr - E * dk
        stiffness = E
        plastic_strain[:, 0, 0] += dk * sign
        plastic_strain[:, 1, 1] -= 0.5 * dk * sign
        plastic_strain[:, 2, 2] -= 0.5 * dk * sign
    else:
        mu, K = material.shear_modulus, material.bulk_modulus
        safe = np.where(norm > 0, norm, 1.0)
        N = s_tr / safe[:, None, None]
        s = s_tr - (SQRT6 * mu * dk)[:, None, None] * N
        stress = s.copy()
        stress[:, [0, 1, 2], [0, 1, 2]] += pressure[:, None]
        eye = np.eye(dim)
        one = np.einsum("ij,kl->ijkl", eye, eye)
        sym = 0.5 * (np.einsum("ik,jl->ijkl", eye, eye) + np.einsum("il,jk->ijkl", eye, eye))
        dev = sym - one / 3.0
        Nd = N[:, :dim, :dim]
        theta = 2 * SQRT6 * mu * mu * dk / safe
        tangent = (K * one + 2 * mu * dev)[None] - theta[:, None, None, None, None] * (
            dev[None] - np.einsum("pij,pkl->pijkl", Nd, Nd)
        )
        stress_kappa = np.where(plastic[:, None, None], -SQRT6 * mu * Nd, 0.0)
        yield_strain = np.where(plastic[:, None, None], SQRT6 * mu * Nd, 0.0)
        q = q_tr - 3 * mu * dk
        stiffness = 3 * mu
        plastic_strain += (np.sqrt(1.5) * dk)[:, None, None] * N
    f = np.where(plastic, q - sigma_y + c * lap, 0.0)
    local = np.where(plastic, q - sigma_y, 0.0)
    yield_kappa = np.where(plastic, -h_loc - (0.0 if projected else stiffness), 0.0)
    yield_kappa_mean = np.where(plastic, -stiffness, 0.0) if projected else np.zeros(n)
    new_state = dict(state)
    new_state["plastic_strain"] = plastic_strain
    new_state["eq_plastic_strain"] = kappa
    new_state["laplacian_kappa"] = lap
    if grad_dkappa is not None and "grad_kappa" in state:
        grad = state["grad_kappa"].copy()
        grad[:, :dim] += np.where(plastic[:, None], grad_dkappa, 0.0)
        new_state["grad_kappa"] = grad
    return GradientResponse(stress, tangent, stress_kappa, f, yield_strain, yield_kappa,
                            plastic, new_state, strain, local, yield_kappa_mean)
