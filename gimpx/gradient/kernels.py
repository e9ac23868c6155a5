"""Group sums of the coupled blocks of gradient plasticity (:mod:`gimpx.gradient.model`).

With the displacement u (stencil functions N_a, gradients G_a) and the nonlocal variable
kappa_bar = h^T Lambda on the Hermite field, the residuals of a load step are

    R_u,ai = sum_p v sigma_ij G_aj                               (equilibrium, seed eq 13)
    R_l,b  = sum_p v (c grad h_b . grad kappa_bar + h_b H_chi (kappa_bar - kappa))

(the micro-force balance of the regularisation), and their coupled blocks per point are

    K_ul[(a,i), b]  = v G_aj S_ij h_b                 S = d sigma / d kappa_bar
    K_lu[b, (a,k)]  = v M_bkl G_al                    M = -h_b F_kl + geometric terms
    K_ll[b, c]      = v (c grad h_b . grad h_c + a h_b h_c),   a = H_chi (1 - d kappa / d kbar)

with F = H_chi d kappa / d eps (small strain) or d kappa / d h (finite strain, h = d(dF)
dF^-1). At finite strain the micro-force balance is integrated over the current
configuration (v = det(dF) v_n, grad = dF^-T grad_n), whose change with u adds the geometric
terms M_bkl += r_b delta_kl - c (grad h_b)_k g_l - c g_k (grad h_b)_l, with g = grad kappa_bar
and r_b = c grad h_b . g + h_b H_chi (kappa_bar - kappa) the point's residual.

Points whose displacement stencils start at the same node and that lie in the same Hermite
cell share all their dofs (ne displacement and nh = 4^d multiplier dofs), so their blocks are
summed before PETSc sees them. With numba the sums run as one compiled pass, parallel over
groups (:func:`grouped_coupled`); :func:`grouped_coupled_numpy` is the readable reference
built on :func:`coupled_blocks`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import numba, use_compiled  # numba is None without it
from gimpx.errors import ConvergenceError

Array = npt.NDArray[np.float64]


def coupled_blocks(gradients: Array, volume: Array, h: Array, grad_h: Array,
                   stress_kbar: Array, kappa_strain: Array, kbar_kbar: Array, c: float,
                   grad_kbar: Array | None = None, local: Array | None = None
                   ) -> tuple[Array, Array, Array]:
    """The coupled blocks of every point (module docstring).

    Args:
        gradients: displacement basis gradients G (N, nn, d).
        volume: point volumes v (N,).
        h: Hermite values (N, nh).
        grad_h: Hermite gradients (N, nh, d) (current configuration).
        stress_kbar: S = d sigma / d kappa_bar (N, d, d).
        kappa_strain: F = H_chi d kappa / d eps (N, d, d).
        kbar_kbar: a = H_chi (1 - d kappa / d kappa_bar) (N,).
        c: the gradient coefficient.
        grad_kbar: g = grad kappa_bar (N, d), for the geometric terms (finite strain), or
            None (small strain: no geometric terms).
        local: H_chi (kappa_bar - kappa) (N,), with ``grad_kbar``.

    Returns:
        K_ul (N, ne, nh), K_lu (N, nh, ne), K_ll (N, nh, nh), ne = nn d.
    """
    n, nn, d = gradients.shape
    hv = h * volume[:, None]
    gs = np.einsum("paj,pij->pai", gradients, stress_kbar).reshape(n, nn * d)
    k_ul = gs[:, :, None] * hv[:, None, :]
    M = -h[:, :, None, None] * kappa_strain[:, None, :, :]  # (N, nh, d, d)
    if grad_kbar is not None:
        r = c * np.einsum("pbj,pj->pb", grad_h, grad_kbar) + h * local[:, None]
        M += r[:, :, None, None] * np.eye(d)[None, None]
        M -= c * np.einsum("pbk,pl->pbkl", grad_h, grad_kbar)
        M -= c * np.einsum("pk,pbl->pbkl", grad_kbar, grad_h)
    k_lu = np.einsum("pbkl,pal->pbak", M, gradients).reshape(n, -1, nn * d)
    k_lu *= volume[:, None, None]
    k_ll = c * np.einsum("pbj,pcj->pbc", grad_h, grad_h)
    k_ll += kbar_kbar[:, None, None] * np.einsum("pb,pc->pbc", h, h)
    k_ll *= volume[:, None, None]
    return k_ul, k_lu, k_ll


def grouped_coupled_numpy(gradients, volume, h, grad_h, stress_kbar, kappa_strain, kbar_kbar,
                          c, grad_kbar, local, order, starts) -> tuple[Array, Array, Array]:
    """Sums over each group (``order`` split at ``starts``) of :func:`coupled_blocks`."""

    def pick(a):
        return None if a is None else a[order]

    blocks = coupled_blocks(gradients[order], volume[order], h[order], grad_h[order],
                            stress_kbar[order], kappa_strain[order], kbar_kbar[order], c,
                            pick(grad_kbar), pick(local))
    first = starts[:-1]
    return tuple(np.add.reduceat(b, first, axis=0) for b in blocks)


if numba is not None:

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _grouped_coupled(gradients, volume, h, grad_h, stress_kbar, kappa_strain, kbar_kbar,
                         c, geometric, grad_kbar, local, order, starts, k_ul, k_lu,
                         k_ll):  # pragma: no cover - compiled; checked against numpy
        n_groups = starts.size - 1
        nn, d = gradients.shape[1], gradients.shape[2]
        nh = h.shape[1]
        for g in numba.prange(n_groups):
            gs = np.empty((nn, d))
            m = np.empty((d, d))
            for q in range(starts[g], starts[g + 1]):
                p = order[q]
                v = volume[p]
                coupled = False  # S = 0 at a point that does not flow: no K_ul
                for i in range(d):
                    for j in range(d):
                        coupled = coupled or stress_kbar[p, i, j] != 0.0
                if coupled:
                    for a in range(nn):
                        for i in range(d):
                            s = 0.0
                            for j in range(d):
                                s += gradients[p, a, j] * stress_kbar[p, i, j]
                            gs[a, i] = s * v
                for b in range(nh):
                    hb = h[p, b]
                    if coupled:
                        for a in range(nn):
                            for i in range(d):
                                k_ul[g, a * d + i, b] += gs[a, i] * hb
                    rb = 0.0
                    if geometric:
                        for j in range(d):
                            rb += c * grad_h[p, b, j] * grad_kbar[p, j]
                        rb += hb * local[p]
                    for k in range(d):
                        for l in range(d):
                            mk = -hb * kappa_strain[p, k, l]
                            if geometric:
                                mk -= c * (grad_h[p, b, k] * grad_kbar[p, l]
                                           + grad_kbar[p, k] * grad_h[p, b, l])
                                if k == l:
                                    mk += rb
                            m[k, l] = mk
                    for a in range(nn):
                        for k in range(d):
                            s = 0.0
                            for l in range(d):
                                s += m[k, l] * gradients[p, a, l]
                            k_lu[g, b, a * d + k] += v * s
                    for e in range(b, nh):  # (symmetric: the lower part below)
                        s = 0.0
                        for j in range(d):
                            s += grad_h[p, b, j] * grad_h[p, e, j]
                        k_ll[g, b, e] += v * (c * s + kbar_kbar[p] * hb * h[p, e])
            for b in range(nh):
                for e in range(b):
                    k_ll[g, b, e] = k_ll[g, e, b]


def grouped_coupled(gradients, volume, h, grad_h, stress_kbar, kappa_strain, kbar_kbar, c,
                    grad_kbar, local, order, starts, compiled: bool | None = None
                    ) -> tuple[Array, Array, Array]:
    """Group sums of K_ul, K_lu, K_ll (module docstring) over the points ``order`` split
    into groups at ``starts``: (n_groups, ne, nh), (n_groups, nh, ne), (n_groups, nh, nh).

    Args: those of :func:`coupled_blocks` (``grad_kbar`` and ``local`` None: small strain),
        ``order`` (M,) and ``starts`` (n_groups + 1,) int64, and ``compiled`` (None: numba
        when available).

    Returns:
        The three group-summed blocks.
    """
    n_groups = starts.size - 1
    if not use_compiled(n_groups, compiled, small=0):  # compiled at any size (with numba)
        return grouped_coupled_numpy(gradients, volume, h, grad_h, stress_kbar, kappa_strain,
                                     kbar_kbar, c, grad_kbar, local, order, starts)
    nn, d = gradients.shape[1], gradients.shape[2]
    nh = h.shape[1]
    ne = nn * d
    k_ul = np.zeros((n_groups, ne, nh))
    k_lu = np.zeros((n_groups, nh, ne))
    k_ll = np.zeros((n_groups, nh, nh))
    if n_groups == 0:
        return k_ul, k_lu, k_ll
    geometric = grad_kbar is not None
    n = volume.shape[0]
    contiguous = np.ascontiguousarray
    _grouped_coupled(contiguous(gradients), contiguous(volume), contiguous(h),
                     contiguous(grad_h), contiguous(stress_kbar), contiguous(kappa_strain),
                     contiguous(kbar_kbar), float(c), geometric,
                     contiguous(grad_kbar if geometric else np.zeros((n, d))),
                     contiguous(local if geometric else np.zeros(n)),
                     contiguous(order, dtype=np.int64), contiguous(starts, dtype=np.int64),
                     k_ul, k_lu, k_ll)
    return k_ul, k_lu, k_ll


def push_forward_numpy(increment_gradient: Array, grad_kbar: Array, grad_h: Array
                       ) -> tuple[Array, Array]:
    """Gradients in the configuration at the start of the step pushed to the current one,
    grad = dF^-T grad_n with dF = I + grad_n du (the readable reference of
    :func:`push_forward`).

    Args:
        increment_gradient: grad_n du per point (N, d, d).
        grad_kbar: grad_n kappa_bar (N, d).
        grad_h: the Hermite gradients grad_n h_b (N, nh, d).

    Returns:
        grad kappa_bar (N, d) and grad h_b (N, nh, d) in the current configuration (as row
        vectors: g dF^-1).
    """
    d = increment_gradient.shape[-1]
    inverse = np.linalg.inv(np.eye(d) + increment_gradient)
    return (grad_kbar[:, None, :] @ inverse)[:, 0], grad_h @ inverse


def push_forward(increment_gradient: Array, grad_kbar: Array, grad_h: Array,
                 compiled: bool | None = None) -> tuple[Array, Array]:
    """:func:`push_forward_numpy` as one compiled pass over the points (dF^-1 by its
    cofactors, d = 1, 2, 3); ``compiled`` None: numba when available.

    Raises:
        ConvergenceError: a point whose dF is singular (det dF = 0: the step inverted it; the
            load step is cut, as for the material update's inverted points).
    """
    n, d = grad_kbar.shape
    if not use_compiled(n, compiled, small=0):
        return push_forward_numpy(increment_gradient, grad_kbar, grad_h)
    grad = np.empty((n, d))
    grad_hc = np.empty(grad_h.shape)
    contiguous = np.ascontiguousarray
    bad = _push_forward(contiguous(increment_gradient), contiguous(grad_kbar),
                        contiguous(grad_h), grad, grad_hc)
    if bad >= 0:
        raise ConvergenceError(f"material point {bad} inverted in the step (det dF = 0); use "
                               "smaller load steps.")
    return grad, grad_hc


def micro_force_numpy(h: Array, grad_h: Array, grad_kbar: Array, kbar: Array, kappa: Array,
                      volume: Array, modulus: float, c: float) -> tuple[Array, Array]:
    """Each point's share of the micro-force residual and of its scale (the readable
    reference of :func:`micro_force`):

        r_pb = v (c grad h_b . grad kappa_bar + h_b H_chi (kappa_bar - kappa))
        s_pb = v (H_chi |h_b| (|kappa_bar| + |kappa|) + c |grad h_b| |grad kappa_bar|)

    Args:
        h: Hermite values (N, nh); grad_h (N, nh, d), grad_kbar (N, d): current gradients.
        kbar, kappa: kappa_bar and the local variable (N,); volume: v (N,).
        modulus: H_chi; c: the gradient coefficient.

    Returns:
        r (N, nh) and s (N, nh).
    """
    local = modulus * (kbar - kappa)
    r = volume[:, None] * (c * np.einsum("pbj,pj->pb", grad_h, grad_kbar) + h * local[:, None])
    s = volume[:, None] * (modulus * np.abs(h) * (np.abs(kbar) + np.abs(kappa))[:, None]
                           + c * np.linalg.norm(grad_h, axis=2)
                           * np.linalg.norm(grad_kbar, axis=1)[:, None])
    return r, s


def micro_force(h: Array, grad_h: Array, grad_kbar: Array, kbar: Array, kappa: Array,
                volume: Array, modulus: float, c: float, compiled: bool | None = None
                ) -> tuple[Array, Array]:
    """:func:`micro_force_numpy` as one compiled pass over the points; ``compiled`` None:
    numba when available."""
    n = volume.shape[0]
    if not use_compiled(n, compiled, small=0):
        return micro_force_numpy(h, grad_h, grad_kbar, kbar, kappa, volume, modulus, c)
    r = np.empty(h.shape)
    s = np.empty(h.shape)
    contiguous = np.ascontiguousarray
    _micro_force(contiguous(h), contiguous(grad_h), contiguous(grad_kbar), contiguous(kbar),
                 contiguous(kappa), contiguous(volume), float(modulus), float(c), r, s)
    return r, s


if numba is not None:

    @numba.njit(cache=True)
    def _inverse(a, out):  # pragma: no cover - compiled; checked against numpy
        """out = a^-1 for d = 1, 2, 3 by cofactors; returns det(a)."""
        d = a.shape[0]
        if d == 1:
            det = a[0, 0]
            if det != 0.0:
                out[0, 0] = 1.0 / det
            return det
        if d == 2:
            det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
            if det != 0.0:
                out[0, 0] = a[1, 1] / det
                out[0, 1] = -a[0, 1] / det
                out[1, 0] = -a[1, 0] / det
                out[1, 1] = a[0, 0] / det
            return det
        c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
        c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
        c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
        det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
        if det != 0.0:
            out[0, 0] = c00 / det
            out[1, 0] = c01 / det
            out[2, 0] = c02 / det
            out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
            out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
            out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
            out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
            out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
            out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
        return det

    @numba.njit(cache=True)
    def _push_forward(increment_gradient, grad_kbar, grad_h, grad,
                      grad_hc):  # pragma: no cover - compiled; checked against numpy
        n, d = grad_kbar.shape
        nh = grad_h.shape[1]
        df = np.empty((d, d))
        inverse = np.empty((d, d))
        for p in range(n):
            for i in range(d):
                for j in range(d):
                    df[i, j] = increment_gradient[p, i, j] + (1.0 if i == j else 0.0)
            if _inverse(df, inverse) == 0.0:
                return p
            for j in range(d):
                s = 0.0
                for i in range(d):
                    s += grad_kbar[p, i] * inverse[i, j]
                grad[p, j] = s
            for b in range(nh):
                for j in range(d):
                    s = 0.0
                    for i in range(d):
                        s += grad_h[p, b, i] * inverse[i, j]
                    grad_hc[p, b, j] = s
        return -1

    @numba.njit(cache=True)
    def _micro_force(h, grad_h, grad_kbar, kbar, kappa, volume, modulus, c, r,
                     s):  # pragma: no cover - compiled; checked against numpy
        n, nh = h.shape
        d = grad_kbar.shape[1]
        for p in range(n):
            v = volume[p]
            local = modulus * (kbar[p] - kappa[p])
            magnitude = modulus * (abs(kbar[p]) + abs(kappa[p]))
            g2 = 0.0
            for j in range(d):
                g2 += grad_kbar[p, j] * grad_kbar[p, j]
            g = np.sqrt(g2)
            for b in range(nh):
                dot = 0.0
                hb2 = 0.0
                for j in range(d):
                    dot += grad_h[p, b, j] * grad_kbar[p, j]
                    hb2 += grad_h[p, b, j] * grad_h[p, b, j]
                r[p, b] = v * (c * dot + h[p, b] * local)
                s[p, b] = v * (abs(h[p, b]) * magnitude + c * np.sqrt(hb2) * g)
