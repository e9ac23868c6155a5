"""The compiled Drucker-Prager return map, small strain (and Hencky through
``update_elastic``).

:func:`drucker_prager_small` is the compiled twin of
:meth:`gimpx.materials.DruckerPrager.update_elastic_numpy`, which stays the definition and
which the tests compare it with (1e-12 relative to the largest entry): per point the trial
state (p_tr = K tr(eps), s_tr = 2 G dev(eps), f_tr = sqrt(J2_tr) + eta p_tr - xi c_reg), the
elastic, smooth-cone or apex return on the branch of the cohesion where it ends (linear,
residual, or, regularised, the floor of c_reg), the consistent tangent

    C = c_dev I_dev + c_nn n x n + c_n1 n x 1 + c_1n 1 x n + c_11 1 x 1

(elastic: c_dev = 2 G, c_11 = K; cone and apex: the coefficients of the module docstring of
:mod:`gimpx.materials.drucker_prager`), the elastic strain eps_e = dev(sigma) / (2 G) +
tr(sigma) / (9 K) 1 at the plastic points, the plastic strain and the equivalent plastic
strain a, and, with the micromorphic term (chi > 0), the coupling (kappa, d kappa / d eps,
d kappa / d kappa_bar, d sigma / d kappa_bar). The points run in chunks in parallel (numba
``prange``), on one thread below ``gimpx.dispatch.PARALLEL`` points.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import PARALLEL, numba, threads_for
from gimpx.materials.kernels import CHUNK

Array = npt.NDArray[np.float64]

#: must equal gimpx.materials.drucker_prager.YIELD_TOLERANCE (checked by the tests)
YIELD_TOLERANCE = 1e-10
_SQRT2 = float(np.sqrt(2.0))

# the return regions, as gimpx.materials.drucker_prager numbers them
_ELASTIC, _CONE, _APEX = 0, 1, 2


if numba is not None:
    _jit = numba.njit(cache=True, fastmath=False)
    _pjit = numba.njit(parallel=True, cache=True, fastmath=False)
    _prange = numba.prange

    @_jit
    def _branch(c_lin, shift, chi, h, c_r, f0, k0, k1, k2,
                rate):  # pragma: no cover - compiled
        """FrictionalMaterial._branch for one point: the multiplier x of a return that solves
        f0 - k1 c_start = (k0 + k2 slope) x on the branch (c_start, slope) of the cohesion
        where it ends, the plastic increment being Da = rate x.

        Cone: (f0, k0, k1, k2, rate) = (sqrt(J2_tr) + eta p_tr, G + K eta eta_bar, xi, xi^2,
        xi); apex: (p_tr, K, beta, alpha beta, alpha).

        Returns:
            (x, slope, chi_eff): the slope of the cohesion in Da on that branch (H + chi,
            chi, or 0 on the floor) and the part of it that kappa_bar drives.
        """
        x = (f0 - k1 * (c_lin + shift)) / (k0 + k2 * (h + chi))
        slope = h + chi
        if not c_lin + h * (rate * x) >= c_r:  # past the residual cohesion
            x = (f0 - k1 * (c_r + shift)) / (k0 + k2 * chi)
            slope = chi
        chi_eff = chi
        if chi > 0.0:  # the floor of the regularised cohesion
            x_floor = (f0 - k1 * c_r) / (k0 + k2 * 0.0)
            da_floor = rate * x_floor
            c_floor = c_lin + h * da_floor
            if c_floor < c_r:
                c_floor = c_r
            if c_floor + shift + chi * da_floor < c_r:
                x, slope, chi_eff = x_floor, 0.0, 0.0
        return x, slope, chi_eff

    @_pjit
    def _dp_small(eps, a_n, c0, shift, K, G, eta, xi, eta_bar, h, c_r, chi, coupled, dim,
                  stress, tangent, eps_new, ep_new, a_new, region, kappa, dk_de, dk_dkbar,
                  ds_dkbar):  # pragma: no cover - compiled
        """DruckerPrager._return_map and _response over the points, in place (ep_new holds
        the committed plastic strain on entry; the coupling arrays are written only when
        ``coupled``)."""
        n = eps.shape[0]
        for chunk in _prange((n + CHUNK - 1) // CHUNK):
            dev = np.empty((3, 3))
            nrm = np.empty((3, 3))
            for p in range(chunk * CHUNK, min(n, (chunk + 1) * CHUNK)):
                tr = eps[p, 0, 0] + eps[p, 1, 1] + eps[p, 2, 2]
                norm2 = 0.0
                for i in range(3):
                    for j in range(3):
                        e = eps[p, i, j] - (tr / 3.0 if i == j else 0.0)
                        dev[i, j] = e
                        norm2 += e * e
                        eps_new[p, i, j] = eps[p, i, j]
                norm = np.sqrt(norm2)
                for i in range(3):
                    for j in range(3):
                        nrm[i, j] = dev[i, j] / norm if norm > 0.0 else 0.0
                sqrt_j2_tr = _SQRT2 * G * norm
                p_tr = K * tr
                c_lin = c0[p] + h * a_n[p]
                c_n = c_lin if c_lin > c_r else c_r
                c_reg = c_n + shift[p]
                if c_reg < c_r:
                    c_reg = c_r
                f_tr = sqrt_j2_tr + eta * p_tr - xi * c_reg
                scale = sqrt_j2_tr + abs(p_tr)
                if xi * c0[p] > scale:
                    scale = xi * c0[p]
                plastic = f_tr > -YIELD_TOLERANCE * scale
                # the return: stress = factor 2 G dev + p 1, tangent coefficients, coupling
                factor, p_new, a_out = 1.0, p_tr, a_n[p]
                c_dev, c_nn, c_n1, c_1n, c_11 = 2.0 * G, 0.0, 0.0, 0.0, K
                dk_dev, dk_one, dkk, ds_dev, ds_one = 0.0, 0.0, 0.0, 0.0, 0.0
                code = _ELASTIC
                if plastic:
                    k0 = G + K * eta * eta_bar
                    dg, slope, ce = _branch(c_lin, shift[p], chi, h, c_r,
                                            sqrt_j2_tr + eta * p_tr, k0, xi, xi * xi, xi)
                    if dg < 0.0:
                        dg = 0.0
                    if sqrt_j2_tr - G * dg >= 0.0 or eta == 0.0:
                        code = _CONE
                        if norm > 0.0:
                            factor = 1.0 - G * dg / (sqrt_j2_tr if sqrt_j2_tr > 0.0 else 1.0)
                            r = dg / (_SQRT2 * norm)
                        else:
                            factor, r = 0.0, 0.0
                        p_new = p_tr - K * eta_bar * dg
                        a_out = a_n[p] + xi * dg
                        A = 1.0 / (k0 + xi * xi * slope)
                        c_dev = 2.0 * G * (1.0 - r)
                        c_nn = 2.0 * G * (r - G * A)
                        c_n1 = -_SQRT2 * G * K * A * eta
                        c_1n = -_SQRT2 * G * K * A * eta_bar
                        c_11 = K * (1.0 - K * eta * eta_bar * A)
                        dk_dev, dk_one = xi * A * _SQRT2 * G, xi * A * eta * K
                        dkk = xi * xi * ce * A
                        ds_dev, ds_one = -xi * ce * A * _SQRT2 * G, -xi * ce * A * eta_bar * K
                    else:
                        code = _APEX
                        factor = 0.0
                        beta = xi / eta
                        c_dev, c_11 = 0.0, 0.0
                        if eta_bar > 0.0:
                            alpha = xi / eta_bar
                            de, slope_a, ce = _branch(c_lin, shift[p], chi, h, c_r, p_tr, K,
                                                      beta, alpha * beta, alpha)
                            a_out = a_n[p] + alpha * de
                            denominator = K + alpha * beta * slope_a
                            c_11 = K * (1.0 - K / denominator)
                            dk_one = alpha * K / denominator
                            dkk = alpha * beta * ce / denominator
                            ds_one = -K * beta * ce / denominator
                        else:  # no dilation: the stress at the apex, a kept
                            unfloored = c_n + shift[p]
                            de = (p_tr - beta * (unfloored if unfloored > c_r else c_r)) / K
                            ds_one = -beta * chi if unfloored >= c_r else 0.0
                        p_new = p_tr - K * de
                for i in range(3):
                    for j in range(3):
                        stress[p, i, j] = factor * 2.0 * G * dev[i, j] \
                            + (p_new if i == j else 0.0)
                if coupled:
                    kappa[p] = a_out
                    dk_dkbar[p] = dkk
                    for i in range(dim):
                        for j in range(dim):
                            one = 1.0 if i == j else 0.0
                            dk_de[p, i, j] = dk_one * one
                            ds_dkbar[p, i, j] = ds_one * one
                            if code == _CONE:
                                dk_de[p, i, j] += dk_dev * nrm[i, j]
                                ds_dkbar[p, i, j] += ds_dev * nrm[i, j]
                a_new[p] = a_out
                region[p] = code
                if code != _ELASTIC:  # eps_e from the stress, the rest plastic
                    s_tr = stress[p, 0, 0] + stress[p, 1, 1] + stress[p, 2, 2]
                    for i in range(3):
                        for j in range(3):
                            e = (stress[p, i, j] - (s_tr / 3.0 if i == j else 0.0)) / (2.0 * G)
                            if i == j:
                                e += s_tr / (9.0 * K)
                            ep_new[p, i, j] += eps[p, i, j] - e
                            eps_new[p, i, j] = e
                for i in range(dim):
                    for j in range(dim):
                        dij = 1.0 if i == j else 0.0
                        for k in range(dim):
                            for l in range(dim):
                                dkl = 1.0 if k == l else 0.0
                                idev = 0.5 * ((1.0 if i == k and j == l else 0.0)
                                              + (1.0 if i == l and j == k else 0.0)) \
                                    - dij * dkl / 3.0
                                c = c_dev * idev + c_11 * dij * dkl
                                if code == _CONE:
                                    c += (c_nn * nrm[i, j] * nrm[k, l] + c_n1 * nrm[i, j] * dkl
                                          + c_1n * dij * nrm[k, l])
                                tangent[p, i, j, k, l] = c


def _c(a) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


def drucker_prager_small(eps_e: Array, plastic_strain: Array, eq_plastic_strain: Array,
                         cohesion0: Array, params: tuple, dim: int, modulus: float = 0.0,
                         shift: Array | None = None) -> dict[str, Array]:
    """The Drucker-Prager return of :class:`gimpx.materials.DruckerPrager`, compiled.

    Args:
        eps_e: trial elastic strain (N, 3, 3).
        plastic_strain: committed plastic strain (N, 3, 3).
        eq_plastic_strain: committed equivalent plastic strain a_n (N,).
        cohesion0: per-point initial cohesion c0 (N,).
        params: ``DruckerPrager.return_map_parameters()``: (K, G, eta, xi, eta_bar, H,
            residual_cohesion).
        dim: 2 (plane strain) or 3.
        modulus: the coupling modulus H_chi of the regularised return (0: local).
        shift: H_chi (a_n - kappa_bar) (N,) of the regularised return; None for the local
            one (then the coupling is not computed).

    Returns:
        Arrays ``stress`` (N, 3, 3), ``tangent`` (N, d, d, d, d), ``elastic_strain`` (N, 3, 3),
        ``plastic_strain`` (N, 3, 3), ``eq_plastic_strain`` (N,), ``region`` (N,) int8
        (0 elastic, 1 cone, 2 apex) and, with ``shift``, the coupling ``kappa`` (N,),
        ``dkappa_dstrain`` (N, d, d), ``dkappa_dkbar`` (N,), ``dstress_dkbar`` (N, d, d).
    """
    K, G, eta, xi, eta_bar, h, c_r = (float(x) for x in params)
    eps_e = _c(eps_e)
    n = eps_e.shape[0]
    coupled = shift is not None
    m = n if coupled else 0
    out = {
        "stress": np.empty((n, 3, 3)),
        "tangent": np.empty((n, dim, dim, dim, dim)),
        "elastic_strain": np.empty((n, 3, 3)),
        "plastic_strain": np.array(plastic_strain, dtype=np.float64, order="C", copy=True),
        "eq_plastic_strain": np.empty(n),
        "region": np.empty(n, dtype=np.int8),
    }
    coupling = {"kappa": np.empty(m), "dkappa_dstrain": np.empty((m, dim, dim)),
                "dkappa_dkbar": np.empty(m), "dstress_dkbar": np.empty((m, dim, dim))}
    shift = np.zeros(n) if shift is None else _c(shift)
    with threads_for(n, PARALLEL):
        _dp_small(eps_e, _c(eq_plastic_strain), _c(cohesion0), shift, K, G, eta, xi, eta_bar,
                  h, c_r, float(modulus), coupled, int(dim), out["stress"], out["tangent"],
                  out["elastic_strain"], out["plastic_strain"], out["eq_plastic_strain"],
                  out["region"], coupling["kappa"], coupling["dkappa_dstrain"],
                  coupling["dkappa_dkbar"], coupling["dstress_dkbar"])
    if coupled:
        out.update(coupling)
    return out
