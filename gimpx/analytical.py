"""Closed-form and semi-analytical references for finite-strain validation.

Two problems, both exact within their model at any deformation:

* **Hencky column under self-weight** (plane strain, nu = 0, rollers on the sides and base).
  The motion is uniaxial, x = X + u(Y) e_y, F = diag(1, lam(Y), 1), J = lam. With nu = 0 the
  Lame constant lambda vanishes and mu = E/2, so the Hencky (logarithmic) law
  tau = lambda tr(eps) I + 2 mu eps, eps = ln V, gives the Kirchhoff stress tau_yy = E ln lam
  and the Cauchy stress sigma_yy = tau_yy / J = E ln(lam) / lam. Equilibrium fixes the stress
  without any kinematic assumption: the mass above a point is conserved, so the weight per
  unit (unchanged) cross-section is

      sigma_yy(Y) = -rho0 g (l0 - Y)                                                  (C1)

  at every strain. With q = rho0 g (l0 - Y) / E, (C1) reads ln(lam) / lam = -q; writing
  lam = exp(-w) gives w exp(w) = q, i.e. w = W(q) (Lambert W, principal branch) and

      lam(Y) = exp(-W(q)) = W(q) / q      (lam -> 1 as q -> 0).                      (C2)

  The displacement is u(Y) = int_0^Y (lam - 1) dY' (u(0) = 0 on the base). With
  dY = -(E / (rho0 g)) dq and the substitution q = w e^w, dq = (1 + w) e^w dw,
  int W(q)/q dq = int (1 + w) dw = W + W^2/2, hence

      u(Y) = (E / (rho0 g)) [ g(q_m) - g(q_Y) ],   g(q) = W + W^2/2 - q,             (C3)

  with q_m = rho0 g l0 / E at the base (Y = 0) and q_Y at Y; the top settles by
  s = -u(l0) = -(E / (rho0 g)) g(q_m). Because W e^W = q, g = -W (expm1(W) - W/2), which is
  evaluated without cancellation for small q. For q -> 0, g ~ -q^2/2 and (C3) becomes the
  small-strain u = -(rho0 g / E)(l0 Y - Y^2/2).

* **Elastica of a cantilever** (Euler-Bernoulli, inextensible and shear-rigid, large rotation)
  clamped horizontally at s = 0 and loaded at s = L by a vertical dead load P (downwards).
  With theta(s) the rotation of the centreline (positive downwards), the moment balance
  EI theta' = P (x(L) - x(s)) differentiates to

      theta'' = -(P / EI) cos(theta),   theta(0) = 0,   theta'(L) = 0,                 (E1)

  (Bisshopp & Drucker 1945, Q. Appl. Math. 3; Timoshenko & Gere, Theory of Elastic
  Stability, sec. 2.7). Multiplying (E1) by theta' and integrating from s to L,
  theta'^2 = 2 alpha (sin theta_L - sin theta), alpha = P / EI, theta_L the tip rotation.
  Hence, with ds = d theta / theta',

      L = int_0^{theta_L} d theta / sqrt(2 alpha (sin theta_L - sin theta)),               (E2)
      x(L) = int cos theta ds = sqrt(2 sin(theta_L) / alpha),                          (E3)
      y(L) = int sin theta ds = int_0^{theta_L} sin theta d theta /
             sqrt(2 alpha (sin theta_L - sin theta)),                                   (E4)

  and the tip deflections are delta_v = y(L) (downwards) and delta_h = L - x(L) (shortening).
  In units of L everything depends on k = P L^2 / EI only. (E2) is solved for theta_L by
  Newton's method; the integrals are taken by Gauss-Legendre quadrature after the substitution
  theta = theta_L (1 - t^2), which removes the inverse square-root singularity at the tip
  (sin theta_L - sin theta = 2 cos(theta_L - d/2) sin(d/2), d = theta_L t^2, evaluated
  without cancellation). :func:`elastica_shooting` solves (E1) independently by shooting with
  a fixed-step RK4 integration, as a cross-check (k <= 20). For large loads the beam hangs
  vertically below a boundary layer at the clamp and delta_v / L -> 1 - (2 - sqrt 2)/sqrt k
  (from (E4) with sin theta_L -> 1), which :func:`elastica_tip` reproduces at k = 50-100.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError

Array = npt.NDArray[np.float64]

_BRANCH = -1.0 / np.e


# -- Lambert W --------------------------------------------------------------------------------
def lambert_w(q: npt.ArrayLike, tol: float = 1e-15, max_iterations: int = 60) -> Array:
    """Principal branch W0(q) of the Lambert W function, w exp(w) = q, for real q >= -1/e.

    Halley's iteration w <- w - f / (f' - f f'' / (2 f')), f = w e^w - q, from an initial
    guess that is already close: the branch-point series w = -1 + p - p^2/3 + 11 p^3/72,
    p = sqrt(2 (e q + 1)), near q = -1/e; w = log1p(q) for moderate q (|error| < 0.6 for
    q <= 3); w = L1 - L2 + L2/L1, L1 = ln q, L2 = ln L1 for large q. Converges cubically;
    vectorised with a per-entry stopping test |dw| <= tol (1 + |w|).
    """
    q = np.asarray(q, dtype=float)
    scalar = q.ndim == 0
    q = np.atleast_1d(q)
    if not np.all(np.isfinite(q)):
        raise GimpxError("lambert_w needs finite arguments.")
    if np.any(q < _BRANCH * (1.0 + 1e-15)):
        raise GimpxError(
            f"lambert_w: the principal branch is real only for q >= -1/e = {_BRANCH:.6f} "
            f"(got min q = {q.min():.6g})."
        )
    q = np.maximum(q, _BRANCH)
    w = np.log1p(np.maximum(q, -0.99))
    near = q < -0.25
    p = np.sqrt(np.maximum(2.0 * (np.e * q[near] + 1.0), 0.0))
    w[near] = -1.0 + p - p * p / 3.0 + 11.0 / 72.0 * p**3
    large = q > 3.0
    l1 = np.log(q[large])
    l2 = np.log(l1)
    w[large] = l1 - l2 + l2 / l1
    active = np.ones(q.shape, dtype=bool)
    for _ in range(max_iterations):
        wa, qa = w[active], q[active]
        ew = np.exp(wa)
        f = wa * ew - qa
        wp1 = wa + 1.0
        # at the branch point (w = -1) f' = 0 and f = 0: the guess is exact there
        denom = ew * wp1 - (wa + 2.0) * f / np.where(wp1 == 0.0, 1.0, 2.0 * wp1)
        step = np.where(denom == 0.0, 0.0, f / np.where(denom == 0.0, 1.0, denom))
        w[active] = wa - step
        done = np.abs(step) <= tol * (1.0 + np.abs(w[active]))
        idx = np.flatnonzero(active)
        active[idx[done]] = False
        if not active.any():
            break
    return w[0] if scalar else w


# -- Hencky column under self-weight ----------------------------------------------------------
def _check_column(l0: float, E: float, rho: float, g: float) -> None:
    if not (l0 > 0 and E > 0 and rho >= 0 and np.isfinite(g)):
        raise GimpxError(
            f"Hencky column needs l0 > 0, E > 0, rho >= 0 and a finite g (got l0 = {l0}, "
            f"E = {E}, rho = {rho}, g = {g})."
        )


def _column_q(Y: npt.ArrayLike, l0: float, E: float, rho: float, g: float) -> Array:
    _check_column(l0, E, rho, g)
    Y = np.asarray(Y, dtype=float)
    if np.any(Y < -1e-12 * l0) or np.any(Y > l0 * (1 + 1e-12)):
        raise GimpxError(f"column heights Y must lie in [0, l0] = [0, {l0}].")
    return rho * g * (l0 - np.clip(Y, 0.0, l0)) / E


def _g(q: Array) -> Array:
    """g(q) = W + W^2/2 - q = -W (expm1(W) - W/2), without cancellation (eq. C3)."""
    w = lambert_w(q)
    return -w * (np.expm1(w) - 0.5 * w)


def hencky_column_stretch(Y: npt.ArrayLike, l0: float, E: float, rho: float, g: float) -> Array:
    """Stretch lam = dy/dY = W(q)/q, q = rho g (l0 - Y)/E, of the Hencky column (eq. C2)."""
    # lam = exp(-W(q)), the same as W(q)/q without its removable singularity at q = 0
    return np.exp(-lambert_w(_column_q(Y, l0, E, rho, g)))


def hencky_column_displacement(
    Y: npt.ArrayLike, l0: float, E: float, rho: float, g: float
) -> Array:
    """Vertical displacement u(Y) = int_0^Y (lam - 1) dY' (negative: downwards), eq. (C3)."""
    q = _column_q(Y, l0, E, rho, g)
    if rho * g == 0.0:
        return np.zeros_like(q)
    q_m = rho * g * l0 / E
    return (E / (rho * g)) * (_g(np.asarray(q_m)) - _g(q))


def hencky_column_settlement(l0: float, E: float, rho: float, g: float) -> float:
    """Settlement of the top s = -u(l0) = -(E / (rho g)) g(q_m), q_m = rho g l0 / E (C3)."""
    return float(-hencky_column_displacement(l0, l0, E, rho, g))


def hencky_column_kirchhoff(Y: npt.ArrayLike, l0: float, E: float, rho: float, g: float) -> Array:
    """Kirchhoff stress tau_yy = E ln(lam) = J sigma_yy = -rho g (l0 - Y) lam."""
    lam = hencky_column_stretch(Y, l0, E, rho, g)
    return E * np.log(lam)


def hencky_column_displacement_error(points, l0: float, E: float, rho: float, g: float) -> float:
    """Volume-weighted mean |u_y - u(Y)| over the points, normalised by the exact settlement.

    ``points``: :class:`gimpx.MaterialPoints` with x, x0 (Y = x0[:, dim-1]) and the reference
    volumes volume0 (the measure dY of the integral in the reference configuration):
    e_u = sum_p V0_p |u_p - u(Y_p)| / (sum_p V0_p s), s = :func:`hencky_column_settlement`.
    """
    d = points.dim - 1
    exact = hencky_column_displacement(points.x0[:, d], l0, E, rho, g)
    err = np.abs(points.x[:, d] - points.x0[:, d] - exact)
    s = hencky_column_settlement(l0, E, rho, g)
    if not s > 0.0:
        raise GimpxError("the column does not settle (rho g <= 0): no settlement to normalise by.")
    return float(np.sum(err * points.volume0) / (np.sum(points.volume0) * s))


# -- elastica of a cantilever under a dead tip load -------------------------------------------
_GL_T, _GL_W = np.polynomial.legendre.leggauss(200)
_GL_T = 0.5 * (_GL_T + 1.0)  # nodes on [0, 1]
_GL_W = 0.5 * _GL_W


def _elastica_integrals(theta_l: Array) -> tuple[Array, Array, Array]:
    """I_L, I_y and dI_L/dtheta_L with I_L = int_0^thL dth / sqrt(sin thL - sin th),
    I_y = int_0^thL sin th dth / sqrt(sin thL - sin th), by Gauss-Legendre in t,
    th = thL (1 - t^2)."""
    thl = theta_l[:, None]
    t = _GL_T[None, :]
    d = thl * t * t
    gap = 2.0 * np.cos(thl - 0.5 * d) * np.sin(0.5 * d)  # sin thL - sin th
    # dth = 2 thL t dt; gap ~ thL cos(thL) t^2, so 2 thL t / sqrt(gap) is smooth in t
    kernel = 2.0 * thl * t / np.sqrt(gap)
    i_len = kernel @ _GL_W
    i_y = (kernel * np.sin(thl - d)) @ _GL_W
    # derivative of I_L with respect to thL (t fixed): differentiate the kernel
    # d gap/d thL = cos(thL) - (1 - t^2) cos(th)
    dgap = np.cos(thl) - (1.0 - t * t) * np.cos(thl - d)
    dkernel = kernel / thl - 0.5 * kernel * dgap / gap
    return i_len, i_y, dkernel @ _GL_W


def elastica_tip(k: npt.ArrayLike, tol: float = 1e-13) -> tuple[Array, Array, Array]:
    """Tip deflections of the elastica cantilever under a vertical dead end load.

    ``k`` = P L^2 / EI (>= 0, any shape). Returns (delta_v / L, delta_h / L, theta_L): the
    downward tip deflection, the horizontal shortening L - x(L) and the tip rotation (rad),
    from eqs (E2)-(E4) of the module docstring. (E2) in units of L,
    sqrt(1 / (2k)) I_L(theta_L) = 1, is solved by Newton's method (theta_L in (0, pi/2)).
    Accurate to ~1e-13 for k <= 20 (agreement with :func:`elastica_shooting`) and to ~1e-6
    at k = 50-100, where delta_v/L approaches the large-load asymptote 1 - (2 - sqrt 2)/sqrt k.
    """
    k = np.asarray(k, dtype=float)
    shape = k.shape
    k = np.atleast_1d(k).ravel()
    if np.any(~np.isfinite(k)) or np.any(k < 0):
        raise GimpxError("elastica_tip needs finite load parameters k = P L^2 / EI >= 0.")
    if np.any(k > 100.0):
        raise GimpxError(
            "elastica_tip is accurate for k = P L^2 / EI <= 100 only (the tip rotation "
            "approaches 90 degrees and the quadrature loses accuracy beyond)."
        )
    dv, dh, thl_out = np.zeros_like(k), np.zeros_like(k), np.zeros_like(k)
    pos = k > 0
    kk = k[pos]
    # initial guess: the small-load rotation k/2, capped below pi/2
    thl = np.minimum(0.5 * kk, 0.5 * np.pi - 1e-3)
    target = np.sqrt(2.0 * kk)
    for _ in range(100):
        i_len, _, di = _elastica_integrals(thl)
        step = (i_len - target) / di
        new = thl - step
        # stay in (0, pi/2): halve towards the bound if Newton overshoots
        new = np.where(new <= 0.0, 0.5 * thl, new)
        new = np.where(new >= 0.5 * np.pi, 0.5 * (thl + 0.5 * np.pi), new)
        change = np.abs(new - thl)
        thl = new
        if np.all(change <= tol * np.maximum(thl, 1e-300)):
            break
    else:  # pragma: no cover - Newton on a smooth monotone function
        raise GimpxError("elastica_tip: Newton on the tip rotation did not converge.")
    _, i_y, _ = _elastica_integrals(thl)
    dv[pos] = i_y / np.sqrt(2.0 * kk)
    dh[pos] = 1.0 - np.sqrt(2.0 * np.sin(thl) / kk)
    thl_out[pos] = thl
    return dv.reshape(shape), dh.reshape(shape), thl_out.reshape(shape)


def _rk4_elastica(k: Array, curvature0: Array, n_steps: int) -> tuple[Array, ...]:
    """Integrate (E1) in units of L from s = 0 with theta = 0, theta' = curvature0: the state
    (theta, theta', x, y) at s = 1 for every k (vectorised, fixed-step RK4)."""
    h = 1.0 / n_steps

    def rhs(s):
        th, om = s[0], s[1]
        return np.stack([om, -k * np.cos(th), np.cos(th), np.sin(th)])

    state = np.stack([np.zeros_like(k), curvature0, np.zeros_like(k), np.zeros_like(k)])
    for _ in range(n_steps):
        k1 = rhs(state)
        k2 = rhs(state + 0.5 * h * k1)
        k3 = rhs(state + 0.5 * h * k2)
        k4 = rhs(state + h * k3)
        state = state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return tuple(state)


def elastica_shooting(k: npt.ArrayLike, n_steps: int = 4000) -> tuple[Array, Array, Array]:
    """(delta_v/L, delta_h/L, theta_L) by shooting on (E1): find theta'(0) such that
    theta'(L) = 0 (bisection on [0, sqrt(2k)], then secant steps), each trial integrated by RK4
    with ``n_steps`` steps (error O(n^-4)).
    An independent check of :func:`elastica_tip` for k <= 20 (agreement ~1e-14); slower,
    vectorised over k."""
    k = np.atleast_1d(np.asarray(k, dtype=float)).ravel()
    if np.any(~np.isfinite(k)) or np.any(k < 0) or np.any(k > 20.0):
        raise GimpxError(
            "elastica_shooting needs 0 <= k = P L^2 / EI <= 20 (beyond, the clamp curvature "
            "approaches the separatrix value sqrt(2k) and shooting is ill-conditioned; use "
            "elastica_tip)."
        )
    # theta'(1) = theta'(0) - k x(1) < 0 at theta'(0) = 0; at theta'(0) = sqrt(2k) the first
    # integral theta'^2 = theta'(0)^2 - 2k sin(theta) keeps theta' > 0 (theta -> pi/2 only
    # as s -> infinity), so theta'(1) > 0: the root sqrt(2k sin theta_L) lies in between,
    # and bisection on a coarse integration brackets it ...
    lo, hi = np.zeros_like(k), np.sqrt(2.0 * k) * (1.0 + 1e-12) + 1e-300
    coarse = max(n_steps // 16, 50)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        _, om, _, _ = _rk4_elastica(k, mid, coarse)
        lo, hi = np.where(om < 0.0, mid, lo), np.where(om < 0.0, hi, mid)
    # ... then the secant method on the fine integration polishes it
    a, b = lo, hi
    fa = _rk4_elastica(k, a, n_steps)[1]
    fb = _rk4_elastica(k, b, n_steps)[1]
    for _ in range(20):
        same = fb == fa
        c = np.where(same, b, b - fb * (b - a) / np.where(same, 1.0, fb - fa))
        a, fa = b, fb
        b = c
        fb = _rk4_elastica(k, b, n_steps)[1]
        if np.all(np.abs(b - a) <= 1e-12 * np.maximum(np.abs(b), 1e-300)):
            break
    th, _, x, y = _rk4_elastica(k, b, n_steps)
    return y, 1.0 - x, th


def elastica_shape(k: float, n: int = 201) -> tuple[Array, Array]:
    """Deformed centreline (x(s)/L, -y(s)/L) at n equally spaced s in [0, L] for k = PL^2/EI
    (y downwards in (E1), returned with the usual upward-positive sign), integrated by RK4
    from the clamp with the exact clamp curvature theta'(0) = sqrt(2 k sin theta_L)."""
    k = float(k)
    _, _, thl = elastica_tip(k)
    om0 = np.sqrt(2.0 * k * np.sin(float(thl)))
    sub = 20
    h = 1.0 / ((n - 1) * sub)
    state = np.array([0.0, om0, 0.0, 0.0])
    xs, ys = [0.0], [0.0]

    def rhs(s):
        return np.array([s[1], -k * np.cos(s[0]), np.cos(s[0]), np.sin(s[0])])

    for _ in range(n - 1):
        for _ in range(sub):
            k1 = rhs(state)
            k2 = rhs(state + 0.5 * h * k1)
            k3 = rhs(state + 0.5 * h * k2)
            k4 = rhs(state + h * k3)
            state = state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(state[2])
        ys.append(-state[3])
    return np.array(xs), np.array(ys)


__all__ = [
    "elastica_shape",
    "elastica_shooting",
    "elastica_tip",
    "hencky_column_displacement",
    "hencky_column_displacement_error",
    "hencky_column_kirchhoff",
    "hencky_column_settlement",
    "hencky_column_stretch",
    "lambert_w",
]


# -- plane-strain compression of a hardening von Mises block at finite strain --------------------
def hencky_plane_strain_compression(E: float, nu: float, sigma_y: float, hardening: float,
                                    stretch: npt.ArrayLike, substeps: int = 20000) -> Array:
    """Kirchhoff stress tau_yy of a homogeneous von Mises block with linear isotropic hardening
    compressed in plane strain between smooth platens (tau_xx = 0, F = diag(l_x, l_y, 1)),
    Hencky elasticity and multiplicative plasticity, at the vertical stretches ``stretch``.

    The motion keeps its principal axes, so the logarithmic strains add and the Hencky model
    is the small-strain model in the logarithmic strain e = ln(l): with e_yy = ln(l_y),
    e_zz = 0 and e_xx such that tau_xx = 0, the Kirchhoff stress follows the small-strain
    plane-strain response (tau = lambda tr(e^e) I + 2 mu e^e, f = sqrt(3/2) norm(dev tau) -
    (sigma_y + H kappa)). That response is integrated here by the radial return in
    ``substeps`` equal steps of e_yy from 0 to the smallest ln(stretch) (backward Euler
    converges to the continuum response as 1/substeps: 2e3 and 2e4 steps differ by 1.5e-3 at
    l_y = 0.92 and by 2e-6 at l_y = 0.5). The platen force per unit width of the
    undeformed block is then sigma_yy l_x = tau_yy / l_y (sigma = tau / J, J = l_x l_y,
    current width l_x W), independent of l_x.

    Args:
        E, nu: Young's modulus and Poisson's ratio.
        sigma_y: the initial yield stress.
        hardening: the linear hardening modulus H (>= 0).
        stretch: vertical stretches l_y in (0, 1] (n,).
        substeps: the steps of the integration.

    Returns:
        tau_yy (n,) (negative in compression).

    Raises:
        GimpxError: a stretch outside (0, 1].
    """
    from gimpx.errors import GimpxError

    lam = np.atleast_1d(np.asarray(stretch, dtype=float))
    if np.any(lam <= 0.0) or np.any(lam > 1.0):
        raise GimpxError("the stretches of a compression must lie in (0, 1].")
    G, K = E / (2.0 * (1.0 + nu)), E / (3.0 * (1.0 - 2.0 * nu))

    def update(e: Array, ep: Array, kappa: float) -> tuple[Array, Array, float]:
        ee = e - ep
        tr = ee.sum()
        tau = K * tr + 2.0 * G * (ee - tr / 3.0)
        s = tau - tau.mean()
        q = np.sqrt(1.5) * np.linalg.norm(s)
        f = q - (sigma_y + hardening * kappa)
        if f <= 0.0:
            return tau, ep, kappa
        dg = f / (3.0 * G + hardening)
        ep = ep + dg * 1.5 * s / q
        ee = e - ep
        tr = ee.sum()
        return K * tr + 2.0 * G * (ee - tr / 3.0), ep, kappa + dg

    grid = np.linspace(0.0, float(np.log(lam.min())), substeps + 1)
    tau_yy = np.zeros(grid.size)
    ep, kappa, exx = np.zeros(3), 0.0, 0.0
    for k in range(1, grid.size):
        for _ in range(40):  # tau_xx(e_xx) = 0 by Newton with a difference quotient
            t0 = update(np.array([exx, grid[k], 0.0]), ep, kappa)[0][0]
            t1 = update(np.array([exx + 1e-9, grid[k], 0.0]), ep, kappa)[0][0]
            step = -t0 * 1e-9 / (t1 - t0)
            exx += step
            if abs(step) < 1e-14:
                break
        tau, ep, kappa = update(np.array([exx, grid[k], 0.0]), ep, kappa)
        tau_yy[k] = tau[1]
    return np.interp(np.log(lam), grid[::-1], tau_yy[::-1])


# -- localisation of a Drucker-Prager material (acoustic tensor) ------------------------------
def critical_hardening(shear_modulus: float, nu: float, stress: Array, friction: float,
                       dilatancy: float, band_angles_deg: npt.ArrayLike) -> Array:
    """The hardening modulus at which a band of each inclination first forms in a
    Drucker-Prager material (the loss of ellipticity of its continuum tangent).

    With f = sqrt(J2) + mu p - ..., g = sqrt(J2) + beta p (p = tr(sigma) / 3, tension
    positive), n = df / dsigma = s / (2 sqrt(J2)) + mu I / 3, m = dg / dsigma and the plastic
    modulus h of the consistency condition (f' = n : sigma' - h lambda' = 0), the continuum
    tangent is C_ep = C - (C : m) (x) (n : C) / (n : C : m + h). A band with normal N forms
    when the acoustic tensor N . C_ep . N is singular, i.e. at

        h_crit(N) = (N . n : C) . (N . C . N)^-1 . (C : m . N) - n : C : m

    (Rudnicki & Rice 1975, J. Mech. Phys. Solids 23, 371; Vardoulakis & Sulem, Bifurcation
    Analysis in Geomechanics, 1995, ch. 6): a band of that orientation is possible once h
    falls to h_crit, and the first band to form is that of the largest h_crit. The normals
    here lie in the x-y plane: the band is inclined at the given angle to the x axis,
    N = (-sin t, cos t, 0).

    Args:
        shear_modulus: the elastic shear modulus G (> 0).
        nu: Poisson's ratio.
        stress: the stress (3, 3) (only its direction in deviatoric space enters n and m).
        friction: mu (DruckerPrager's eta).
        dilatancy: beta (DruckerPrager's eta_bar).
        band_angles_deg: the bands' inclinations to the x axis (degrees) (M,).

    Returns:
        h_crit of each inclination (M,).
    """
    stress = np.asarray(stress, dtype=float)
    eye = np.eye(3)
    s = stress - np.trace(stress) / 3.0 * eye
    tau = np.sqrt(0.5 * np.sum(s * s))
    if not tau > 0.0:
        raise GimpxError("critical_hardening needs a stress with a deviatoric part.")
    G = float(shear_modulus)
    lam = 2.0 * G * nu / (1.0 - 2.0 * nu)
    C = (lam * np.einsum("ij,kl->ijkl", eye, eye)
         + G * (np.einsum("ik,jl->ijkl", eye, eye) + np.einsum("il,jk->ijkl", eye, eye)))
    n = s / (2.0 * tau) + friction / 3.0 * eye
    m = s / (2.0 * tau) + dilatancy / 3.0 * eye
    cm = np.einsum("ijkl,kl->ij", C, m)
    nc = np.einsum("ij,ijkl->kl", n, C)
    ncm = float(np.sum(n * cm))
    angles = np.radians(np.atleast_1d(np.asarray(band_angles_deg, dtype=float)))
    out = np.empty(angles.size)
    for k, t in enumerate(angles):
        normal = np.array([-np.sin(t), np.cos(t), 0.0])
        acoustic = np.einsum("i,ijkl,l->jk", normal, C, normal)
        out[k] = (nc @ normal) @ np.linalg.solve(acoustic, cm @ normal) - ncm
    return out


def plane_strain_plastic_stress(dilatancy: float) -> Array:
    """The deviatoric stress direction of Drucker-Prager plastic flow in plane strain under
    compression along y (3, 3), scaled to sqrt(J2) = 1.

    In plane strain (x-y) the out-of-plane plastic strain rate vanishes, m_zz = 0, so
    s_zz = -2 beta sqrt(J2) / 3; with s_xx + s_yy = -s_zz and J2 = 1 the in-plane deviators
    are s_xx, s_yy = -s_zz / 2 +- sqrt(1 - beta^2 / 3) (s_yy the more compressive). The
    Lode angle, and so the band angle of :func:`critical_hardening`, does not depend on the
    confinement or the cohesion.

    Args:
        dilatancy: beta (DruckerPrager's eta_bar), with beta^2 < 3.

    Returns:
        The deviatoric stress diag(s_xx, s_yy, s_zz).
    """
    beta = float(dilatancy)
    s_zz = -2.0 * beta / 3.0
    t = np.sqrt(1.0 - beta * beta / 3.0)
    return np.diag([-0.5 * s_zz + t, -0.5 * s_zz - t, s_zz])


def drucker_prager_band(nu: float, friction: float, dilatancy: float,
                        shear_modulus: float = 1.0, resolution_deg: float = 1e-3
                        ) -> tuple[float, float]:
    """The first band of a Drucker-Prager material in plane-strain compression along y
    (plastic plane strain, :func:`plane_strain_plastic_stress`): the inclination to the x axis
    with the largest critical hardening modulus, and that modulus
    (:func:`critical_hardening`; a coarse scan, then a fine one around its maximum).

    For associated flow (beta = mu) h_crit = 0 on the Coulomb planes, 45 + phi / 2 (with
    DruckerPrager's plane-strain fit, mu = 3 tan(phi) / sqrt(9 + 12 tan^2(phi))); for
    beta < mu, h_crit > 0 (a band forms before the peak) at an angle between Roscoe's
    45 + psi / 2 and Coulomb's.

    Args:
        nu: Poisson's ratio.
        friction, dilatancy: mu and beta (DruckerPrager's eta, eta_bar).
        shear_modulus: G (h_crit scales with it).
        resolution_deg: the fine scan's step (degrees).

    Returns:
        (inclination in degrees, h_crit).
    """
    stress = plane_strain_plastic_stress(dilatancy)

    def h(angles):
        return critical_hardening(shear_modulus, nu, stress, friction, dilatancy, angles)

    coarse = np.arange(0.0, 90.0 + 0.25, 0.25)
    best = float(coarse[int(np.argmax(h(coarse)))])
    fine = np.arange(best - 0.25, best + 0.25 + resolution_deg, resolution_deg)
    values = h(fine)
    k = int(np.argmax(values))
    return float(fine[k]), float(values[k])
