"""B-bar: volumetric strain averaged over the particles of a stencil group (anti-locking).

Isochoric plastic flow and near-incompressible elasticity lock with Q1 grids and several points
per cell: every point imposes its own volume constraint. The B-bar method (Hughes 1980; for
MPM Coombs et al. 2018) replaces the volumetric part of each point's strain by its average over
a patch:

    eps_bar = eps - (tr(eps) - theta_bar) I / 3,     theta_bar = sum_q v_q tr(eps_q) / sum_q v_q,

which relaxes the constraints to one per patch. gimpx averages over the points of a stencil
group (points whose weights reach the same grid nodes, about the points of one cell): the
averaged strain then lives on each point's own stencil, so the assembly pattern is unchanged.
The strain operator and its stiffness are in :func:`bbar_force` and :func:`bbar_stiffness`
below. With finite strain the same effect selects F-bar (:mod:`gimpx.kinematics.fbar`), its
finite-strain counterpart: det(dF) of the step averaged over the same groups.

A stencil group is a discrete label (a point's first stencil node) and its mean jumps when a
point crosses a grid line. ``patch = "cell"`` or ``"nodal"`` projects the trace of the
increment onto the grid cells (with the fractions of the points' domains in them) or nodes
(with the GIMP weights) and back, :class:`gimpx.kinematics.fbar.ProjectedAverage`, which is
continuous in the positions: theta_bar = P(tr deps) with weights v. ``patch = "centre"``
projects onto the cell of each point's centre alone (a discrete label, as a group, but a
cell's points even where their GIMP stencils differ). A projected patch's force is that of
the stress with its pressure projected, sigma - s I + P(s) I (s = tr(sigma) / 3), on each
point's own stencil (sum_p v_p s_p Gbar_p = sum_q v_q P(s)_q G_q); its stiffness
sum_p v_p Bbar_p^T A Bbar_p, Bbar = B_dev + I (x) Gbar / 3, couples the points that share a
cell (node), on dof pairs the step's matrix reserves (:meth:`BBarOperator.tangent_pattern`).

Dilatant plastic flow (Drucker-Prager, Mohr-Coulomb with psi > 0) still locks with B-bar:
each point ties its plastic volume change to its own plastic shear. ``dilatancy = "patch"``
also averages the plastic dilatancy over B-bar's disjoint patches ("group" or "centre"), one
constraint per patch (:mod:`gimpx.materials.patch_dilatancy`, :class:`PatchDilatancyLaw`); its
tangent adds a rank-one block per patch (:func:`dilatancy_stiffness`, :func:`dilatancy_coupling`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import sparse

from gimpx.errors import GimpxError
from gimpx.kinematics.fbar import (
    FBAR_J,
    PROJECTED,
    FBarOperator,
    ProjectedAverage,
    check_options,
)
from gimpx.kinematics.small import StandardOperator, pad3
from gimpx.terms.base import LawResponse, StepData, Term


class BBar(Term):
    """Average the volumetric deformation over stencil groups: B-bar at small strain, F-bar
    with ``finite_strain`` (see the module docstring and :mod:`gimpx.kinematics.fbar`).

    Args:
        fbar_split: with finite strain, the exponent of F-bar: "3d" (1/3, also in plane
            strain: the counterpart of this B-bar) or "plane" (1/d on the in-plane block).
        fbar_average: with finite strain, what F-bar averages: "total" (the volume ratio the
            material has seen) or "step" (the step's det(dF) only).
        patch: over what B-bar and F-bar average: "group" (the stencil groups), or,
            continuous as points cross grid lines (for large deformation), "cell" (the grid
            cells, with the fractions of the points' domains in them) or "nodal" (the grid
            nodes, with the GIMP weights); or "centre" (B-bar only: the points whose centres
            lie in one cell, disjoint patches for ``dilatancy = "patch"``). All but "group"
            on one process only.
        dilatancy: "patch" also averages the plastic dilatancy of Drucker-Prager and
            Mohr-Coulomb over the patches (:mod:`gimpx.materials.patch_dilatancy`: the
            remedy of dilatant locking with several points per cell; small strain, patch
            "centre" or "group"), or "local" (each point its own).

    Raises:
        GimpxError: for an unknown choice.
    """

    name = "bbar"

    def __init__(self, fbar_split: str = "3d", fbar_average: str = "total",
                 patch: str = "group", dilatancy: str = "local") -> None:
        check_options(fbar_split, fbar_average, patch)
        if dilatancy not in DILATANCY:
            raise GimpxError(f"unknown bbar dilatancy '{dilatancy}'; use one of "
                             f"{', '.join(DILATANCY)}.")
        if dilatancy == "patch" and patch not in DILATANCY_PATCHES:
            raise GimpxError("bbar dilatancy = 'patch' averages over disjoint patches: use "
                             "patch = 'centre' (the cells of the points' centres) or 'group' "
                             "with it, or dilatancy = 'local'.")
        self.fbar_split, self.fbar_average = fbar_split, fbar_average
        self.patch = patch
        self.dilatancy = dilatancy

    def check(self, scene) -> None:
        if scene.grid.dim == 1:
            raise GimpxError("bbar has no meaning in 1D (uniaxial stress): remove it.")
        if self.patch == "centre" and scene.finite_strain:
            raise GimpxError("patch = 'centre' is built for B-bar at small strain: with "
                             "'finite_strain' use patch = 'cell', 'nodal' or 'group'.")
        if self.dilatancy == "patch":
            self._check_patch_dilatancy(scene)
        if any(e.point_law(scene.material) is not None for e in scene.effects):
            from gimpx.materials import VonMises

            if not scene.finite_strain:
                if self.patch in PROJECTED:
                    raise GimpxError(
                        f"bbar with patch = '{self.patch}' is not combined with "
                        "gradient_plasticity at small strain (its volumetric coupling "
                        "reaches beyond the stencil pairs): use patch = 'group', or add "
                        "'finite_strain' with a von Mises material.")
            elif not isinstance(scene.material, VonMises):
                raise GimpxError("F-bar with gradient_plasticity takes one von Mises material "
                                 "(a hardening variable that does not depend on the volume "
                                 f"change); got {type(scene.material).__name__}: remove "
                                 "'bbar' or use von_mises.")
        if self.patch in PROJECTED and scene.grid.comm.size > 1:
            raise GimpxError(f"patch = '{self.patch}' runs on one process: run without "
                             "mpiexec, or use patch = 'group'.")

    def _check_patch_dilatancy(self, scene) -> None:
        """GimpxError where the patch-averaged dilatancy is not built: finite strain, a
        regularised material, no Drucker-Prager material."""
        from gimpx.materials.dispatch import members
        from gimpx.materials.patch_dilatancy import patch_return_of

        if scene.finite_strain:
            raise GimpxError("bbar dilatancy = 'patch' is built at small strain: remove "
                             "'finite_strain' or use dilatancy = 'local'.")
        if scene.grid.comm.size > 1:  # (a patch's points may sit on two ranks)
            raise GimpxError("bbar dilatancy = 'patch' runs on one process: run without "
                             "mpiexec, or use dilatancy = 'local'.")
        if any(e.point_law(scene.material) is not None for e in scene.effects):
            raise GimpxError("bbar dilatancy = 'patch' is not combined with a term that owns "
                             "the point update (gradient_plasticity): use dilatancy = "
                             "'local'.")
        if not any(patch_return_of(m) is not None for m in members(scene.material)):
            raise GimpxError("bbar dilatancy = 'patch' averages the dilatancy of "
                             "Drucker-Prager and Mohr-Coulomb materials and the scene has "
                             "none: use dilatancy = 'local'.")

    def strain_operator(self) -> BBarOperator:
        return BBarOperator(self.fbar_split, self.fbar_average, self.patch, self.dilatancy)

    def commit(self, step: StepData, it) -> None:
        """Keep each point's stencil group of the converged step (its first stencil node),
        by point id, for :meth:`diagnose`.

        Args:
            step: the step's data.
            it: the converged iterate (not used).
        """
        order = np.argsort(step.points.ids)
        self._groups = (step.points.ids[order], self._labels(step)[order])

    def _labels(self, step: StepData) -> npt.NDArray[np.int64]:
        """Each point's discrete patch: its stencil group (first stencil node), or with
        ``patch = "centre"`` the cell of its centre."""
        if self.patch == "centre":
            return step.grid.flat_cell_of(step.points.x)
        return step.stencil.first

    def diagnose(self, step: StepData) -> str | None:
        """The points that entered other stencil groups between the last converged step and
        the failed one: the group averages of their old and new groups (B-bar: the
        volumetric strain, in the force through the mean gradients; F-bar: det(F_bar), in
        the stress) jump with them, which puts the converged state out of balance before
        any increment (a jump of the order of the pressure differences between the groups).

        Args:
            step: the data of the last attempt.

        Returns:
            The cause, or None (no point changed its group).
        """
        groups = getattr(self, "_groups", None)
        if groups is None or self.patch in CONTINUOUS:
            return None  # (a projected patch does not jump with the groups)
        ids, start = groups
        points = step.points
        n = 0
        if ids.size:
            where = np.clip(np.searchsorted(ids, points.ids), 0, ids.size - 1)
            n = int(np.sum((ids[where] == points.ids)
                           & (start[where] != self._labels(step))))
        comm = step.grid.comm
        if comm.size > 1:
            n = comm.allreduce(n)
        if n == 0:
            return None
        fbar = FBAR_J in points.state
        what = ("det(F_bar), and with it the pressure of every point of those groups"
                if fbar else "the volumetric strain, and with it the pressure force through "
                "the groups' mean gradients")
        where = "other cells (B-bar's patches over the points' centres)" \
            if self.patch == "centre" else "other stencil groups"
        return (f"{n} point(s) entered {where} of {'F-bar' if fbar else 'B-bar'} "
                f"at the start of the step: the group averages of {what}, jumped with them")


class BBarOperator(StandardOperator):
    """The B-bar strain operator: the volumetric strain increment of each point is the
    volume mean over its patch (its stencil group, or projected over the cells or nodes:
    the module docstring); the material law sees the full 3D strain.

    Args:
        fbar_split, fbar_average: the options of its finite-strain counterpart
            (:class:`gimpx.kinematics.fbar.FBarOperator`).
        patch: "group", "cell" or "nodal", for both.
    """

    name = "bbar"

    def __init__(self, fbar_split: str = "3d", fbar_average: str = "total",
                 patch: str = "group", dilatancy: str = "local") -> None:
        self.fbar_options = (fbar_split, fbar_average, patch)
        self.patch = patch
        self.dilatancy = dilatancy
        self._projection: tuple[object, ProjectedAverage] | None = None

    def point_law(self, law):
        """The point law the operator runs: ``law``, or with ``dilatancy = "patch"`` the
        material's update with the dilatancy averaged over the groups
        (:class:`PatchDilatancyLaw`) in place of the material's own."""
        if self.dilatancy != "patch":
            return law
        return PatchDilatancyLaw(law.material, self.patch)

    def finite_strain(self) -> FBarOperator:
        """The finite-strain counterpart: F-bar over the same patches."""
        return FBarOperator(*self.fbar_options)

    def projection(self, step: StepData) -> ProjectedAverage:
        """The step's projection over the patch (built once per stencil; weights v)."""
        if self._projection is None or self._projection[0] is not step.stencil:
            self._projection = (step.stencil, ProjectedAverage.of_step(
                self.patch, step, step.points.volume, both_sides=True))
        return self._projection[1]

    def tangent_pattern(self, step: StepData):
        """The dof pairs of a projected patch's coupling (None for the stencil groups)."""
        if self.patch not in PROJECTED:
            return None
        projection = self.projection(step)
        return projection.rows, projection.cols

    def strain(self, step: StepData, grad: npt.NDArray) -> tuple[npt.NDArray, int, dict]:
        asm, points = step.assembler, step.points
        trace = np.trace(grad, axis1=1, axis2=2)
        projected = self.patch in PROJECTED
        mean_trace = (self.projection(step).mean(trace) if projected
                      else asm.group_mean(trace, points.volume))
        d_strain = pad3(0.5 * (grad + grad.transpose(0, 2, 1)))
        d_strain += ((mean_trace - trace) / 3.0)[:, None, None] * np.eye(3)
        if projected:
            return points.strain + d_strain, 3, {}
        mean_gradients = asm.group_mean(step.stencil.gradients, points.volume)
        return points.strain + d_strain, 3, {"mean_gradients": mean_gradients}

    def force(self, step: StepData, trial) -> npt.NDArray:
        if self.patch in PROJECTED:  # the stress with its pressure projected
            pressure = np.trace(trial.stress, axis1=1, axis2=2) / 3.0
            shift = self.projection(step).mean(pressure) - pressure
            stress = trial.stress + shift[:, None, None] * np.eye(3)
            return step.assembler.internal_force(trial.gradients, stress, trial.volume)
        return step.assembler.assemble_vector(bbar_force(
            trial.gradients, trial.extras["mean_gradients"], trial.stress, trial.volume))

    def stiffness(self, step: StepData, trial):
        asm = step.assembler
        if self.patch in PROJECTED:  # v B_dev^T A B_dev on the pairs; the rest is wide
            d = asm.dim
            full = np.broadcast_to(trial.tangent, (trial.volume.size, 3, 3, 3, 3))
            # P A P with P = DEVIATORIC, as 9 x 9 matrices
            tangent = (_DEV9 @ full.reshape(-1, 9, 9) @ _DEV9).reshape(
                -1, 3, 3, 3, 3)[:, :d, :d, :d, :d]
            return asm.group_stiffness(trial.gradients, np.ascontiguousarray(tangent),
                                       trial.volume)
        out = bbar_stiffness(trial.gradients, trial.extras["mean_gradients"], trial.tangent,
                             trial.volume, asm.order, asm.group_starts)
        if "dilatancy_a" in trial.extras:
            dilatancy_stiffness(out, trial.gradients, trial.extras["mean_gradients"],
                                trial.extras["dilatancy_a"], trial.extras["dilatancy_c"],
                                trial.volume, patches(step), asm.point_groups())
        return out

    def wide_stiffness(self, step: StepData, trial):
        """A projected patch's coupling (None for the stencil groups):
        sum_p v_p [B_dev^T A I / 3 (x) Gbar + Gbar (x) I A B_dev / 3 + (I:A:I) / 9 Gbar (x)
        Gbar] on the dof pairs of :meth:`tangent_pattern`, with
        Gbar_p = sum_c phi_cp W_c^-1 sum_q phi_cq v_q G_q."""
        if self.patch not in PROJECTED:
            return None
        d = step.grid.dim
        projection = self.projection(step)
        gradients, volume = trial.gradients, trial.volume
        tangent = np.broadcast_to(trial.tangent, (volume.size, 3, 3, 3, 3)).reshape(-1, 9, 9)
        eye = np.eye(3).ravel()
        # P : A : 1 / 3, 1 : A : P / 3 and 1 : A : 1 / 9, as 9 x 9 products
        left = (tangent @ eye @ _DEV9).reshape(-1, 3, 3)[:, :d, :d] / 3.0
        right = (eye @ tangent @ _DEV9).reshape(-1, 3, 3)[:, :d, :d] / 3.0
        bulk = tangent @ eye @ eye / 9.0
        u_left = np.matmul(gradients, left.transpose(0, 2, 1)) * volume[:, None, None]
        u_right = np.matmul(gradients, right.transpose(0, 2, 1)) * volume[:, None, None]
        beta = projection.project(gradients * volume[:, None, None])  # rows Gbar per target
        weighted = projection.weights_t @ sparse.diags(volume * bulk) @ projection.weights_t.T
        matrix = (projection.gather(u_left).T @ beta + beta.T @ projection.gather(u_right)
                  + beta.T @ (weighted @ beta))
        if "dilatancy_a" in trial.extras:
            matrix = matrix + dilatancy_coupling(
                projection, gradients, volume, beta, trial.extras["dilatancy_a"],
                trial.extras["dilatancy_c"], patches(step, self.patch),
                step.grid.flat_cell_of(step.points.x))
        return projection.on_pattern(matrix)


#: the projected patches whose averages are continuous in the point positions
CONTINUOUS = ("cell", "nodal")
#: the choices of B-bar's ``dilatancy``, and the patches "patch" works with
DILATANCY = ("local", "patch")
DILATANCY_PATCHES = ("group", "centre")


def patches(step: StepData, patch: str = "group") -> npt.NDArray[np.int64]:
    """The patch of every point (N,) over which :class:`PatchDilatancyLaw` averages: B-bar's
    (its stencil group, or the cell of its centre), split by material (each material its own
    mean)."""
    asm, points = step.assembler, step.points
    group = step.grid.flat_cell_of(points.x) if patch == "centre" else asm.point_groups()
    material = np.asarray(points.material, dtype=np.int64)
    return group * (int(material.max()) + 1 if material.size else 1) + material


class PatchDilatancyLaw:
    """Each material's small-strain update, Drucker-Prager and Mohr-Coulomb with their plastic
    dilatancy averaged over the points' patches
    (:func:`gimpx.materials.patch_dilatancy.patch_return_of`); the coupling vectors a, c go
    to the stiffness in the extras ``dilatancy_a``, ``dilatancy_c``.

    Args:
        material: the scene's material (or :class:`gimpx.MaterialSet`).
        patch: B-bar's patch ("group" or "centre", :func:`patches`).
    """

    def __init__(self, material, patch: str = "group") -> None:
        self.material = material
        self.patch = patch

    def __call__(self, strain, state, dim: int, step: StepData, it) -> LawResponse:
        from gimpx.materials.dispatch import by_material

        return by_material(self.material, step.points.material, _patch_update, strain,
                           state, patches(step, self.patch), step.points.volume, dim=dim)


def _patch_update(material, strain, state, patch, volume, dim: int) -> LawResponse:
    """One material's update: the patch return for Drucker-Prager and Mohr-Coulomb
    (:func:`gimpx.materials.patch_dilatancy.patch_return_of`), else its own."""
    from gimpx.materials.patch_dilatancy import patch_return_of

    patch_return = patch_return_of(material)
    if patch_return is None:
        response = material.update(strain, state, dim)
        return LawResponse(response.stress, response.tangent, response.state)
    response, a, c = patch_return(material, strain - state["plastic_strain"], state, patch,
                                  volume)
    return LawResponse(response.stress, response.tangent, response.state,
                       extras={"dilatancy_a": a, "dilatancy_c": c})


def dilatancy_stiffness(out, gradients, mean_gradients, a, c, volume, patch, group,
                        chunk: int = 16384) -> None:
    """Add each patch's rank-one block of the averaged dilatancy to its group's block,
    (sum_i v_i Bbar_i^T a_i) (x) (sum_j Bbar_j^T c_j) (module
    :mod:`gimpx.materials.patch_dilatancy`), in place.

    Args:
        out: the groups' blocks (n_groups, nn d, nn d) of :func:`bbar_stiffness`.
        gradients, mean_gradients: (N, nn, d), as :func:`bbar_operator`.
        a, c: the coupling tensors (N, 3, 3).
        volume: (N,).
        patch: each point's patch (N,) int (:func:`patches`), within one group.
        group: each point's stencil group (N,) (the assembler's ``point_groups()``).
    """
    n, nn, d = gradients.shape
    active = np.abs(c).reshape(n, -1).max(axis=1) > 0.0
    _, label = np.unique(patch, return_inverse=True)
    coupled = np.isin(label, label[active])
    idx = np.flatnonzero(coupled)
    if idx.size == 0:
        return
    _, local = np.unique(label[idx], return_inverse=True)
    m = int(local.max()) + 1
    left = np.zeros((m, nn * d))
    right = np.zeros((m, nn * d))
    for lo in range(0, idx.size, chunk):
        rows = idx[lo:lo + chunk]
        op = bbar_operator(gradients[rows], mean_gradients[rows])
        u = np.einsum("paimn,pmn->pai", op, a[rows]) * volume[rows][:, None, None]
        v = np.einsum("paimn,pmn->pai", op, c[rows])
        np.add.at(left, local[lo:lo + chunk], u.reshape(rows.size, -1))
        np.add.at(right, local[lo:lo + chunk], v.reshape(rows.size, -1))
    first = np.zeros(m, dtype=np.int64)
    first[local] = group[idx]
    np.add.at(out, first, np.einsum("pi,pj->pij", left, right))


def dilatancy_coupling(projection: ProjectedAverage, gradients, volume, beta, a, c, patch,
                       cell) -> sparse.csr_matrix:
    """The averaged dilatancy's stiffness over the cells of the points' centres (B-bar's
    ``patch = "centre"``): sum over the patches l of L_l (x) R_l with
    L_l = sum_{i in l} v_i Bbar_i^T a_i, R_l = sum_{j in l} Bbar_j^T c_j (module
    :mod:`gimpx.materials.patch_dilatancy`) and Bbar_i^T x = dev(x) G_i + tr(x) / 3 Gbar_c
    for a symmetric x (Gbar_c: the cell's mean gradient, ``beta``).

    Args:
        projection: B-bar's projection over the centres' cells.
        gradients: (N, nn, d); volume: (N,).
        beta: Gbar_c as a (cells, n_nodes d) sparse matrix.
        a, c: the coupling tensors (N, 3, 3).
        patch: each point's patch (N,) (its cell, split by material); cell: its cell (N,).

    Returns:
        An (n_nodes d)^2 sparse matrix on the pattern of the projection.
    """
    n, nn, d = gradients.shape
    active = np.abs(c).reshape(n, -1).max(axis=1) > 0.0
    _, label = np.unique(patch, return_inverse=True)
    idx = np.flatnonzero(np.isin(label, label[active]))
    size = projection.size
    if idx.size == 0:
        return sparse.csr_matrix((size, size))
    _, local = np.unique(label[idx], return_inverse=True)
    m = int(local.max()) + 1
    member = sparse.csr_matrix((np.ones(idx.size), (local, np.arange(idx.size))),
                               shape=(m, idx.size))
    cell_of = np.zeros(m, dtype=np.int64)
    cell_of[local] = cell[idx]
    in_cell = sparse.csr_matrix((np.ones(m), (np.arange(m), cell_of)),
                                shape=(m, beta.shape[0]))
    g = gradients[idx]
    sides = []
    for tensor, weight in ((a[idx], volume[idx]), (c[idx], np.ones(idx.size))):
        dev = tensor - (np.trace(tensor, axis1=1, axis2=2) / 3.0)[:, None, None] * np.eye(3)
        u = np.einsum("pkj,paj->pak", dev[:, :d, :d], g) * weight[:, None, None]
        trace = member @ (weight * np.trace(tensor, axis1=1, axis2=2) / 3.0)
        rows = projection._dof_rows_of(idx, u)
        sides.append(member @ rows + sparse.diags(trace) @ (in_cell @ beta))
    return (sides[0].T @ sides[1]).tocsr()


#: P_ijkl = delta_ik delta_jl - delta_ij delta_kl / 3 (3, 3, 3, 3): the deviatoric part of a
#: symmetric tensor
DEVIATORIC = (np.einsum("ik,jl->ijkl", np.eye(3), np.eye(3))
              - np.einsum("ij,kl->ijkl", np.eye(3), np.eye(3)) / 3.0)


#: DEVIATORIC as a 9 x 9 matrix (symmetric)
_DEV9 = DEVIATORIC.reshape(9, 9)


def bbar_operator(gradients, mean_gradients) -> npt.NDArray[np.float64]:
    """d eps_bar_mn / d u_ai (N, nn, d, 3, 3): sym(G) with the volumetric part replaced by that
    of the group-mean gradients (B-bar, the module docstring)."""
    n, nn, d = gradients.shape
    op = np.zeros((n, nn, d, 3, 3))
    for i in range(d):
        op[:, :, i, i, :d] += 0.5 * gradients
        op[:, :, i, :d, i] += 0.5 * gradients
    correction = (mean_gradients - gradients) / 3.0  # (N, nn, d)
    for m in range(3):
        op[:, :, :, m, m] += correction
    return op


def bbar_force(gradients, mean_gradients, stress, volume) -> npt.NDArray[np.float64]:
    """Internal force with the B-bar strain: v (sigma_ij G_aj + tr(sigma)/3 (Gbar - G)_ai)."""
    d = gradients.shape[2]
    f = np.einsum("paj,pij->pai", gradients, stress[:, :d, :d])
    trace = np.trace(stress, axis1=1, axis2=2)
    f += trace[:, None, None] / 3.0 * (mean_gradients - gradients)
    f *= volume[:, None, None]
    return f.reshape(f.shape[0], -1)


def bbar_stiffness(gradients, mean_gradients, tangent, volume, order, starts,
                   chunk: int = 16384) -> npt.NDArray[np.float64]:
    """Group sums of v B_bar^T A B_bar with the full 3D tangent A (N or 1, 3, 3, 3, 3)."""
    n, nn, d = gradients.shape
    n_groups = starts.size - 1
    group_of = np.repeat(np.arange(n_groups), np.diff(starts))
    out = np.zeros((n_groups, nn * d, nn * d))
    for lo in range(0, n, chunk):
        idx = order[lo:lo + chunk]
        op = bbar_operator(gradients[idx], mean_gradients[idx])
        a = tangent if tangent.shape[0] == 1 else tangent[idx]
        t = np.einsum("paimn,pmnrs->pairs", op, np.broadcast_to(a, (idx.size, 3, 3, 3, 3)),
                      optimize=True)
        k = np.einsum("pairs,pbkrs->paibk", t, op, optimize=True)
        k = (k * volume[idx][:, None, None, None, None]).reshape(idx.size, nn * d, nn * d)
        g = group_of[lo:lo + chunk]
        first = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
        out[g[first]] += np.add.reduceat(k, first, axis=0)
    return out
