"""Updated-Lagrangian finite strain: any small-strain material becomes a Hencky material.

The multiplicative split F = F^e F^p is carried by the elastic left Cauchy-Green tensor b^e
(Simo 1992, CMAME 99; Charlton, Coombs & Augarde 2017, iGIMP, Comput. Struct. 190; Coombs'
AMPLE code). In a load step, with dF the deformation gradient of the step relative to the
configuration at its start,

    F = dF F_n,    b^e_tr = dF b^e_n dF^T,    eps^e_tr = 1/2 log(b^e_tr),

the small-strain return map of the material runs in logarithmic principal strain space and
gives the Kirchhoff stress tau and eps^e; then b^e = exp(2 eps^e) and sigma = tau / det(F).
This is exact for isotropic materials (the return map is coaxial with b^e_tr).

The internal force and tangent are those of the current configuration (updated Lagrangian):

    f_ai = v sigma_ij G_aj,    K_ai,bk = v G_aj A_ijkl G_bl,
    G = G_n dF^-1 (current basis gradients),   v = det(dF) v_n (current volume),

so :func:`gimpx.assembly.kernels.particle_force` and
:func:`gimpx.assembly.kernels.particle_stiffness` apply
unchanged with ``G``, ``A`` and ``v`` of a :class:`FiniteStrainResponse`.

:func:`hencky_update` runs the whole update of a linear elastic or von Mises material as one
compiled kernel (:func:`gimpx.materials.kernels.hencky_von_mises`) from
``gimpx.dispatch.SMALL`` points on, the regularised von Mises update of gradient plasticity
included (its coupling in the current configuration, d kappa / d h and the Cauchy stress's
d sigma / d kappa_bar); any other material, and small problems, take
:func:`hencky_update_numpy`, the reference (the material's own ``update_elastic``) that the
tests compare the kernel with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from gimpx.dispatch import use_compiled
from gimpx.errors import ConvergenceError, GimpxError
from gimpx.materials.base import Coupling, Material, Nonlocal
from gimpx.materials.kernels import (
    INVERTED,
    INVERTED_STEP,
    NOT_FINITE,
    NOT_SPD,
    hencky_von_mises,
)
from gimpx.terms.base import PointResponse

Array = npt.NDArray[np.float64]

#: below this relative eigenvalue gap the divided difference of log uses its Taylor series
_CLOSE = 1e-5


def _spectral(b: Array) -> tuple[Array, Array]:
    """Eigenvalues (N, 3) and eigenvectors (N, 3, 3) of the symmetric part of b."""
    b = np.asarray(b, dtype=float)
    if b.ndim != 3 or b.shape[1:] != (3, 3):
        raise GimpxError(f"expected symmetric tensors of shape (N, 3, 3), got {b.shape}.")
    if not np.all(np.isfinite(b)):
        raise ConvergenceError("a tensor passed to the spectral decomposition has NaN or Inf")
    return np.linalg.eigh(0.5 * (b + b.transpose(0, 2, 1)))


def _positive(lam: Array, what: str) -> None:
    if np.any(lam <= 0.0):
        bad = int(np.any(lam <= 0.0, axis=1).sum())
        raise ConvergenceError(
            f"{what} is not positive definite at {bad} point(s) (smallest eigenvalue "
            f"{lam.min():.3e}): the material points are inverted or crushed; use smaller "
            "load steps."
        )


def _compose(q: Array, values: Array) -> Array:
    """Q diag(values) Q^T, vectorised: (N, 3, 3)."""
    return (q * values[:, None, :]) @ q.transpose(0, 2, 1)


def sym_log(b: Array) -> Array:
    """Logarithm of symmetric positive definite tensors (N, 3, 3) by their eigenvalues."""
    lam, q = _spectral(b)
    _positive(lam, "the tensor whose logarithm is taken")
    return _compose(q, np.log(lam))


def sym_exp(e: Array) -> Array:
    """Exponential of symmetric tensors (N, 3, 3) by their eigenvalues."""
    lam, q = _spectral(e)
    return _compose(q, np.exp(lam))


def log_divided_difference(a: Array, b: Array) -> Array:
    """(log a - log b) / (a - b), elementwise for a, b > 0, with its limit 1/a at a = b.

    Written as log1p(x) / (b x), x = (a - b)/b, which is accurate down to tiny gaps; below a
    relative gap of 1e-5 the series (1 - x/2 + x^2/3 - x^3/4)/b is used (error < 1e-20).
    """
    x = (a - b) / b
    close = np.abs(x) < _CLOSE
    safe = np.where(close, 1.0, x)
    exact = np.log1p(safe) / (b * safe)
    series = (1.0 - x * (0.5 - x * (1.0 / 3.0 - 0.25 * x))) / b
    return np.where(close, series, exact)


def dlog_db(b: Array) -> Array:
    """Derivative L_ijkl = d(log b)_ij / d b_kl of the log of SPD tensors: (N, 3, 3, 3, 3).

    Daleckii-Krein formula in the eigenbasis b = sum_a lam_a n_a (x) n_a:
    L_ijkl = sum_ab f_ab n_a,i n_b,j n_a,k n_b,l with f_ab = (log lam_a - log lam_b) /
    (lam_a - lam_b) (1/lam_a when equal), symmetrised in (k, l), so that
    d(log b) = L : db for every symmetric db. Equal eigenvalues need no special case.
    """
    lam, q = _spectral(b)
    _positive(lam, "the tensor whose logarithm is differentiated")
    return _dlog_spectral(lam, q)


def _dlog_spectral(lam: Array, q: Array) -> Array:
    """:func:`dlog_db` from the eigenvalues (N, 3) and eigenvectors (N, 3, 3) of b."""
    f = log_divided_difference(lam[:, :, None], lam[:, None, :])
    n = lam.shape[0]
    pairs = (q[:, :, None, :] * q[:, None, :, :]).reshape(n, 9, 3)  # [ik, a] = n_a,i n_a,k
    L = (pairs @ f @ pairs.transpose(0, 2, 1)).reshape(n, 3, 3, 3, 3).transpose(0, 1, 3, 2, 4)
    return 0.5 * (L + L.transpose(0, 1, 2, 4, 3))


def increment_gradient(gradients_n: Array, du_at_stencil: Array) -> Array:
    """grad_du_ij = sum_a du_a,i G_n,a,j: (N, d, d) from (N, nn, d) gradients and (N, nn, d)
    stencil increments (the same as :meth:`gimpx.stencil.Stencil.gradient`)."""
    return np.einsum("paj,pai->pij", gradients_n, du_at_stencil)


@dataclass
class FiniteStrainResponse:
    """The particle update of one Newton iteration of a finite-strain load step.

    ``stress`` Cauchy sigma (N, 3, 3); ``tangent`` spatial A (N, d, d, d, d); ``gradients``
    current G = G_n dF^-1 (N, nn, d); ``volume`` current v = det(dF) v_n (N,); ``state`` the
    material's trial state; ``be`` elastic left Cauchy-Green tensor after the return map
    (N, 3, 3); ``F`` total deformation gradient (N, 3, 3); ``kirchhoff`` tau (N, 3, 3);
    ``elastic_strain`` logarithmic elastic strain 1/2 log(be) (N, 3, 3).
    """

    stress: Array
    tangent: Array
    gradients: Array
    volume: Array
    state: dict[str, Array] = field(default_factory=dict)
    be: Array | None = None
    F: Array | None = None
    kirchhoff: Array | None = None
    elastic_strain: Array | None = None
    #: a regularised update's coupling, in the current configuration: dkappa_dstrain is
    #: d kappa / d h_kl with h = d(dF) dF^-1 (N, d, d), dstress_dkbar the Cauchy stress's
    #: derivative (N, d, d); None without regularisation
    coupling: Coupling | None = None


def hencky_update(
    material: Material,
    grad_du: Array,
    gradients_n: Array,
    F_n: Array,
    be_n: Array,
    volume_n: Array,
    state: dict[str, Array],
    dim: int,
    compiled: bool | None = None,
    regularisation: Nonlocal | None = None,
) -> FiniteStrainResponse:
    """:func:`hencky_update_numpy`, as one compiled kernel for the materials that have one.

    The compiled kernel (:func:`gimpx.materials.kernels.hencky_von_mises`) serves
    :class:`gimpx.materials.LinearElastic` and :class:`gimpx.materials.VonMises` (exactly
    these classes: their ``kernel_parameters()`` is not None) when
    :func:`gimpx.dispatch.use_compiled` chooses it; ``compiled`` (or, when None, the
    material's own ``compiled`` attribute) forces the choice. A regularised von Mises update
    (``regularisation`` given) runs compiled too, with its coupling in the current
    configuration. Every other material runs :func:`hencky_update_numpy` (a regularised one
    too, or a linear elastic material given ``regularisation``: its ``update_elastic`` has
    no such input). Arguments, result and errors are those of :func:`hencky_update_numpy`.

    Args:
        material: the material of the points.
        grad_du: increment gradient (N, d, d) w.r.t. the configuration at the step's start.
        gradients_n: basis gradients at the start of the step (N, nn, d).
        F_n: committed deformation gradient (N, 3, 3).
        be_n: committed elastic left Cauchy-Green tensor (N, 3, 3).
        volume_n: committed volumes (N,).
        state: the committed material state.
        dim: 2 (plane strain) or 3.
        compiled: True / False to force the compiled kernel or the numpy reference; None:
            the material's ``compiled``, else by size.
        regularisation: the nonlocal input of a regularised return map, or None.

    Returns:
        The :class:`FiniteStrainResponse` of :func:`hencky_update_numpy`.
    """
    if compiled is None:
        compiled = getattr(material, "compiled", None)
    params = getattr(material, "kernel_parameters", lambda: None)()
    n = np.shape(grad_du)[0] if np.ndim(grad_du) else 0
    plastic = not getattr(material, "linear", False)
    if params is None or (regularisation is not None and not plastic) \
            or not use_compiled(n, compiled):
        return hencky_update_numpy(material, grad_du, gradients_n, F_n, be_n, volume_n,
                                   state, dim, regularisation)
    grad_du, gradients_n = _check_increment(grad_du, gradients_n, dim)
    chi, shift = 0.0, None
    if plastic:
        material._check_state(state, n)
        if regularisation is not None:
            chi, shift = material._nonlocal_input(state, n, regularisation)
        material._check_modulus(3)
        ep_n, a_n, sy0 = state["plastic_strain"], state["eq_plastic_strain"], state["sigma_y0"]
    else:
        ep_n, a_n, sy0 = np.zeros((n, 3, 3)), np.zeros(n), np.zeros(n)
    out = hencky_von_mises(grad_du, gradients_n, F_n, be_n, volume_n, ep_n, a_n, sy0, params,
                           plastic, dim, chi, shift)
    status = out["status"]
    if np.any(status != 0):
        _raise_for(status, grad_du, F_n, be_n, dim)
    tau = out["kirchhoff"]
    if plastic:
        computed = {"plastic_strain": out["plastic_strain"],
                    "eq_plastic_strain": out["eq_plastic_strain"]}
        new_state = {key: computed[key] if key in computed else np.array(value, copy=True)
                     for key, value in state.items()}
    else:
        new_state = {}
    coupling = None
    if shift is not None:
        coupling = Coupling(out["eq_plastic_strain"].copy(), out["dkappa_dstrain"],
                            out["dkappa_dkbar"], out["dstress_dkbar"])
    return FiniteStrainResponse(
        stress=out["stress"], tangent=out["tangent"], gradients=out["gradients"],
        volume=out["volume"], state=new_state, be=out["be"], F=out["F"], kirchhoff=tau,
        elastic_strain=out["elastic_strain"], coupling=coupling)


def _raise_for(status: npt.NDArray[np.int8], grad_du: Array, F_n: Array, be_n: Array,
               dim: int) -> None:
    """The ConvergenceError of :func:`hencky_update_numpy` for the first failing check."""
    for code in (INVERTED_STEP, INVERTED, NOT_SPD, NOT_FINITE):
        bad = np.flatnonzero(status == code)
        if bad.size:
            break
    if code == NOT_FINITE:
        raise ConvergenceError("the material update returned NaN or Inf")
    dF = np.broadcast_to(np.eye(3), (bad.size, 3, 3)).copy()
    dF[:, :dim, :dim] += grad_du[bad]
    if code == INVERTED_STEP:
        raise ConvergenceError(
            f"{bad.size} material point(s) inverted in the step "
            f"(det dF = {np.linalg.det(dF).min():.3e} <= 0); use smaller load steps."
        )
    if code == INVERTED:
        raise ConvergenceError(f"{bad.size} material point(s) inverted (det F <= 0)")
    b_tr = dF @ np.asarray(be_n, dtype=float)[bad] @ dF.transpose(0, 2, 1)
    _positive(np.linalg.eigvalsh(0.5 * (b_tr + b_tr.transpose(0, 2, 1))),
              "the trial elastic left Cauchy-Green tensor")
    raise ConvergenceError(  # pragma: no cover - eigvalsh agrees with the kernel on signs
        f"the trial elastic left Cauchy-Green tensor is not positive definite at {bad.size} "
        "point(s); use smaller load steps."
    )


def _check_increment(grad_du: Array, gradients_n: Array, dim: int) -> tuple[Array, Array]:
    """Validated float arrays grad_du (N, d, d) and gradients_n (N, nn, d)."""
    if dim not in (2, 3):
        raise GimpxError(
            f"finite strain needs a 2D or 3D grid (got dim = {dim}); a 1D grid has no "
            "plane-strain or 3D deformation gradient: use the small-strain formulation."
        )
    grad_du = np.asarray(grad_du, dtype=float)
    gradients_n = np.asarray(gradients_n, dtype=float)
    n = grad_du.shape[0]
    if grad_du.shape != (n, dim, dim) or gradients_n.shape[0] != n or \
            gradients_n.shape[2:] != (dim,):
        raise GimpxError(
            f"hencky_update expects grad_du (N, {dim}, {dim}) and gradients_n (N, nn, {dim}); "
            f"got {grad_du.shape} and {gradients_n.shape}."
        )
    if not np.all(np.isfinite(grad_du)):
        raise ConvergenceError("the displacement increment gradient has NaN or Inf")
    return grad_du, gradients_n


def hencky_update_numpy(
    material: Material,
    grad_du: Array,
    gradients_n: Array,
    F_n: Array,
    be_n: Array,
    volume_n: Array,
    state: dict[str, Array],
    dim: int,
    regularisation: Nonlocal | None = None,
) -> FiniteStrainResponse:
    """Hencky finite-strain update of the points for the increment of the load step.

    Inputs: ``grad_du`` (N, d, d) = sum_a du_a (x) G_n,a, the gradient of the grid increment
    of the step w.r.t. the configuration at the start of the step (``stencil.gradient(du)``);
    ``gradients_n`` (N, nn, d) the basis gradients G_n in that configuration; ``F_n``, ``be_n``
    (N, 3, 3) and ``volume_n`` (N,) committed at the end of the last step; ``state`` the
    committed material state; ``dim`` 2 (plane strain, dF_zz = 1) or 3.

    The tangent is the exact linearisation of the internal force of this particle,

        f_ai(du) = v sigma_ij G_aj = (v_n / det F_n) tau_ij(b^e_tr) (G_n dF^-1)_aj,

    i.e. df_ai = v G_aj A_ijkl G_bl du_bk, with (d(dF) = dh dF, dh = du_b (x) G_b)

        A_ijkl = 1/(2J) D_ijmn L_mnop B_opkl - sigma_il delta_jk,
        B_opkl = delta_ok be_tr_pl + delta_pk be_tr_ol,

    where D = d tau / d eps^e_tr is the material's consistent tangent (``update_elastic`` with
    dim = 3), L = :func:`dlog_db` (b^e_tr), and J = det(F) = det(dF) det(F_n), the same J as
    in sigma = tau / J (the factor is c/v with c = v_n / det F_n, v = det(dF) v_n). With L
    symmetric in (o, p) the first term equals (1/J) (D : L)_ijkq be_tr_ql, which is how it is
    evaluated. It is not major-symmetric term by term; for an elastic material the total
    stiffness is symmetric (it is the Hessian of the stored energy).

    A regularised update (``regularisation``, :class:`gimpx.materials.base.Nonlocal`) passes
    it to the return map in log strain and turns the material's coupling into the current
    configuration: with K = d kappa / d eps^e_tr, d kappa / d h_kl = (K : L)_kq be_tr_ql
    (the chain of the tangent above) and d sigma / d kappa_bar = (d tau / d kappa_bar) / J.

    This is the reference of the compiled kernel :func:`hencky_update` runs for linear
    elastic and von Mises materials, local and regularised.
    """
    grad_du, gradients_n = _check_increment(grad_du, gradients_n, dim)
    n = grad_du.shape[0]
    eye = np.eye(3)
    dF = np.broadcast_to(eye, (n, 3, 3)).copy()
    dF[:, :dim, :dim] += grad_du
    det_dF = np.linalg.det(dF)
    if np.any(det_dF <= 0.0):
        raise ConvergenceError(
            f"{int((det_dF <= 0.0).sum())} material point(s) inverted in the step "
            f"(det dF = {det_dF.min():.3e} <= 0); use smaller load steps."
        )
    F = dF @ F_n
    J = np.linalg.det(F)
    if np.any(J <= 0.0):
        raise ConvergenceError(
            f"{int((J <= 0.0).sum())} material point(s) inverted (det F <= 0)"
        )
    b_tr = dF @ be_n @ dF.transpose(0, 2, 1)
    b_tr = 0.5 * (b_tr + b_tr.transpose(0, 2, 1))
    lam, q = np.linalg.eigh(b_tr)
    _positive(lam, "the trial elastic left Cauchy-Green tensor")
    eps_tr = _compose(q, 0.5 * np.log(lam))
    if regularisation is None:
        response = material.update_elastic(eps_tr, state, 3)
    else:
        response = material.update_elastic(eps_tr, state, 3, regularisation=regularisation)
    tau = np.asarray(response.stress, dtype=float)
    if not np.all(np.isfinite(tau)):
        raise ConvergenceError("the material update returned NaN or Inf")
    D = np.asarray(response.tangent, dtype=float)
    if D.shape[1:] != (3, 3, 3, 3) or D.shape[0] not in (1, n):
        raise GimpxError(
            f"the material tangent for dim = 3 must have shape (N or 1, 3, 3, 3, 3), got "
            f"{D.shape}."
        )
    eps_e = eps_tr if response.elastic_strain is None else response.elastic_strain
    be = sym_exp(2.0 * eps_e)
    sigma = tau / J[:, None, None]
    L = _dlog_spectral(lam, q).reshape(n, 9, 9)
    DL = D.reshape(-1, 9, 9) @ L  # (D : L)_ij,op
    A = (DL.reshape(n, 27, 3) @ b_tr).reshape(n, 3, 3, 3, 3) / J[:, None, None, None, None]
    for j in range(3):
        A[:, :, j, j, :] -= sigma  # - sigma_il delta_jk
    s = slice(0, dim)
    G = gradients_n @ np.linalg.inv(dF)[:, s, s]  # G_aj = G_n,am dF^-1_mj
    coupling = None
    if regularisation is not None:
        c = response.coupling
        KL = (c.dkappa_dstrain.reshape(n, 1, 9) @ L).reshape(n, 3, 3)  # (K : L)_kq
        coupling = Coupling(c.kappa, (KL @ b_tr)[:, s, s], c.dkappa_dkbar,
                            c.dstress_dkbar[:, s, s] / J[:, None, None])
    return FiniteStrainResponse(
        stress=sigma,
        tangent=np.ascontiguousarray(A[:, s, s, s, s]),
        gradients=G,
        volume=np.asarray(volume_n, dtype=float) * det_dF,
        state=response.state,
        be=be,
        F=F,
        kirchhoff=tau,
        elastic_strain=np.asarray(eps_e, dtype=float),
        coupling=coupling,
    )


class Hencky:
    """Updated-Lagrangian finite strain, Hencky elasticity (:func:`hencky_update`).

    The material law runs in logarithmic strain through ``material.update_elastic`` (3D),
    each material of a scene with several on its own points
    (:func:`gimpx.materials.dispatch.by_material`); the internal force uses the current
    gradients and volumes the update returns. The strain operator runs the update
    (``operator.finite_update``): the standard one is :func:`hencky_update`, F-bar
    (:mod:`gimpx.kinematics.fbar`) first averages det(dF) over the stencil groups. A point law
    with a ``regularisation(step, it, state)`` method (gradient plasticity's) passes its
    nonlocal input to the return map; the coupling comes back in the response's extras.
    """

    name = "hencky"
    finite = True

    def evaluate(self, law, operator, step, it) -> PointResponse:
        """The points' trial response to the iterate (collective: an inverted point on one
        rank stops every rank)."""
        from gimpx.parallel import collectively

        grad = step.stencil.gradient(it.du)
        regularise = getattr(law, "regularisation", None)  # a regularised point law
        regularisation = None if regularise is None else regularise(step, it, step.points.state)
        with collectively(step.grid.comm):
            fs, extras = operator.finite_update(law.material, step, grad, regularisation)
        if fs.coupling is not None:
            extras = {**extras, "coupling": fs.coupling}
        return PointResponse(fs.stress, fs.tangent, fs.gradients, fs.volume, fs.state,
                             fs.elastic_strain, fs.F, fs.be, extras=extras)
