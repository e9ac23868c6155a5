"""Compiled material updates over points: small-strain and Hencky finite-strain.

Each kernel is the compiled twin of a numpy reference that stays the definition and that the
tests compare it with (1e-12 relative to the largest entry):

* :func:`von_mises_small` - :meth:`gimpx.materials.VonMises.update_elastic_numpy` (the radial
  return in 3D / plane strain, and the uniaxial-stress return in 1D), stress, consistent
  tangent (N, d, d, d, d), elastic strain and the new state; regularised (gradient
  plasticity: the yield stress r = max(sigma_y(a) + H_chi (a - kappa_bar), residual_yield))
  also the :class:`gimpx.materials.base.Coupling`;
* :func:`linear_elastic_small` - :meth:`gimpx.materials.LinearElastic.update_elastic`;
* :func:`hencky_von_mises` - :func:`gimpx.kinematics.hencky.hencky_update_numpy` for a linear
  elastic or von Mises material, the von Mises one local or regularised: trial b^e, its
  spectral decomposition (cyclic Jacobi rotations, accurate for repeated eigenvalues), the
  return map in principal logarithmic strains, exp, the Cauchy stress, the exact spatial
  tangent (with the divided differences of log of
  :func:`gimpx.kinematics.hencky.log_divided_difference`, Taylor branch included), the
  current gradients G_n dF^-1, the current volume and, regularised, the coupling in the
  current configuration, in one pass per point.

The Hencky tangent is assembled in the eigenbasis of b^e_tr, where for an isotropic return
map (D coaxial with b^e_tr, D = K 1x1 + 2 mu theta I_dev - 2 mu theta_bar n x n) the spatial
tangent A = (1/J) (D : L) . b^e_tr - sigma_il delta_jk has only 21 nonzero entries:

    A^_aacc = D^_aacc / J - sigma_a delta_ac,
    A^_abab = mu theta f_ab lam_b / J,   A^_abba = mu theta f_ab lam_a / J - sigma_a  (a != b),

with f_ab = (log lam_a - log lam_b) / (lam_a - lam_b); it is then rotated back with the
eigenvectors. The regularised return (gradient plasticity) replaces H by H_eff + chi_eff in
theta_bar (H_eff = H, chi_eff = H_chi; H_eff = 0 where sigma_y is at its floor, both 0 where
the regularised yield stress is), and its coupling is coaxial with b^e_tr too (the diagonal
pairs of L are 1 / lam_a):

    d kappa / d h = (K : L) . b^e_tr = K = sqrt(6) mu n / k,
    d sigma / d kappa_bar = -sqrt(6) mu chi_eff n / (k J),    k = 3 mu + H_eff + chi_eff,

with n = V diag(n_a) V^T the unit deviatoric normal of the trial state.

The kernels run over chunks of points in parallel (numba ``prange``) on one thread below
``PARALLEL`` points; :func:`gimpx.dispatch.use_compiled` decides whether they run at all
(small problems and installations without numba take the numpy references).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import PARALLEL, numba, threads_for
from gimpx.materials.base import Coupling

Array = npt.NDArray[np.float64]

#: points per parallel work item (scratch arrays are allocated once per chunk)
CHUNK = 512
#: must equal gimpx.kinematics.hencky._CLOSE (checked by the tests)
CLOSE = 1e-5
_SQRT_3_2 = float(np.sqrt(1.5))
_SQRT6 = float(np.sqrt(6.0))
_MAX_SWEEPS = 50

# status codes of the Hencky kernel (per point)
OK, INVERTED_STEP, INVERTED, NOT_SPD, NOT_FINITE = 0, 1, 2, 3, 4


if numba is not None:
    _jit = numba.njit(cache=True, fastmath=False)
    _pjit = numba.njit(parallel=True, cache=True, fastmath=False)
    _prange = numba.prange

    # -- shared pieces -------------------------------------------------------------------------
    @_jit
    def _increment(q, a_n, sy0, h, r, stiffness, chi, shift):  # pragma: no cover - compiled
        """VonMises._plastic_increment for one point: Delta eps_bar_p from q - k Da = r(a_n +
        Da) with k = ``stiffness``, r the yield stress, or, with the micromorphic term (chi >
        0, shift = chi (a_n - kappa_bar)), the regularised one max(sigma_y(a) + chi (a -
        kappa_bar), residual) (the floor's root Da = (q - residual) / k where r is floored).

        Returns:
            (Da, H_eff, chi_eff): the slopes d sigma_y / da (H or 0) and d r / da - H_eff
            (chi, or 0 on the floor) at the root.
        """
        da_lin = (q - (sy0 + h * a_n) - shift) / (stiffness + h + chi)
        if sy0 + h * (a_n + da_lin) >= r:
            da, h_eff = da_lin, h
        else:
            da, h_eff = (q - r - shift) / (stiffness + chi), 0.0
        chi_eff = chi
        if chi > 0.0:
            da_floor = (q - r) / stiffness
            ys = sy0 + h * (a_n + da_floor)
            if ys < r:
                ys = r
            if ys + shift + chi * da_floor < r:
                da, h_eff, chi_eff = da_floor, 0.0, 0.0
        if da < 0.0:
            da = 0.0
        return da, h_eff, chi_eff

    @_jit
    def _trial_yield(a_n, sy0, h, r, shift):  # pragma: no cover - compiled
        """The (regularised) yield stress of the trial state, max(max(sy0 + H a_n, r) +
        shift, r), as VonMises._radial_return evaluates it (shift = 0: sigma_y(a_n))."""
        ys = sy0 + h * a_n
        if ys < r:
            ys = r
        ys = ys + shift
        if ys < r:
            ys = r
        return ys

    @_jit
    def _log_dd(a, b):  # pragma: no cover - compiled
        """(log a - log b) / (a - b) as gimpx.kinematics.hencky.log_divided_difference."""
        x = (a - b) / b
        if abs(x) < CLOSE:
            return (1.0 - x * (0.5 - x * (1.0 / 3.0 - 0.25 * x))) / b
        return np.log1p(x) / (b * x)

    @_jit
    def _det3(m):  # pragma: no cover - compiled
        return (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))

    @_jit
    def _rotate(app, aqq, apq, arp, arq, v0p, v1p, v2p, v0q, v1q,
                v2q):  # pragma: no cover - compiled
        """One Jacobi rotation zeroing a_pq (Numerical Recipes, eqs 11.1.16-18); r is the
        third index, v_ip / v_iq the columns p and q of the eigenvector matrix."""
        if apq == 0.0:
            return app, aqq, 0.0, arp, arq, v0p, v1p, v2p, v0q, v1q, v2q
        g = 100.0 * abs(apq)
        if abs(app) + g == abs(app) and abs(aqq) + g == abs(aqq):
            return app, aqq, 0.0, arp, arq, v0p, v1p, v2p, v0q, v1q, v2q
        theta = 0.5 * (aqq - app) / apq
        if abs(theta) > 1e150:
            t = 0.5 / theta
        else:
            t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
            if theta < 0.0:
                t = -t
        c = 1.0 / np.sqrt(t * t + 1.0)
        s = t * c
        return (app - t * apq, aqq + t * apq, 0.0, c * arp - s * arq, s * arp + c * arq,
                c * v0p - s * v0q, c * v1p - s * v1q, c * v2p - s * v2q,
                s * v0p + c * v0q, s * v1p + c * v1q, s * v2p + c * v2q)

    @_jit
    def _eigh3(a, w, v):  # pragma: no cover - compiled
        """Eigenvalues w (3,) and eigenvectors v (3, 3) (columns) of the symmetric a (3, 3):
        cyclic Jacobi rotations (Numerical Recipes, section 11.1), an off-diagonal entry
        being dropped once it is below round-off of both diagonal entries. Repeated
        eigenvalues need no special case (any orthonormal basis of the eigenspace)."""
        a00, a01, a02, a11, a12, a22 = a[0, 0], a[0, 1], a[0, 2], a[1, 1], a[1, 2], a[2, 2]
        v00, v01, v02, v10, v11, v12, v20, v21, v22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        for _sweep in range(_MAX_SWEEPS):
            if a01 == 0.0 and a02 == 0.0 and a12 == 0.0:
                break
            a00, a11, a01, a02, a12, v00, v10, v20, v01, v11, v21 = _rotate(
                a00, a11, a01, a02, a12, v00, v10, v20, v01, v11, v21)
            a00, a22, a02, a01, a12, v00, v10, v20, v02, v12, v22 = _rotate(
                a00, a22, a02, a01, a12, v00, v10, v20, v02, v12, v22)
            a11, a22, a12, a01, a02, v01, v11, v21, v02, v12, v22 = _rotate(
                a11, a22, a12, a01, a02, v01, v11, v21, v02, v12, v22)
        w[0], w[1], w[2] = a00, a11, a22
        v[0, 0], v[0, 1], v[0, 2] = v00, v01, v02
        v[1, 0], v[1, 1], v[1, 2] = v10, v11, v12
        v[2, 0], v[2, 1], v[2, 2] = v20, v21, v22

    @_jit
    def _compose(v, values, out):  # pragma: no cover - compiled
        """out = V diag(values) V^T (3, 3)."""
        for i in range(3):
            for j in range(i, 3):
                x = v[i, 0] * values[0] * v[j, 0] + v[i, 1] * values[1] * v[j, 1] \
                    + v[i, 2] * values[2] * v[j, 2]
                out[i, j] = x
                out[j, i] = x

    # -- small strain --------------------------------------------------------------------------
    @_pjit
    def _vm_small(eps_e, a_n, sy0, shift, K, mu, h, r, chi, tol_base, coupled, dim, stress,
                  tangent, eps_new, ep_new, a_new, dk_de, dk_dkbar,
                  ds_dkbar):  # pragma: no cover - compiled
        """VonMises._radial_return (dim 2 or 3) over the points, in place; with ``coupled``
        (the regularised return, chi > 0) also the coupling d kappa / d eps (N, d, d),
        d kappa / d kappa_bar (N,) and d sigma / d kappa_bar (N, d, d)."""
        n = eps_e.shape[0]
        for chunk in _prange((n + CHUNK - 1) // CHUNK):
            for p in range(chunk * CHUNK, min(n, (chunk + 1) * CHUNK)):
                vol = eps_e[p, 0, 0] + eps_e[p, 1, 1] + eps_e[p, 2, 2]
                norm2 = 0.0
                for i in range(3):
                    for j in range(3):
                        s = 2.0 * mu * (eps_e[p, i, j] - (vol / 3.0 if i == j else 0.0))
                        stress[p, i, j] = s
                        norm2 += s * s
                        eps_new[p, i, j] = eps_e[p, i, j]
                norm = np.sqrt(norm2)
                q = _SQRT_3_2 * norm
                ys = _trial_yield(a_n[p], sy0[p], h, r, shift[p])
                f = q - ys
                tol = tol_base if tol_base > sy0[p] else sy0[p]
                plastic = f > -1e-10 * tol and norm > 0.0
                omt, tb, dk, ds, dkk = 0.0, 0.0, 0.0, 0.0, 0.0
                a_new[p] = a_n[p]
                if plastic:
                    da, h_eff, chi_eff = _increment(q, a_n[p], sy0[p], h, r, 3.0 * mu, chi,
                                                    shift[p])
                    k = 3.0 * mu + h_eff + chi_eff
                    # d kappa / d eps = sqrt(6) mu n / k, d sigma / d kappa_bar = -sqrt(6) mu
                    # chi_eff n / k (n = s_tr / |s_tr|), d kappa / d kappa_bar = chi_eff / k
                    dk, ds, dkk = _SQRT6 * mu / k, -_SQRT6 * mu * chi_eff / k, chi_eff / k
                    dg = _SQRT_3_2 * da
                    if coupled:
                        for i in range(dim):
                            for j in range(dim):
                                nij = stress[p, i, j] / norm
                                dk_de[p, i, j] = dk * nij
                                ds_dkbar[p, i, j] = ds * nij
                    for i in range(3):
                        for j in range(3):
                            de = dg * stress[p, i, j] / norm
                            stress[p, i, j] -= 2.0 * mu * de
                            eps_new[p, i, j] -= de
                            ep_new[p, i, j] += de
                    a_new[p] = a_n[p] + da
                    omt = 3.0 * mu * da / q
                    tb = 3.0 * mu / k - omt
                elif coupled:
                    for i in range(dim):
                        for j in range(dim):
                            dk_de[p, i, j] = 0.0
                            ds_dkbar[p, i, j] = 0.0
                if coupled:
                    dk_dkbar[p] = dkk
                for i in range(3):
                    stress[p, i, i] += K * vol
                th2 = 2.0 * mu * (1.0 - omt)
                for i in range(dim):
                    for j in range(dim):
                        for k in range(dim):
                            for l in range(dim):
                                idev = 0.5 * ((1.0 if i == k and j == l else 0.0)
                                              + (1.0 if i == l and j == k else 0.0))
                                one = 1.0 if i == j and k == l else 0.0
                                c = K * one + th2 * (idev - one / 3.0)
                                if plastic:
                                    dij = eps_e[p, i, j] - (vol / 3.0 if i == j else 0.0)
                                    dkl = eps_e[p, k, l] - (vol / 3.0 if k == l else 0.0)
                                    c -= 2.0 * mu * tb * dij * dkl * (4.0 * mu * mu / norm2)
                                tangent[p, i, j, k, l] = c

    @_pjit
    def _vm_uniaxial(eps_e, a_n, sy0, shift, E, h, r, chi, tol_base, coupled, stress, tangent,
                     eps_new, ep_new, a_new, dk_de, dk_dkbar,
                     ds_dkbar):  # pragma: no cover - compiled
        """VonMises._uniaxial over the points (with ``coupled``, the regularised return's
        coupling, (N, 1, 1) and (N,))."""
        n = eps_e.shape[0]
        for c in _prange((n + CHUNK - 1) // CHUNK):
            for p in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
                st = E * eps_e[p, 0, 0]
                for i in range(3):
                    for j in range(3):
                        stress[p, i, j] = 0.0
                        eps_new[p, i, j] = eps_e[p, i, j]
                stress[p, 0, 0] = st
                tangent[p, 0, 0, 0, 0] = E
                a_new[p] = a_n[p]
                if coupled:
                    dk_de[p, 0, 0], dk_dkbar[p], ds_dkbar[p, 0, 0] = 0.0, 0.0, 0.0
                ys = _trial_yield(a_n[p], sy0[p], h, r, shift[p])
                tol = tol_base if tol_base > sy0[p] else sy0[p]
                if abs(st) - ys > -1e-10 * tol:
                    sign = 1.0 if st > 0.0 else (-1.0 if st < 0.0 else 0.0)
                    da, h_eff, chi_eff = _increment(abs(st), a_n[p], sy0[p], h, r, E, chi,
                                                    shift[p])
                    slope = h_eff + chi_eff
                    stress[p, 0, 0] = st - E * da * sign
                    tangent[p, 0, 0, 0, 0] = E * slope / (E + slope)
                    dxx, dyy = da * sign, -0.5 * da * sign
                    eps_new[p, 0, 0] -= dxx
                    eps_new[p, 1, 1] -= dyy
                    eps_new[p, 2, 2] -= dyy
                    ep_new[p, 0, 0] += dxx
                    ep_new[p, 1, 1] += dyy
                    ep_new[p, 2, 2] += dyy
                    a_new[p] = a_n[p] + da
                    if coupled:
                        dk_de[p, 0, 0] = E * sign / (E + slope)
                        dk_dkbar[p] = chi_eff / (E + slope)
                        ds_dkbar[p, 0, 0] = -E * sign * chi_eff / (E + slope)

    @_pjit
    def _le_small(strain, lam, mu, E, dim, stress):  # pragma: no cover - compiled
        """LinearElastic.update_elastic's stress over the points."""
        n = strain.shape[0]
        for p in _prange(n):
            if dim == 1:
                for i in range(3):
                    for j in range(3):
                        stress[p, i, j] = 0.0
                stress[p, 0, 0] = E * strain[p, 0, 0]
                continue
            tr = strain[p, 0, 0] + strain[p, 1, 1] + strain[p, 2, 2]
            for i in range(3):
                for j in range(3):
                    stress[p, i, j] = 2.0 * mu * strain[p, i, j]
                stress[p, i, i] += lam * tr

    # -- Hencky finite strain ------------------------------------------------------------------
    @_pjit
    def _hencky(grad_du, gradients_n, F_n, be_n, volume_n, ep_n, a_n, sy0, shift, K, mu, h,
                r, chi, tol_base, plastic_law, coupled, dim, sigma, A, G, volume, ep_new, a_new,
                be, F, tau, eps_e, dk_dh, dk_dkbar, ds_dkbar,
                status):  # pragma: no cover - compiled
        """The whole Hencky update per point (see the module docstring); A is the tangent
        flattened (N, d^4); scratch arrays per chunk of points. With ``coupled`` (the
        regularised return: chi > 0, shift = chi (a_n - kappa_bar)) also the coupling in the
        current configuration: d kappa / d h (N, d, d), d kappa / d kappa_bar (N,) and the
        Cauchy stress's d sigma / d kappa_bar (N, d, d)."""
        n = grad_du.shape[0]
        nn = gradients_n.shape[1]
        for chunk in _prange((n + CHUNK - 1) // CHUNK):
            dF = np.empty((3, 3))
            inv = np.empty((3, 3))
            m = np.empty((3, 3))
            b = np.empty((3, 3))
            w = np.empty(3)
            v = np.empty((3, 3))
            tv = np.empty(3)
            ev = np.empty(3)
            dd = np.empty((3, 3))
            ahat = np.empty((3, 3))
            u = np.zeros((9, 9))
            wt = np.zeros((9, 9))
            ut = np.zeros(9)
            x = np.empty((3, 3))
            y = np.empty((3, 3))
            for p in range(chunk * CHUNK, min(n, (chunk + 1) * CHUNK)):
                for i in range(3):
                    for j in range(3):
                        dF[i, j] = 1.0 if i == j else 0.0
                for i in range(dim):
                    for j in range(dim):
                        dF[i, j] += grad_du[p, i, j]
                det_df = _det3(dF)
                volume[p] = volume_n[p] * det_df
                a_new[p] = a_n[p]
                if det_df <= 0.0:  # NaN passes (as in numpy) and ends NOT_FINITE
                    status[p] = INVERTED_STEP
                    continue
                for i in range(3):
                    for j in range(3):
                        s = 0.0
                        for k in range(3):
                            s += dF[i, k] * F_n[p, k, j]
                        F[p, i, j] = s
                J = _det3(F[p])
                if J <= 0.0:
                    status[p] = INVERTED
                    continue
                # b_tr = dF be_n dF^T (symmetrised)
                for i in range(3):
                    for j in range(3):
                        s = 0.0
                        for k in range(3):
                            s += dF[i, k] * be_n[p, k, j]
                        m[i, j] = s
                for i in range(3):
                    for j in range(3):
                        s = 0.0
                        for k in range(3):
                            s += m[i, k] * dF[j, k]
                        b[i, j] = s
                for i in range(3):
                    for j in range(i + 1, 3):
                        s = 0.5 * (b[i, j] + b[j, i])
                        b[i, j] = s
                        b[j, i] = s
                _eigh3(b, w, v)
                if w[0] <= 0.0 or w[1] <= 0.0 or w[2] <= 0.0:
                    status[p] = NOT_SPD
                    continue
                # return map in principal logarithmic strains
                for a in range(3):
                    ev[a] = 0.5 * np.log(w[a])
                vol = ev[0] + ev[1] + ev[2]
                norm2 = 0.0
                for a in range(3):
                    tv[a] = 2.0 * mu * (ev[a] - vol / 3.0)
                    norm2 += tv[a] * tv[a]
                norm = np.sqrt(norm2)
                q = _SQRT_3_2 * norm
                ys = _trial_yield(a_n[p], sy0[p], h, r, shift[p])
                tol = tol_base if tol_base > sy0[p] else sy0[p]
                plastic = plastic_law and q - ys > -1e-10 * tol and norm > 0.0
                theta, tb = 1.0, 0.0
                if coupled:
                    dk_dkbar[p] = 0.0
                    for i in range(dim):
                        for j in range(dim):
                            dk_dh[p, i, j] = 0.0
                            ds_dkbar[p, i, j] = 0.0
                for i in range(3):
                    for j in range(3):
                        ep_new[p, i, j] = ep_n[p, i, j]
                if plastic:
                    da, h_eff, chi_eff = _increment(q, a_n[p], sy0[p], h, r, 3.0 * mu, chi,
                                                    shift[p])
                    k_reg = 3.0 * mu + h_eff + chi_eff
                    dg = _SQRT_3_2 * da
                    for a in range(3):
                        y[0, a] = dg * tv[a] / norm  # principal plastic increment
                        dd[0, a] = tv[a] / norm  # the unit normal n_a
                    if coupled:
                        # d kappa / d h = (K : L) . b_tr = K = sqrt(6) mu n / k (coaxial
                        # with b_tr), d sigma / d kappa_bar = -sqrt(6) mu chi_eff n / (k J)
                        _compose(v, dd[0], m)
                        dk = _SQRT6 * mu / k_reg
                        ds = -_SQRT6 * mu * chi_eff / k_reg
                        for i in range(dim):
                            for j in range(dim):
                                dk_dh[p, i, j] = dk * m[i, j]
                                ds_dkbar[p, i, j] = ds * m[i, j] / J
                        dk_dkbar[p] = chi_eff / k_reg
                    for a in range(3):
                        tv[a] -= 2.0 * mu * y[0, a]
                        ev[a] -= y[0, a]
                    _compose(v, y[0], m)
                    for i in range(3):
                        for j in range(3):
                            ep_new[p, i, j] += m[i, j]
                    a_new[p] = a_n[p] + da
                    omt = 3.0 * mu * da / q
                    theta = 1.0 - omt
                    tb = 3.0 * mu / k_reg - omt
                    for a in range(3):
                        x[0, a] = dd[0, a]
                for a in range(3):
                    tv[a] += K * vol
                _compose(v, tv, tau[p])
                _compose(v, ev, eps_e[p])
                for a in range(3):
                    y[1, a] = np.exp(2.0 * ev[a])
                _compose(v, y[1], be[p])
                for i in range(3):
                    for j in range(3):
                        sigma[p, i, j] = tau[p, i, j] / J
                # tangent in the eigenbasis: ahat[a, c] = A^_aacc
                for a in range(3):
                    for c in range(3):
                        dac = 1.0 if a == c else 0.0
                        d_ac = K + 2.0 * mu * theta * (dac - 1.0 / 3.0)
                        if plastic:
                            d_ac -= 2.0 * mu * tb * x[0, a] * x[0, c]
                        ahat[a, c] = d_ac / J - dac * tv[a] / J
                finite = abs(tv[0] + tv[1] + tv[2]) < np.inf
                # A_(ij)(kl) = sum over the 9 pairs (a, b) of U^ab_ij W^ab_kl, U^ab_ij = v_ia v_jb,
                # W^aa = sum_c A^_aacc U^cc, W^ab = A^_abab U^ab + A^_abba U^ba (a != b)
                d2 = dim * dim
                for a in range(3):
                    for bb in range(3):
                        pr = 3 * a + bb
                        for i in range(dim):
                            for j in range(dim):
                                u[pr, i * dim + j] = v[i, a] * v[j, bb]
                for a in range(3):
                    for kl in range(d2):
                        wt[4 * a, kl] = ahat[a, 0] * u[0, kl] + ahat[a, 1] * u[4, kl] \
                            + ahat[a, 2] * u[8, kl]
                shear = mu * theta / J
                for a in range(3):
                    for bb in range(a + 1, 3):
                        fab = _log_dd(w[a], w[bb])
                        fba = _log_dd(w[bb], w[a])
                        ab, ba = 3 * a + bb, 3 * bb + a
                        al_ab, be_ab = shear * fab * w[bb], shear * fab * w[a] - tv[a] / J
                        al_ba, be_ba = shear * fba * w[a], shear * fba * w[bb] - tv[bb] / J
                        for kl in range(d2):
                            wt[ab, kl] = al_ab * u[ab, kl] + be_ab * u[ba, kl]
                            wt[ba, kl] = al_ba * u[ba, kl] + be_ba * u[ab, kl]
                for ij in range(d2):
                    for pr in range(9):
                        ut[pr] = u[pr, ij]
                    for kl in range(d2):
                        acc = 0.0
                        for pr in range(9):
                            acc += ut[pr] * wt[pr, kl]
                        A[p, ij * d2 + kl] = acc
                        if not abs(acc) < np.inf:  # NaN or Inf (a test and a rare
                            finite = False  # branch: no chain of additions through
                            # the 81 entries, which held the loop back)
                # current gradients G = G_n dF^-1 (adjugate / det)
                inv[0, 0] = (dF[1, 1] * dF[2, 2] - dF[1, 2] * dF[2, 1]) / det_df
                inv[0, 1] = (dF[0, 2] * dF[2, 1] - dF[0, 1] * dF[2, 2]) / det_df
                inv[0, 2] = (dF[0, 1] * dF[1, 2] - dF[0, 2] * dF[1, 1]) / det_df
                inv[1, 0] = (dF[1, 2] * dF[2, 0] - dF[1, 0] * dF[2, 2]) / det_df
                inv[1, 1] = (dF[0, 0] * dF[2, 2] - dF[0, 2] * dF[2, 0]) / det_df
                inv[1, 2] = (dF[0, 2] * dF[1, 0] - dF[0, 0] * dF[1, 2]) / det_df
                inv[2, 0] = (dF[1, 0] * dF[2, 1] - dF[1, 1] * dF[2, 0]) / det_df
                inv[2, 1] = (dF[0, 1] * dF[2, 0] - dF[0, 0] * dF[2, 1]) / det_df
                inv[2, 2] = (dF[0, 0] * dF[1, 1] - dF[0, 1] * dF[1, 0]) / det_df
                for node in range(nn):
                    for j in range(dim):
                        s = 0.0
                        for k in range(dim):
                            s += gradients_n[p, node, k] * inv[k, j]
                        G[p, node, j] = s
                status[p] = OK if finite else NOT_FINITE


def _c(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


def linear_elastic_small(strain: Array, lam: float, mu: float, E: float, dim: int) -> Array:
    """The stress of linear elasticity (N, 3, 3) from the strain (N, 3, 3), compiled.

    Args:
        strain: total strain (N, 3, 3).
        lam, mu: Lame parameters (dim 2, 3).
        E: Young's modulus (dim 1, uniaxial stress: sigma_xx = E eps_xx).
        dim: 1, 2 or 3.

    Returns:
        The stress (N, 3, 3).
    """
    strain = _c(strain)
    stress = np.empty_like(strain)
    with threads_for(strain.shape[0], PARALLEL):
        _le_small(strain, float(lam), float(mu), float(E), int(dim), stress)
    return stress


def _coupling_arrays(n: int, dim: int, coupled: bool) -> tuple[Array, Array, Array]:
    """The kernels' coupling outputs d kappa / d strain (N, d, d), d kappa / d kappa_bar (N,)
    and d stress / d kappa_bar (N, d, d); empty (0 points) when not ``coupled``."""
    m = n if coupled else 0
    return np.empty((m, dim, dim)), np.empty(m), np.empty((m, dim, dim))


def von_mises_small(eps_e: Array, plastic_strain: Array, eq_plastic_strain: Array,
                    sigma_y0: Array, params: tuple, dim: int, modulus: float = 0.0,
                    shift: Array | None = None) -> tuple:
    """The von Mises return of :class:`gimpx.materials.VonMises`, compiled, local or
    regularised.

    Regularised (``shift`` given): the yield stress is r = max(sigma_y(a) + H_chi (a -
    kappa_bar), residual_yield), the return's slope H + H_chi (0 where r is floored), as
    :meth:`gimpx.materials.VonMises.update_elastic_numpy` with ``regularisation``.

    Args:
        eps_e: trial elastic strain (N, 3, 3).
        plastic_strain: committed plastic strain (N, 3, 3).
        eq_plastic_strain: committed eps_bar_p (N,).
        sigma_y0: per-point initial yield stress (N,).
        params: ``VonMises.kernel_parameters()`` (E, K, mu, H, residual, sigma_y).
        dim: 1 (uniaxial stress), 2 (plane strain) or 3.
        modulus: the coupling modulus H_chi of the regularised return (0: local).
        shift: H_chi (a_n - kappa_bar) (N,) of the regularised return; None for the local
            one (then no coupling is computed).

    Returns:
        stress (N, 3, 3), tangent (N, d, d, d, d), elastic strain after the return (N, 3, 3),
        new plastic strain (N, 3, 3), new eps_bar_p (N,), and the
        :class:`gimpx.materials.base.Coupling` with ``shift`` (kappa (N,), d kappa / d eps
        (N, d, d), d kappa / d kappa_bar (N,), d sigma / d kappa_bar (N, d, d)), else None.
    """
    E, K, mu, h, r, sy = (float(x) for x in params)
    eps_e = _c(eps_e)
    n = eps_e.shape[0]
    stress = np.empty((n, 3, 3))
    tangent = np.empty((n, dim, dim, dim, dim))
    eps_new = np.empty((n, 3, 3))
    ep_new = np.array(plastic_strain, dtype=np.float64, order="C", copy=True)
    a_new = np.empty(n)
    a_n, sy0 = _c(eq_plastic_strain), _c(sigma_y0)
    coupled = shift is not None
    dk_de, dk_dkbar, ds_dkbar = _coupling_arrays(n, dim, coupled)
    shift = np.zeros(n) if shift is None else _c(shift)
    chi = float(modulus)
    with threads_for(n, PARALLEL):
        if dim == 1:
            _vm_uniaxial(eps_e, a_n, sy0, shift, E, h, r, chi, sy, coupled, stress, tangent,
                         eps_new, ep_new, a_new, dk_de, dk_dkbar, ds_dkbar)
        else:
            _vm_small(eps_e, a_n, sy0, shift, K, mu, h, r, chi, sy, coupled, int(dim), stress,
                      tangent, eps_new, ep_new, a_new, dk_de, dk_dkbar, ds_dkbar)
    coupling = Coupling(a_new.copy(), dk_de, dk_dkbar, ds_dkbar) if coupled else None
    return stress, tangent, eps_new, ep_new, a_new, coupling


def hencky_von_mises(grad_du: Array, gradients_n: Array, F_n: Array, be_n: Array,
                     volume_n: Array, plastic_strain: Array, eq_plastic_strain: Array,
                     sigma_y0: Array, params: tuple, plastic: bool, dim: int,
                     modulus: float = 0.0, shift: Array | None = None) -> dict[str, Array]:
    """The Hencky update of a linear elastic or von Mises material, compiled, local or
    regularised.

    Regularised (``shift`` given, von Mises): the return map of :func:`von_mises_small`'s
    regularised mode in principal logarithmic strains, and the coupling turned into the
    current configuration as :func:`gimpx.kinematics.hencky.hencky_update_numpy` does: with
    the return's K = d kappa / d eps^e_tr = sqrt(6) mu n / (3 mu + H_eff + chi_eff), coaxial
    with b^e_tr, d kappa / d h = (K : L) . b^e_tr = K (L = d log b / d b), and d sigma /
    d kappa_bar = -sqrt(6) mu chi_eff n / ((3 mu + H_eff + chi_eff) J).

    Args:
        grad_du: increment gradient (N, d, d).
        gradients_n: basis gradients at the start of the step (N, nn, d).
        F_n, be_n: committed deformation gradient and b^e (N, 3, 3).
        volume_n: committed volumes (N,).
        plastic_strain, eq_plastic_strain, sigma_y0: the von Mises state (N, 3, 3), (N,),
            (N,) (zeros for an elastic material).
        params: (E, K, mu, H, residual, sigma_y) as ``kernel_parameters()`` gives them.
        plastic: False for linear elasticity (no return map).
        dim: 2 or 3.
        modulus: the coupling modulus H_chi of the regularised return (0: local).
        shift: H_chi (a_n - kappa_bar) (N,) of the regularised return; None for the local
            one (then no coupling is computed).

    Returns:
        Arrays ``stress``, ``tangent`` (N, d, d, d, d), ``gradients``, ``volume``,
        ``plastic_strain``, ``eq_plastic_strain``, ``be``, ``F``, ``kirchhoff``,
        ``elastic_strain`` and ``status`` (N,) int8: 0 fine, 1 inverted in the step
        (det dF <= 0), 2 inverted (det F <= 0), 3 b^e_tr not positive definite, 4 the
        Kirchhoff stress or the tangent has NaN or Inf; the other
        outputs of a point with a nonzero status are undefined. With ``shift`` also the
        coupling in the current configuration: ``dkappa_dstrain`` d kappa / d h (N, d, d),
        ``dkappa_dkbar`` (N,) and ``dstress_dkbar`` the Cauchy stress's (N, d, d).
    """
    _, K, mu, h, r, sy = (float(x) for x in params)
    grad_du, gradients_n = _c(grad_du), _c(gradients_n)
    n, nn = gradients_n.shape[0], gradients_n.shape[1]
    out = {
        "stress": np.empty((n, 3, 3)),
        "tangent": np.empty((n, dim, dim, dim, dim)),
        "gradients": np.empty((n, nn, dim)),
        "volume": np.empty(n),
        "plastic_strain": np.empty((n, 3, 3)),
        "eq_plastic_strain": np.empty(n),
        "be": np.empty((n, 3, 3)),
        "F": np.empty((n, 3, 3)),
        "kirchhoff": np.empty((n, 3, 3)),
        "elastic_strain": np.empty((n, 3, 3)),
        "status": np.empty(n, dtype=np.int8),
    }
    coupled = shift is not None
    dk_dh, dk_dkbar, ds_dkbar = _coupling_arrays(n, dim, coupled)
    shift = np.zeros(n) if shift is None else _c(shift)
    with threads_for(n, PARALLEL):
        _hencky(grad_du, gradients_n, _c(F_n), _c(be_n), _c(volume_n), _c(plastic_strain),
                _c(eq_plastic_strain), _c(sigma_y0), shift, K, mu, h, r, float(modulus), sy,
                bool(plastic), coupled, int(dim), out["stress"],
                out["tangent"].reshape(n, dim**4), out["gradients"], out["volume"],
                out["plastic_strain"], out["eq_plastic_strain"], out["be"], out["F"],
                out["kirchhoff"], out["elastic_strain"], dk_dh, dk_dkbar, ds_dkbar,
                out["status"])
    if coupled:
        out.update(dkappa_dstrain=dk_dh, dkappa_dkbar=dk_dkbar, dstress_dkbar=ds_dkbar)
    return out
