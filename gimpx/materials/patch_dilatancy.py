"""Drucker-Prager with its plastic dilatancy averaged over B-bar's patches (dilatant locking).

Why. With several points per cell, associated (dilatant) flow locks on Q1-like grids even with
B-bar: at the limit load the elastic strains are stationary, so every plastic point imposes
its own constraint tr(d eps) = eta_bar sqrt(2) |d e| (the dilatancy), and B-bar, which
averages only tr(d eps) over the patch, leaves one constraint per point (four per cell with
2 x 2 points), because the right-hand side |d e| is the point's own. Averaging the plastic
volume change as well leaves one constraint per patch: avg(tr d eps) = eta_bar avg(Dg)
(with one point per patch both are the local return).

What. For the points of one B-bar patch g (a stencil group) with volumes v_j, the plastic
volumetric strain of the step is the same at every point of the patch, eta_bar D_g, with

    D_g = sum_j v_j Dg_j / sum_j v_j,

the volume mean of the points' plastic multipliers (elastic points contribute Dg = 0 and take
the patch's dilatancy too, as with a pressure constant on the patch). Each point keeps its own
deviatoric return. With the trial state of the point (s_tr, p_tr; module
:mod:`gimpx.materials.drucker_prager`) the point's stress is

    s_j = s_tr_j (1 - G Dg_j / sqrt(J2_tr_j)),     p_j = p_tr_j - K eta_bar D_g,

and its consistency on the branch of its cohesion (slope S_j: H, or 0 on the residual)

    sqrt(J2_tr_j) + eta (p_tr_j - K eta_bar D_g) - xi c_start_j = (G + xi^2 S_j) Dg_j,

with Dg_j = 0 where the left side is negative (Kuhn-Tucker at every point). D_g then solves one
scalar equation per patch, r(D) = D - sum_j w_j Dg_j(D) = 0 (w_j = v_j / sum v), increasing
and piecewise linear in D: safeguarded Newton from D = 0 (bracket [0, sum_j w_j Dg_j(0)]),
exact once the active set and the branches settle. A point whose deviatoric return would
overshoot the apex (sqrt(J2_tr) < G Dg_j) is returned locally (the apex return of
:class:`gimpx.DruckerPrager`) and leaves its patch's mean; the others re-solve.

Tangent. Differentiating, with n_j the unit deviatoric trial strain, den_j = G + xi^2 S_j and
M_g = 1 + K eta eta_bar sum_{j plastic} w_j / den_j:

    d D_g = sum_j c_j : d eps_j,   c_j = w_j / (den_j M_g) (sqrt(2) G n_j + eta K 1),
    d sigma_i = A_i : d eps_i + a_i (d D_g),
    A_i = 2G (1 - r_i) I_dev + 2G (r_i - G / den_i) n_i x n_i - sqrt(2) G eta K / den_i
          n_i x 1 + K 1 x 1,   r_i = Dg_i / (sqrt(2) |e_tr_i|),
    a_i = K eta_bar (sqrt(2) G eta n_i / den_i - 1)   (plastic),   -K eta_bar 1 (elastic),

so the patch adds the rank-one block (sum_i v_i Bbar_i^T a_i) (x) (sum_j Bbar_j^T c_j) to its
stencil block (:func:`gimpx.kinematics.bbar.dilatancy_stiffness`), on dof pairs B-bar already
has. With eta_bar = 0 (no dilation) D_g = 0 and this is the local return exactly.

Mohr-Coulomb (:func:`mohr_coulomb_patch_return`): the same in principal stresses, with the
patch's mean plastic volume change delta_g as the unknown (a plane or edge return of the
deviatoric flows at the pressure p_tr - K delta_g per point).

Small strain, not regularised: :class:`gimpx.kinematics.BBar` with ``dilatancy = "patch"``
(patch "group" or "centre").
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.errors import ConvergenceError
from gimpx.materials.base import MaterialResponse
from gimpx.materials.drucker_prager import (
    YIELD_TOLERANCE,
    DruckerPrager,
    deviator,
    fourth_order_bases,
)

Array = npt.NDArray[np.float64]
_SQRT2 = np.sqrt(2.0)
#: Newton iterations of the patch equation before it is declared failed
PATCH_ITERATIONS = 200


def _cone_multipliers(material: DruckerPrager, f0: Array, c_lin: Array):
    """The deviatoric return's multiplier on the branch of the cohesion where it ends.

    Args:
        material: the Drucker-Prager material.
        f0: sqrt(J2_tr) + eta p (N,) at the pressure of the patch.
        c_lin: c0 + H a_n (N,).

    Returns:
        (Dg (N,) >= 0, den (N,) = G + xi^2 S, plastic (N,) bool).
    """
    G = material.shear_modulus
    _, xi, _ = material.constants
    h, c_r = material.hardening, material.residual_cohesion
    den_lin = G + xi * xi * h
    dg_lin = (f0 - xi * c_lin) / den_lin
    dg_res = (f0 - xi * c_r) / G
    linear = c_lin + h * xi * dg_lin >= c_r
    dg = np.where(linear, dg_lin, dg_res)
    den = np.where(linear, den_lin, G)
    f_trial = f0 - xi * np.maximum(c_lin, c_r)
    return np.maximum(dg, 0.0), den, f_trial


def solve_patch_means(evaluate, label: npt.NDArray[np.int64], weight: Array, n_groups: int,
                      resolution: Array, what: str):
    """The root D_g (n_groups,) of r(D) = D - sum_j w_j x_j(D) in every patch, x_j(D) >= 0 the
    points' values at their patch's D, nonincreasing in D (safeguarded Newton from 0 in the
    bracket [0, sum_j w_j x_j(0)]; exact once the piecewise linear x_j settle).

    Args:
        evaluate: D (n_groups,) -> (x (m,), dx/dD (m,) <= 0, extra): the points' values at
            their patch's D, their slopes and whatever else the caller keeps.
        label: each point's patch (m,) in [0, n_groups).
        weight: v_j / sum of the patch (m,).
        n_groups: the number of patches.
        resolution: the round-off of x in each patch (n_groups,).
        what: the material's name, for the error.

    Returns:
        (D (n_groups,), and the last (x, dx/dD, extra)).

    Raises:
        ConvergenceError: the patch equation did not converge (it is piecewise linear and
            monotone: this does not happen for finite input).
    """
    D = np.zeros(n_groups)
    result = evaluate(D)
    hi = np.bincount(label, weight * result[0], minlength=n_groups)
    lo = np.zeros(n_groups)
    tol = 1e-14 * hi + resolution
    for _ in range(PATCH_ITERATIONS):
        x, slope = result[0], result[1]
        r = D - np.bincount(label, weight * x, minlength=n_groups)
        if np.all(np.abs(r) <= tol):
            return D, result
        lo = np.where(r < 0.0, D, lo)
        hi = np.where(r > 0.0, D, hi)
        step = D - r / (1.0 - np.bincount(label, weight * slope, minlength=n_groups))
        D = np.where((step > lo) & (step < hi), step, 0.5 * (lo + hi))
        result = evaluate(D)
    raise ConvergenceError(f"the patch-averaged dilatancy of {what} did not converge in "
                           f"{PATCH_ITERATIONS} iterations (non-finite strains?)")


def _round_off(label: npt.NDArray[np.int64], scale: Array, n_groups: int,
               modulus: float) -> Array:
    """The round-off of a multiplier in each patch, 8 eps max(scale) / modulus: the yield
    function resolves to eps times its stress scale."""
    floor = np.zeros(n_groups)
    np.maximum.at(floor, label, scale)
    return 8.0 * np.finfo(float).eps * floor / modulus


def _solve_patches(material, f0_trial, c_lin, scale, label, weight, n_groups):
    """D_g of every patch (n_groups,) and the points' multipliers at it (module docstring).

    Args:
        material: the Drucker-Prager material.
        f0_trial: sqrt(J2_tr) + eta p_tr (m,) of the patch-averaged points.
        c_lin: c0 + H a_n (m,).
        scale: the stress scale of each point's yield tolerance (m,).
        label: each point's patch (m,) in [0, n_groups).
        weight: v_j / sum of the patch (m,).
        n_groups: the number of patches.

    Returns:
        (D (n_groups,), Dg (m,), den (m,), plastic (m,) bool).
    """
    K = material.bulk_modulus
    eta, _, eta_bar = material.constants
    drop = K * eta * eta_bar

    def at(D):
        dg, den, f_trial = _cone_multipliers(material, f0_trial - drop * D[label], c_lin)
        plastic = f_trial > -YIELD_TOLERANCE * scale
        return dg, -drop * (dg > 0.0) / den, (den, plastic)

    D, (dg, _, (den, plastic)) = solve_patch_means(
        at, label, weight, n_groups,
        _round_off(label, scale, n_groups, material.shear_modulus), "Drucker-Prager")
    return D, dg, den, plastic


def patch_return(material: DruckerPrager, elastic_strain: Array, state: dict[str, Array],
                 patch: npt.NDArray[np.int64], volume: Array):
    """The Drucker-Prager return with the plastic dilatancy averaged over patches (module
    docstring), small strain, numpy.

    Args:
        material: a :class:`gimpx.DruckerPrager` (not regularised).
        elastic_strain: the trial elastic strain (N, 3, 3) (B-bar's: its volumetric part is the
            patch's).
        state: the committed state (never written into).
        patch: each point's patch (N,) int (B-bar's stencil group).
        volume: the points' volumes (N,), the weights of the means.

    Returns:
        (:class:`gimpx.MaterialResponse` with the 3D tangent A_i at fixed D (N, 3, 3, 3, 3),
        a (N, 3, 3), c (N, 3, 3)): d sigma_i = A_i : d eps_i + a_i sum_{j in patch i}
        c_j : d eps_j.
    """
    eps = np.asarray(elastic_strain, dtype=float)
    n = eps.shape[0]
    material._check_input(3, state, n)
    new_state = {key: np.array(value, copy=True) for key, value in state.items()}
    K, G = material.bulk_modulus, material.shear_modulus
    eta, xi, eta_bar = material.constants
    h = material.hardening
    e_dev = deviator(eps)
    e_norm = np.sqrt(np.einsum("pij,pij->p", e_dev, e_dev))
    sqrt_j2_tr = _SQRT2 * G * e_norm
    p_tr = K * np.trace(eps, axis1=1, axis2=2)
    a_n = state["eq_plastic_strain"]
    c_lin = state["cohesion0"] + h * a_n
    scale = np.maximum(xi * state["cohesion0"], sqrt_j2_tr + np.abs(p_tr))
    _, patch = np.unique(np.asarray(patch), return_inverse=True)
    n_groups = int(patch.max()) + 1 if n else 0

    local = np.zeros(n, dtype=bool)  # points returned locally (the apex)
    while True:
        keep = np.flatnonzero(~local)
        label = patch[keep]
        total = np.bincount(label, volume[keep], minlength=n_groups)
        weight = volume[keep] / total[label]
        D, dg, den, plastic = _solve_patches(
            material, sqrt_j2_tr[keep] + eta * p_tr[keep], c_lin[keep], scale[keep], label,
            weight, n_groups)
        overshoot = (sqrt_j2_tr[keep] - G * dg < 0.0) if eta > 0.0 else np.zeros(keep.size,
                                                                                  bool)
        if not np.any(overshoot):
            break
        local[keep[overshoot]] = True

    one_one, i_sym = fourth_order_bases(3)
    i_dev = i_sym - one_one / 3.0
    eye = np.eye(3)
    stress = np.empty((n, 3, 3))
    tangent = np.empty((n, 3, 3, 3, 3))
    a = np.zeros((n, 3, 3))
    c = np.zeros((n, 3, 3))
    # -- the patch-averaged points
    safe = np.where(e_norm[keep] > 0.0, e_norm[keep], 1.0)
    nrm = e_dev[keep] / safe[:, None, None]
    Dp = D[label]
    stress[keep] = 2.0 * G * e_dev[keep] - (_SQRT2 * G * dg)[:, None, None] * nrm
    stress[keep] += (p_tr[keep] - K * eta_bar * Dp)[:, None, None] * eye
    new_state["eq_plastic_strain"][keep] = a_n[keep] + xi * dg
    r = np.where(e_norm[keep] > 0.0, dg / (_SQRT2 * safe), 0.0)
    plastic = plastic & (e_norm[keep] > 0.0)

    def w(x: Array) -> Array:
        return x[:, None, None, None, None]

    nn = np.einsum("pij,pkl->pijkl", nrm, nrm)
    n1 = np.einsum("pij,kl->pijkl", nrm, eye)
    pl = plastic.astype(float)
    tangent[keep] = (2.0 * G * w(1.0 - r) * i_dev[None]
                     + 2.0 * G * w(pl * (r - G / den)) * nn
                     - _SQRT2 * G * eta * K * w(pl / den) * n1
                     + K * one_one[None])
    a[keep] = K * eta_bar * ((_SQRT2 * G * eta * pl / den)[:, None, None] * nrm - eye)
    m = 1.0 + K * eta * eta_bar * np.bincount(label, weight * pl / den, minlength=n_groups)
    c[keep] = (weight * pl / (den * m[label]))[:, None, None] * (_SQRT2 * G * nrm
                                                                  + eta * K * eye)
    # -- the points returned locally (apex)
    if np.any(local):
        idx = np.flatnonzero(local)
        sub = {key: value[idx] for key, value in state.items()}
        sub_new = {key: np.array(value, copy=True) for key, value in sub.items()}
        s_l, t_l, _, _ = material._return_map(eps[idx], sub, sub_new)
        stress[idx], tangent[idx] = s_l, t_l
        new_state["eq_plastic_strain"][idx] = sub_new["eq_plastic_strain"]
    # the elastic strain from the stress, the plastic strain the rest
    eps_e = deviator(stress) / (2.0 * G)
    eps_e[:, [0, 1, 2], [0, 1, 2]] += (np.trace(stress, axis1=1, axis2=2) / (9.0 * K))[:, None]
    untouched = np.zeros(n, dtype=bool)  # elastic, no dilatancy: exactly the trial strain
    untouched[keep] = (dg == 0.0) & (Dp == 0.0)
    eps_e[untouched] = eps[untouched]
    new_state["plastic_strain"] += eps - eps_e
    response = MaterialResponse(stress, tangent, state=new_state, elastic_strain=eps_e)
    return response, a, c


def patch_return_of(material):
    """The patch-averaged return of ``material`` (:func:`patch_return` for
    :class:`gimpx.DruckerPrager`, :func:`mohr_coulomb_patch_return` for
    :class:`gimpx.MohrCoulomb`; exactly these classes: a subclass may change the law), or
    None."""
    from gimpx.materials.mohr_coulomb import MohrCoulomb

    if type(material) is DruckerPrager:
        return patch_return
    if type(material) is MohrCoulomb:
        return mohr_coulomb_patch_return
    return None


# -- Mohr-Coulomb ------------------------------------------------------------------------------
def _mohr_coulomb_shifted(material, e: Array, c_lin: Array, scale: Array, delta: Array):
    """Mohr-Coulomb's plane and edge returns in principal stresses with the pressure of the
    patch: the flows without their volumetric part, the pressure shifted by -K delta.

    With the trial s_tr = D^e e - K delta 1, the flows' deviatoric parts N'_b (D^e N'_b =
    2 G N'_b) and the planes g_a (g_a . 1 = 2 sin(phi)), the multipliers solve
    M Dg = g . s_tr - 2 cos(phi) c_start, M_ab = g_a . 2G N'_b + 4 cos^2(phi) S; the point's
    plastic volume change is x = 2 sin(psi) sum_b Dg_b.

    Args:
        material: the :class:`gimpx.MohrCoulomb`.
        e: principal trial strains (m, 3), descending.
        c_lin: c0 + H a_n (m,).
        scale: the stress scale of each point's yield tolerance (m,).
        delta: the patch's plastic volume change at each point (m,).

    Returns:
        dict: ``x`` (m,), ``dx_ddelta`` (m,), ``sig`` (m, 3), ``Dp`` (m, 3, 3) the principal
        tangent at fixed delta, ``ds_ddelta`` (m, 3), ``dx_de`` (m, 3), ``da`` (m,) the
        increment of a, ``region`` (m,) and ``local`` (m,) bool: the points whose return
        ends at the apex (returned locally).
    """
    from gimpx.materials.mohr_coulomb import EDGE_COMPRESSION, EDGE_EXTENSION, MAIN_PLANE

    K, G = material.bulk_modulus, material.shear_modulus
    lam = K - 2.0 * G / 3.0
    phi, psi = np.radians(material.friction_angle), np.radians(material.dilation_angle)
    sp, cp, ss = np.sin(phi), np.cos(phi), np.sin(psi)
    c_r = material.residual_cohesion
    m = e.shape[0]
    De = lam * np.ones((3, 3)) + 2.0 * G * np.eye(3)
    s_tr = e @ De - (K * delta)[:, None]
    hc = 4.0 * cp * cp

    def plane(i: int, j: int, angle_sin: float) -> Array:
        v = np.zeros(3)
        v[i], v[j] = 1.0 + angle_sin, -(1.0 - angle_sin)
        return v

    def deviatoric(v: Array) -> Array:
        return v - v.sum() / 3.0

    g13, g12, g23 = plane(0, 2, sp), plane(0, 1, sp), plane(1, 2, sp)
    n13, n12, n23 = (deviatoric(plane(0, 2, ss)), deviatoric(plane(0, 1, ss)),
                     deviatoric(plane(1, 2, ss)))
    out = {"x": np.zeros(m), "dx_ddelta": np.zeros(m), "sig": s_tr.copy(),
           "Dp": np.repeat(De[None], m, axis=0), "ds_ddelta": np.full((m, 3), -K),
           "dx_de": np.zeros((m, 3)), "da": np.zeros(m), "region": np.zeros(m, dtype=int),
           "local": np.zeros(m, dtype=bool)}
    f_tr = s_tr @ g13 - 2.0 * np.maximum(c_lin, c_r) * cp
    todo = np.flatnonzero(f_tr > -YIELD_TOLERANCE * scale)

    def planes(idx, gs, ns):
        DN = np.stack([2.0 * G * nv for nv in ns], axis=1)  # (3, k)
        gm = np.stack(gs)  # (k, 3)
        M0 = gm @ DN
        g_tr = s_tr[idx] @ gm.T
        k = len(gs)

        def solve(c_start, slope):
            M = M0[None] + hc * slope[:, None, None] * np.ones((k, k))[None]
            dg_ = np.linalg.solve(M, (g_tr - 2.0 * cp * c_start[:, None])[..., None])[..., 0]
            return dg_, 2.0 * cp * dg_.sum(axis=1)

        dg, _, slope, _ = material._branch(c_lin[idx], np.zeros(idx.size), 0.0, solve)
        return dg, s_tr[idx] - dg @ DN.T, slope, M0, DN, gm

    def commit(idx, dg, s, slope, M0, DN, gm, code):
        if idx.size == 0:
            return
        k = gm.shape[0]
        Minv = np.linalg.inv(M0[None] + hc * slope[:, None, None] * np.ones((k, k))[None])
        gD = gm @ De  # (k, 3)
        out["sig"][idx] = s
        out["Dp"][idx] = De[None] - np.einsum("ia,pab,bj->pij", DN, Minv, gD)
        column = Minv @ np.full(k, 2.0 * sp * K)  # M^-1 (d f_tr / d delta = -2 sin(phi) K)
        out["ds_ddelta"][idx] = -K + column @ DN.T
        row = Minv.sum(axis=1)  # 1^T M^-1 (p, k)
        out["x"][idx] = 2.0 * ss * dg.sum(axis=1)
        out["dx_ddelta"][idx] = -2.0 * ss * column.sum(axis=1)
        out["dx_de"][idx] = 2.0 * ss * row @ gD
        out["da"][idx] = 2.0 * cp * dg.sum(axis=1)
        out["region"][idx] = code

    if todo.size == 0:
        return out
    dg, s, slope, M0, DN, gm = planes(todo, [g13], [n13])
    positive = dg[:, 0] > 0.0
    s = np.where(positive[:, None], s, s_tr[todo])
    dg = np.maximum(dg, 0.0)
    tol = 1e-12 * np.maximum(np.abs(s).max(axis=1), scale[todo])
    ok = (s[:, 0] - s[:, 1] >= -tol) & (s[:, 1] - s[:, 2] >= -tol)
    commit(todo[ok], dg[ok], s[ok], slope[ok], M0, DN, gm, MAIN_PLANE)
    rest = todo[~ok]
    if rest.size == 0:
        return out
    st = s_tr[rest]
    s2_is_s3 = (1.0 - ss) * st[:, 0] - 2.0 * st[:, 1] + (1.0 + ss) * st[:, 2] > 0.0
    for mask, g2, n2, code in ((s2_is_s3, g12, n12, EDGE_EXTENSION),
                               (~s2_is_s3, g23, n23, EDGE_COMPRESSION)):
        idx = rest[mask]
        if idx.size == 0:
            continue
        dg, s, slope, M0, DN, gm = planes(idx, [g13, g2], [n13, n2])
        tol = 1e-12 * np.maximum(np.abs(s).max(axis=1), scale[idx])
        ok = (s[:, 0] - s[:, 2] >= -tol) | (sp == 0.0)
        # past the apex: the edge's values all the same (x continuous in delta for the
        # patch equation), the point flagged for its local return
        commit(idx, dg, s, slope, M0, DN, gm, code)
        out["local"][idx[~ok]] = True
    return out


def mohr_coulomb_patch_return(material, elastic_strain: Array, state: dict[str, Array],
                              patch: npt.NDArray[np.int64], volume: Array):
    """The Mohr-Coulomb return with the plastic dilatancy averaged over patches, small
    strain, numpy: the module docstring's scheme in principal stresses. Each point keeps
    its own deviatoric return (plane or edge, :func:`_mohr_coulomb_shifted`), the patch's mean
    plastic volume change delta_g = sum_j w_j x_j(delta_g) sets every point's pressure
    (p = p_tr - K delta_g); a point whose return would reach the apex is returned locally.

    Tangent: with the principal tangent at fixed delta rotated with the eigenvectors of the
    trial strain (:func:`gimpx.materials.mohr_coulomb._rotate_tangent`), and, coaxial with
    it, a_i = d sigma_i / d delta = sum_k (d s_k / d delta) n_k x n_k and
    c_j = w_j (d x_j / d eps_j) / (1 - sum_l w_l d x_l / d delta):
    d sigma_i = A_i : d eps_i + a_i sum_j c_j : d eps_j.

    Args:
        material: a :class:`gimpx.MohrCoulomb` (not regularised).
        elastic_strain: the trial elastic strain (N, 3, 3).
        state: the committed state (never written into).
        patch: each point's patch (N,) int.
        volume: the points' volumes (N,).

    Returns:
        (:class:`gimpx.MaterialResponse` with the 3D tangent at fixed delta, a (N, 3, 3),
        c (N, 3, 3)), as :func:`patch_return`.
    """
    from gimpx.materials.mohr_coulomb import _rotate_tangent

    eps = np.asarray(elastic_strain, dtype=float)
    n = eps.shape[0]
    material._check_input(3, state, n)
    new_state = {key: np.array(value, copy=True) for key, value in state.items()}
    K, G = material.bulk_modulus, material.shear_modulus
    cp = np.cos(np.radians(material.friction_angle))
    lam_e, q = np.linalg.eigh(0.5 * (eps + eps.transpose(0, 2, 1)))
    e = lam_e[:, ::-1]
    q = q[:, :, ::-1]
    a_n = state["eq_plastic_strain"]
    c_lin = state["cohesion0"] + material.hardening * a_n
    De = (K - 2.0 * G / 3.0) * np.ones((3, 3)) + 2.0 * G * np.eye(3)
    scale = np.maximum(2.0 * cp * state["cohesion0"], np.abs(e @ De).max(axis=1))
    _, patch = np.unique(np.asarray(patch), return_inverse=True)
    n_groups = int(patch.max()) + 1 if n else 0

    local = np.zeros(n, dtype=bool)
    while True:
        keep = np.flatnonzero(~local)
        label = patch[keep]
        total = np.bincount(label, volume[keep], minlength=n_groups)
        weight = volume[keep] / total[label]

        def at(delta, keep=keep, label=label):
            r = _mohr_coulomb_shifted(material, e[keep], c_lin[keep], scale[keep],
                                      delta[label])
            return r["x"], r["dx_ddelta"], r

        delta, (_, _, r) = solve_patch_means(
            at, label, weight, n_groups,
            _round_off(label, scale[keep], n_groups, G), "Mohr-Coulomb")
        if not np.any(r["local"]):
            break
        local[keep[r["local"]]] = True

    sig = np.empty((n, 3))
    Dp = np.empty((n, 3, 3))
    a_princ = np.zeros((n, 3))
    c_princ = np.zeros((n, 3))
    sig[keep], Dp[keep] = r["sig"], r["Dp"]
    a_princ[keep] = r["ds_ddelta"]
    m_g = 1.0 - np.bincount(label, weight * r["dx_ddelta"], minlength=n_groups)
    c_princ[keep] = (weight / m_g[label])[:, None] * r["dx_de"]
    new_state["eq_plastic_strain"][keep] = a_n[keep] + r["da"]
    if np.any(local):
        idx = np.flatnonzero(local)
        sub = {key: value[idx] for key, value in state.items()}
        s_l, D_l, a_l, _, _ = material._principal_return(e[idx], sub)
        sig[idx], Dp[idx] = s_l, D_l
        new_state["eq_plastic_strain"][idx] = a_l
    stress = (q * sig[:, None, :]) @ q.transpose(0, 2, 1)
    tangent = _rotate_tangent(e, sig, Dp, q)

    def coaxial(x: Array) -> Array:
        return (q * x[:, None, :]) @ q.transpose(0, 2, 1)

    pe = (sig - sig.mean(axis=1, keepdims=True)) / (2.0 * G) \
        + sig.sum(axis=1, keepdims=True) / (9.0 * K)
    eps_e = coaxial(pe)
    untouched = np.zeros(n, dtype=bool)
    untouched[keep] = (r["region"] == 0) & (delta[label] == 0.0)
    eps_e[untouched] = eps[untouched]
    new_state["plastic_strain"] = state["plastic_strain"] + (eps - eps_e)
    response = MaterialResponse(stress, tangent, state=new_state, elastic_strain=eps_e)
    return response, coaxial(a_princ), coaxial(c_princ)
