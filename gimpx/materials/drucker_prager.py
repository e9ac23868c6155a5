"""Drucker-Prager elasto-plasticity with the apex return, small strain (and Hencky through
``update_elastic``).

Stress is positive in tension; p = tr(sigma)/3, s = dev(sigma), J2 = s:s/2. The yield function
and the plastic potential are the cones

    f   = sqrt(J2) + eta     p - xi c(a),
    psi = sqrt(J2) + eta_bar p,

with c(a) = max(c0 + H a, c_residual) the cohesion, linear in the equivalent plastic strain a
(H > 0 hardens, H < 0 softens down to ``residual_cohesion``). The constants come from the fit
of the cone to the Mohr-Coulomb hexagon with the friction angle phi (and the dilation angle psi
for eta_bar, the same formula), de Souza Neto, Peric & Owen, Computational Methods for
Plasticity (2008), sec. 6.4.6 and 8.3:

* ``outer`` (through the compression meridian, exact in triaxial compression):
  eta = 6 sin(phi) / (sqrt(3) (3 - sin(phi))), xi = 6 cos(phi) / (sqrt(3) (3 - sin(phi)));
* ``inner`` (through the extension meridian, exact in triaxial extension): the same with
  3 + sin(phi);
* ``plane_strain`` (the same plane-strain limit as Mohr-Coulomb for associated flow):
  eta = 3 tan(phi) / sqrt(9 + 12 tan^2(phi)), xi = 3 / sqrt(9 + 12 tan^2(phi)).

Integration: backward Euler (de Souza Neto et al. box 8.9). With the trial state
(p_tr = K eps_v^e_tr, s_tr = 2 G e^e_tr) and f_tr > 0:

* smooth cone: sqrt(J2) = sqrt(J2_tr) - G Dg, p = p_tr - K eta_bar Dg, the hardening variable
  grows by xi Dg, and f = 0 gives Dg = f_tr / (G + K eta eta_bar + xi^2 H) on the linear
  branch of c. Valid when sqrt(J2_tr) - G Dg >= 0;
* apex: s = 0, p = p_tr - K D eps_v^p with a growing by (xi / eta_bar) D eps_v^p and
  p = (xi / eta) c(a): D eps_v^p = (p_tr - beta c_n) / (K + alpha beta H), alpha = xi / eta_bar,
  beta = xi / eta. For eta_bar = 0 (no dilation) the apex return keeps a (no volumetric flow
  can harden it) and the stress at the apex.

Consistent tangent d sigma / d eps^e_tr, with n = e_tr / |e_tr| (unit deviatoric trial strain)
and A = 1 / (G + K eta eta_bar + xi^2 H):

* cone: 2G (1 - Dg / (sqrt(2) |e_tr|)) I_dev + 2G (Dg / (sqrt(2) |e_tr|) - G A) n x n
  - sqrt(2) G A K (eta n x 1 + eta_bar 1 x n) + K (1 - K eta eta_bar A) 1 x 1;
* apex: K (1 - K / (K + alpha beta H)) 1 x 1 (zero for perfect plasticity).

The cone tangent is not symmetric for non-associated flow (eta_bar != eta).

Regularised return (``regularisation=`` :class:`gimpx.materials.base.Nonlocal`, gradient
plasticity on a: :class:`gimpx.GradientPlasticity`). The cohesion becomes

    c_reg = max(c(a) + H_chi (a - a_bar), residual_cohesion)

with a_bar the nonlocal variable at the point and H_chi the coupling modulus: the returns
above with the cohesion's slope H + H_chi (H_chi once c is at its residual, 0 where c_reg
is floored) and c_n shifted by H_chi (a_n - a_bar) (:meth:`FrictionalMaterial._branch`
chooses the branch). The floor: where the micro-force H_chi (a_bar - a) exceeds
c(a) - residual_cohesion no point is weaker than the fully softened material; it flows at the
residual cohesion, perfectly plastic, and does not depend on a_bar. The response then carries
the :class:`gimpx.materials.base.Coupling`: with A = 1 / (G + K eta eta_bar + xi^2 slope) and
chi_eff = H_chi (0 where floored), on the cone d a / d eps = xi A (sqrt(2) G n + eta K 1),
d a / d a_bar = xi^2 chi_eff A, d sigma / d a_bar = -xi chi_eff A (sqrt(2) G n + eta_bar K 1);
at the apex (eta_bar > 0, B = K + alpha beta slope) d a / d eps = alpha K / B 1,
d a / d a_bar = alpha beta chi_eff / B, d sigma / d a_bar = -K beta chi_eff / B 1, and without
dilation (a kept) d sigma / d a_bar = -beta chi_eff 1.

Compiled twin: from ``gimpx.dispatch.SMALL`` points on :meth:`DruckerPrager.update_elastic`
(and so ``update`` and, at finite strain, the return inside
:func:`gimpx.kinematics.hencky.hencky_update`) runs as the compiled kernel
:func:`gimpx.materials.dp_kernels.drucker_prager_small`, local and regularised (the coupling
too); :meth:`DruckerPrager.update_elastic_numpy` is the reference it is tested against.
``compiled`` (True / False, default None: by size) forces either path; a subclass of
:class:`DruckerPrager` always runs the numpy one. :meth:`DruckerPrager.regions` and
:class:`gimpx.MohrCoulomb` are numpy only.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import use_compiled
from gimpx.errors import GimpxError
from gimpx.materials.base import Coupling, Material, MaterialResponse, Nonlocal
from gimpx.materials.dp_kernels import drucker_prager_small

Array = npt.NDArray[np.float64]

YIELD_TOLERANCE = 1e-10  # relative to the stress scale: |f_trial| below it is on the surface
MATCHES = ("plane_strain", "outer", "inner")
_STATE_KEYS = ("plastic_strain", "eq_plastic_strain", "cohesion0")
_SQRT2 = np.sqrt(2.0)
#: return regions, as reported by :meth:`DruckerPrager.regions`
ELASTIC, CONE, APEX = 0, 1, 2


def deviator(t: Array) -> Array:
    """s = t - tr(t) 1 / 3 for a stack (N, 3, 3)."""
    out = np.array(t, dtype=float, copy=True)
    out[:, [0, 1, 2], [0, 1, 2]] -= np.trace(t, axis1=1, axis2=2)[:, None] / 3.0
    return out


def fourth_order_bases(d: int) -> tuple[Array, Array]:
    """1 x 1 and the symmetric identity I_sym (d, d, d, d)."""
    eye = np.eye(d)
    one_one = np.einsum("ij,kl->ijkl", eye, eye)
    i_sym = 0.5 * (np.einsum("ik,jl->ijkl", eye, eye) + np.einsum("il,jk->ijkl", eye, eye))
    return one_one, i_sym


def cone_constants(angle_deg: float, match: str) -> tuple[float, float]:
    """(eta, xi) of the Drucker-Prager cone fitted to Mohr-Coulomb with the angle in degrees.

    Args:
        angle_deg: the friction angle (for eta, xi) or the dilation angle (for eta_bar).
        match: "plane_strain", "outer" or "inner".

    Returns:
        eta and xi (floats).
    """
    a = np.radians(angle_deg)
    if match == "plane_strain":
        t = np.tan(a)
        root = np.sqrt(9.0 + 12.0 * t * t)
        return 3.0 * t / root, 3.0 / root
    if match == "outer":
        den = np.sqrt(3.0) * (3.0 - np.sin(a))
    elif match == "inner":
        den = np.sqrt(3.0) * (3.0 + np.sin(a))
    else:
        raise GimpxError(
            f"unknown Drucker-Prager match {match!r}: use one of {', '.join(MATCHES)}."
        )
    return 6.0 * np.sin(a) / den, 6.0 * np.cos(a) / den


def check_frictional(E: float, nu: float, cohesion: float, phi: float, psi: float,
                     hardening: float, residual: float) -> None:
    """The parameter checks shared by the frictional materials (GimpxError on the first bad
    one)."""
    if not np.isfinite(E) or E <= 0.0:
        raise GimpxError(f"Young's modulus E must be finite and > 0 (got E = {E}).")
    if not np.isfinite(nu) or not -1.0 < nu < 0.5:
        raise GimpxError(
            f"Poisson's ratio nu must lie in (-1, 0.5) (got nu = {nu}); nu = 0.5 is "
            "incompressible and has no finite bulk modulus."
        )
    if not np.isfinite(cohesion) or cohesion <= 0.0:
        raise GimpxError(
            f"the cohesion must be finite and > 0 (got cohesion = {cohesion}); a cohesionless "
            "soil has its apex at zero stress: give a small cohesion."
        )
    if not np.isfinite(phi) or not 0.0 <= phi < 90.0:
        raise GimpxError(
            f"the friction angle must lie in [0, 90) degrees (got friction_angle = {phi})."
        )
    if not np.isfinite(psi) or not 0.0 <= psi <= phi:
        raise GimpxError(
            f"the dilation angle must lie in [0, friction_angle] = [0, {phi}] degrees (got "
            f"dilation_angle = {psi}); leave it out for associated flow."
        )
    if not np.isfinite(hardening):
        raise GimpxError(f"the hardening modulus hardening must be finite (got {hardening}).")
    if not np.isfinite(residual) or not 0.0 <= residual <= cohesion:
        raise GimpxError(
            "the residual cohesion residual_cohesion must lie in [0, cohesion] "
            f"(got residual_cohesion = {residual}, cohesion = {cohesion})."
        )


class FrictionalMaterial(Material):
    """What the frictional materials share (Drucker-Prager, Mohr-Coulomb): the elastic and
    strength parameters, the state (plastic strain, equivalent plastic strain a, per-point
    initial cohesion), the cohesion law c(a) = max(c0 + H a, residual_cohesion), the
    small-strain update through the return map of ``update_elastic``, and the interface of a
    regularised material (gradient plasticity on a, ``hardening_variable``; docs/extending.md):
    the floored regularised cohesion max(c(a) + H_chi (a - a_bar), residual_cohesion) and its
    yield function.

    Args:
        E: Young's modulus.
        nu: Poisson's ratio.
        cohesion: c0, the initial cohesion (> 0).
        friction_angle: phi in degrees, [0, 90).
        dilation_angle: psi in degrees, [0, phi]; None means psi = phi (associated).
        hardening: H = dc / da, the cohesion's slope in the equivalent plastic strain a.
        residual_cohesion: the floor of c under softening.
    """

    linear = False
    hardening_variable = "eq_plastic_strain"

    def __init__(self, E: float, nu: float, cohesion: float, friction_angle: float,
                 dilation_angle: float | None = None, hardening: float = 0.0,
                 residual_cohesion: float = 0.0) -> None:
        self.E = float(E)
        self.nu = float(nu)
        self.cohesion = float(cohesion)
        self.friction_angle = float(friction_angle)
        self.dilation_angle = self.friction_angle if dilation_angle is None \
            else float(dilation_angle)
        self.hardening = float(hardening)
        self.residual_cohesion = float(residual_cohesion)

    @property
    def bulk_modulus(self) -> float:
        """K = E / (3 (1 - 2 nu))."""
        return self.E / (3.0 * (1.0 - 2.0 * self.nu))

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu))."""
        return self.E / (2.0 * (1.0 + self.nu))

    def initial_state(self, n: int) -> dict[str, Array]:
        """Zero plastic strain (n, 3, 3) and equivalent plastic strain (n,), and the per-point
        initial cohesion ``cohesion0`` = cohesion (n,).

        Args:
            n: the number of points.

        Returns:
            name -> (n, ...) arrays.
        """
        return {
            "plastic_strain": np.zeros((n, 3, 3)),
            "eq_plastic_strain": np.zeros(n),
            "cohesion0": np.full(n, self.cohesion),
        }

    def cohesion_of(self, eq_plastic_strain: Array, cohesion0: Array) -> Array:
        """c(a) = max(c0 + H a, residual_cohesion) (N,).

        Args:
            eq_plastic_strain: the equivalent plastic strain (N,).
            cohesion0: the initial cohesion of each point (N,).

        Returns:
            (N,) cohesions.
        """
        return np.maximum(cohesion0 + self.hardening * eq_plastic_strain,
                          self.residual_cohesion)

    def regularised_cohesion(self, state: dict[str, Array], kappa_bar: Array,
                             modulus: float) -> Array:
        """The cohesion of the regularised yield function (N,),

            c_reg = max(c(a) + H_chi (a - a_bar), residual_cohesion),

        with a the state's equivalent plastic strain. The floor: where the micro-force
        H_chi (a_bar - a) exceeds c(a) - residual_cohesion (the flanks of a band softened to
        its residual strength) no point is weakened below the fully softened material; it
        flows at the residual strength, perfectly plastic, independent of a_bar.

        Args:
            state: the points' state (``eq_plastic_strain``, ``cohesion0``).
            kappa_bar: the nonlocal variable a_bar at the points (N,).
            modulus: the coupling modulus H_chi.

        Returns:
            (N,) regularised cohesions.
        """
        a = state["eq_plastic_strain"]
        return np.maximum(self.cohesion_of(a, state["cohesion0"]) + modulus * (a - kappa_bar),
                          self.residual_cohesion)

    def regularised_yield_function(self, stress: Array, state: dict[str, Array],
                                   kappa_bar: Array, modulus: float, dim: int) -> Array:
        """The yield function with the cohesion :meth:`regularised_cohesion` (N,), stress
        units (:meth:`yield_function` with the regularised cohesion; gradient plasticity's
        Kuhn-Tucker report).

        Args:
            stress: stresses (N, 3, 3) (Kirchhoff at finite strain).
            state: the state after the return (``eq_plastic_strain``, ``cohesion0``).
            kappa_bar: the nonlocal variable at the points (N,).
            modulus: the coupling modulus H_chi.
            dim: 2 or 3 (unused: the stress carries its zz component).

        Returns:
            (N,) values of f.
        """
        return self._yield_of(stress, self.regularised_cohesion(state, kappa_bar, modulus))

    def floored_by_regularisation(self, state: dict[str, Array], kappa_bar: Array,
                                  modulus: float) -> npt.NDArray[np.bool_]:
        """Where the floor of :meth:`regularised_cohesion` holds (N,) bool: c(a) + H_chi (a -
        a_bar) < residual_cohesion.

        Args:
            state: the state after the return (``eq_plastic_strain``, ``cohesion0``).
            kappa_bar: the nonlocal variable at the points (N,).
            modulus: the coupling modulus H_chi.

        Returns:
            (N,) booleans.
        """
        a = state["eq_plastic_strain"]
        return (self.cohesion_of(a, state["cohesion0"]) + modulus * (a - kappa_bar)
                < self.residual_cohesion)

    @property
    def strength_scale(self) -> float:
        """The stress that scales the yield function in reports: the initial cohesion c0."""
        return float(self.cohesion)

    def _branch(self, c_lin: Array, shift: Array, chi: float, solve):
        """The branch of the (regularised) cohesion on which a return ends, and its solution.

        The return's cohesion after a plastic increment Da from a_n is
        max(max(c_lin + H Da, c_r) + shift + chi Da, c_r) (c_lin = c0 + H a_n, shift =
        chi (a_n - a_bar); chi = shift = 0 for the local return), nondecreasing in Da when
        chi > -H, so the consistency condition has one root. It lies on one of three linear
        branches c_start + slope Da: the linear one (c_lin + shift, H + chi), the residual
        one of c (c_r + shift, chi) and the floor of the regularised cohesion (c_r, 0). The
        floor holds if its root leaves the unfloored cohesion below c_r; otherwise the linear
        branch if its root keeps c_lin + H Da >= c_r; otherwise the residual one.

        Args:
            c_lin: c0 + H a_n at the points (m,).
            shift: chi (a_n - a_bar) (m,).
            chi: the coupling modulus (0: local).
            solve: (c_start (m,), slope (m,)) -> (x, Da): the return's multipliers x
                (m, ...) and the increment Da (m,) of a on that branch.

        Returns:
            (x, Da, slope (m,), chi_eff (m,)): the solution, the slope of the cohesion in Da
            (H + chi, chi or 0) and the part of it that a_bar drives (chi, or 0 where
            floored: d c_reg / d a_bar = -chi_eff).
        """
        h, c_r = self.hardening, self.residual_cohesion
        m = c_lin.shape[0]

        def pick(mask, a, b):
            return np.where(mask.reshape(mask.shape + (1,) * (np.ndim(a) - 1)), a, b)

        x_lin, da_lin = solve(c_lin + shift, np.full(m, h + chi))
        x_res, da_res = solve(c_r + shift, np.full(m, chi))
        linear = c_lin + h * da_lin >= c_r
        x, da = pick(linear, x_lin, x_res), np.where(linear, da_lin, da_res)
        slope = np.where(linear, h + chi, chi)
        chi_eff = np.full(m, chi)
        if chi > 0.0:
            x_flo, da_flo = solve(np.full(m, c_r), np.zeros(m))
            floored = (np.maximum(c_lin + h * da_flo, c_r) + shift + chi * da_flo) < c_r
            x, da = pick(floored, x_flo, x), np.where(floored, da_flo, da)
            slope = np.where(floored, 0.0, slope)
            chi_eff = np.where(floored, 0.0, chi_eff)
        return x, da, slope, chi_eff

    def update(self, strain: Array, state: dict[str, Array], dim: int,
               regularisation: Nonlocal | None = None) -> MaterialResponse:
        """Response to the trial total strain (N, 3, 3): trial elastic = strain - eps_p_n.

        Args:
            strain: the trial total strain (N, 3, 3).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.
            regularisation: the regularisation input (the material's module docstring,
                "Regularised return"), or None.

        Returns:
            A :class:`gimpx.MaterialResponse` (stress, tangent, trial state, elastic strain;
            with ``regularisation`` the coupling, whose derivatives with respect to the total
            strain are those with respect to the elastic one: d eps_e = d eps at fixed
            eps_p_n).
        """
        self._check_state(state, strain.shape[0])
        return self.update_elastic(strain - state["plastic_strain"], state, dim,
                                   regularisation=regularisation)

    def _yield_of(self, stress: Array, cohesion: Array) -> Array:
        """The yield function of the stresses (N, 3, 3) with the cohesions (N,)."""
        raise NotImplementedError

    def _prepare(self, elastic_strain: Array, state: dict[str, Array], dim: int,
                 regularisation: Nonlocal | None):
        """The checked input of a return: the strain (N, 3, 3), a fresh copy of the state, the
        coupling modulus chi and the shift chi (a_n - kappa_bar) (N,) (0 and 0 without
        regularisation)."""
        eps = np.asarray(elastic_strain, dtype=float)
        n = eps.shape[0]
        self._check_input(dim, state, n)
        new_state = {key: np.array(value, copy=True) for key, value in state.items()}
        chi, shift = self._nonlocal_input(state, n, regularisation)
        return eps, new_state, chi, shift

    def _check_input(self, dim: int, state: dict[str, Array], n: int) -> None:
        """GimpxError for a dim other than 2 or 3 or a state unfit for ``n`` points."""
        if dim not in (2, 3):
            raise GimpxError(
                f"{type(self).__name__} supports dim 2 (plane strain) or 3 (got dim = {dim}); "
                "uniaxial stress (1D) is not implemented for frictional materials."
            )
        self._check_state(state, n)

    @staticmethod
    def _nonlocal_input(state: dict[str, Array], n: int,
                        regularisation: Nonlocal | None) -> tuple[float, Array]:
        """The coupling modulus chi and the shift chi (a_n - kappa_bar) (n,) of a regularised
        return (0 and zeros without ``regularisation``); GimpxError for a bad input."""
        if regularisation is None:
            return 0.0, np.zeros(n)
        chi = float(regularisation.modulus)
        kappa_bar = np.asarray(regularisation.kappa_bar, dtype=float)
        if kappa_bar.shape != (n,) or not chi > 0.0 or not np.isfinite(chi):
            raise GimpxError(f"the nonlocal input needs kappa_bar of shape ({n},) and a "
                             f"finite modulus > 0 (got {kappa_bar.shape}, {chi}).")
        return chi, chi * (state["eq_plastic_strain"] - kappa_bar)

    def _check_state(self, state: dict[str, Array], n: int) -> None:
        missing = [key for key in _STATE_KEYS if key not in state]
        if missing:
            raise GimpxError(
                f"the {type(self).__name__} state lacks {missing}; start it with "
                f"{type(self).__name__}.initial_state(n)."
            )
        shapes = {"plastic_strain": (n, 3, 3), "eq_plastic_strain": (n,), "cohesion0": (n,)}
        for key, shape in shapes.items():
            if np.shape(state[key]) != shape:
                raise GimpxError(
                    f"state['{key}'] has shape {np.shape(state[key])}, expected {shape} "
                    f"for {n} points."
                )
        c0 = state["cohesion0"]
        if not np.all(np.isfinite(c0)) or np.any(c0 < 0.0):
            raise GimpxError(
                "state['cohesion0'] (the per-point initial cohesion) must be finite and >= 0."
            )


