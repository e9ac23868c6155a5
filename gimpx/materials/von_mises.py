"""Rate-independent von Mises elasto-plasticity, small strain (seed section 3.1, eqs 15-21).

Yield surface. The seed writes the von Mises surface with the deviatoric measure
rho = sqrt(2 J2) = |s| (eqs 16-17), J2 = tr(s s)/2, as f = rho^2 - rho_y^2 = 0 (eq 15); its zero
set is that of f_seed = rho - rho_y. With the uniaxial (equivalent) stress
sigma_eq = sqrt(3 J2) one has rho = sqrt(2/3) sigma_eq, so with rho_y = sqrt(2/3) sigma_y

    f_seed = rho - rho_y = sqrt(2/3) (sigma_eq - sigma_y(eps_bar_p)),

the same yield surface. gimpx states the parameters in uniaxial terms: ``sigma_y`` is the
initial uniaxial yield stress and ``hardening`` H = d sigma_y / d eps_bar_p, with the equivalent
plastic strain eps_bar_p = int sqrt(2/3) |d eps_p|. The yield stress is linear and floored,

    sigma_y(eps_bar_p) = max(sigma_y0 + H eps_bar_p, residual_yield),

so H > 0 hardens, H = 0 is perfect plasticity and H < 0 softens down to ``residual_yield``
(where the local hardening is zero). The strain splits additively (eq 18), the stress follows
the elastic strain (eq 19), the flow is associated (eq 20: d eps_p = d gamma n, n = s/|s|) and
the Kuhn-Tucker conditions (eq 21) hold at the end of every step.

Integration. Implicit backward Euler, i.e. the radial return of Simo & Hughes, Computational
Inelasticity (1998), box 3.1, with the consistent (algorithmic) tangent of box 3.2. In uniaxial
terms (q = sigma_eq, Delta a = Delta eps_bar_p) the consistency condition of the return is
q_trial - 3 mu Delta a = sigma_y(a_n + Delta a): Delta a = f_trial / (3 mu + H) on the linear
branch. ``dim = 1`` is uniaxial stress (a bar, lateral strains free): the same return with E in
place of 3 mu. 2D is plane strain (eps_zz = 0, the 3D return restricted), 3D is full.

Per-point initial yield stress: ``state["sigma_y0"]`` (set to ``sigma_y`` by ``initial_state``)
is what the return map reads, so a scene can weaken a zone by lowering it at some points.

Regularised return (``regularisation=`` :class:`gimpx.materials.base.Nonlocal`, gradient
plasticity): the yield stress gains the micromorphic term H_chi (eps_bar_p - kappa_bar), so
the consistency condition reads q_trial - 3 mu Delta a = sigma_y(a_n + Delta a) + H_chi
(a_n + Delta a - kappa_bar), a return with the slope H + H_chi, and the response carries the
derivatives of eps_bar_p and of the stress with respect to kappa_bar and of eps_bar_p with
respect to the strain (:class:`gimpx.materials.base.Coupling`).

Compiled twin: from ``gimpx.dispatch.SMALL`` points on the return runs as the compiled kernel
:func:`gimpx.materials.kernels.von_mises_small` (and, at finite strain, the whole Hencky update
as :func:`gimpx.materials.kernels.hencky_von_mises`), local and regularised (the floor of the
regularised yield stress and the coupling included); :meth:`VonMises.update_elastic_numpy` is
the reference it is tested against (and :func:`gimpx.kinematics.hencky.hencky_update_numpy`
at finite strain). ``compiled`` (True / False, default None: by size) forces either path.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import use_compiled
from gimpx.errors import GimpxError
from gimpx.materials.base import Coupling, Material, MaterialResponse, Nonlocal
from gimpx.materials.kernels import von_mises_small

_SQRT_3_2 = np.sqrt(1.5)
YIELD_TOLERANCE = 1e-10  # relative to sigma_y: |f_trial| below it counts as on the surface
_STATE_KEYS = ("plastic_strain", "eq_plastic_strain", "sigma_y0")


def _deviator(t: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """s = t - tr(t) 1 / 3 for a stack (N, 3, 3)."""
    out = t.copy()
    out[:, [0, 1, 2], [0, 1, 2]] -= np.trace(t, axis1=1, axis2=2)[:, None] / 3.0
    return out


def _fourth_order_bases(d: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """1 x 1 and the symmetric identity I_sym (d, d, d, d), restrictions of the 3D tensors."""
    eye = np.eye(d)
    one_one = np.einsum("ij,kl->ijkl", eye, eye)
    i_sym = 0.5 * (np.einsum("ik,jl->ijkl", eye, eye) + np.einsum("il,jk->ijkl", eye, eye))
    return one_one, i_sym


def _elastic_coupling(kappa_n: npt.NDArray[np.float64], dim: int) -> Coupling:
    """The coupling of elastic points: kappa unchanged, zero derivatives."""
    n = kappa_n.shape[0]
    return Coupling(np.array(kappa_n, dtype=float, copy=True), np.zeros((n, dim, dim)),
                    np.zeros(n), np.zeros((n, dim, dim)))


class VonMises(Material):
    """Von Mises elasto-plasticity with linear hardening/softening and a residual yield stress.

    Args:
        E: Young's modulus (> 0).
        nu: Poisson's ratio.
        sigma_y: the uniaxial initial yield stress (> 0).
        hardening: the hardening modulus d sigma_y / d eps_bar_p (negative: softening).
        residual_yield: the floor of the yield stress under softening.
    """

    name = "von_mises"
    hardening_variable = "eq_plastic_strain"
    linear = False
    #: True / False forces the compiled kernels or the numpy reference; None chooses by size
    compiled: bool | None = None

    def __init__(
        self,
        E: float,
        nu: float,
        sigma_y: float,
        hardening: float = 0.0,
        residual_yield: float = 0.0,
    ) -> None:
        self.E = float(E)
        self.nu = float(nu)
        self.sigma_y = float(sigma_y)
        self.hardening = float(hardening)
        self.residual_yield = float(residual_yield)

    # -- parameters ----------------------------------------------------------------------------
    @property
    def lame(self) -> tuple[float, float]:
        """(lambda, mu) from E and nu."""
        mu = self.E / (2.0 * (1.0 + self.nu))
        lam = self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))
        return lam, mu

    @property
    def bulk_modulus(self) -> float:
        """K = E / (3 (1 - 2 nu))."""
        return self.E / (3.0 * (1.0 - 2.0 * self.nu))

    @property
    def shear_modulus(self) -> float:
        """mu = E / (2 (1 + nu))."""
        return self.E / (2.0 * (1.0 + self.nu))

    def check(self) -> None:
        """Raise GimpxError naming the first invalid parameter."""
        if not np.isfinite(self.E) or self.E <= 0.0:
            raise GimpxError(f"Young's modulus E must be finite and > 0 (got E = {self.E}).")
        if not np.isfinite(self.nu) or not -1.0 < self.nu < 0.5:
            raise GimpxError(
                f"Poisson's ratio nu must lie in (-1, 0.5) (got nu = {self.nu}); nu = 0.5 is "
                "incompressible and has no finite bulk modulus."
            )
        if not np.isfinite(self.sigma_y) or self.sigma_y <= 0.0:
            raise GimpxError(
                f"the yield stress sigma_y must be finite and > 0 (got sigma_y = {self.sigma_y})."
            )
        if not np.isfinite(self.residual_yield) or not 0.0 <= self.residual_yield <= self.sigma_y:
            raise GimpxError(
                "the residual yield stress residual_yield must lie in [0, sigma_y] "
                f"(got residual_yield = {self.residual_yield}, sigma_y = {self.sigma_y})."
            )
        if not np.isfinite(self.hardening):
            raise GimpxError(
                f"the hardening modulus hardening must be finite (got {self.hardening})."
            )
        if 3.0 * self.shear_modulus + self.hardening <= 0.0:
            raise GimpxError(
                f"the softening modulus hardening = {self.hardening} is too negative: "
                f"3 mu + hardening = {3.0 * self.shear_modulus + self.hardening:g} <= 0 "
                "(mu = E / (2 (1 + nu))), so the return map has no unique solution. Use "
                "hardening > -3 mu (> -E for 1D uniaxial stress) or regularise the softening."
            )

    def initial_state(self, n: int) -> dict[str, npt.NDArray[np.float64]]:
        """Zero plastic strain (n, 3, 3) and eps_bar_p (n,), and sigma_y0 = sigma_y (n,).

        Args:
            n: the number of points.

        Returns:
            name -> (n, ...) arrays.
        """
        return {
            "plastic_strain": np.zeros((n, 3, 3)),
            "eq_plastic_strain": np.zeros(n),
            "sigma_y0": np.full(n, self.sigma_y),
        }

    # -- yield stress and yield function -------------------------------------------------------
    def yield_stress(
        self, eq_plastic_strain: npt.NDArray[np.float64], sigma_y0: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """sigma_y(eps_bar_p) = max(sigma_y0 + H eps_bar_p, residual_yield) (uniaxial units).

        Args:
            eq_plastic_strain: the equivalent plastic strain (N,).
            sigma_y0: the initial yield stress of each point (N,).

        Returns:
            (N,) yield stresses.
        """
        return np.maximum(sigma_y0 + self.hardening * eq_plastic_strain, self.residual_yield)

    @staticmethod
    def equivalent_stress(stress: npt.NDArray[np.float64], dim: int) -> npt.NDArray[np.float64]:
        """sigma_eq = sqrt(3 J2) = sqrt(3/2) rho (eqs 16-17); the absolute value of sigma_xx for
        dim = 1.

        Args:
            stress: stresses (N, 3, 3).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.

        Returns:
            (N,) equivalent stresses.
        """
        if dim == 1:
            return np.abs(stress[:, 0, 0])
        s = _deviator(stress)
        return _SQRT_3_2 * np.sqrt(np.einsum("pij,pij->p", s, s))

    def yield_function(
        self, stress: npt.NDArray[np.float64], state: dict[str, npt.NDArray], dim: int
    ) -> npt.NDArray[np.float64]:
        """f = sigma_eq - sigma_y(eps_bar_p) (N,): sqrt(3/2) times the seed's rho - rho_y.

        Args:
            stress: stresses (N, 3, 3).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.

        Returns:
            (N,) values of f.
        """
        return self.equivalent_stress(stress, dim) - self.yield_stress(
            state["eq_plastic_strain"], state["sigma_y0"]
        )

    def kernel_parameters(self) -> tuple[float, ...] | None:
        """(E, K, mu, H, residual_yield, sigma_y) for the compiled kernels, or None for a
        subclass (which may change the law: it runs the numpy path)."""
        if type(self) is not VonMises:
            return None
        return (self.E, self.bulk_modulus, self.shear_modulus, self.hardening,
                self.residual_yield, self.sigma_y)

    # -- return map ----------------------------------------------------------------------------
    def update(
        self, strain: npt.NDArray[np.float64], state: dict[str, npt.NDArray], dim: int,
        regularisation: Nonlocal | None = None,
    ) -> MaterialResponse:
        """Response to the trial total strain: trial elastic strain = strain - eps_p_n (eq 18).

        Args:
            strain: the trial total strain (N, 3, 3).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.
            regularisation: the regularisation input (module docstring), or None.

        Returns:
            A :class:`gimpx.MaterialResponse` (stress, tangent, trial state, elastic strain;
            the coupling when ``regularisation`` is given: d eps_e = d eps at fixed eps_p_n,
            so the derivatives with respect to the total strain are those of the elastic
            one).
        """
        self._check_state(state, strain.shape[0])
        return self.update_elastic(strain - state["plastic_strain"], state, dim, regularisation)

    def update_elastic(
        self, elastic_strain: npt.NDArray[np.float64], state: dict[str, npt.NDArray], dim: int,
        regularisation: Nonlocal | None = None,
    ) -> MaterialResponse:
        """Radial return from the trial elastic strain (N, 3, 3), state committed at step n.

        Returns the stress (N, 3, 3), the consistent tangent (N, d, d, d, d) (d = dim; 1 for
        uniaxial stress), the new state (fresh arrays) and the elastic strain after the return.
        From ``gimpx.dispatch.SMALL`` points on (``compiled`` None) it runs as the compiled
        kernel :func:`gimpx.materials.kernels.von_mises_small`, local or regularised; below,
        for a subclass, or with ``compiled = False`` as :meth:`update_elastic_numpy`.

        Args:
            elastic_strain: the trial elastic strain (N, 3, 3) (logarithmic at finite strain).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.
            regularisation: the regularisation input (module docstring), or None.

        Returns:
            A :class:`gimpx.MaterialResponse` (stress, tangent, trial state, elastic strain,
            and the coupling when ``regularisation`` is given).
        """
        if dim not in (1, 2, 3):
            raise GimpxError(f"VonMises supports dim 1, 2 or 3 (got dim = {dim}).")
        n = elastic_strain.shape[0]
        params = self.kernel_parameters()
        if params is None or not use_compiled(n, self.compiled):
            return self.update_elastic_numpy(elastic_strain, state, dim, regularisation)
        self._check_state(state, n)
        chi, shift = self._nonlocal_input(state, n, regularisation)
        self._check_modulus(dim)
        stress, tangent, eps_new, ep_new, a_new, coupling = von_mises_small(
            elastic_strain, state["plastic_strain"], state["eq_plastic_strain"],
            state["sigma_y0"], params, dim, chi, None if regularisation is None else shift)
        computed = {"plastic_strain": ep_new, "eq_plastic_strain": a_new}
        new_state = {key: computed[key] if key in computed else np.array(value, copy=True)
                     for key, value in state.items()}
        return MaterialResponse(stress, tangent, state=new_state, elastic_strain=eps_new,
                                coupling=coupling)

    @staticmethod
    def _nonlocal_input(state: dict[str, npt.NDArray], n: int,
                       regularisation: Nonlocal | None) -> tuple[float, npt.NDArray[np.float64]]:
        """The coupling modulus and the shift of a regularised return.

        Args:
            state: the committed state (its ``eq_plastic_strain`` a_n).
            n: the number of points.
            regularisation: the regularisation input, or None.

        Returns:
            (H_chi, H_chi (a_n - kappa_bar) (n,)); (0, zeros) without ``regularisation``.

        Raises:
            GimpxError: kappa_bar is not of shape (n,) or the modulus is not > 0.
        """
        if regularisation is None:
            return 0.0, np.zeros(n)
        chi = float(regularisation.modulus)
        kappa_bar = np.asarray(regularisation.kappa_bar, dtype=float)
        if kappa_bar.shape != (n,) or not chi > 0.0:
            raise GimpxError(f"the nonlocal input needs kappa_bar of shape ({n},) and a "
                             f"modulus > 0 (got {kappa_bar.shape}, {chi}).")
        return chi, chi * (state["eq_plastic_strain"] - kappa_bar)

    def _check_modulus(self, dim: int) -> None:
        """The checks of the numpy return before it runs: a unique return map."""
        if dim == 1:
            if self.hardening < 0.0 and self.E + self.hardening <= 0.0:
                raise GimpxError(
                    f"in 1D (uniaxial stress) the softening modulus hardening = "
                    f"{self.hardening} must exceed -E = {-self.E:g} for a unique return map."
                )
        elif 3.0 * self.shear_modulus + self.hardening <= 0.0:
            self.check()

    def update_elastic_numpy(
        self, elastic_strain: npt.NDArray[np.float64], state: dict[str, npt.NDArray], dim: int,
        regularisation: Nonlocal | None = None,
    ) -> MaterialResponse:
        """:meth:`update_elastic` in numpy: the reference of the compiled kernel.

        Args:
            elastic_strain: the trial elastic strain (N, 3, 3) (logarithmic at finite strain).
            state: the state committed at the end of the last step (never written into).
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.
            regularisation: the regularisation input (module docstring), or None.

        Returns:
            The same :class:`gimpx.MaterialResponse` as :meth:`update_elastic`.
        """
        if dim not in (1, 2, 3):
            raise GimpxError(f"VonMises supports dim 1, 2 or 3 (got dim = {dim}).")
        n = elastic_strain.shape[0]
        self._check_state(state, n)
        new_state = {key: np.array(value, copy=True) for key, value in state.items()}
        chi, shift = self._nonlocal_input(state, n, regularisation)
        if dim == 1:
            response = self._uniaxial(elastic_strain, state, new_state, chi, shift)
        else:
            response = self._radial_return(elastic_strain, state, new_state, dim, chi, shift)
        if regularisation is None:
            response.coupling = None
        return response

    def _yield_tolerance(self, state) -> npt.NDArray[np.float64]:
        """A point on the yield surface to round-off (the committed state of a plastic point)
        takes the plastic branch with zero flow, i.e. the elasto-plastic tangent: the first
        Newton iteration from a converged plastic state then does not depend on the last
        digits of the committed stress."""
        return YIELD_TOLERANCE * np.maximum(state["sigma_y0"], self.sigma_y)

    def _check_state(self, state: dict[str, npt.NDArray], n: int) -> None:
        missing = [key for key in _STATE_KEYS if key not in state]
        if missing:
            raise GimpxError(
                f"the von Mises state lacks {missing}; start it with VonMises.initial_state(n)."
            )
        shapes = {"plastic_strain": (n, 3, 3), "eq_plastic_strain": (n,), "sigma_y0": (n,)}
        for key, shape in shapes.items():
            if np.shape(state[key]) != shape:
                raise GimpxError(
                    f"state['{key}'] has shape {np.shape(state[key])}, expected {shape} "
                    f"for {n} points."
                )
        sy0 = state["sigma_y0"]
        if not np.all(np.isfinite(sy0)) or np.any(sy0 < 0.0):
            raise GimpxError(
                "state['sigma_y0'] (the per-point initial yield stress) must be finite and >= 0."
            )

    def _plastic_increment(
        self,
        q_trial: npt.NDArray[np.float64],
        a_n: npt.NDArray[np.float64],
        sy0: npt.NDArray[np.float64],
        stiffness: float,
        chi: float = 0.0,
        shift: npt.NDArray[np.float64] | float = 0.0,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Delta eps_bar_p from q_trial - k Da = r(a_n + Da), and the slopes of r there.

        k = 3 mu (3D) or E (uniaxial stress). Without regularisation r = sigma_y, piecewise
        linear (slopes H and 0 at the residual floor). With it (``chi`` > 0, ``shift`` = chi
        (a_n - kappa_bar)) r is the regularised yield stress :meth:`regularised_yield_stress`,
        max(sigma_y(a) + chi (a - kappa_bar), residual_yield): nondecreasing in a, since
        k + chi + min(H, 0) > 0, so the root is unique. It is the floor's, Da = (q_trial -
        residual_yield) / k, when r is floored there; otherwise the linear branch's if it lies
        on that branch (sigma_y0 + H a >= residual_yield), else the one of sigma_y's floor.

        Returns:
            (Da, H_eff, chi_eff) (N,) each: the slopes dsigma_y/da and the coupling's d r /
            d a at the root (H or 0; chi or 0 where r is floored).
        """
        h, r = self.hardening, self.residual_yield
        da_lin = (q_trial - (sy0 + h * a_n) - shift) / (stiffness + h + chi)
        on_linear = sy0 + h * (a_n + da_lin) >= r
        da = np.where(on_linear, da_lin, (q_trial - r - shift) / (stiffness + chi))
        h_eff = np.where(on_linear, h, 0.0)
        chi_eff = np.full(np.shape(q_trial), chi)
        if chi > 0.0:
            da_floor = (q_trial - r) / stiffness
            regularised = self.yield_stress(a_n + da_floor, sy0) + shift + chi * da_floor
            floored = regularised < r
            da = np.where(floored, da_floor, da)
            h_eff = np.where(floored, 0.0, h_eff)
            chi_eff = np.where(floored, 0.0, chi_eff)
        # points on the yield surface to round-off flow by zero: elasto-plastic tangent
        return np.maximum(da, 0.0), h_eff, chi_eff

    def regularised_yield_stress(
        self, eq_plastic_strain: npt.NDArray[np.float64], sigma_y0: npt.NDArray[np.float64],
        kappa_bar: npt.NDArray[np.float64], modulus: float,
    ) -> npt.NDArray[np.float64]:
        """r = max(sigma_y(a) + H_chi (a - kappa_bar), residual_yield) (N,), the yield stress
        of the regularised return.

        The floor: where the micro-force H_chi (kappa_bar - a) exceeds sigma_y(a) -
        residual_yield (the flanks of a band softened to its residual strength), no point is
        weakened below the fully softened material; it flows at the residual strength and its
        yield stress does not depend on kappa_bar there.

        Args:
            eq_plastic_strain: a (N,).
            sigma_y0: the initial yield stress of each point (N,).
            kappa_bar: the nonlocal variable at the points (N,).
            modulus: the coupling modulus H_chi.

        Returns:
            (N,) regularised yield stresses.
        """
        return np.maximum(self.yield_stress(eq_plastic_strain, sigma_y0)
                          + modulus * (eq_plastic_strain - kappa_bar), self.residual_yield)

    def regularised_yield_function(
        self, stress: npt.NDArray[np.float64], state: dict[str, npt.NDArray],
        kappa_bar: npt.NDArray[np.float64], modulus: float, dim: int,
    ) -> npt.NDArray[np.float64]:
        """f = sigma_eq - r (N,), r the :meth:`regularised_yield_stress` of the state's
        eps_bar_p: the yield function of the regularised return (gradient plasticity's
        Kuhn-Tucker report).

        Args:
            stress: stresses (N, 3, 3) (Kirchhoff at finite strain).
            state: the state after the return (``eq_plastic_strain``, ``sigma_y0``).
            kappa_bar: the nonlocal variable at the points (N,).
            modulus: the coupling modulus H_chi.
            dim: 1 (uniaxial stress), 2 (plane strain) or 3.

        Returns:
            (N,) values of f, stress units.
        """
        radius = self.regularised_yield_stress(state["eq_plastic_strain"], state["sigma_y0"],
                                               kappa_bar, modulus)
        return self.equivalent_stress(stress, dim) - radius

    def floored_by_regularisation(
        self, state: dict[str, npt.NDArray], kappa_bar: npt.NDArray[np.float64], modulus: float,
    ) -> npt.NDArray[np.bool_]:
        """Where the floor of :meth:`regularised_yield_stress` holds (N,) bool: sigma_y(a) +
        H_chi (a - kappa_bar) < residual_yield.

        Args:
            state: the state after the return (``eq_plastic_strain``, ``sigma_y0``).
            kappa_bar: the nonlocal variable at the points (N,).
            modulus: the coupling modulus H_chi.

        Returns:
            (N,) booleans.
        """
        a = state["eq_plastic_strain"]
        return (self.yield_stress(a, state["sigma_y0"]) + modulus * (a - kappa_bar)
                < self.residual_yield)

    def at_residual_strength(self, state: dict[str, npt.NDArray]) -> npt.NDArray[np.bool_]:
        """Where sigma_y(a) has reached its floor, sigma_y0 + H a <= residual_yield (N,)
        bool (softening only): the local hardening slope is 0 there.

        Args:
            state: the points' state (``eq_plastic_strain``, ``sigma_y0``).

        Returns:
            (N,) booleans.
        """
        if self.hardening >= 0.0:
            return np.zeros(state["eq_plastic_strain"].shape, dtype=bool)
        return (state["sigma_y0"] + self.hardening * state["eq_plastic_strain"]
                <= self.residual_yield)

    @property
    def strength_scale(self) -> float:
        """The stress that scales the yield function in reports: sigma_y."""
        return float(self.sigma_y)

    def _uniaxial(self, eps_e, state, new_state, chi: float = 0.0,
                  shift=0.0) -> MaterialResponse:
        """1D uniaxial stress: sigma = E eps_e_xx, f = |sigma| - sigma_y, Dg = f / (E + H)
        (with the micromorphic term ``chi``, ``shift``: :meth:`_plastic_increment`)."""
        E = self.E
        if self.hardening < 0.0 and E + self.hardening <= 0.0:
            raise GimpxError(
                f"in 1D (uniaxial stress) the softening modulus hardening = {self.hardening} "
                f"must exceed -E = {-E:g} for a unique return map."
            )
        n = eps_e.shape[0]
        sigma_trial = E * eps_e[:, 0, 0]
        a_n = state["eq_plastic_strain"]
        shift = np.broadcast_to(shift, (n,))
        f_trial = np.abs(sigma_trial) - np.maximum(
            self.yield_stress(a_n, state["sigma_y0"]) + shift, self.residual_yield)
        stress = np.zeros((n, 3, 3))
        stress[:, 0, 0] = sigma_trial
        tangent = np.full((n, 1, 1, 1, 1), E)
        eps_e_new = np.array(eps_e, copy=True)
        coupling = _elastic_coupling(a_n, 1)
        idx = np.nonzero(f_trial > -self._yield_tolerance(state))[0]
        if idx.size:
            sign = np.sign(sigma_trial[idx])
            da, h_eff, chi_eff = self._plastic_increment(
                np.abs(sigma_trial[idx]), a_n[idx], state["sigma_y0"][idx], E, chi, shift[idx]
            )
            d_eps_p = np.zeros((idx.size, 3, 3))
            d_eps_p[:, 0, 0] = da * sign
            d_eps_p[:, 1, 1] = d_eps_p[:, 2, 2] = -0.5 * da * sign  # isochoric, for output
            stress[idx, 0, 0] = sigma_trial[idx] - E * da * sign
            slope = h_eff + chi_eff
            tangent[idx, 0, 0, 0, 0] = E * slope / (E + slope)
            eps_e_new[idx] -= d_eps_p
            new_state["plastic_strain"][idx] += d_eps_p
            new_state["eq_plastic_strain"][idx] += da
            coupling.kappa[idx] += da
            coupling.dkappa_dstrain[idx, 0, 0] = E * sign / (E + slope)
            coupling.dkappa_dkbar[idx] = chi_eff / (E + slope)
            coupling.dstress_dkbar[idx, 0, 0] = -E * sign * chi_eff / (E + slope)
        return MaterialResponse(stress, tangent, state=new_state, elastic_strain=eps_e_new,
                                coupling=coupling)

    def _radial_return(self, eps_e, state, new_state, dim: int, chi: float = 0.0,
                       shift=0.0) -> MaterialResponse:
        """Simo & Hughes box 3.1 (return) and 3.2 (consistent tangent), restricted to dim axes.

        c = K 1x1 + 2 mu theta I_dev - 2 mu theta_bar n x n with theta = 1 - 2 mu Dg / |s_tr|,
        theta_bar = 1 / (1 + H / (3 mu)) - (1 - theta); Dg = sqrt(3/2) Da (|D eps_p| = Dg).
        With the micromorphic term (``chi``, ``shift``: :meth:`_plastic_increment`) H becomes
        H + chi, and with k = 3 mu + H + chi: d Da / d kappa_bar = chi / k,
        d Da / d eps = sqrt(6) mu n / k, d sigma / d kappa_bar = -sqrt(6) mu n chi / k.
        """
        K, mu = self.bulk_modulus, self.shear_modulus
        if 3.0 * mu + self.hardening <= 0.0:
            self.check()
        n = eps_e.shape[0]
        volumetric = np.trace(eps_e, axis1=1, axis2=2)
        s_trial = 2.0 * mu * _deviator(eps_e)
        norm_trial = np.sqrt(np.einsum("pij,pij->p", s_trial, s_trial))
        q_trial = _SQRT_3_2 * norm_trial
        a_n = state["eq_plastic_strain"]
        shift = np.broadcast_to(shift, (n,))
        f_trial = q_trial - np.maximum(self.yield_stress(a_n, state["sigma_y0"]) + shift,
                                       self.residual_yield)
        coupling = _elastic_coupling(a_n, dim)

        stress = s_trial.copy()
        stress[:, [0, 1, 2], [0, 1, 2]] += K * volumetric[:, None]
        one_one, i_sym = _fourth_order_bases(dim)
        i_dev = i_sym - one_one / 3.0
        c_elastic = K * one_one + 2.0 * mu * i_dev
        tangent = np.repeat(c_elastic[None], n, axis=0)
        eps_e_new = np.array(eps_e, copy=True)

        # f_trial > 0 implies q_trial > sigma_y >= 0, so |s_trial| > 0 on the plastic subset.
        idx = np.nonzero((f_trial > -self._yield_tolerance(state)) & (norm_trial > 0.0))[0]
        if idx.size:
            q = q_trial[idx]
            normal = s_trial[idx] / norm_trial[idx, None, None]
            da, h_eff, chi_eff = self._plastic_increment(
                q, a_n[idx], state["sigma_y0"][idx], 3.0 * mu, chi, shift[idx])
            d_gamma = _SQRT_3_2 * da
            d_eps_p = d_gamma[:, None, None] * normal
            stress[idx] -= 2.0 * mu * d_eps_p
            eps_e_new[idx] -= d_eps_p
            new_state["plastic_strain"][idx] += d_eps_p
            new_state["eq_plastic_strain"][idx] += da
            # 2 mu Dg / |s_tr| = 3 mu Da / q_tr
            one_minus_theta = 3.0 * mu * da / q
            k = 3.0 * mu + h_eff + chi_eff
            theta_bar = 3.0 * mu / k - one_minus_theta
            nd = normal[:, :dim, :dim]
            tangent[idx] -= 2.0 * mu * (
                one_minus_theta[:, None, None, None, None] * i_dev[None]
                + theta_bar[:, None, None, None, None] * np.einsum("pij,pkl->pijkl", nd, nd)
            )
            coupling.kappa[idx] += da
            coupling.dkappa_dstrain[idx] = (np.sqrt(6.0) * mu / k)[:, None, None] * nd
            coupling.dkappa_dkbar[idx] = chi_eff / k
            coupling.dstress_dkbar[idx] = (-np.sqrt(6.0) * mu * chi_eff / k)[:, None, None] * nd
        return MaterialResponse(stress, tangent, state=new_state, elastic_strain=eps_e_new,
                                coupling=coupling)
