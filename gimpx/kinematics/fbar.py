"""F-bar: the finite-strain counterpart of the B-bar group average (anti-locking).

At finite strain the volumetric constraint of each point is det(dF) (the volume change of
the step), not tr(eps). The F-bar method (de Souza Neto, Peric, Dutko & Owen 1996, IJSS 33;
for the material point method Coombs, Charlton, Cortis & Augarde 2018, CMAME 333) gives the
material a deformation gradient whose volume change is a mean over a patch. gimpx's patch
is the point's stencil group (the points whose weights reach the same grid nodes, about the
points of one cell: the group :class:`gimpx.kinematics.bbar.BBarOperator` averages over):

    dF_bar = (J_bar / (c j))^(1/3) dF,    j = det(dF),    c = det(F_bar_n),
    J_bar = sum_q V_q c_q j_q / sum_q V_q    (V = v_n / det(F_n), the reference volumes),

with dF the deformation gradient of the load step at a point (relative to the configuration
at the start of the step, dF_zz = 1 in plane strain) and c the volume ratio the material
has seen up to the step (``fbar_J`` in the point state; det(F_n) when absent, 1 at the
start). So every point of a group ends the step with det(F_bar) = c det(dF_bar) = J_bar,
the group's F-bar volume over its reference volume. Averaging the total volume ratio, not
only the step's det(dF), matters in a material point method: points change groups as they
move, and with the step's average alone a group would hold points whose volumetric history
(and pressure) differ; the standard F-bar force would then carry those differences (the
strip footing's limit load came out 2.9 % above the B-bar one, docs/results/fbar_locking.json),
where averaging the total makes the pressure uniform over each group, as B-bar's is. A group
that receives points of other groups averages their volume ratios at once, also in a step
with no motion (a projection of the volumetric state onto the new groups). ``average =
"step"`` gives the classical incremental form instead: J_bar / c = the v_n-weighted mean of
j alone, each point keeping its own c.

Exponent: 1/3 by default also in plane strain (``split = "3d"``: dF_bar_zz becomes
(J_bar / (c j))^(1/3), while the points' own F stays plane), which linearises to gimpx's
B-bar strain eps - (tr eps - theta_bar) I / 3; ``split = "plane"`` scales only the in-plane
block by the power 1/d (dF_bar_zz = 1), offered with ``average = "step"`` only. Both give
det(dF_bar) = J_bar / c.

The material sees only F_bar: the trial elastic left Cauchy-Green tensor is
b^e_tr = dF_bar b^e_n dF_bar^T, the return map gives tau (Hencky,
:func:`gimpx.kinematics.hencky.hencky_update`, run with dF_bar), and the Cauchy stress is
sigma = tau / det(F_bar) = tau / J_bar. The points themselves follow the grid: their
F = dF F_n, current volume v = j v_n and current basis gradients G = G_n dF^-1 are those of
the actual motion, and the internal force is the standard one of the current configuration
(de Souza Neto's form),

    f_ai = v sigma_ij G_aj.

Its exact linearisation (dh = sum_b du_b (x) G_b, the increment's current gradient) is

    K_ai,bk = v G_aj A_ijkl G_bl + v G_aj Q_ij (Gbar_bk - G_bk),
    Q_ij = (1/m) A_ijnn - (1 - 1/m) sigma_ij      (n summed over the m scaled axes),
    Gbar_b = sum_q w_q G_q,b / sum_q w_q,   w_q = V_q c_q j_q,

with m = 3 (or d), A the spatial tangent of dF_bar (its material part divided by
det(F_bar)), because d ln J_bar = sum_b Gbar_b . du_b. The second term couples every point
to its whole group; it is not symmetric (F-bar has no potential). A group of one point, or
a homogeneous deformation, gives dF_bar = dF and the standard Hencky result.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gimpx.errors import ConvergenceError, GimpxError
from gimpx.kinematics.hencky import FiniteStrainResponse, hencky_update
from gimpx.kinematics.small import StandardOperator
from gimpx.terms.base import StepData

Array = npt.NDArray[np.float64]

#: the point state that carries det(F_bar), the volume ratio the material has seen
FBAR_J = "fbar_J"
#: the volumetric splits of dF: exponent 1/3 on the 3D tensor, or 1/d on the in-plane block
SPLITS = ("3d", "plane")
#: what is averaged: the total volume ratio det(F_bar_n) det(dF), or the step's det(dF)
AVERAGES = ("total", "step")


def check_options(split: str, average: str) -> None:
    """Refuse an unknown split or average.

    Raises:
        GimpxError: naming the choices.
    """
    if split not in SPLITS:
        raise GimpxError(f"unknown F-bar split '{split}'; use one of {', '.join(SPLITS)}.")
    if average not in AVERAGES:
        raise GimpxError(f"unknown F-bar average '{average}'; use one of "
                         f"{', '.join(AVERAGES)}.")
    if split == "plane" and average == "total":
        raise GimpxError("fbar_split = 'plane' is offered with fbar_average = 'step' only (with "
                         "the total average the strip footing stops well below its limit "
                         "load, a Newton iterate inverting points at any step size): use "
                         "fbar_split = '3d' (the default) or fbar_average = 'step'.")


def group_mean_numpy(values: Array, weights: Array, order: npt.NDArray[np.int64],
                     starts: npt.NDArray[np.int64]) -> Array:
    """The weighted mean of ``values`` (N, ...) over each point's group, per point (N, ...).

    Groups are ``order`` split at ``starts`` (as :class:`gimpx.assembly.StencilAssembler`
    holds them); the same as :meth:`gimpx.assembly.StencilAssembler.group_mean`.
    """
    w = weights[order].reshape(-1, *([1] * (values.ndim - 1)))
    sums = np.add.reduceat(values[order] * w, starts[:-1], axis=0)
    totals = np.add.reduceat(w, starts[:-1], axis=0)
    out = np.empty_like(values)
    out[order] = np.repeat(sums / totals, np.diff(starts), axis=0)
    return out


def fbar_update(material, grad_du: Array, gradients_n: Array, F_n: Array, be_n: Array,
                volume_n: Array, state: dict[str, Array], dim: int,
                order: npt.NDArray[np.int64], starts: npt.NDArray[np.int64],
                split: str = "3d", average: str = "total",
                compiled: bool | None = None) -> tuple[FiniteStrainResponse, Array, Array]:
    """The F-bar finite-strain update of the points (the module docstring).

    Args:
        material: the scene's material (any material :func:`hencky_update` takes).
        grad_du: the increment's gradient w.r.t. the configuration at the start of the
            step (N, d, d) (``stencil.gradient(du)``).
        gradients_n: basis gradients at the start of the step G_n (N, nn, d).
        F_n: committed deformation gradients (N, 3, 3).
        be_n: committed elastic left Cauchy-Green tensors (N, 3, 3).
        volume_n: committed volumes (N,).
        state: the committed material state, with ``fbar_J`` = det(F_bar_n) (N,) (when
            absent, det(F_n)).
        dim: 2 (plane strain) or 3.
        order: the points sorted by group (N,).
        starts: where each group starts in ``order``, and N at the end (G + 1,).
        split: "3d" (exponent 1/3, also in plane strain) or "plane" (exponent 1/d on the
            in-plane block); see the module docstring.
        average: "total" (the group mean of det(F_bar_n) det(dF)) or "step" (the group mean
            of det(dF) alone, each point keeping its own history); the module docstring.
        compiled: passed to :func:`hencky_update` (None: its own choice).

    Returns:
        The response (stress sigma = tau / det(F_bar), the spatial tangent A of dF_bar, the
        material state with ``fbar_J`` = det(F_bar), b^e, and the actual F = dF F_n,
        current gradients G = G_n dF^-1 and volumes v = j v_n), the group-mean current
        gradients Gbar (N, nn, d) and Q (N, d, d) of the coupling term.

    Raises:
        GimpxError: for a 1D grid or arrays of the wrong shape.
        ConvergenceError: when a point inverts in the step (det dF <= 0), or as
            :func:`hencky_update` does.
    """
    if dim not in (2, 3):
        raise GimpxError(f"F-bar needs a 2D or 3D grid (got dim = {dim}).")
    check_options(split, average)
    grad_du = np.asarray(grad_du, dtype=float)
    gradients_n = np.asarray(gradients_n, dtype=float)
    volume_n = np.asarray(volume_n, dtype=float)
    n = grad_du.shape[0]
    if grad_du.shape != (n, dim, dim) or gradients_n.shape[0] != n or volume_n.shape != (n,):
        raise GimpxError(f"fbar_update expects grad_du (N, {dim}, {dim}), gradients_n "
                         f"(N, nn, {dim}) and volume_n (N,); got {grad_du.shape}, "
                         f"{gradients_n.shape} and {volume_n.shape}.")
    if not np.all(np.isfinite(grad_du)):
        raise ConvergenceError("the displacement increment gradient has NaN or Inf")
    dF = np.eye(dim) + grad_du
    j = np.linalg.det(dF)
    if np.any(j <= 0.0):
        raise ConvergenceError(
            f"{int((j <= 0.0).sum())} material point(s) inverted in the step "
            f"(det dF = {j.min():.3e} <= 0); use smaller load steps."
        )
    m = 3 if split == "3d" else dim  # the exponent is 1/m, applied to the first m axes
    dF_m = np.broadcast_to(np.eye(m), (n, m, m)).copy()
    dF_m[:, :dim, :dim] = dF
    G_m = np.zeros((*gradients_n.shape[:2], m))
    G_m[:, :, :dim] = gradients_n
    F_n = np.asarray(F_n, dtype=float)
    det_n = np.linalg.det(F_n)
    det_bar_n = np.asarray(state[FBAR_J], dtype=float) if FBAR_J in state else det_n
    material_state = {k: v for k, v in state.items() if k != FBAR_J}
    # det(F_bar) of every point of a group: the mean over the group of det(F_bar_n) j,
    # weighted by the reference volumes V_0 = v_n / det(F_n)
    if average == "total":
        weights = volume_n / det_n * det_bar_n * j  # V_0 c j
        j_bar = group_mean_numpy(det_bar_n * j, volume_n / det_n, order, starts)
    else:  # the step's mean: det(F_bar) = c J_step, J_step the v_n-weighted mean of j
        weights = volume_n * j
        j_bar = det_bar_n * group_mean_numpy(j, volume_n, order, starts)
    scale = (j_bar / (det_bar_n * j)) ** (1.0 / m)
    fs = hencky_update(material, scale[:, None, None] * dF_m - np.eye(m), G_m, F_n, be_n,
                       volume_n, material_state, m, compiled)
    # hencky_update divides tau by det(dF_bar F_n) = J_bar det(F_n); F-bar by det(F_bar) =
    # J_bar det(F_bar_n): rescale sigma and the material part of A (A + sigma_il delta_jk)
    ratio = (det_n / det_bar_n)[:, None, None]
    sm = slice(0, m)
    A = fs.tangent.copy()  # (N, m, m, m, m)
    for k in range(m):
        A[:, :, k, k, :] += fs.stress[:, sm, sm]
    fs.stress = fs.stress * ratio
    A *= ratio[:, :, :, None, None]
    for k in range(m):
        A[:, :, k, k, :] -= fs.stress[:, sm, sm]
    s = slice(0, dim)
    q = (np.einsum("pijkk->pij", A) / m - (1.0 - 1.0 / m) * fs.stress[:, sm, sm])[:, s, s]
    fs.tangent = np.ascontiguousarray(A[:, s, s, s, s])
    new_state = {k: np.array(v, copy=True) for k, v in state.items()}
    new_state.update(fs.state)
    new_state[FBAR_J] = j_bar
    fs.state = new_state
    # the points follow the actual motion of the grid
    F = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    F[:, :dim, :dim] = dF
    fs.F = F @ F_n
    fs.gradients = gradients_n @ np.linalg.inv(dF)
    fs.volume = volume_n * j
    # d ln(J_bar) = sum_b Gbar_b . du_b, Gbar weighted by the F-bar volumes V_0 c j (total)
    # or by the current volumes v_n j (step)
    mean_gradients = group_mean_numpy(fs.gradients, weights, order, starts)
    return fs, mean_gradients, q


def fbar_coupling(gradients: Array, mean_gradients: Array, q: Array, volume: Array,
                  order: npt.NDArray[np.int64], starts: npt.NDArray[np.int64],
                  chunk: int = 4096) -> Array:
    """The group sums of the F-bar coupling v (G_aj Q_ij) (Gbar - G)_bk: (G, nn d, nn d).

    Per point a rank-one matrix u (x) w with u_ai = v G_aj Q_ij and w = Gbar - G, so a
    group's sum is U^T W over its points (the module docstring); formed ``chunk`` points at
    a time.
    """
    n, nn, d = gradients.shape
    ne = nn * d
    n_groups = starts.size - 1
    group_of = np.repeat(np.arange(n_groups), np.diff(starts))  # group of order[i]
    out = np.zeros((n_groups, ne, ne))
    for lo in range(0, n, chunk):
        idx = order[lo:lo + chunk]
        u = np.einsum("paj,pij->pai", gradients[idx], q[idx]) * volume[idx][:, None, None]
        w = mean_gradients[idx] - gradients[idx]
        outer = u.reshape(-1, ne, 1) * w.reshape(-1, 1, ne)
        g = group_of[lo:lo + chunk]
        first = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
        out[g[first]] += np.add.reduceat(outer, first, axis=0)
    return out


class FBarOperator(StandardOperator):
    """The F-bar operator of a finite-strain run (what ``bbar`` becomes with
    ``finite_strain``): the update :func:`fbar_update`, the standard force with the current
    gradients and volumes, and the stiffness with the group coupling (:func:`fbar_coupling`).

    Args:
        split: "3d" or "plane" (:func:`fbar_update`).
        average: "total" or "step" (:func:`fbar_update`).

    Raises:
        GimpxError: for an unknown choice.
    """

    name = "fbar"

    def __init__(self, split: str = "3d", average: str = "total") -> None:
        check_options(split, average)
        self.split, self.average = split, average

    def finite_strain(self) -> FBarOperator:
        """Already the finite-strain operator."""
        return self

    def strain(self, step: StepData, grad):
        """Not a small-strain operator: B-bar is (:class:`gimpx.kinematics.bbar.BBarOperator`).

        Raises:
            GimpxError: always.
        """
        raise GimpxError("F-bar is the finite-strain operator; at small strain use B-bar "
                         "(the 'bbar' effect without 'finite_strain').")

    def finite_update(self, material, step: StepData, grad,
                      regularisation=None) -> tuple[FiniteStrainResponse, dict]:
        """The F-bar update of the step's points (:func:`fbar_update`) and the extras the
        stiffness needs (``mean_gradients``, ``fbar_q``); ``regularisation`` must be None
        (gradient plasticity refuses B-bar and F-bar)."""
        if regularisation is not None:
            raise GimpxError("F-bar does not take a regularised point law: remove 'bbar' or "
                             "'gradient_plasticity'.")
        points, asm = step.points, step.assembler
        fs, mean_gradients, q = fbar_update(
            material, grad, step.stencil.gradients, points.F, points.be, points.volume,
            points.state, step.grid.dim, asm.order, asm.group_starts, self.split,
            self.average)
        return fs, {"mean_gradients": mean_gradients, "fbar_q": q}

    def stiffness(self, step: StepData, trial):
        """The standard stiffness (pair blocks) plus the group coupling summed onto them."""
        asm = step.assembler
        blocks = asm.group_stiffness(trial.gradients, trial.tangent, trial.volume)
        coupling = fbar_coupling(trial.gradients, trial.extras["mean_gradients"],
                                 trial.extras["fbar_q"], trial.volume, asm.order,
                                 asm.group_starts)
        blocks.add(asm.pairs.sum_blocks(coupling, asm.dim))
        return blocks
