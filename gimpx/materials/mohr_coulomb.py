"""Mohr-Coulomb elasto-plasticity in principal stresses, small strain (and Hencky through
``update_elastic``).

Stress is positive in tension; the principal stresses are ordered s1 >= s2 >= s3. With the
friction angle phi, the dilation angle psi and the cohesion c(a) = max(c0 + H a, c_residual),

    f_ij = (s_i - s_j) + (s_i + s_j) sin(phi) - 2 c cos(phi),   (i, j) = (1, 3), (1, 2), (2, 3),

the main plane is f_13, f_12 the other plane at the edge s2 = s3 (triaxial extension: the
two most compressive stresses equal) and f_23 the other plane at the edge s1 = s2 (triaxial
compression: the two least compressive stresses equal). The plastic potential has the
same form with psi: the flow of plane (i, j) is N_ij = (1 + sin(psi)) e_i - (1 - sin(psi)) e_j.

Integration: backward Euler in principal stresses (de Souza Neto, Peric & Owen, Computational
Methods for Plasticity (2008), boxes 8.4 and 8.5), with sigma_tr = D^e eps_tr in principal
components (D^e = lambda 1 x 1 + 2G I, 3 x 3):

* main plane: sigma = sigma_tr - Dg D^e N_13, f_13 = 0 with a += 2 cos(phi) Dg, i.e.
  Dg = f_tr / (g D^e N + 4 H cos^2(phi)) on the linear branch (g = df_13 / dsigma). Valid when
  the result keeps s1 >= s2 >= s3;
* otherwise an edge: s2 = s3 when (1 - sin(psi)) s1_tr - 2 s2_tr + (1 + sin(psi)) s3_tr > 0,
  else s1 = s2 (the edge the main-plane return crosses first); two multipliers from the 2 x 2
  system M Dg = f_tr, M_ab = g_a D^e N_b + 4 H cos^2(phi), a += 2 cos(phi) (Dg_a + Dg_b).
  Valid when the result keeps s1 >= s3;
* otherwise the apex: sigma = p 1, p = p_tr - K D eps_v^p = c(a) cot(phi),
  a += (cos(phi) / sin(psi)) D eps_v^p; for psi = 0 the stress sits at the apex and a stays.

Consistent tangent. In principal components D^p = D^e - sum_ab (D^e N_a) [M^-1]_ab (g_b D^e)
on a plane or an edge, K (1 - K / (K + alpha cot(phi) H)) 1 x 1 at the apex
(alpha = cos(phi) / sin(psi)); it is rotated back with the eigenvectors n_a of eps_tr,

    D = sum_ab D^p_ab M_aa x M_bb + 1/2 sum_(a != b) G_ab (M_ab x M_ab + M_ab x M_ba),

M_ab = n_a x n_b, G_ab = (s_a - s_b) / (e_a - e_b) (the eigenvector terms), which for
(nearly) equal principal trial strains takes its limit D^p_aa - D^p_ab.

Regularised return (``regularisation=`` :class:`gimpx.materials.base.Nonlocal`, gradient
plasticity on a): the cohesion c_reg = max(c(a) + H_chi (a - a_bar), residual_cohesion) of
:mod:`gimpx.materials.drucker_prager` ("Regularised return"), i.e. the returns above with the
slope H + H_chi (H_chi, or 0 where floored) in M and the shifted cohesion in f_tr. The
coupling follows in principal components (:meth:`MohrCoulomb._commit`) and is rotated with the
eigenvectors of eps_tr, whose derivatives are coaxial with it: d a / d eps = sum_a
(d a / d e_a) n_a x n_a, d sigma / d a_bar = sum_a (d s_a / d a_bar) n_a x n_a. Numpy only.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.errors import GimpxError
from gimpx.materials.base import Coupling, MaterialResponse, Nonlocal
from gimpx.materials.drucker_prager import YIELD_TOLERANCE, FrictionalMaterial, check_frictional

Array = npt.NDArray[np.float64]

#: relative gap of principal trial strains below which G_ab takes its limit
EQUAL_GAP = 1e-9
#: return regions, as reported by :meth:`MohrCoulomb.regions`
ELASTIC, MAIN_PLANE, EDGE_COMPRESSION, EDGE_EXTENSION, APEX = 0, 1, 2, 3, 4


class MohrCoulomb(FrictionalMaterial):
    """Mohr-Coulomb with plane, edge and apex returns, non-associated flow, cohesion hardening.

    Args:
        E: Young's modulus.
        nu: Poisson's ratio.
        cohesion: c0, the initial cohesion (> 0).
        friction_angle: phi in degrees, [0, 90).
        dilation_angle: psi in degrees, [0, phi]; None means psi = phi (associated).
        hardening: H = dc / da, the cohesion's slope in the equivalent plastic strain a.
        residual_cohesion: the floor of c under softening.
    """

    name = "mohr_coulomb"

    def check(self) -> None:
        """Raise GimpxError naming the first invalid parameter."""
        check_frictional(self.E, self.nu, self.cohesion, self.friction_angle,
                         self.dilation_angle, self.hardening, self.residual_cohesion)
        G, K = self.shear_modulus, self.bulk_modulus
        sp, ss = np.sin(np.radians(self.friction_angle)), np.sin(np.radians(self.dilation_angle))
        a = 4.0 * G * (1.0 + sp * ss / 3.0) + 4.0 * K * sp * ss
        cos2 = np.cos(np.radians(self.friction_angle)) ** 2
        if a + 4.0 * cos2 * min(self.hardening, 0.0) <= 0.0:
            raise GimpxError(
                f"the softening modulus hardening = {self.hardening} is too negative: the "
                "main-plane return has no unique solution; use hardening > "
                f"{-a / (4.0 * cos2):g}."
            )

    def yield_function(self, stress: Array, state: dict[str, Array]) -> Array:
        """The main-plane f_13 = (s1 - s3) + (s1 + s3) sin(phi) - 2 c cos(phi) (N,), which is
        the largest of the six planes (the Mohr-Coulomb yield function).

        Args:
            stress: stresses (N, 3, 3).
            state: the state committed at the end of the last step (never written into).

        Returns:
            (N,) values of f.
        """
        return self._yield_of(stress, self.cohesion_of(state["eq_plastic_strain"],
                                                       state["cohesion0"]))

    def _yield_of(self, stress: Array, cohesion: Array) -> Array:
        """f_13 (N,) of the stresses (N, 3, 3) with the cohesions c (N,)."""
        s = np.linalg.eigvalsh(0.5 * (stress + stress.transpose(0, 2, 1)))  # ascending
        sp, cp = np.sin(np.radians(self.friction_angle)), np.cos(np.radians(self.friction_angle))
        return (s[:, 2] - s[:, 0]) + (s[:, 2] + s[:, 0]) * sp - 2.0 * cohesion * cp

    def update_elastic(self, elastic_strain: Array, state: dict[str, Array], dim: int,
                       regularisation: Nonlocal | None = None) -> MaterialResponse:
        """Return map from the trial elastic strain (N, 3, 3) and the state of step n.

        Args:
            elastic_strain: trial elastic strain (N, 3, 3).
            state: the committed state (see :meth:`initial_state`).
            dim: 2 (plane strain) or 3.
            regularisation: the regularisation input (module docstring, "Regularised
                return"), or None.

        Returns:
            Stress (N, 3, 3), consistent tangent (N, dim, dim, dim, dim), the new state and the
            elastic strain after the return (N, 3, 3); :meth:`regions` tells the return
            region. With ``regularisation`` the :class:`gimpx.materials.base.Coupling` (the
            tangent is then at fixed kappa_bar).

        Raises:
            GimpxError: for dim 1 (uniaxial stress is not supported) or a bad state.
        """
        eps, new_state, chi, shift = self._prepare(elastic_strain, state, dim, regularisation)
        lam_e, q = np.linalg.eigh(0.5 * (eps + eps.transpose(0, 2, 1)))
        e = lam_e[:, ::-1]  # descending: e1 >= e2 >= e3
        q = q[:, :, ::-1]
        sig, Dp, a_new, region, principal = self._principal_return(e, state, chi, shift)
        new_state["eq_plastic_strain"] = a_new
        stress = (q * sig[:, None, :]) @ q.transpose(0, 2, 1)
        tangent = _rotate_tangent(e, sig, Dp, q)
        K, G = self.bulk_modulus, self.shear_modulus
        pe = (sig - sig.mean(axis=1, keepdims=True)) / (2.0 * G) \
            + sig.sum(axis=1, keepdims=True) / (9.0 * K)
        eps_e = (q * pe[:, None, :]) @ q.transpose(0, 2, 1)
        elastic = region == ELASTIC
        eps_e[elastic] = eps[elastic]  # exactly the trial strain
        new_state["plastic_strain"] = state["plastic_strain"] + (eps - eps_e)
        s = slice(0, dim)
        coupling = None
        if regularisation is not None:
            # isotropic functions of the strain: their derivatives are coaxial with it,
            # d kappa / d eps = sum_a (d kappa / d e_a) n_a x n_a, and at fixed strain the
            # eigenvectors stay: d sigma / d kappa_bar = sum_a (d s_a / d kappa_bar) n_a x n_a
            dk_de, dk_dkbar, ds_dkbar = principal
            qd = q[:, s, :]
            coupling = Coupling(
                np.array(a_new, copy=True), (qd * dk_de[:, None, :]) @ qd.transpose(0, 2, 1),
                dk_dkbar, (qd * ds_dkbar[:, None, :]) @ qd.transpose(0, 2, 1))
        return MaterialResponse(stress, np.ascontiguousarray(tangent[:, s, s, s, s]),
                                state=new_state, elastic_strain=eps_e, coupling=coupling)

    def regions(self, elastic_strain: Array, state: dict[str, Array],
                regularisation: Nonlocal | None = None) -> Array:
        """The return region of each trial elastic strain (N,) int: :data:`ELASTIC`,
        :data:`MAIN_PLANE`, :data:`EDGE_COMPRESSION` (s1 = s2, triaxial compression),
        :data:`EDGE_EXTENSION` (s2 = s3, triaxial extension) or :data:`APEX`.

        Args:
            elastic_strain: the trial elastic strain (N, 3, 3) (logarithmic at finite strain).
            state: the state committed at the end of the last step (never written into).
            regularisation: the regularisation input, or None.

        Returns:
            (N,) region codes.
        """
        eps, _, chi, shift = self._prepare(elastic_strain, state, 3, regularisation)
        e = np.linalg.eigvalsh(0.5 * (eps + eps.transpose(0, 2, 1)))
        return self._principal_return(e[:, ::-1], state, chi, shift)[3]

    # -- the return in principal space ---------------------------------------------------------
    def _principal_return(self, e: Array, state: dict[str, Array], chi: float = 0.0,
                          shift: Array | float = 0.0):
        """Principal stresses (N, 3), principal tangent (N, 3, 3), new a (N,), region (N,)
        and the principal coupling (d a / d e (N, 3), d a / d kappa_bar (N,), d s / d
        kappa_bar (N, 3)). ``chi`` and ``shift`` = chi (a_n - kappa_bar) are the
        micromorphic term (zero: the local return)."""
        K, G = self.bulk_modulus, self.shear_modulus
        lam = K - 2.0 * G / 3.0
        phi, psi = np.radians(self.friction_angle), np.radians(self.dilation_angle)
        sp, cp, ss = np.sin(phi), np.cos(phi), np.sin(psi)
        h, c_r = self.hardening, self.residual_cohesion
        n = e.shape[0]
        De = lam * np.ones((3, 3)) + 2.0 * G * np.eye(3)
        s_tr = e @ De  # De symmetric
        a_n = state["eq_plastic_strain"]
        shift = np.broadcast_to(shift, (n,))
        c_lin = state["cohesion0"] + h * a_n
        c_n = np.maximum(c_lin, c_r)

        def plane(i: int, j: int, angle_sin: float) -> Array:
            v = np.zeros(3)
            v[i], v[j] = 1.0 + angle_sin, -(1.0 - angle_sin)
            return v

        g13, g12, g23 = plane(0, 2, sp), plane(0, 1, sp), plane(1, 2, sp)
        n13, n12, n23 = plane(0, 2, ss), plane(0, 1, ss), plane(1, 2, ss)
        f_tr = s_tr @ g13 - 2.0 * np.maximum(c_n + shift, c_r) * cp
        scale = np.maximum(2.0 * cp * state["cohesion0"], np.abs(s_tr).max(axis=1))

        sig = s_tr.copy()
        Dp = np.repeat(De[None], n, axis=0)
        a_new = np.array(a_n, copy=True)
        region = np.zeros(n, dtype=int)
        principal = (np.zeros((n, 3)), np.zeros(n), np.zeros((n, 3)))
        todo = np.nonzero(f_tr > -YIELD_TOLERANCE * scale)[0]
        if todo.size == 0:
            return sig, Dp, a_new, region, principal
        hc = 4.0 * cp * cp  # d(2 c cos(phi)) / d(Dg) per unit H

        def planes_return(idx: Array, gs: list[Array], ns: list[Array]):
            """Multipliers, stresses, the cohesion's slope and its a_bar part for planes gs
            with flows ns, on the branch of the cohesion where the return ends
            (:meth:`FrictionalMaterial._branch`)."""
            m = len(gs)
            DN = [De @ nv for nv in ns]
            M0 = np.array([[gs[a] @ DN[b] for b in range(m)] for a in range(m)])
            g_tr = np.stack([s_tr[idx] @ g for g in gs], axis=1)

            def solve(c_start, slope):
                rhs = g_tr - 2.0 * cp * c_start[:, None]
                M = M0[None] + hc * slope[:, None, None] * np.ones((m, m))[None]
                dg_ = np.linalg.solve(M, rhs[..., None])[..., 0]
                return dg_, 2.0 * cp * dg_.sum(axis=1)

            dg, _, slope, chi_eff = self._branch(c_lin[idx], shift[idx], chi, solve)
            s = s_tr[idx] - dg @ np.stack(DN)
            return dg, s, slope, chi_eff, M0, DN

        def commit(idx, s, dg_sum, slope, chi_eff, gs, DN, M0) -> None:
            self._commit(idx, s, dg_sum, slope, gs, DN, M0, sig, Dp, a_new, a_n, De, hc,
                         chi_eff, principal)

        # main plane
        dg, s, slope, chi_eff, M0, DN = planes_return(todo, [g13], [n13])
        dg = np.maximum(dg, 0.0)
        s = s_tr[todo] - dg @ np.stack(DN)
        tol = 1e-12 * np.maximum(np.abs(s).max(axis=1), scale[todo])
        ok = (s[:, 0] - s[:, 1] >= -tol) & (s[:, 1] - s[:, 2] >= -tol)
        commit(todo[ok], s[ok], dg[ok].sum(axis=1), slope[ok], chi_eff[ok], [g13], DN, M0)
        region[todo[ok]] = MAIN_PLANE
        rest = todo[~ok]
        if rest.size == 0:
            return sig, Dp, a_new, region, principal
        # edges
        st = s_tr[rest]
        s2_is_s3 = (1.0 - ss) * st[:, 0] - 2.0 * st[:, 1] + (1.0 + ss) * st[:, 2] > 0.0
        apex_candidates = []
        for mask, g2, n2, code in ((s2_is_s3, g12, n12, EDGE_EXTENSION),
                                   (~s2_is_s3, g23, n23, EDGE_COMPRESSION)):
            idx = rest[mask]
            if idx.size == 0:
                continue
            dg, s, slope, chi_eff, M0, DN = planes_return(idx, [g13, g2], [n13, n2])
            tol = 1e-12 * np.maximum(np.abs(s).max(axis=1), scale[idx])
            ok = s[:, 0] - s[:, 2] >= -tol
            if sp == 0.0:
                ok[:] = True  # Tresca: no apex
            commit(idx[ok], s[ok], dg[ok].sum(axis=1), slope[ok], chi_eff[ok], [g13, g2], DN,
                   M0)
            region[idx[ok]] = code
            apex_candidates.append(idx[~ok])
        ia = np.concatenate(apex_candidates) if apex_candidates else np.zeros(0, dtype=int)
        if ia.size:
            dk_de, dk_dkbar, ds_dkbar = principal
            cot = cp / sp
            p_tr = K * e[ia].sum(axis=1)
            if ss > 0.0:
                alpha = cp / ss

                def apex_solve(c_start, slope):
                    de_ = (p_tr - cot * c_start) / (K + alpha * cot * slope)
                    return de_, alpha * de_

                de, _, slope, ce = self._branch(c_lin[ia], shift[ia], chi, apex_solve)
                a_new[ia] = a_n[ia] + alpha * de
                denominator = K + alpha * cot * slope
                dpde = K * (1.0 - K / denominator)
                dk_de[ia] = (alpha * K / denominator)[:, None]
                dk_dkbar[ia] = alpha * cot * ce / denominator
                ds_dkbar[ia] = (-K * cot * ce / denominator)[:, None]
            else:  # no dilation: the stress sits at the apex, a is unchanged
                unfloored = c_n[ia] + shift[ia]
                de = (p_tr - cot * np.maximum(unfloored, c_r)) / K
                dpde = np.zeros(ia.size)
                # p = cot(phi) max(c(a_n) + chi (a_n - kappa_bar), c_r)
                ds_dkbar[ia] = np.where(unfloored >= c_r, -cot * chi, 0.0)[:, None]
            sig[ia] = (p_tr - K * de)[:, None]
            Dp[ia] = dpde[:, None, None] * np.ones((3, 3))
            region[ia] = APEX
        return sig, Dp, a_new, region, principal

    @staticmethod
    def _commit(idx, s, dg_sum, slope, gs, DN, M0, sig, Dp, a_new, a_n, De, hc,
                chi_eff=None, principal=None) -> None:
        """Write the stresses, tangent, a and the principal coupling of a plane or edge
        return at the points idx: with M = M0 + 4 cos^2(phi) slope 1 1^T (slope the
        cohesion's, H + chi, chi or 0: :meth:`FrictionalMaterial._branch`) and
        f_tr,a = g_a . D^e e - 2 cos(phi) c_start (d c_start / d kappa_bar = -chi_eff),
        Dg = M^-1 f_tr and a = a_n + 2 cos(phi) 1 . Dg give
        d a / d e = 2 cos(phi) 1^T M^-1 (g D^e),
        d a / d kappa_bar = 4 cos^2(phi) chi_eff 1^T M^-1 1 and
        d s / d kappa_bar = -(D^e N) M^-1 1 2 cos(phi) chi_eff."""
        if idx.size == 0:
            return
        cp2 = hc / 4.0
        sig[idx] = s
        a_new[idx] = a_n[idx] + 2.0 * np.sqrt(cp2) * dg_sum
        m = len(gs)
        M = M0[None] + hc * slope[:, None, None] * np.ones((m, m))[None]
        Minv = np.linalg.inv(M)
        DNs = np.stack(DN, axis=1)  # (3, m)
        gD = np.stack([De @ g for g in gs])  # (m, 3)
        Dp[idx] = De[None] - np.einsum("ia,pab,bj->pij", DNs, Minv, gD)
        if principal is not None:
            dk_de, dk_dkbar, ds_dkbar = principal
            cp = np.sqrt(cp2)
            row = Minv.sum(axis=1)  # 1^T M^-1 (p, m)
            column = Minv.sum(axis=2)  # M^-1 1 (p, m)
            dk_de[idx] = 2.0 * cp * row @ gD
            dk_dkbar[idx] = hc * chi_eff * row.sum(axis=1)
            ds_dkbar[idx] = -2.0 * cp * chi_eff[:, None] * (column @ DNs.T)


def _rotate_tangent(e: Array, sig: Array, Dp: Array, q: Array) -> Array:
    """d sigma / d eps (N, 3, 3, 3, 3) from the principal tangent Dp (N, 3, 3), the principal
    trial strains e (N, 3), stresses sig (N, 3) and eigenvectors q (N, 3, 3) (columns)."""
    gap = e[:, :, None] - e[:, None, :]
    big = EQUAL_GAP * np.maximum(np.abs(e).max(axis=1), 1e-300)[:, None, None]
    distinct = np.abs(gap) > big
    limit = np.einsum("paa->pa", Dp)[:, :, None] - Dp
    Gab = np.where(distinct, (sig[:, :, None] - sig[:, None, :]) / np.where(distinct, gap, 1.0),
                   limit)
    n = e.shape[0]
    # columns of Q: vec(n_a x n_b) for the pairs (a, b) -> 3a + b (a Kronecker product)
    Q = np.einsum("pia,pjb->pijab", q, q).reshape(n, 9, 9)
    X = np.zeros((n, 3, 3, 3, 3))  # the tangent in the eigenbasis, indices (a, b, c, d)
    idx = np.arange(3)
    X[:, idx[:, None], idx[:, None], idx[None, :], idx[None, :]] = Dp
    off = ~np.eye(3, dtype=bool)
    w = np.where(off[None], 0.5 * Gab, 0.0)
    a, b = np.nonzero(off)
    X[:, a, b, a, b] += w[:, a, b]
    X[:, a, b, b, a] += w[:, a, b]
    out = (Q @ X.reshape(n, 9, 9) @ Q.transpose(0, 2, 1)).reshape(n, 3, 3, 3, 3)
    return out
