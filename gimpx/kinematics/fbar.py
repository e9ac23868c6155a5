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
j alone, each point keeping its own c. Both group means jump when a point enters another
group (a new stencil), which puts a converged state out of balance at the start of the next
step; ``patch = "cell"`` or ``"nodal"`` (:class:`ProjectedAverage`) takes either average
over the grid cells (with the fractions of the points' domains in them) or nodes (with the
GIMP weights) instead, projected there and back: continuous in the point positions, at the
price of a tangent that couples the points that share a cell (a node).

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
from scipy import sparse

from gimpx.errors import ConvergenceError, GimpxError
from gimpx.kinematics.hencky import FiniteStrainResponse, hencky_update
from gimpx.kinematics.small import StandardOperator
from gimpx.materials.base import Coupling, Nonlocal
from gimpx.terms.base import StepData

Array = npt.NDArray[np.float64]

#: the point state that carries det(F_bar), the volume ratio the material has seen
FBAR_J = "fbar_J"
#: the volumetric splits of dF: exponent 1/3 on the 3D tensor, or 1/d on the in-plane block
SPLITS = ("3d", "plane")
#: what is averaged: the total volume ratio det(F_bar_n) det(dF), or the step's det(dF)
AVERAGES = ("total", "step")
#: over what: the point's stencil group, or a field continuous in the point positions onto
#: which the average is projected and back (the grid cells, the grid nodes)
PATCHES = ("group", "cell", "nodal", "centre")
#: the patches that project onto a field continuous in the point positions
PROJECTED = ("cell", "nodal", "centre")


def check_options(split: str, average: str, patch: str = "group") -> None:
    """Refuse an unknown split, average or patch.

    Raises:
        GimpxError: naming the choices.
    """
    if split not in SPLITS:
        raise GimpxError(f"unknown F-bar split '{split}'; use one of {', '.join(SPLITS)}.")
    if average not in AVERAGES:
        raise GimpxError(f"unknown F-bar average '{average}'; use one of "
                         f"{', '.join(AVERAGES)}.")
    if patch not in PATCHES:
        raise GimpxError(f"unknown F-bar patch '{patch}'; use one of {', '.join(PATCHES)}.")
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


def cell_overlaps(grid, x: Array, half_width: Array) -> tuple[npt.NDArray[np.int64], Array]:
    """The fractions of each point's domain inside the grid cells it overlaps (a zero-width
    domain: its cell; a domain is clipped to the grid).

    Args:
        grid: the :class:`gimpx.BackgroundGrid` (uniform, axis-aligned).
        x: point centres (N, d).
        half_width: domain half-widths (N, d) (zeros for MPM's points).

    Returns:
        Flat cell indices (N, k^d) and fractions (N, k^d) that sum to one per point, k the
        most cells a domain spans along an axis (unused slots: cell 0, fraction 0).
    """
    x = np.asarray(x, dtype=float)
    n, d = x.shape
    lo = np.maximum((x - half_width - grid.lower) / grid.spacing, 0.0)
    hi = np.minimum((x + half_width - grid.lower) / grid.spacing, grid.cells)
    first = np.clip(np.floor(lo), 0, grid.cells - 1).astype(np.int64)
    k = int(max(1, np.ceil(hi - first).max(initial=1.0))) if n else 1
    cells = np.zeros((n, 1), dtype=np.int64)
    fractions = np.ones((n, 1))
    stride = 1
    for axis in range(d):
        c = first[:, axis:axis + 1] + np.arange(k)  # (N, k)
        length = hi[:, axis] - lo[:, axis]
        inside = np.clip(np.minimum(hi[:, axis:axis + 1], c + 1.0)
                         - np.maximum(lo[:, axis:axis + 1], c), 0.0, None)
        f = np.where(length[:, None] > 0.0, inside / np.where(length > 0.0, length, 1.0)[:, None],
                     (np.arange(k) == 0)[None, :].astype(float))
        f = np.where(c < grid.cells[axis], f, 0.0)
        c = np.minimum(c, grid.cells[axis] - 1)
        cells = (cells[:, :, None] + stride * c[:, None, :]).reshape(n, -1)
        fractions = (fractions[:, :, None] * f[:, None, :]).reshape(n, -1)
        stride *= int(grid.cells[axis])
    return cells, fractions


