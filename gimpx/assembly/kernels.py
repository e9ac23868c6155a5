"""Compiled kernels for the hot path of a Newton iteration: stiffness values and residual.

Particles whose stencils start at the same grid node share all their dofs ("groups", about one
per cell). :func:`pair_stiffness` sums the particle stiffness (eq 14) over each group and adds
it straight onto the unique node pairs of the matrix's COO value array, in one pass without any
(N, ne, ne) or (G, ne, ne) array; :func:`force_vector` sums the internal force (eq 13) onto the
dofs in one pass. Each compiled kernel has a readable numpy reference that the tests compare it
with (:func:`grouped_stiffness_numpy` + :func:`sum_pairs_numpy`, :func:`particle_force_numpy`,
:func:`dof_vector_numpy`); the numpy path also serves problems below ``SMALL`` points and
installations without numba.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import (  # noqa: F401 - SMALL and PARALLEL re-exported
    PARALLEL,
    SMALL,
    numba,
    threads_for,
    use_compiled,
)
from gimpx.errors import GimpxError

CHUNK = 65536


def particle_stiffness(gradients, tangent, volume) -> npt.NDArray[np.float64]:
    """Particle stiffness (eq 14): v_p dS_a/dx_j A_ijkl dS_b/dx_l -> (N, nn*d, nn*d).

    Two batched matrix products (BLAS) instead of one five-index einsum; a tangent shared by
    all points (shape (1, d, d, d, d), e.g. linear elasticity) is contracted once as a matrix.
    """
    n, nn, d = gradients.shape
    if tangent.shape[0] == 1:
        # T[p, a, (i, k, l)] = sum_j G[p, a, j] A[i, j, k, l]
        a_j = np.ascontiguousarray(tangent[0].transpose(1, 0, 2, 3)).reshape(d, d * d * d)
        t = (gradients.reshape(n * nn, d) @ a_j).reshape(n, nn * d * d, d)
    else:
        t = np.einsum("paj,pijkl->paikl", gradients, tangent, optimize=True)
        t = t.reshape(n, nn * d * d, d)
    k = t @ gradients.transpose(0, 2, 1)  # (p, (a, i, k), b)
    k = k.reshape(n, nn, d, d, nn).transpose(0, 1, 2, 4, 3)  # (p, a, i, b, k)
    return (k * volume[:, None, None, None, None]).reshape(n, nn * d, nn * d)


def grouped_stiffness_numpy(gradients, tangent, volume, order, starts, chunk: int = CHUNK):
    """sum over each group of v_p G_aj A_ijkl G_bl (groups: ``order`` split at ``starts``)."""
    n, nn, d = gradients.shape
    n_groups = starts.size - 1
    group_of = np.repeat(np.arange(n_groups), np.diff(starts))  # group of order[i]
    out = np.zeros((n_groups, nn * d, nn * d))
    shared = tangent.shape[0] == 1
    for lo in range(0, n, chunk):
        idx = order[lo:lo + chunk]
        t = tangent if shared else tangent[idx]
        k = particle_stiffness(gradients[idx], t, volume[idx])
        g = group_of[lo:lo + chunk]
        first = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
        out[g[first]] += np.add.reduceat(k, first, axis=0)
    return out


# -- group sums scattered straight onto the unique node pairs ----------------------------------
#
# Groups are processed in slabs along the slowest lattice axis (two groups whose start nodes
# lie in slabs two or more apart share no node, so no node pair). :func:`pair_stiffness` and
# :func:`sum_pairs` zero their output, then run the slabs in ``SLAB_CHUNKS`` runs of
# consecutive slabs (:func:`slab_runs`): every run but its first slab, the runs in parallel,
# then the first slabs, without write conflicts. A run adds onto the pairs of one slab after
# the other, as a serial loop over the groups would, while they are in cache (an order of all
# even slabs, then all odd ones, touched every pair twice, half the matrix apart: 1.5x the time
# at 1e6 points, one thread), and the order of the additions depends on the slabs alone, not
# on the thread count. Per group the stiffness is formed in a small buffer laid out (a, i, k, b),
# b contiguous, then added onto its pairs.

#: the runs of consecutive slabs :func:`pair_stiffness` splits the slabs into (at least two
#: slabs each); a fixed number, so that the result does not depend on the thread count
SLAB_CHUNKS = 16


def slab_runs(n_slabs: int, chunks: int = SLAB_CHUNKS) -> tuple[int, int]:
    """The length of the runs of consecutive slabs (at least 2, so that the runs' first slabs
    lie two or more apart) and their number, for ``n_slabs`` slabs.

    Args:
        n_slabs: the number of slabs (:class:`gimpx.assembly.pattern.NodePairPattern`).
        chunks: the wanted number of runs.

    Returns:
        (length, count) with length * count >= n_slabs.
    """
    length = max(2, -(-n_slabs // max(chunks, 1)))
    return length, -(-n_slabs // length)


def shared_tangent_entries(tangent) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64],
                                             bool]:
    """The nonzero entries (m, 4), their values (m,) and the major symmetry
    (A_ijkl = A_klij) of a tangent shared by all points, shape (1, d, d, d, d)."""
    a = np.asarray(tangent[0], dtype=float)
    index = np.argwhere(a != 0.0).astype(np.int64)
    return np.ascontiguousarray(index), a[tuple(index.T)].copy(), bool(
        np.array_equal(a, a.transpose(2, 3, 0, 1)))


if numba is not None:

    @numba.njit(cache=True, fastmath=False)
    def _symmetric_group(tangent, order, lo, hi):  # pragma: no cover - compiled
        """Whether every point of order[lo:hi] has a major-symmetric tangent."""
        d = tangent.shape[1]
        for q in range(lo, hi):
            p = order[q]
            for i in range(d):
                for j in range(d):
                    for k in range(d):
                        for l in range(d):
                            if tangent[p, i, j, k, l] != tangent[p, k, l, i, j]:
                                return False
        return True

    @numba.njit(cache=True, fastmath=False)
    def _active_nodes(gradients, order, lo, hi, flag, act):  # pragma: no cover - compiled
        """The stencil nodes where some point of order[lo:hi] has a nonzero basis gradient,
        in increasing order, into act[:m]; returns m. Only their node pairs get a nonzero
        stiffness (eq 14 is bilinear in the gradients): a uGIMP domain inside one cell
        weighs 2 of its 3 nodes per axis."""
        nn, d = gradients.shape[1], gradients.shape[2]
        flag[:] = False
        for q in range(lo, hi):
            p = order[q]
            for a in range(nn):
                if not flag[a]:
                    for j in range(d):
                        if gradients[p, a, j] != 0.0:
                            flag[a] = True
                            break
        m = 0
        for a in range(nn):
            if flag[a]:
                act[m] = a
                m += 1
        return m

    @numba.njit(cache=True, fastmath=False)
    def _block_per_point(gradients, tangent, volume, order, lo, hi, sym, act, m, gt, buf):
        """buf[ia, i, k, ib] = sum_p v_p G_paj A_pijkl G_pbl over order[lo:hi] (eq 14), for
        the active nodes a = act[ia], b = act[ib] (:func:`_active_nodes`); with ``sym`` only
        ib >= ia (the rest follows from A_ijkl = A_klij)."""  # pragma: no cover
        d = gradients.shape[2]
        buf[:m, :, :, :m] = 0.0
        for q in range(lo, hi):
            p = order[q]
            v = volume[p]
            for ib in range(m):
                for l in range(d):
                    gt[l, ib] = gradients[p, act[ib], l]
            if d == 3:
                for ia in range(m):
                    a = act[ia]
                    b0 = ia if sym else 0
                    ga0, ga1 = v * gradients[p, a, 0], v * gradients[p, a, 1]
                    ga2 = v * gradients[p, a, 2]
                    g0, g1, g2 = gt[0, b0:m], gt[1, b0:m], gt[2, b0:m]
                    for i in range(3):
                        for k in range(3):
                            t0 = (ga0 * tangent[p, i, 0, k, 0] + ga1 * tangent[p, i, 1, k, 0]
                                  + ga2 * tangent[p, i, 2, k, 0])
                            t1 = (ga0 * tangent[p, i, 0, k, 1] + ga1 * tangent[p, i, 1, k, 1]
                                  + ga2 * tangent[p, i, 2, k, 1])
                            t2 = (ga0 * tangent[p, i, 0, k, 2] + ga1 * tangent[p, i, 1, k, 2]
                                  + ga2 * tangent[p, i, 2, k, 2])
                            row = buf[ia, i, k, b0:m]
                            for b in range(m - b0):
                                row[b] += t0 * g0[b] + t1 * g1[b] + t2 * g2[b]
                continue
            for ia in range(m):
                a = act[ia]
                b0 = ia if sym else 0
                w = m - b0  # (views from b0 and a loop from 0: numba then vectorises it)
                for i in range(d):
                    for k in range(d):
                        row = buf[ia, i, k, b0:m]
                        for l in range(d):
                            s = 0.0
                            for j in range(d):
                                s += gradients[p, a, j] * tangent[p, i, j, k, l]
                            s *= v
                            if s == 0.0:
                                continue
                            g = gt[l, b0:m]
                            for b in range(w):
                                row[b] += s * g[b]

    @numba.njit(cache=True, fastmath=False)
    def _block_shared(gradients, volume, order, lo, hi, nz_index, nz_value, sym, act, m, gt,
                      mom, buf):  # pragma: no cover - compiled
        """The same sum for a tangent shared by the group: first the moments
        mom[ia, j, l, ib] = sum_p v_p G_paj G_pbl, then buf = A_ijkl mom over A's nonzeros
        (active nodes only, as :func:`_block_per_point`)."""
        d = gradients.shape[2]
        mom[:m, :, :, :m] = 0.0
        for q in range(lo, hi):
            p = order[q]
            v = volume[p]
            for ib in range(m):
                for l in range(d):
                    gt[l, ib] = gradients[p, act[ib], l]
            for ia in range(m):
                a = act[ia]
                b0 = ia if sym else 0
                w = m - b0
                for j in range(d):
                    s = v * gradients[p, a, j]
                    if s == 0.0:
                        continue
                    for l in range(d):
                        row = mom[ia, j, l, b0:m]
                        g = gt[l, b0:m]
                        for b in range(w):
                            row[b] += s * g[b]
        buf[:m, :, :, :m] = 0.0
        for e in range(nz_index.shape[0]):
            i, j, k, l = nz_index[e, 0], nz_index[e, 1], nz_index[e, 2], nz_index[e, 3]
            c = nz_value[e]
            for ia in range(m):
                b0 = ia if sym else 0
                row = buf[ia, i, k, b0:m]
                src = mom[ia, j, l, b0:m]
                for b in range(m - b0):
                    row[b] += c * src[b]

    @numba.njit(cache=True, fastmath=False, inline="always")
    def _block_2d(gradients, tangent, volume, order, lo, hi, shared, sym, act, m,
                  blk):  # pragma: no cover - compiled
        """The 2D group stiffness in scalars: blk[ia, ib, 2 i + k] = sum_p v_p G_paj A_ijkl
        G_pbl (eq 14) for the active nodes a = act[ia], b = act[ib] (with ``sym`` only
        ib >= ia). A ``shared`` tangent (tangent[0]) is applied once to the moments
        M_jl = sum_p v_p G_paj G_pbl; a per-point tangent per point through
        T_ikl = v_p G_paj A_pijkl. Plain indexed loops: no array views in the loops over
        the few nodes of a stencil (the view-based loops of :func:`_block_shared` and
        :func:`_block_per_point` took 1.4-1.8x as long at 1e6 points). The moments are
        summed pair by pair over the group's points in four scalars (the points of a group,
        a few hundred bytes, stay in cache), not point by point into ``blk``: 0.85-0.9x the
        time at 1e6 points, with the same order of additions."""
        if shared:
            A = tangent[0]
            for ia in range(m):
                a = act[ia]
                for ib in range(ia if sym else 0, m):
                    b = act[ib]
                    m00, m01, m10, m11 = 0.0, 0.0, 0.0, 0.0
                    for q in range(lo, hi):
                        p = order[q]
                        v = volume[p]
                        s0, s1 = v * gradients[p, a, 0], v * gradients[p, a, 1]
                        g0, g1 = gradients[p, b, 0], gradients[p, b, 1]
                        m00 += s0 * g0
                        m01 += s0 * g1
                        m10 += s1 * g0
                        m11 += s1 * g1
                    for i in range(2):
                        for k in range(2):
                            blk[ia, ib, 2 * i + k] = (
                                A[i, 0, k, 0] * m00 + A[i, 0, k, 1] * m01
                                + A[i, 1, k, 0] * m10 + A[i, 1, k, 1] * m11)
            return
        for ia in range(m):
            for ib in range(m):
                for c in range(4):
                    blk[ia, ib, c] = 0.0
        for q in range(lo, hi):
            p = order[q]
            v = volume[p]
            for ia in range(m):
                a = act[ia]
                s0, s1 = v * gradients[p, a, 0], v * gradients[p, a, 1]
                t000 = s0 * tangent[p, 0, 0, 0, 0] + s1 * tangent[p, 0, 1, 0, 0]
                t001 = s0 * tangent[p, 0, 0, 0, 1] + s1 * tangent[p, 0, 1, 0, 1]
                t010 = s0 * tangent[p, 0, 0, 1, 0] + s1 * tangent[p, 0, 1, 1, 0]
                t011 = s0 * tangent[p, 0, 0, 1, 1] + s1 * tangent[p, 0, 1, 1, 1]
                t100 = s0 * tangent[p, 1, 0, 0, 0] + s1 * tangent[p, 1, 1, 0, 0]
                t101 = s0 * tangent[p, 1, 0, 0, 1] + s1 * tangent[p, 1, 1, 0, 1]
                t110 = s0 * tangent[p, 1, 0, 1, 0] + s1 * tangent[p, 1, 1, 1, 0]
                t111 = s0 * tangent[p, 1, 0, 1, 1] + s1 * tangent[p, 1, 1, 1, 1]
                for ib in range(ia if sym else 0, m):
                    b = act[ib]
                    g0, g1 = gradients[p, b, 0], gradients[p, b, 1]
                    blk[ia, ib, 0] += t000 * g0 + t001 * g1
                    blk[ia, ib, 1] += t010 * g0 + t011 * g1
                    blk[ia, ib, 2] += t100 * g0 + t101 * g1
                    blk[ia, ib, 3] += t110 * g0 + t111 * g1

    @numba.njit(cache=True, fastmath=False, inline="always")
    def _scatter_2d(position, g, blk, sym, act, m, base, row_length, csr,
                    out):  # pragma: no cover - compiled
        """Add the 2D group blocks of :func:`_block_2d` onto their pairs (as
        :func:`_scatter_block`; with ``sym`` the block (b, a) as the transpose of (a, b))."""
        for ia in range(m):
            a = act[ia]
            for ib in range(ia if sym else 0, m):
                b = act[ib]
                k00, k01 = blk[ia, ib, 0], blk[ia, ib, 1]
                k10, k11 = blk[ia, ib, 2], blk[ia, ib, 3]
                o, w = _place(position[g, a, b], 2, base, row_length, csr)
                out[o] += k00
                out[o + 1] += k01
                out[o + w] += k10
                out[o + w + 1] += k11
                if sym and ib > ia:
                    o, w = _place(position[g, b, a], 2, base, row_length, csr)
                    out[o] += k00
                    out[o + w] += k01
                    out[o + 1] += k10
                    out[o + w + 1] += k11

    @numba.njit(cache=True, fastmath=False, inline="always")
    def _groups_2d(g_lo, g_hi, gradients, tangent, volume, order, starts, position, shared,
                   sym, base, row_length, csr, out, flag, act,
                   blk):  # pragma: no cover - compiled
        """The 2D groups g_lo:g_hi formed (:func:`_block_2d`) and added onto their pairs
        (:func:`_scatter_2d`), one after the other. Inlined, so that flags passed as
        constants fold their branches out of the loops over the nodes (a shared symmetric
        tangent into the CSR values: 0.85-0.9x the time of the same loop with the flags as
        values, 1e6 points). Returns the number of groups with a nonzero gradient at a node
        outside the pattern (:func:`_outside`), which are left out."""
        outside = 0
        for g in range(g_lo, g_hi):
            lo, hi = starts[g], starts[g + 1]
            m = _active_nodes(gradients, order, lo, hi, flag, act)
            if _outside(position, g, act, m):
                outside += 1
                continue
            sym_g = sym and (shared or _symmetric_group(tangent, order, lo, hi))
            _block_2d(gradients, tangent, volume, order, lo, hi, shared, sym_g, act, m, blk)
            _scatter_2d(position, g, blk, sym_g, act, m, base, row_length, csr, out)
        return outside

    @numba.njit(cache=True, fastmath=False, inline="always")
    def _outside(position, g, act, m):  # pragma: no cover - compiled
        """Whether a node act[:m] of group g lies outside the pattern (its diagonal pair,
        marked for every node the group weighs, has position -1)."""
        for ia in range(m):
            if position[g, act[ia], act[ia]] < 0:
                return True
        return False

    @numba.njit(cache=True, fastmath=False, inline="always")
    def _place(r, d, base, row_length, csr):  # pragma: no cover - compiled
        """Where pair r's (i, k) entry lies in the flat output: at start + i * stride + k
        (pair blocks: r d^2 + i d + k; CSR values: base[r] + i row_length[r] + k)."""
        if csr:
            return base[r], row_length[r]
        return r * d * d, d

    @numba.njit(cache=True, fastmath=False)
    def _scatter_block(position, g, buf, sym, act, m, base, row_length, csr,
                       out):  # pragma: no cover - compiled
        """Add a group's buffer onto its active node pairs (a, b) = (act[ia], act[ib]),
        entry (i, k) of pair r = position[g, a, b] at out[start + i * stride + k]
        (:func:`_place`: the pair blocks (n_pairs, d, d) flat, or the CSR values); the d x d
        block written out for d = 2 and 3 (half the time of the loops). The other pairs of
        the group receive only zeros and are left alone."""
        d = buf.shape[1]
        if d == 2:
            for ia in range(m):
                a = act[ia]
                for ib in range(ia if sym else 0, m):
                    b = act[ib]
                    o, w = _place(position[g, a, b], 2, base, row_length, csr)
                    out[o] += buf[ia, 0, 0, ib]
                    out[o + 1] += buf[ia, 0, 1, ib]
                    out[o + w] += buf[ia, 1, 0, ib]
                    out[o + w + 1] += buf[ia, 1, 1, ib]
                    if sym and ib > ia:
                        o, w = _place(position[g, b, a], 2, base, row_length, csr)
                        out[o] += buf[ia, 0, 0, ib]
                        out[o + w] += buf[ia, 0, 1, ib]
                        out[o + 1] += buf[ia, 1, 0, ib]
                        out[o + w + 1] += buf[ia, 1, 1, ib]
            return
        if d == 3:
            for ia in range(m):
                a = act[ia]
                for ib in range(ia if sym else 0, m):
                    b = act[ib]
                    o, w = _place(position[g, a, b], 3, base, row_length, csr)
                    o1, o2 = o + w, o + 2 * w
                    out[o] += buf[ia, 0, 0, ib]
                    out[o + 1] += buf[ia, 0, 1, ib]
                    out[o + 2] += buf[ia, 0, 2, ib]
                    out[o1] += buf[ia, 1, 0, ib]
                    out[o1 + 1] += buf[ia, 1, 1, ib]
                    out[o1 + 2] += buf[ia, 1, 2, ib]
                    out[o2] += buf[ia, 2, 0, ib]
                    out[o2 + 1] += buf[ia, 2, 1, ib]
                    out[o2 + 2] += buf[ia, 2, 2, ib]
                    if sym and ib > ia:
                        o, w = _place(position[g, b, a], 3, base, row_length, csr)
                        o1, o2 = o + w, o + 2 * w
                        out[o] += buf[ia, 0, 0, ib]
                        out[o1] += buf[ia, 0, 1, ib]
                        out[o2] += buf[ia, 0, 2, ib]
                        out[o + 1] += buf[ia, 1, 0, ib]
                        out[o1 + 1] += buf[ia, 1, 1, ib]
                        out[o2 + 1] += buf[ia, 1, 2, ib]
                        out[o + 2] += buf[ia, 2, 0, ib]
                        out[o1 + 2] += buf[ia, 2, 1, ib]
                        out[o2 + 2] += buf[ia, 2, 2, ib]
            return
        for ia in range(m):
            a = act[ia]
            for ib in range(ia if sym else 0, m):
                b = act[ib]
                o, w = _place(position[g, a, b], d, base, row_length, csr)
                for i in range(d):
                    for k in range(d):
                        out[o + i * w + k] += buf[ia, i, k, ib]
                if sym and ib > ia:
                    o, w = _place(position[g, b, a], d, base, row_length, csr)
                    for i in range(d):
                        for k in range(d):
                            out[o + k * w + i] += buf[ia, i, k, ib]

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _pair_stiffness(gradients, tangent, volume, order, starts, position, slabs,
                        length, n_runs, nz_index, nz_value, shared, sym, base, row_length,
                        csr, out):  # pragma: no cover - compiled
        """The group sums scattered onto the pairs, ``out`` flat (:func:`_scatter_block`): the
        pair blocks or (``csr``) the CSR values, zeroed first; the slabs in runs of
        ``length`` (:func:`slab_runs`): in parallel every run but its first slab, then the
        runs' first slabs. Returns the number of groups left out because a node where they
        have a nonzero gradient lies outside the pattern."""
        nn, d = gradients.shape[1], gradients.shape[2]
        out[:] = 0.0
        n_slabs = slabs.shape[0]
        outside = np.zeros(n_runs, dtype=np.int64)  # (per run: no reduction variable)
        for phase in range(2):
            for c in numba.prange(n_runs):
                s_lo = c * length + (1 if phase == 0 else 0)
                s_hi = min(c * length + (length if phase == 0 else 1), n_slabs)
                if s_lo >= s_hi:
                    continue
                gt = np.empty((d, nn))
                mom = np.empty((nn, d, d, nn))
                buf = np.empty((nn, d, d, nn))
                flag = np.empty(nn, dtype=np.bool_)
                act = np.empty(nn, dtype=np.int64)
                blk = np.empty((nn, nn, 4))
                g_lo, g_hi = slabs[s_lo, 0], slabs[s_hi - 1, 1]
                if d == 2:  # (the usual flags as constants: their branches fold away)
                    if shared and sym and csr:
                        outside[c] += _groups_2d(
                            g_lo, g_hi, gradients, tangent, volume, order, starts,
                            position, True, True, base, row_length, True, out, flag,
                            act, blk)
                    elif csr:
                        outside[c] += _groups_2d(
                            g_lo, g_hi, gradients, tangent, volume, order, starts,
                            position, shared, sym, base, row_length, True, out, flag,
                            act, blk)
                    else:
                        outside[c] += _groups_2d(
                            g_lo, g_hi, gradients, tangent, volume, order, starts,
                            position, shared, sym, base, row_length, False, out, flag,
                            act, blk)
                    continue
                for g in range(g_lo, g_hi):
                    lo, hi = starts[g], starts[g + 1]
                    m = _active_nodes(gradients, order, lo, hi, flag, act)
                    if _outside(position, g, act, m):
                        outside[c] += 1
                    elif shared:
                        _block_shared(gradients, volume, order, lo, hi, nz_index, nz_value,
                                      sym, act, m, gt, mom, buf)
                        _scatter_block(position, g, buf, sym, act, m, base, row_length, csr,
                                       out)
                    else:
                        sym_g = sym and _symmetric_group(tangent, order, lo, hi)
                        _block_per_point(gradients, tangent, volume, order, lo, hi, sym_g, act,
                                         m, gt, buf)
                        _scatter_block(position, g, buf, sym_g, act, m, base, row_length, csr,
                                       out)
        return outside.sum()

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _scatter_groups(k_groups, position, slabs, length, n_runs,
                        out):  # pragma: no cover - compiled
        """Group matrices (G, nn*d, nn*d) summed onto the unique pairs (n_pairs, d, d), the
        slabs in runs as :func:`_pair_stiffness`; returns the number of nonzero entries on
        pairs outside the pattern (position -1), which are left out."""
        nn, d = position.shape[1], out.shape[1]
        out[:] = 0.0
        n_slabs = slabs.shape[0]
        outside = np.zeros(n_runs, dtype=np.int64)  # (per run: no reduction variable)
        for phase in range(2):
            for c in numba.prange(n_runs):
                s_lo = c * length + (1 if phase == 0 else 0)
                s_hi = min(c * length + (length if phase == 0 else 1), n_slabs)
                if s_lo >= s_hi:
                    continue
                for g in range(slabs[s_lo, 0], slabs[s_hi - 1, 1]):
                    for a in range(nn):
                        for b in range(nn):
                            r = position[g, a, b]
                            if r < 0:
                                for i in range(d):
                                    for k in range(d):
                                        if k_groups[g, a * d + i, b * d + k] != 0.0:
                                            outside[c] += 1
                                continue
                            for i in range(d):
                                for k in range(d):
                                    out[r, i, k] += k_groups[g, a * d + i, b * d + k]
        return outside.sum()

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _particle_force(gradients, stress, volume, out):  # pragma: no cover - compiled
        n, nn, d = gradients.shape
        for p in numba.prange(n):
            v = volume[p]
            for a in range(nn):
                for i in range(d):
                    s = 0.0
                    for j in range(d):
                        s += gradients[p, a, j] * (stress[p, i, j] * v)
                    out[p, a * d + i] = s

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _dof_vector(local, dofs, buffers, out):  # pragma: no cover - compiled
        """out[dofs[p, e]] += local[p, e] over all p: points split into one contiguous chunk
        per row of ``buffers`` (per thread), summed at the end."""
        n, m = local.shape
        chunks, n_dofs = buffers.shape
        for c in numba.prange(chunks):
            for r in range(n_dofs):
                buffers[c, r] = 0.0
            for p in range(c * n // chunks, (c + 1) * n // chunks):
                for e in range(m):
                    buffers[c, dofs[p, e]] += local[p, e]
        for r in numba.prange(n_dofs):
            s = 0.0
            for c in range(chunks):
                s += buffers[c, r]
            out[r] = s

    @numba.njit(parallel=True, cache=True, fastmath=False)
    def _force_vector(gradients, stress, volume, dofs, buffers, out):  # pragma: no cover
        """The internal force (eq 13) of each point summed straight onto its dofs, in one pass:
        out[dof(p, a, i)] += v_p sigma_ij G_paj (chunks as in :func:`_dof_vector`); ``dofs``
        holds the stencil dofs (N, nn d), or the stencil nodes (N, nn), dof n d + i."""
        n, nn, d = gradients.shape
        chunks, n_dofs = buffers.shape
        by_node = dofs.shape[1] == nn
        for c in numba.prange(chunks):
            for r in range(n_dofs):
                buffers[c, r] = 0.0
            for p in range(c * n // chunks, (c + 1) * n // chunks):
                v = volume[p]
                for a in range(nn):
                    for i in range(d):
                        s = 0.0
                        for j in range(d):
                            s += gradients[p, a, j] * (stress[p, i, j] * v)
                        r = dofs[p, a] * d + i if by_node else dofs[p, a * d + i]
                        buffers[c, r] += s
        for r in numba.prange(n_dofs):
            s = 0.0
            for c in range(chunks):
                s += buffers[c, r]
            out[r] = s


def _outside_pattern(count: int) -> GimpxError:
    """The error of group matrices with nonzero blocks on node pairs outside the pattern."""
    return GimpxError(
        f"{count} nonzero entries of the group matrices couple stencil nodes where no point "
        "of the group has a nonzero weight or gradient, which the matrix pattern leaves out "
        "(Stencil.active): a term's group matrices must vanish there, as every product of "
        "the points' weights and gradients does.")


def sum_pairs_numpy(k_groups, position, out) -> npt.NDArray[np.float64]:
    """Group matrices (G, nn*d, nn*d) summed onto the unique pairs: out[position[g, a, b]]
    (n_pairs, d, d) = sum of the (a, b) node blocks (one ``bincount`` per component); the
    blocks of pairs outside the pattern (position -1) must be zero.

    Raises:
        GimpxError: a nonzero block outside the pattern.
    """
    g, ne, _ = k_groups.shape
    nn = position.shape[1]
    d = ne // nn
    blocks = k_groups.reshape(g, nn, d, nn, d)
    where = position.ravel()
    inside = where >= 0
    outside = int(np.count_nonzero(blocks.transpose(0, 1, 3, 2, 4).reshape(-1, d * d)[~inside]))
    if outside:
        raise _outside_pattern(outside)
    for i in range(d):
        for k in range(d):
            out[:, i, k] = np.bincount(where[inside],
                                       weights=blocks[:, :, i, :, k].ravel()[inside],
                                       minlength=out.shape[0])
    return out


def sum_pairs(k_groups, position, slabs, out,
              compiled: bool | None = None) -> npt.NDArray[np.float64]:
    """:func:`sum_pairs_numpy`, compiled (slab-parallel) for large problems.

    Raises:
        GimpxError: a nonzero block outside the pattern.
    """
    if not use_compiled(k_groups.shape[0] * 4, compiled):
        return sum_pairs_numpy(k_groups, position, out)
    with threads_for(k_groups.shape[0] * 4, PARALLEL):
        length, n_runs = slab_runs(slabs.shape[0])
        outside = _scatter_groups(np.ascontiguousarray(k_groups), position, slabs, length,
                                  n_runs, out)
    if outside:
        raise _outside_pattern(int(outside))
    return out


def pair_stiffness(gradients, tangent, volume, order, starts, position, slabs, out,
                   compiled: bool | None = None, csr=None) -> npt.NDArray[np.float64]:
    """The particle stiffness (eq 14) summed over each group and onto the unique node pairs,
    written into ``out`` in one pass.

    ``position[g, a, b]`` is the pair of group g's node block (a, b); ``slabs`` (S, 2) holds
    per slab its group range (:class:`NodePairPattern`): runs of consecutive slabs run in
    parallel, each in order but its first slab, then the runs' first slabs (:func:`slab_runs`).
    A shared tangent (1, d, d, d, d) is contracted once per group with the group's
    moments sum_p v_p G_paj G_pbl, over its nonzero entries only; with A_ijkl = A_klij (per
    group, for a per-point tangent) only the blocks b >= a are formed and the rest mirrored.
    Without numba, or below ``SMALL`` points, the numpy reference
    (:func:`grouped_stiffness_numpy` + :func:`sum_pairs_numpy`) does the same.

    Args:
        gradients: the basis gradients at the points (N, nn, d).
        tangent: dsigma/deps (N or 1, d, d, d, d).
        volume: the point volumes (N,).
        order, starts: the points in group order (N,) and the group starts (G + 1,).
        position, slabs: as above (:class:`NodePairPattern`).
        out: the pair blocks (n_pairs, d, d), or with ``csr`` the CSR values (nnz,).
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size.
        csr: None, or (base, row_length) of the pairs (:func:`csr_pattern`): pair r's (i, k)
            entry is then out[base[r] + i row_length[r] + k] and every other entry is zeroed
            (in one pass, without the pair blocks).

    Returns:
        ``out``.

    Raises:
        GimpxError: a nonzero gradient at a node outside the pattern (the compiled kernel; the
            numpy reference's group matrices are refused by :func:`sum_pairs_numpy`).
    """
    d = gradients.shape[2]
    if not use_compiled(gradients.shape[0], compiled):
        k = grouped_stiffness_numpy(gradients, tangent, volume, order, starts)
        if csr is None:
            return sum_pairs_numpy(k, position, out)
        blocks = sum_pairs_numpy(k, position, np.empty((csr[0].size, d, d)))
        out[:] = 0.0
        comp = np.arange(d)
        where = csr[0][:, None, None] + comp[:, None] * csr[1][:, None, None] + comp
        out[where.ravel()] = blocks.ravel()
        return out
    tangent = np.ascontiguousarray(tangent, dtype=float)
    shared = tangent.shape[0] == 1
    if shared:
        nz_index, nz_value, sym = shared_tangent_entries(tangent)
    else:
        nz_index, nz_value, sym = np.zeros((0, 4), np.int64), np.zeros(0), True
    if csr is None:
        base = row_length = np.zeros(0, dtype=np.int64)
    else:
        base, row_length = csr
    flat = out.reshape(-1)
    if not np.shares_memory(flat, out):  # pragma: no cover - callers pass contiguous arrays
        raise ValueError("pair_stiffness needs a contiguous output array")
    with threads_for(gradients.shape[0], PARALLEL):
        length, n_runs = slab_runs(slabs.shape[0])
        outside = _pair_stiffness(
            np.ascontiguousarray(gradients), tangent, np.ascontiguousarray(volume), order,
            starts, position, slabs, length, n_runs, nz_index, nz_value, shared, sym, base,
            row_length, csr is not None, flat)
    if outside:
        raise GimpxError(
            f"{outside} stencil group(s) have a nonzero basis gradient at a node outside the "
            "matrix pattern, which holds the nodes the stencil's points weigh "
            "(Stencil.active): assemble with the assembler of the stencil these gradients "
            "come from.")
    return out


def particle_force_numpy(gradients, stress, volume) -> npt.NDArray[np.float64]:
    """Internal force per particle and stencil dof: v_p sigma_ij dS_a/dx_j -> (N, nn*d)."""
    n, nn, d = gradients.shape
    f = np.zeros((n, nn, d))
    for i in range(d):  # d^2 fused multiply-adds over (N, nn): ~10x an einsum here
        for j in range(d):
            f[:, :, i] += gradients[:, :, j] * (stress[:, i, j] * volume)[:, None]
    return f.reshape(n, nn * d)


def particle_force(gradients, stress, volume,
                   compiled: bool | None = None) -> npt.NDArray[np.float64]:
    """:func:`particle_force_numpy` as one compiled, parallel pass for large problems."""
    if not use_compiled(gradients.shape[0], compiled):
        return particle_force_numpy(gradients, stress, volume)
    n, nn, d = gradients.shape
    out = np.empty((n, nn * d))
    with threads_for(n, PARALLEL):
        _particle_force(np.ascontiguousarray(gradients), np.ascontiguousarray(stress),
                        np.ascontiguousarray(volume), out)
    return out


def dof_vector_numpy(local, dofs, n_dofs: int) -> npt.NDArray[np.float64]:
    """Particle vectors (N, ne) summed onto their dofs ``dofs`` (N, ne): one ``bincount``."""
    return np.bincount(dofs.ravel(), weights=local.ravel(), minlength=n_dofs)


def dof_vector(local, dofs, n_dofs: int, compiled: bool | None = None) -> npt.NDArray[np.float64]:
    """:func:`dof_vector_numpy`, compiled: the points in one contiguous chunk per thread,
    each summed into its own nodal buffer, then the buffers added."""
    if not use_compiled(local.shape[0], compiled):
        return dof_vector_numpy(local, dofs, n_dofs)
    out = np.empty(n_dofs)
    with threads_for(local.shape[0], PARALLEL) as threads:
        buffers = np.empty((threads, n_dofs))
        _dof_vector(np.ascontiguousarray(local, dtype=float), np.ascontiguousarray(dofs),
                    buffers, out)
    return out


def force_vector(gradients, stress, volume, dofs, n_dofs: int,
                 compiled: bool | None = None) -> npt.NDArray[np.float64]:
    """The internal force (eq 13) summed onto the dofs (n_dofs,): :func:`particle_force`
    then :func:`dof_vector` fused into one compiled pass, without the (N, nn*d) array.

    Args:
        gradients: the basis gradients at the points (N, nn, d).
        stress: the stresses (N, d, d) (or their d x d block of (N, 3, 3)).
        volume: the point volumes (N,).
        dofs: the stencil dofs (N, nn d), or the stencil nodes (N, nn), whose component i
            is the dof n d + i.
        n_dofs: the number of dofs.
        compiled: True / False to force the compiled kernel / the numpy reference; None
            chooses by size.

    Returns:
        (n_dofs,).
    """
    n, nn, d = gradients.shape
    if not use_compiled(n, compiled):
        if dofs.shape[1] == nn and d > 1:  # the nodes: their dofs
            dofs = (dofs[:, :, None] * d + np.arange(d)).reshape(n, nn * d)
        return dof_vector_numpy(particle_force_numpy(gradients, stress, volume), dofs, n_dofs)
    out = np.empty(n_dofs)
    with threads_for(n, PARALLEL) as threads:
        buffers = np.empty((threads, n_dofs))
        _force_vector(np.ascontiguousarray(gradients), np.ascontiguousarray(stress),
                      np.ascontiguousarray(volume), np.ascontiguousarray(dofs), buffers, out)
    return out
