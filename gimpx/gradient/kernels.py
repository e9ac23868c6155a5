"""Group sums of the coupled blocks of gradient plasticity (seed eqs 30-32).

Particles whose displacement stencils start at the same grid node and that lie in the same
cell of the Hermite field share all their dofs, the ne displacement dofs and the nh = 4^d
multiplier dofs, so their blocks K_ul (ne, nh), K_lu (nh, ne) and K_ll (nh, nh) can be summed
before PETSc sees them: one block per group (about one per cell) instead of one per particle.
With numba the sums run as one compiled pass, parallel over groups, and no per-particle
(N, ne, nh) array is formed; without numba the same sums are done with numpy
(:func:`grouped_coupled_numpy`, the readable reference built on
:func:`coupled_blocks`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import numba, use_compiled  # numba is None without it

Array = npt.NDArray[np.float64]


def coupled_blocks(gradients, volume, h, lap_h, stress_kappa, yield_strain, yield_kappa, c,
                   grad_h=None, h_mean=None, yield_kappa_mean=None):
    """Particle blocks of the coupled system (seed eqs 30-32):
    K_ul = v G_aj S_ij h_b, K_lu = -v h_b F_kl G_al, K_ll = -v h_b (f_k h_c + c p_c),
    with S = dsigma/dkappa, F = df/deps, f_k = df/dkappa and c (scalar or per point: zero at
    elastic points); shapes (N, ne, nh), (N, nh, ne), (N, nh, nh). With the cell-mean plastic
    strain in the elastic law (``h_mean``: the cell mean of h, ``yield_kappa_mean`` = df/d
    mean kappa; gimpx.gradient.cell_mean) K_ul = v G S h_mean and K_ll gains
    -v h_b f_km h_mean_c."""
    n, nn, d = gradients.shape
    gs = np.einsum("paj,pij->pai", gradients, stress_kappa).reshape(n, nn * d)
    fg = np.einsum("pkl,pal->pak", yield_strain, gradients).reshape(n, nn * d)
    hv = h * volume[:, None]
    hm = h if h_mean is None else h_mean
    k_ul = gs[:, :, None] * (hm * volume[:, None])[:, None, :]
    k_lu = -hv[:, :, None] * fg[:, None, :]
    c = np.broadcast_to(np.asarray(c, dtype=float), (n,))
    dk_terms = yield_kappa[:, None] * h
    if yield_kappa_mean is not None:
        dk_terms = dk_terms + yield_kappa_mean[:, None] * hm
    if grad_h is None:  # the Laplacian form: K_ll = -v h (f_k h + c p)
        k_ll = -np.einsum("pb,pc->pbc", h, dk_terms + c[:, None] * lap_h)
    else:  # integrated by parts: K_ll = v (-f_k h h + c grad h . grad h)
        k_ll = -np.einsum("pb,pc->pbc", h, dk_terms)
        k_ll += c[:, None, None] * np.einsum("pbj,pcj->pbc", grad_h, grad_h)
    k_ll *= volume[:, None, None]
    return k_ul, k_lu, k_ll


def grouped_coupled_numpy(gradients, volume, h, lap_h, stress_kappa, yield_strain,
                          yield_kappa, c, grad_h, order, starts, h_mean=None,
                          yield_kappa_mean=None) -> tuple[Array, Array, Array]:
    """Sums over each group (``order`` split at ``starts``) of the particle blocks of
    :func:`coupled_blocks` (``grad_h`` None: the Laplacian form)."""
    c = np.broadcast_to(np.asarray(c, dtype=float), volume.shape)

    def pick(a):
        return None if a is None else a[order]

    blocks = coupled_blocks(gradients[order], volume[order], h[order], lap_h[order],
                            stress_kappa[order], yield_strain[order], yield_kappa[order],
                            c[order], pick(grad_h), pick(h_mean), pick(yield_kappa_mean))
    first = starts[:-1]
    return tuple(np.add.reduceat(b, first, axis=0) for b in blocks)


if numba is not None:

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _grouped_coupled(gradients, volume, h, lap_h, stress_kappa, yield_strain, yield_kappa,
                         c, grad_h, by_parts, h_mean, yield_kappa_mean, order, starts, k_ul,
                         k_lu, k_ll):  # pragma: no cover - compiled; checked against numpy
        n_groups = starts.size - 1
        nn, d = gradients.shape[1], gradients.shape[2]
        nh = h.shape[1]
        ne = nn * d
        for g in numba.prange(n_groups):
            gs = np.empty(ne)
            fg = np.empty(ne)
            for q in range(starts[g], starts[g + 1]):
                p = order[q]
                v = volume[p]
                for a in range(nn):
                    for i in range(d):
                        s, f = 0.0, 0.0
                        for j in range(d):
                            s += gradients[p, a, j] * stress_kappa[p, i, j]
                            f += yield_strain[p, i, j] * gradients[p, a, j]
                        gs[a * d + i] = s * v
                        fg[a * d + i] = f * v
                fk, fkm, cp = yield_kappa[p], yield_kappa_mean[p], c[p]
                for b in range(nh):
                    hb, hmb = h[p, b], h_mean[p, b]
                    for e in range(ne):
                        k_ul[g, e, b] += gs[e] * hmb
                        k_lu[g, b, e] -= hb * fg[e]
                    for e in range(nh):
                        dk = fk * h[p, e] + fkm * h_mean[p, e]
                        if by_parts:
                            s = 0.0
                            for j in range(d):
                                s += grad_h[p, b, j] * grad_h[p, e, j]
                            k_ll[g, b, e] += v * (cp * s - hb * dk)
                        else:
                            k_ll[g, b, e] -= v * hb * (dk + cp * lap_h[p, e])


def grouped_coupled(gradients, volume, h, lap_h, stress_kappa, yield_strain, yield_kappa, c,
                    grad_h, order, starts, h_mean=None, yield_kappa_mean=None,
                    compiled: bool | None = None) -> tuple[Array, Array, Array]:
    """Group sums of K_ul, K_lu, K_ll (eqs 30-32) over the particles ``order`` split into
    groups at ``starts``: (n_groups, ne, nh), (n_groups, nh, ne), (n_groups, nh, nh).
    ``c`` is a scalar or per point; ``grad_h`` None selects the Laplacian form of K_ll;
    ``h_mean``, ``yield_kappa_mean``: the cell-mean terms of :func:`coupled_blocks`."""
    n_groups = starts.size - 1
    if not use_compiled(n_groups, compiled, small=0):  # compiled at any size (with numba)
        return grouped_coupled_numpy(gradients, volume, h, lap_h, stress_kappa, yield_strain,
                                     yield_kappa, c, grad_h, order, starts, h_mean,
                                     yield_kappa_mean)
    nn, d = gradients.shape[1], gradients.shape[2]
    nh = h.shape[1]
    ne = nn * d
    k_ul = np.zeros((n_groups, ne, nh))
    k_lu = np.zeros((n_groups, nh, ne))
    k_ll = np.zeros((n_groups, nh, nh))
    if n_groups == 0:
        return k_ul, k_lu, k_ll
    by_parts = grad_h is not None
    grad = np.ascontiguousarray(grad_h if by_parts else np.zeros((1, nh, d)))
    c = np.ascontiguousarray(np.broadcast_to(np.asarray(c, dtype=float), volume.shape))
    _grouped_coupled(np.ascontiguousarray(gradients), np.ascontiguousarray(volume),
                     np.ascontiguousarray(h), np.ascontiguousarray(lap_h),
                     np.ascontiguousarray(stress_kappa), np.ascontiguousarray(yield_strain),
                     np.ascontiguousarray(yield_kappa), c, grad, by_parts,
                     np.ascontiguousarray(h if h_mean is None else h_mean),
                     np.ascontiguousarray(np.zeros(volume.shape) if yield_kappa_mean is None
                                          else yield_kappa_mean),
                     np.ascontiguousarray(order, dtype=np.int64),
                     np.ascontiguousarray(starts, dtype=np.int64), k_ul, k_lu, k_ll)
    return k_ul, k_lu, k_ll