class ProjectedAverage:
    """A B-bar or F-bar average projected onto a coarse field and back: onto the grid cells
    with the fractions of the points' domains inside them (``patch = "cell"``,
    :func:`cell_overlaps`) or onto the grid nodes with the GIMP weights (``patch = "nodal"``,
    a nodal mixed discretisation of the volumetric constraint, Mast, Mackenzie-Helnwein,
    Arduino, Miller & Shin 2012, J. Comput. Phys. 231):

        x_hat_c = sum_q phi_cq V_q x_q / sum_q phi_cq V_q,     P(x)_p = sum_c phi_cp x_hat_c,

    with phi the weights of the step (fixed within it) and V the volume weights (the
    reference volumes V_0 for the total average x = c j, whose projection is J_bar; the
    volumes v_n at the start of the step for the step's average x = j, J_bar = c P(j)). The
    weights are continuous in the point positions (the cell fractions of uGIMP/cpGIMP
    domains; MPM's zero-width points jump from cell to cell), so, unlike a stencil group's
    mean, P does not jump when a point crosses a grid line; a point's weights sum to one, so
    P(1) = 1 and the step average's zero increment keeps the converged stress exactly. Onto
    the cells there is one constraint per cell, as with B-bar; onto the nodes about one per
    cell too, each smoothed over two cells. The linearisation of ln J_bar,

        d ln J_bar_p = sum_b Gbar_pb . du_b,
        Gbar_pb = (1 / D_p) sum_c phi_cp (1 / W_c) sum_q phi_cq w_q G_qb,  W_c = sum_q phi_cq V_q,

    (D = J_bar and w = V_0 c j for the total average, D = J_bar / c and w = v_n j for the
    step's) couples a point to the points that share a cell (node) with it; the coupling
    stiffness sum_p u_p (x) Gbar_p (u_p = v_p G_p Q_p, :func:`fbar_update`) is the sum over
    the targets c of alpha_c (x) beta_c, alpha_c = sum_p phi_cp u_p / D_p and
    beta_c = (1 / W_c) sum_q phi_cq w_q G_q, formed by sparse products (:meth:`coupling`) on
    the dof pairs :attr:`rows`, :attr:`cols`.

    Args:
        targets: the cells or nodes each point projects onto (N, k).
        weights: its weights phi (N, k), summing to one per point.
        n_targets: the number of cells or nodes.
        nodes: the points' local stencil nodes (N, nn).
        volume: the volume weights V (N,).
        n_nodes: the number of local nodes.
        dim: the grid dimension d.
        both_sides: reserve the pairs of a coupling projected on both sides (B-bar's
            sum_p Gbar_p (x) Gbar_p: nodes that reach two targets of one point) besides the
            one-sided pairs (F-bar's sum_p u_p (x) Gbar_p).
    """

    def __init__(self, targets: npt.NDArray[np.int64], weights: Array, n_targets: int,
                 nodes: npt.NDArray[np.int64], volume: Array, n_nodes: int, dim: int,
                 both_sides: bool = False) -> None:
        n, nn = nodes.shape
        self.dim, self.n_nodes = dim, n_nodes
        self.nodes = np.asarray(nodes, dtype=np.int64)
        self.volume = np.asarray(volume, dtype=float)
        k = targets.shape[1]
        #: phi_cp as a (targets, N) matrix
        self.weights_t = sparse.csr_matrix(
            (np.asarray(weights, dtype=float).ravel(),
             np.asarray(targets, dtype=np.int64).ravel(), np.arange(n + 1) * k),
            shape=(n, n_targets)).T.tocsr()
        support = self.weights_t @ self.volume
        self.inverse_support = np.divide(1.0, support, out=np.zeros(n_targets),
                                         where=support > 0.0)
        # the node pairs (a, b) with points p at a and q at b that share a target
        member = sparse.csr_matrix((np.ones(n * nn), self.nodes.ravel(), np.arange(n + 1) * nn),
                                   shape=(n, n_nodes))
        touch = self.weights_t.astype(bool).astype(float)  # (targets, N)
        reach = touch @ member  # (targets, nodes)
        if both_sides:  # nodes reaching targets c1, c2 that one point overlaps
            pairs = (reach.T @ ((touch @ touch.T) @ reach)).tocoo()
        else:
            pairs = (reach.T @ reach).tocoo()
        comp = np.arange(dim)
        shape = (pairs.nnz, dim, dim)
        rows = np.broadcast_to(pairs.row.astype(np.int64)[:, None, None] * dim
                               + comp[:, None], shape)
        cols = np.broadcast_to(pairs.col.astype(np.int64)[:, None, None] * dim + comp, shape)
        self.size = n_nodes * dim
        self.keys = np.sort((rows * self.size + cols).ravel())
        #: the dof rows and columns of the coupling (local dofs n d + i)
        self.rows, self.cols = np.divmod(self.keys, self.size)

    @classmethod
    def onto_nodes(cls, stencil, volume: Array, dim: int,
                   both_sides: bool = False) -> ProjectedAverage:
        """The projection onto the grid nodes with the step's GIMP weights (volume weights
        ``volume``)."""
        return cls(stencil.nodes, stencil.weights, stencil.node_volume.size, stencil.nodes,
                   volume, stencil.node_volume.size, dim, both_sides)

    @classmethod
    def onto_cells(cls, grid, stencil, points, volume: Array,
                   both_sides: bool = False) -> ProjectedAverage:
        """The projection onto the grid cells with the fractions of the points' domains
        inside them (zero-width domains with MPM; volume weights ``volume``)."""
        half_width = (np.zeros_like(points.x) if stencil.scheme == "mpm"
                      else points.half_width)
        cells, fractions = cell_overlaps(grid, points.x, half_width)
        return cls(cells, fractions, int(np.prod(grid.cells)), stencil.nodes, volume,
                   stencil.node_volume.size, grid.dim, both_sides)

    @classmethod
    def onto_centre_cells(cls, grid, stencil, points, volume: Array,
                          both_sides: bool = False) -> ProjectedAverage:
        """The mean over the points whose centres lie in one grid cell (``patch =
        "centre"``: disjoint patches, each point wholly in the cell of its centre; a point
        changes patch when its centre crosses a grid line)."""
        cells = grid.flat_cell_of(points.x)[:, None]
        return cls(cells, np.ones(cells.shape), int(np.prod(grid.cells)), stencil.nodes,
                   volume, stencil.node_volume.size, grid.dim, both_sides)

    @classmethod
    def of_step(cls, patch: str, step: StepData, volume: Array,
                both_sides: bool = False) -> ProjectedAverage:
        """The step's projection over ``patch`` ("cell" or "nodal").

        Raises:
            GimpxError: on more than one process (the projection sums over the points of
                every rank at each cell or node, which gimpx does not do yet).
        """
        if step.grid.comm.size > 1:
            raise GimpxError(f"patch = '{patch}' runs on one process: run without mpiexec, "
                             "or use patch = 'group'.")
        if patch == "nodal":
            return cls.onto_nodes(step.stencil, volume, step.grid.dim, both_sides)
        if patch == "centre":
            return cls.onto_centre_cells(step.grid, step.stencil, step.points, volume,
                                         both_sides)
        return cls.onto_cells(step.grid, step.stencil, step.points, volume, both_sides)

    def mean(self, values: Array) -> Array:
        """P(x)_p = sum_c phi_cp sum_q phi_cq V_q x_q / sum_q phi_cq V_q for x (N,): (N,)."""
        projected = self.inverse_support * (self.weights_t @ (self.volume * values))
        return self.weights_t.T @ projected

    def gather(self, values: Array) -> sparse.csr_matrix:
        """sum_p phi_cp x_p of per-point dof vectors x (N, nn, d): (targets, n_nodes d)."""
        return self.weights_t @ self._dof_rows(values)

    def project(self, values: Array) -> sparse.csr_matrix:
        """(1 / W_c) sum_q phi_cq x_q of per-point dof vectors x (N, nn, d) (the volume
        weights already in x): (targets, n_nodes d)."""
        return sparse.diags(self.inverse_support) @ self.gather(values)

    def on_pattern(self, matrix: sparse.spmatrix) -> Array:
        """The entries of an (n_nodes d)^2 matrix on (:attr:`rows`, :attr:`cols`): (M,)."""
        product = matrix.tocoo()
        keys = product.row.astype(np.int64) * self.size + product.col
        values = np.zeros(self.keys.size)
        np.add.at(values, np.searchsorted(self.keys, keys), product.data)
        return values

    def _dof_rows_of(self, points: npt.NDArray[np.int64], values: Array) -> sparse.csr_matrix:
        """Dof vectors (m, nn, d) of the points ``points`` (m,) as an (m, n_nodes d) sparse
        matrix."""
        m, d = values.shape[0], self.dim
        cols = (self.nodes[points][:, :, None] * d + np.arange(d)).reshape(m, -1)
        indptr = np.arange(m + 1, dtype=np.int64) * cols.shape[1]
        return sparse.csr_matrix((values.reshape(m, -1).ravel(), cols.ravel(), indptr),
                                 shape=(m, self.n_nodes * d))

    def _dof_rows(self, values: Array) -> sparse.csr_matrix:
        """Per-point dof vectors (N, nn, d) as a (N, n_nodes d) sparse matrix."""
        n = values.shape[0]
        d = self.dim
        cols = (self.nodes[:, :, None] * d + np.arange(d)).reshape(n, -1)
        indptr = np.arange(n + 1, dtype=np.int64) * cols.shape[1]
        return sparse.csr_matrix((values.reshape(n, -1).ravel(), cols.ravel(), indptr),
                                 shape=(n, self.size))

    def coupling(self, u: Array, denominator: Array, gradients: Array,
                 weights: Array) -> Array:
        """The coupling stiffness sum_p u_p (x) Gbar_p on (:attr:`rows`, :attr:`cols`).

        Args:
            u: u_p,ai = v_p G_aj Q_ij per point (N, nn, d).
            denominator: D_p (N,) (the class docstring).
            gradients: current basis gradients G_q (N, nn, d).
            weights: w_q (N,) (the class docstring).

        Returns:
            The values (M,) in the order of :attr:`rows`.
        """
        alpha = self.gather(u / denominator[:, None, None])
        beta = self.project(gradients * weights[:, None, None])
        return self.on_pattern(alpha.T @ beta)