class DruckerPrager(FrictionalMaterial):
    """Drucker-Prager cone with the apex return, non-associated flow and cohesion hardening.

    Args:
        E: Young's modulus.
        nu: Poisson's ratio.
        cohesion: c0, the initial cohesion (> 0).
        friction_angle: phi in degrees, [0, 90).
        dilation_angle: psi in degrees, [0, phi]; None means psi = phi (associated).
        match: the cone's fit to Mohr-Coulomb: "plane_strain", "outer" or "inner".
        hardening: H = dc / da, the cohesion's slope in the equivalent plastic strain a.
        residual_cohesion: the floor of c under softening.
    """

    name = "drucker_prager"
    #: True / False forces the compiled return map or the numpy reference; None chooses by size
    compiled: bool | None = None

    def __init__(self, E: float, nu: float, cohesion: float, friction_angle: float,
                 dilation_angle: float | None = None, match: str = "plane_strain",
                 hardening: float = 0.0, residual_cohesion: float = 0.0) -> None:
        super().__init__(E, nu, cohesion, friction_angle, dilation_angle, hardening,
                         residual_cohesion)
        self.match = str(match)

    # -- parameters ----------------------------------------------------------------------------
    @property
    def constants(self) -> tuple[float, float, float]:
        """(eta, xi, eta_bar) of the fit named by ``match``."""
        eta, xi = cone_constants(self.friction_angle, self.match)
        eta_bar, _ = cone_constants(self.dilation_angle, self.match)
        return eta, xi, eta_bar

    def check(self) -> None:
        """Raise GimpxError naming the first invalid parameter."""
        if self.match not in MATCHES:
            raise GimpxError(
                f"unknown Drucker-Prager match {self.match!r}: use one of {', '.join(MATCHES)}."
            )
        check_frictional(self.E, self.nu, self.cohesion, self.friction_angle,
                         self.dilation_angle, self.hardening, self.residual_cohesion)
        eta, xi, eta_bar = self.constants
        G, K = self.shear_modulus, self.bulk_modulus
        if G + K * eta * eta_bar + xi * xi * min(self.hardening, 0.0) <= 0.0:
            raise GimpxError(
                f"the softening modulus hardening = {self.hardening} is too negative: "
                "G + K eta eta_bar + xi^2 hardening <= 0, so the return map has no unique "
                f"solution; use hardening > {-(G + K * eta * eta_bar) / xi ** 2:g}."
            )

    def yield_function(self, stress: Array, state: dict[str, Array]) -> Array:
        """f = sqrt(J2) + eta p - xi c(a) (N,) for stresses (N, 3, 3).

        Args:
            stress: stresses (N, 3, 3).
            state: the state committed at the end of the last step (never written into).

        Returns:
            (N,) values of f.
        """
        return self._yield_of(stress, self.cohesion_of(state["eq_plastic_strain"],
                                                       state["cohesion0"]))

    def _yield_of(self, stress: Array, cohesion: Array) -> Array:
        """sqrt(J2) + eta p - xi c (N,) with the cohesions c (N,)."""
        eta, xi, _ = self.constants
        s = deviator(stress)
        sqrt_j2 = np.sqrt(0.5 * np.einsum("pij,pij->p", s, s))
        p = np.trace(stress, axis1=1, axis2=2) / 3.0
        return sqrt_j2 + eta * p - xi * cohesion

    def return_map_parameters(self) -> tuple[float, ...] | None:
        """(K, G, eta, xi, eta_bar, H, residual_cohesion) for the compiled return map
        (:func:`gimpx.materials.dp_kernels.drucker_prager_small`), or None for a subclass
        (which may change the law: it runs the numpy path).

        Not named ``kernel_parameters``: :func:`gimpx.kinematics.hencky.hencky_update` reads
        that name as the von Mises constants of its own kernel.
        """
        if type(self) is not DruckerPrager:
            return None
        eta, xi, eta_bar = self.constants
        return (self.bulk_modulus, self.shear_modulus, eta, xi, eta_bar, self.hardening,
                self.residual_cohesion)

    # -- return map ----------------------------------------------------------------------------
    def update_elastic(self, elastic_strain: Array, state: dict[str, Array], dim: int,
                       regularisation: Nonlocal | None = None) -> MaterialResponse:
        """Return map from the trial elastic strain (N, 3, 3) and the state of step n.

        From ``gimpx.dispatch.SMALL`` points on (``compiled`` None) it runs as the compiled
        kernel :func:`gimpx.materials.dp_kernels.drucker_prager_small`, with or without
        ``regularisation``; below, for a subclass, or with ``compiled = False`` as
        :meth:`update_elastic_numpy`, the reference. Both give the same response.

        Args:
            elastic_strain: trial elastic strain (N, 3, 3).
            state: the committed state (see :meth:`initial_state`).
            dim: 2 (plane strain) or 3.
            regularisation: the regularisation input (module docstring, "Regularised
                return"), or None.

        Returns:
            Stress (N, 3, 3), consistent tangent (N, dim, dim, dim, dim), the new state and the
            elastic strain after the return (N, 3, 3); with ``regularisation`` the
            :class:`gimpx.materials.base.Coupling` (the tangent is then at fixed kappa_bar).

        Raises:
            GimpxError: for dim 1 (uniaxial stress is not supported), a bad state or a bad
                regularisation input.
        """
        n = np.shape(elastic_strain)[0] if np.ndim(elastic_strain) else 0
        params = self.return_map_parameters()
        if params is None or not use_compiled(n, self.compiled):
            return self.update_elastic_numpy(elastic_strain, state, dim, regularisation)
        self._check_input(dim, state, n)
        if np.shape(elastic_strain) != (n, 3, 3):
            raise GimpxError(f"the elastic strain must have shape (N, 3, 3) (got "
                             f"{np.shape(elastic_strain)}).")
        chi, shift = self._nonlocal_input(state, n, regularisation)
        out = drucker_prager_small(elastic_strain, state["plastic_strain"],
                                   state["eq_plastic_strain"], state["cohesion0"], params, dim,
                                   chi, None if regularisation is None else shift)
        computed = {"plastic_strain": out["plastic_strain"],
                    "eq_plastic_strain": out["eq_plastic_strain"]}
        new_state = {key: computed[key] if key in computed else np.array(value, copy=True)
                     for key, value in state.items()}
        coupling = None
        if regularisation is not None:
            coupling = Coupling(out["kappa"], out["dkappa_dstrain"], out["dkappa_dkbar"],
                                out["dstress_dkbar"])
        return MaterialResponse(out["stress"], out["tangent"], state=new_state,
                                elastic_strain=out["elastic_strain"], coupling=coupling)

    def update_elastic_numpy(self, elastic_strain: Array, state: dict[str, Array], dim: int,
                             regularisation: Nonlocal | None = None) -> MaterialResponse:
        """:meth:`update_elastic` in numpy: the reference of the compiled kernel.

        Args:
            elastic_strain: trial elastic strain (N, 3, 3).
            state: the committed state (see :meth:`initial_state`).
            dim: 2 (plane strain) or 3.
            regularisation: the regularisation input (module docstring), or None.

        Returns:
            The same :class:`gimpx.MaterialResponse` as :meth:`update_elastic`.

        Raises:
            GimpxError: for dim 1 (uniaxial stress is not supported), a bad state or a bad
                regularisation input.
        """
        eps, new_state, chi, shift = self._prepare(elastic_strain, state, dim, regularisation)
        stress, tangent, region, coupling = self._return_map(eps, state, new_state, chi, shift)
        return self._response(eps, state, new_state, stress, tangent, region, coupling, dim,
                              regularisation is not None)

    def regions(self, elastic_strain: Array, state: dict[str, Array],
                regularisation: Nonlocal | None = None) -> Array:
        """The return region of each trial elastic strain (N,) int: :data:`ELASTIC`,
        :data:`CONE` or :data:`APEX`.

        Args:
            elastic_strain: the trial elastic strain (N, 3, 3) (logarithmic at finite strain).
            state: the state committed at the end of the last step (never written into).
            regularisation: the regularisation input, or None.

        Returns:
            (N,) region codes.
        """
        eps, new_state, chi, shift = self._prepare(elastic_strain, state, 3, regularisation)
        return self._return_map(eps, state, new_state, chi, shift)[2]

    def _response(self, eps: Array, state: dict[str, Array], new_state: dict[str, Array],
                  stress: Array, tangent: Array, region: Array, coupling, dim: int,
                  regularised: bool) -> MaterialResponse:
        """The response of the return at the points: the elastic strain from the stress at
        the plastic points (exactly the trial strain at the others), the plastic strain, the
        tangent and the coupling restricted to the dim axes."""
        K, G = self.bulk_modulus, self.shear_modulus
        eps_e = np.array(eps, copy=True)  # elastic points: exactly the trial strain
        ip = np.nonzero(region != ELASTIC)[0]
        sp = stress[ip]
        ep = deviator(sp) / (2.0 * G)
        ep[:, [0, 1, 2], [0, 1, 2]] += (np.trace(sp, axis1=1, axis2=2) / (9.0 * K))[:, None]
        eps_e[ip] = ep
        new_state["plastic_strain"][ip] += eps[ip] - ep
        s = slice(0, dim)
        out = None
        if regularised:
            kappa, dk_de, dk_dkbar, ds_dkbar = coupling
            out = Coupling(kappa, np.ascontiguousarray(dk_de[:, s, s]), dk_dkbar,
                           np.ascontiguousarray(ds_dkbar[:, s, s]))
        return MaterialResponse(stress, np.ascontiguousarray(tangent[:, s, s, s, s]),
                                state=new_state, elastic_strain=eps_e, coupling=out)

    def _return_map(self, eps: Array, state: dict[str, Array], new_state: dict[str, Array],
                    chi: float = 0.0, shift: Array | float = 0.0):
        """Stress (N, 3, 3), 3D tangent (N, 3, 3, 3, 3), the region (N, int: 0 elastic, 1 cone,
        2 apex) and the 3D coupling (kappa (N,), dkappa/deps (N, 3, 3), dkappa/dkappa_bar (N,),
        dsigma/dkappa_bar (N, 3, 3)); updates new_state's a. ``chi`` and ``shift`` =
        chi (a_n - kappa_bar) are the micromorphic term (zero: the local return)."""
        K, G = self.bulk_modulus, self.shear_modulus
        eta, xi, eta_bar = self.constants
        h, c_r = self.hardening, self.residual_cohesion
        n = eps.shape[0]
        e_dev = deviator(eps)
        e_norm = np.sqrt(np.einsum("pij,pij->p", e_dev, e_dev))
        sqrt_j2_tr = _SQRT2 * G * e_norm
        p_tr = K * np.trace(eps, axis1=1, axis2=2)
        a_n = state["eq_plastic_strain"]
        shift = np.broadcast_to(shift, (n,))
        c_lin = state["cohesion0"] + h * a_n  # linear branch of c at the start
        c_n = np.maximum(c_lin, c_r)
        f_tr = sqrt_j2_tr + eta * p_tr - xi * np.maximum(c_n + shift, c_r)

        stress = 2.0 * G * e_dev
        stress[:, [0, 1, 2], [0, 1, 2]] += p_tr[:, None]
        one_one, i_sym = fourth_order_bases(3)
        i_dev = i_sym - one_one / 3.0
        tangent = np.repeat((K * one_one + 2.0 * G * i_dev)[None], n, axis=0)
        eye = np.eye(3)
        coupling = (np.array(a_n, dtype=float, copy=True), np.zeros((n, 3, 3)), np.zeros(n),
                    np.zeros((n, 3, 3)))
        kappa, dk_de, dk_dkbar, ds_dkbar = coupling

        scale = np.maximum(xi * state["cohesion0"], sqrt_j2_tr + np.abs(p_tr))
        plastic = f_tr > -YIELD_TOLERANCE * scale
        region = plastic.astype(int)
        idx = np.nonzero(plastic)[0]
        if idx.size == 0:
            return stress, tangent, region, coupling
        # smooth cone: Dg on the branch of the cohesion where the return ends (_branch)
        f0 = sqrt_j2_tr[idx] + eta * p_tr[idx]

        def cone_solve(c_start, slope):
            dg_ = (f0 - xi * c_start) / (G + K * eta * eta_bar + xi * xi * slope)
            return dg_, xi * dg_

        dg, _, slope, chi_eff = self._branch(c_lin[idx], shift[idx], chi, cone_solve)
        dg = np.maximum(dg, 0.0)
        cone = sqrt_j2_tr[idx] - G * dg >= 0.0
        if eta == 0.0:
            cone[:] = True  # a cylinder (phi = 0) has no apex
        # -- cone
        ic = idx[cone]
        if ic.size:
            dgc = dg[cone]
            norm = e_norm[ic]
            safe = np.where(norm > 0.0, norm, 1.0)
            nrm = e_dev[ic] / safe[:, None, None]
            factor = np.where(norm > 0.0, 1.0 - G * dgc / np.where(
                sqrt_j2_tr[ic] > 0.0, sqrt_j2_tr[ic], 1.0), 0.0)
            p = p_tr[ic] - K * eta_bar * dgc
            stress[ic] = factor[:, None, None] * 2.0 * G * e_dev[ic]
            stress[ic] += p[:, None, None] * eye
            new_state["eq_plastic_strain"][ic] = a_n[ic] + xi * dgc
            A = 1.0 / (G + K * eta * eta_bar + xi * xi * slope[cone])
            r = np.where(norm > 0.0, dgc / (_SQRT2 * safe), 0.0)
            nn = np.einsum("pij,pkl->pijkl", nrm, nrm)
            n1 = np.einsum("pij,kl->pijkl", nrm, eye)
            one_n = np.einsum("ij,pkl->pijkl", eye, nrm)

            def w(x: Array) -> Array:
                return x[:, None, None, None, None]

            tangent[ic] = (2.0 * G * w(1.0 - r) * i_dev[None]
                           + 2.0 * G * w(r - G * A) * nn
                           - _SQRT2 * G * K * w(A) * (eta * n1 + eta_bar * one_n)
                           + K * w(1.0 - K * eta * eta_bar * A) * one_one[None])
            # Dg = f_tr A with d f_tr / d eps = sqrt(2) G n + eta K 1 and d f_tr / d kappa_bar
            # = xi chi_eff; d sigma / d Dg = -(sqrt(2) G n + eta_bar K 1) (a point on the
            # surface to round-off flows by zero: the plastic derivatives, as its tangent)
            ce = chi_eff[cone]
            kappa[ic] = a_n[ic] + xi * dgc
            dk_de[ic] = (xi * A)[:, None, None] * (_SQRT2 * G * nrm + eta * K * eye)
            dk_dkbar[ic] = xi * xi * ce * A
            ds_dkbar[ic] = (-xi * ce * A)[:, None, None] * (_SQRT2 * G * nrm + eta_bar * K * eye)
        # -- apex
        ia = idx[~cone]
        if ia.size:
            region[ia] = APEX
            beta = xi / eta
            ptr = p_tr[ia]
            if eta_bar > 0.0:
                alpha = xi / eta_bar

                def apex_solve(c_start, slope):
                    de_ = (ptr - beta * c_start) / (K + alpha * beta * slope)
                    return de_, alpha * de_

                de, _, slope_a, ce = self._branch(c_lin[ia], shift[ia], chi, apex_solve)
                new_state["eq_plastic_strain"][ia] = a_n[ia] + alpha * de
                denominator = K + alpha * beta * slope_a
                dpde = K * (1.0 - K / denominator)
                kappa[ia] = a_n[ia] + alpha * de
                dk_de[ia] = (alpha * K / denominator)[:, None, None] * eye
                dk_dkbar[ia] = alpha * beta * ce / denominator
                ds_dkbar[ia] = (-K * beta * ce / denominator)[:, None, None] * eye
            else:  # no dilation: the stress sits at the apex, a is unchanged
                unfloored = c_n[ia] + shift[ia]
                de = (ptr - beta * np.maximum(unfloored, c_r)) / K
                dpde = np.zeros(ia.size)
                # p = beta max(c(a_n) + chi (a_n - kappa_bar), c_r)
                ds_dkbar[ia] = np.where(unfloored >= c_r, -beta * chi, 0.0)[:, None, None] * eye
            p = ptr - K * de
            stress[ia] = p[:, None, None] * eye
            tangent[ia] = dpde[:, None, None, None, None] * one_one[None]
        return stress, tangent, region, coupling
