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

Small strain, Drucker-Prager (and not regularised): :class:`gimpx.kinematics.BBar` with
``dilatancy = "patch"``.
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

    Raises:
        ConvergenceError: the patch equation did not converge (it is piecewise linear and
            monotone: this does not happen for finite input).
    """
    K = material.bulk_modulus
    eta, _, eta_bar = material.constants
    drop = K * eta * eta_bar

    def at(D):
        dg, den, f_trial = _cone_multipliers(material, f0_trial - drop * D[label], c_lin)
        plastic = f_trial > -YIELD_TOLERANCE * scale
        return dg, den, plastic

    D = np.zeros(n_groups)
    dg, den, plastic = at(D)
    hi = np.bincount(label, weight * dg, minlength=n_groups)
    lo = np.zeros(n_groups)
    # the multipliers resolve the yield function to its round-off, eps * scale / G
    floor = np.zeros(n_groups)
    np.maximum.at(floor, label, scale)
    tol = 1e-14 * hi + 8.0 * np.finfo(float).eps * floor / material.shear_modulus
    for _ in range(PATCH_ITERATIONS):
        r = D - np.bincount(label, weight * dg, minlength=n_groups)
        if np.all(np.abs(r) <= tol):
            return D, dg, den, plastic
        lo = np.where(r < 0.0, D, lo)
        hi = np.where(r > 0.0, D, hi)
        slope = 1.0 + drop * np.bincount(label, weight * (dg > 0.0) / den,
                                         minlength=n_groups)
        step = D - r / slope
        D = np.where((step > lo) & (step < hi), step, 0.5 * (lo + hi))
        dg, den, plastic = at(D)
    raise ConvergenceError("the patch-averaged dilatancy of Drucker-Prager did not converge "
                           f"in {PATCH_ITERATIONS} iterations (non-finite strains?)")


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