def fbar_update(material, grad_du: Array, gradients_n: Array, F_n: Array, be_n: Array,
                volume_n: Array, state: dict[str, Array], dim: int,
                order: npt.NDArray[np.int64], starts: npt.NDArray[np.int64],
                split: str = "3d", average: str = "total",
                compiled: bool | None = None, projection: ProjectedAverage | None = None,
                regularisation: Nonlocal | None = None,
                material_index: npt.ArrayLike | None = None
                ) -> tuple[FiniteStrainResponse, Array | None, Array]:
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
        average: "total" (the mean of det(F_bar_n) det(dF)) or "step" (the mean of det(dF)
            alone, each point keeping its own history); the module docstring.
        compiled: passed to :func:`hencky_update` (None: its own choice).
        projection: the step's :class:`ProjectedAverage` (the cell or nodal patch, built
            with the weights V_0 = v_n / det(F_n) for "total", v_n for "step"), or None
            for the stencil groups.
        regularisation: the nonlocal input of a regularised return map (gradient
            plasticity), for a material whose hardening variable does not depend on the
            volume change (von Mises): its coupling is then that of dF_bar with the Cauchy
            stress rescaled as sigma is (d kappa / d h has no trace, so the volumetric
            scaling of dF_bar adds nothing to it).
        material_index: with several materials (a :class:`gimpx.MaterialSet`), each
            point's material (N,): each material's Hencky update runs on its own points
            (:func:`gimpx.materials.dispatch.by_material`); the average is over all points.

    Returns:
        The response (stress sigma = tau / det(F_bar), the spatial tangent A of dF_bar, the
        material state with ``fbar_J`` = det(F_bar), b^e, and the actual F = dF F_n,
        current gradients G = G_n dF^-1 and volumes v = j v_n), the group-mean current
        gradients Gbar (N, nn, d) (with a projection instead the inputs of
        :meth:`ProjectedAverage.coupling`: ``{"denominator": D (N,), "weights": w (N,)}``,
        d ln J_bar_p = sum_c phi_cp W_c^-1 sum_q phi_cq w_q G_q . du / D_p) and Q (N, d, d)
        of the coupling term.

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
    # (or projected onto the cells or nodes and back, ProjectedAverage, with these weights)
    if average == "total":
        weights = volume_n / det_n * det_bar_n * j  # V_0 c j
        j_bar = (group_mean_numpy(det_bar_n * j, volume_n / det_n, order, starts)
                 if projection is None else projection.mean(det_bar_n * j))
        denominator = j_bar
    else:  # det(F_bar) = c J_step, J_step the v_n-weighted mean of j
        weights = volume_n * j
        j_bar = det_bar_n * (group_mean_numpy(j, volume_n, order, starts)
                             if projection is None else projection.mean(j))
        denominator = j_bar / det_bar_n
    scale = (j_bar / (det_bar_n * j)) ** (1.0 / m)
    scaled = scale[:, None, None] * dF_m - np.eye(m)
    if material_index is None:
        fs = hencky_update(material, scaled, G_m, F_n, be_n, volume_n, material_state, m,
                           compiled, regularisation=regularisation)
    else:  # (regularisation takes one material: BBar.check)
        from gimpx.materials.dispatch import by_material

        fs = by_material(material, material_index, hencky_update, scaled, G_m, F_n, be_n,
                         volume_n, material_state, dim=m, compiled=compiled)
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
    if fs.coupling is not None:
        c = fs.coupling
        fs.coupling = Coupling(c.kappa, np.ascontiguousarray(c.dkappa_dstrain[:, s, s]),
                               c.dkappa_dkbar, c.dstress_dkbar[:, s, s] * ratio)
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
    if projection is not None:
        return fs, {"denominator": denominator, "weights": weights}, q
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
    gradients and volumes, and the stiffness with the group coupling (:func:`fbar_coupling`)
    or, over a projected patch ("cell", "nodal"), the coupling of the points that share a
    cell or node (:meth:`ProjectedAverage.coupling`) on dof pairs the step's matrix reserves
    (:meth:`tangent_pattern`).

    Args:
        split: "3d" or "plane" (:func:`fbar_update`).
        average: "total" or "step" (:func:`fbar_update`).
        patch: "group" (the stencil groups), "cell" or "nodal" (:class:`ProjectedAverage`).

    Raises:
        GimpxError: for an unknown choice.
    """

    name = "fbar"

    def __init__(self, split: str = "3d", average: str = "total", patch: str = "group") -> None:
        check_options(split, average, patch)
        self.split, self.average, self.patch = split, average, patch
        self._projection: tuple[object, ProjectedAverage] | None = None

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

    def projection(self, step: StepData) -> ProjectedAverage:
        """The step's :class:`ProjectedAverage` (built once per stencil), with the volume
        weights of the average (V_0 = v_n / det(F_n) for "total", v_n for "step").

        Raises:
            GimpxError: on more than one process (the projection sums over the points of
                every rank at each cell or node, which gimpx does not do yet).
        """
        if self._projection is not None and self._projection[0] is step.stencil:
            return self._projection[1]
        volume = step.points.volume
        if self.average == "total":
            volume = volume / np.linalg.det(step.points.F)
        projection = ProjectedAverage.of_step(self.patch, step, volume)
        self._projection = (step.stencil, projection)
        return projection

    def tangent_pattern(self, step: StepData) -> tuple[npt.NDArray[np.int64],
                                                       npt.NDArray[np.int64]] | None:
        """The dof pairs (rows, cols) beyond the stencil pairs that the tangent fills: those
        of a projected patch's coupling (None for the stencil groups)."""
        if self.patch not in PROJECTED:
            return None
        projection = self.projection(step)
        return projection.rows, projection.cols

    def finite_update(self, material, step: StepData, grad,
                      regularisation=None) -> tuple[FiniteStrainResponse, dict]:
        """The F-bar update of the step's points (:func:`fbar_update`) and the extras the
        stiffness needs (``mean_gradients``, or ``fbar_coupling`` over a projected patch,
        and ``fbar_q``), with the regularised return map of gradient plasticity when
        ``regularisation`` (its nonlocal input) is given (one von Mises material,
        :meth:`gimpx.kinematics.BBar.check`)."""
        points, asm = step.points, step.assembler
        projection = self.projection(step) if self.patch in PROJECTED else None
        fs, mean, q = fbar_update(
            material, grad, step.stencil.gradients, points.F, points.be, points.volume,
            points.state, step.grid.dim, asm.order, asm.group_starts, self.split,
            self.average, projection=projection, regularisation=regularisation,
            material_index=None if regularisation is not None else points.material)
        key = "mean_gradients" if projection is None else "fbar_coupling"
        return fs, {key: mean, "fbar_q": q}

    def stiffness(self, step: StepData, trial):
        """The standard stiffness (pair blocks) plus the group coupling summed onto them;
        over a projected patch, the coupling's own-point part -v G_aj Q_ij G_bk in the pair
        blocks (a tangent A_ijkl - Q_ij delta_kl) and the rest in :meth:`wide_stiffness`."""
        asm = step.assembler
        q = trial.extras["fbar_q"]
        if self.patch in PROJECTED:
            tangent = trial.tangent - q[:, :, :, None, None] * np.eye(asm.dim)
            return asm.group_stiffness(trial.gradients, tangent, trial.volume)
        blocks = asm.group_stiffness(trial.gradients, trial.tangent, trial.volume)
        coupling = fbar_coupling(trial.gradients, trial.extras["mean_gradients"], q,
                                 trial.volume, asm.order, asm.group_starts)
        blocks.add(asm.pairs.sum_blocks(coupling, asm.dim))
        return blocks

    def wide_stiffness(self, step: StepData, trial) -> Array | None:
        """A projected patch's coupling sum_p v_p (G_p Q_p) (x) Gbar_p on the dof pairs of
        :meth:`tangent_pattern` (None for the stencil groups)."""
        if self.patch not in PROJECTED:
            return None
        u = np.einsum("paj,pij->pai", trial.gradients, trial.extras["fbar_q"])
        u *= trial.volume[:, None, None]
        inputs = trial.extras["fbar_coupling"]
        return self.projection(step).coupling(u, inputs["denominator"], trial.gradients,
                                              inputs["weights"])
