"""Implicit quasi-static GIMP: load steps, Newton on the background grid, commit, grid reset.

One load step (seed sec. 2.2): locate the particles and weigh them (stencil), build the COO
pattern, Newton iterations on the grid increment (strain at points -> material -> internal
force and tangent -> PETSc solve), then move the particles, update their domains and volumes,
commit stress and state, and discard the grid increment (grid reset). A step that does not
converge is cut in halves; the last converged state is never touched by a failed attempt.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI, PETSc, dolfinx
from gimpx.assembly import (
    StencilAssembler,
    bbar_force,
)
from gimpx.effects.bbar import BBar
from gimpx.errors import ConvergenceError, GimpxError, as_float, as_int
from gimpx.finite_strain import hencky_update
from gimpx.gradient import (
    GradientPlasticity,
    cell_mean,
    gradient_update,
    initial_gradient_state,
    plastic_set,
)
from gimpx.parallel import collectively, migrate
from gimpx.points import MaterialPoints
from gimpx.stencil import Stencil, build_stencil, check_points_in_grid

UNLOADING = 1e-2  # a multiplier below -UNLOADING * max counts as unloading (gradient model)

DEFAULT_PETSC_OPTIONS = {
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
}


@dataclass
class SolverSettings:
    """Newton and linear-solver settings (``petsc_options`` use the prefix ``gimpx_``)."""

    rtol: float = 1e-9
    max_iterations: int = 25
    max_cuts: int = 6
    petsc_options: dict = field(default_factory=dict)

    def check(self) -> None:
        rtol = as_float(self.rtol, "solver rtol")
        if not 0.0 < rtol < 1.0:
            raise GimpxError(f"solver rtol must lie in (0, 1) (got {self.rtol}).")
        self.max_iterations = as_int(self.max_iterations, "solver max_iterations", 1)
        self.max_cuts = as_int(self.max_cuts, "solver max_cuts", 0)
        if not isinstance(self.petsc_options, dict):
            raise GimpxError(
                "solver petsc_options must be a table of PETSc options, e.g. "
                f"{{ksp_type = \"cg\", pc_type = \"gamg\"}} (got {self.petsc_options!r})."
            )


@dataclass
class StepRecord:
    step: int
    load_factor: float
    iterations: int
    residuals: list[float]
    cuts: int
    wall_time: float
    active_nodes: int
    reactions: dict = field(default_factory=dict)
    path: float = 0.0


@dataclass
class TrialState:
    """The points' response to a trial grid increment (committed only on convergence)."""

    stress: npt.NDArray[np.float64]
    tangent: npt.NDArray[np.float64]
    gradients: npt.NDArray[np.float64]
    volume: npt.NDArray[np.float64]
    state: dict[str, npt.NDArray[np.float64]]
    strain: npt.NDArray[np.float64]
    F: npt.NDArray[np.float64]
    be: npt.NDArray[np.float64] | None
    plastic: npt.NDArray[np.bool_] | None = None
    gradient_response: object = None
    mean_gradients: npt.NDArray[np.float64] | None = None  # B-bar: group-mean gradients


class PhaseTimer:
    """Wall time accumulated by phase (locate_basis, material, assembly, solve, output)."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)

    def __call__(self, phase: str):
        timer = self

        class _Span:
            def __enter__(self):
                self.t0 = time.perf_counter()

            def __exit__(self, *exc):
                timer.totals[phase] += time.perf_counter() - self.t0

        return _Span()


def convergence_rate(residuals: list[float], floor: float = 1e-13) -> float:
    """Observed Newton order from the last three relative residuals above round-off (``floor``:
    a residual at the round-off level of ~1e-15 no longer measures the rate):
    p = log(r_k+1 / r_k) / log(r_k / r_k-1) (2 for quadratic convergence)."""
    r = [x for x in residuals if x > floor]
    if len(r) < 3:
        raise ValueError(f"need three residuals above {floor:g} to estimate a rate, got {r}")
    r0, r1, r2 = r[-3:]
    return float(np.log(r2 / r1) / np.log(r1 / r0))


def pad3(a: npt.NDArray) -> npt.NDArray:
    """Embed (N, d, d) tensors in (N, 3, 3) with zeros (plane strain / uniaxial)."""
    out = np.zeros((a.shape[0], 3, 3))
    d = a.shape[1]
    out[:, :d, :d] = a
    return out


def right_stretch_diagonal(F: npt.NDArray, dim: int) -> npt.NDArray:
    """Diagonal of U = sqrt(F^T F) on the grid axes (N, dim), for cpGIMP domains."""
    f = F[:, :dim, :dim]
    c = np.einsum("pki,pkj->pij", f, f)
    lam, q = np.linalg.eigh(c)
    u = np.einsum("pik,pk,pjk->pij", q, np.sqrt(np.maximum(lam, 0.0)), q)
    return np.diagonal(u, axis1=1, axis2=2).copy()


class Solver:
    """Runs a validated :class:`gimpx.Scene`: ``run()`` goes through every load step."""

    def __init__(self, scene, writer=None, progress=None) -> None:
        self.scene = scene
        self.grid = scene.grid
        self.points: MaterialPoints = scene.points
        self.material = scene.material
        self.settings: SolverSettings = scene.solver
        self.writer = writer
        self.progress = progress
        self.timer = PhaseTimer()
        self.history: list[StepRecord] = []
        self.load_factor = 0.0
        self.path = 0.0  # load factor, or the controlled measure under indirect control
        self._path_name = "load factor" if scene.loading.control is None else "control"
        self.step_index = 0
        self.increment = dolfinx.fem.Function(self.grid.space, name="displacement_increment")
        self.finite_strain = scene.finite_strain
        self.bbar = any(isinstance(e, BBar) for e in scene.effects)
        self.reactions: dict[str, npt.NDArray[np.float64]] = {}
        self._ksp = self._create_ksp()
        if not self.points.state:
            self.points.state = self.material.initial_state(self.points.count)
        self.gradient = next(
            (e for e in scene.effects if isinstance(e, GradientPlasticity)), None)
        self.hermite = None
        if self.gradient is not None:
            from gimpx.basis.hermite import HermiteSpace

            self.hermite = HermiteSpace(self.grid)
            self.multiplier_increment = self.hermite.create_function("multiplier_increment")
            for key, value in initial_gradient_state(self.points.count).items():
                self.points.state.setdefault(key, value)

    # -- linear solver -----------------------------------------------------------------------
    def _create_ksp(self) -> PETSc.KSP:
        options = PETSc.Options()
        prefix = "gimpx_"
        user = dict(self.settings.petsc_options)
        # the MUMPS default only when the user picks no preconditioner of their own
        defaults = DEFAULT_PETSC_OPTIONS if "pc_type" not in user else {}
        merged = {**defaults, **user}
        for key, value in merged.items():
            options[prefix + key] = value
        ksp = PETSc.KSP().create(self.grid.comm)
        ksp.setOptionsPrefix(prefix)
        try:
            ksp.setFromOptions()
            ksp.getPC().setFromOptions()
        except PETSc.Error as exc:
            raise GimpxError(
                f"PETSc refused the solver options {merged}: {exc}. Check the names against "
                "the PETSc manual (e.g. ksp_type cg/gmres/preonly, pc_type gamg/lu/jacobi)."
            ) from exc
        finally:
            for key in merged:  # the options live in this KSP now, not in the global database
                options.delValue(prefix + key)
        return ksp

    # -- the load-step loop --------------------------------------------------------------------
    def run(self) -> list[StepRecord]:
        factors = self.scene.loading.factors()
        done = self.step_index
        for k, target in enumerate(factors[done:], start=done + 1):
            record = self.advance(target, step=k)
            if self.writer is not None:
                with self.timer("output"):
                    self.writer.write_step(self, record)
            if self.progress is not None:
                self.progress(record, len(factors))
        return self.history

    def advance(self, target: float, step: int) -> StepRecord:
        """Go from the current load factor to ``target``, cutting the increment on failure."""
        t0 = time.perf_counter()
        start = self.path
        pending = [target]
        cuts, iterations, residuals = 0, 0, []
        active = 0
        while pending:
            goal = pending[-1]
            try:
                result = self._load_step(self.path, goal, step)
            except ConvergenceError as exc:
                if cuts >= self.settings.max_cuts:
                    error = ConvergenceError(
                        f"load step {step} ({self._path_name} {start:g} -> {target:g}) did not "
                        f"converge after {cuts} cuts of the increment: {exc}. The last "
                        f"converged state ({self._converged_at()}) is kept; try more load "
                        "steps, a looser rtol or more max_iterations."
                    )
                    error.cause = str(exc)  # the reason of the last attempt, without advice
                    raise error from exc
                cuts += 1
                pending.append(0.5 * (self.path + goal))
                continue
            pending.pop()
            iterations += result[0]
            residuals.extend(result[1])
            active = result[2]
        self.step_index = step
        record = StepRecord(step, self.load_factor, iterations, residuals, cuts,
                            time.perf_counter() - t0, active,
                            {k: v.tolist() for k, v in self.reactions.items()}, target)
        self.history.append(record)
        return record

    def _converged_at(self) -> str:
        if self.scene.loading.control is None:
            return f"load factor {self.load_factor:g}"
        return f"control {self.path:g}, load factor {self.load_factor:g}"

    def _load_step(self, path_n: float, path: float, step: int) -> tuple[int, list[float], int]:
        """One Newton solve of the step from path parameter path_n to path; commits on success.

        The path parameter is the load factor (load control) or the controlled displacement
        measure (indirect control, where the load factor is an unknown of the step). With
        gradient plasticity the unknowns are the displacement and the multiplier increments.
        """
        grid, points, dim = self.grid, self.points, self.grid.dim
        comm = grid.comm
        control = self.scene.loading.control
        with self.timer("locate_basis"):
            stencil = build_stencil(grid, points, self.scene.scheme)
            active = stencil.active_nodes(self.scene.active_tolerance)
            hermite = None
            if self.gradient is not None:
                hermite = self.hermite.evaluate(points.x)
        with self.timer("assembly"):
            extra = None
            stabilising = [e for e in self.scene.effects if getattr(e, "stiffens", False)]
            if stabilising:
                blocks = [e.blocks(grid, points, stencil, self.material) for e in stabilising]
                blocks = [b for b in blocks if b[0].size]
                if blocks:
                    extra = (np.concatenate([b[0] for b in blocks]),
                             np.concatenate([b[1] for b in blocks]))
            expected_plastic = None  # the coupled pattern starts from the last converged set
            if hermite is not None and "plastic_zone" in points.state:
                expected_plastic = np.flatnonzero(points.state["plastic_zone"] > 0.5)
            asm = StencilAssembler(grid, stencil, self.hermite,
                                   None if hermite is None else hermite.dofs, extra,
                                   coupled_points=expected_plastic)
            f_unit = self.scene.external_force(stencil)
            if comm.size > 1 or f_unit.any():  # collective in parallel
                f_unit = asm.nodal_sum(f_unit)
        if control is None:
            lam = path
            dofs, target = self.scene.constrained_dofs(stencil, path_n, path)
        else:
            lam = self.load_factor
            dofs, target = self.scene.constrained_dofs(stencil, lam, lam)
            if np.any(target != 0.0):
                raise GimpxError(
                    "indirect control needs homogeneous Dirichlet conditions (fixed, roller or "
                    "zero displacement): the controlled measure drives the loading."
                )
            c = asm.nodal_sum(control.nodal_vector(points, stencil, asm.n_nodes, dim))
            d_path = path - path_n
        inactive_dofs = np.repeat(~active[: asm.n_owned_nodes], dim).astype(float)
        du = np.zeros((asm.n_nodes, dim))
        dl = np.zeros(asm.n_l) if hermite is not None else None
        residuals: list[float] = []
        bc_rows = asm.global_dofs[dofs[dofs < asm.n_owned_nodes * dim]]
        free = np.ones(asm.n_nodes * dim, dtype=bool)
        free[dofs] = False
        free &= np.repeat(active, dim)
        free = free.reshape(asm.n_nodes, dim)
        x_bc, solution, rhs = asm.create_vector(), asm.create_vector(), asm.create_vector()
        # the plastic set of the last converged step carries over (its f is zero only weakly)
        reference = 0.0
        released = np.zeros(points.count, dtype=bool)  # unloaded plastic points (this step)
        plastic_before = None
        if hermite is not None and "plastic_zone" in points.state:
            plastic_before = points.state["plastic_zone"] > 0.5
        try:
            for iteration in range(self.settings.max_iterations + 1):
                with self.timer("material"):
                    trial = self._evaluate(stencil, du, dl, hermite, plastic_before, asm,
                                           released)
                with self.timer("assembly"):
                    if trial.mean_gradients is not None:
                        f_int = asm.assemble_vector(bbar_force(
                            trial.gradients, trial.mean_gradients, trial.stress, trial.volume))
                    else:  # fused: particle forces summed straight into the nodes
                        f_int = asm.internal_force(trial.gradients, trial.stress, trial.volume)
                    f_ext = lam * f_unit
                    r = f_int - f_ext
                    stabilisation = asm.extra_force(du)
                    if stabilisation is not None:
                        r = r + stabilisation
                    r_norm = asm.owned_norm(np.where(free, r, 0.0), comm)
                    # the largest force seen in the step: a stress-free solution (a rigid
                    # motion) must not make the reference vanish with the residual
                    reference = max(reference, asm.owned_norm(f_int, comm),
                                    asm.owned_norm(f_ext, comm))
                    r_l, l_converged, l_fixed_rows = None, True, None
                    if hermite is not None:
                        r_l, l_converged, l_free = self._multiplier_residual(
                            asm, hermite, trial, plastic_before if iteration else None)
                        plastic_before = trial.plastic
                        dl[~l_free] = 0.0  # fixed multiplier dofs
                        l_fixed_rows = asm.l_global[np.flatnonzero(~l_free[: asm.n_l_owned])]
                remaining = target - du.ravel()[dofs]
                constraint_done = comm.allreduce(
                    float(np.max(np.abs(remaining), initial=0.0)), op=MPI.MAX
                ) == 0.0
                if control is not None:
                    gap = d_path - asm.owned_dot(c, du, comm)
                    constraint_done = abs(gap) <= 1e-10 * abs(d_path)
                residuals.append(r_norm / reference if reference > 0 else 0.0)
                if not np.isfinite(r_norm):
                    raise ConvergenceError("the residual is NaN or Inf")
                converged = constraint_done and r_norm <= self.settings.rtol * reference
                if converged and l_converged and hermite is not None:
                    # Kuhn-Tucker (eq 21): plastic points whose multiplier went negative unload;
                    # they leave the plastic set for the rest of the step and Newton goes on
                    dk = hermite.field(dl)[0]
                    dk_max = comm.allreduce(float(dk.max(initial=0.0)), op=MPI.MAX)
                    unloading = trial.plastic & (dk < -UNLOADING * max(dk_max, 0.0))
                    unloading &= dk < -1e-14
                    if comm.allreduce(int(unloading.sum())) > 0:
                        released |= unloading
                        l_converged = False
                if converged and l_converged:
                    break
                if iteration == self.settings.max_iterations:
                    why = (f"relative residual {residuals[-1]:.3e} > rtol {self.settings.rtol:g}"
                           if residuals[-1] > self.settings.rtol else
                           "the plastic set of the gradient model still changing"
                           if not l_converged else "the prescribed increments not reached")
                    raise ConvergenceError(f"Newton reached {iteration} iterations with {why}")
                with self.timer("assembly"):
                    k_local = asm.group_stiffness(trial.gradients, trial.tangent, trial.volume,
                                                  trial.mean_gradients)
                    coupled, groups, diagonal = None, None, inactive_dofs
                    if hermite is not None:
                        g = trial.gradient_response
                        h_mean = None
                        if self.gradient.plastic_strain == "cell":
                            h_mean = cell_mean(hermite.values, hermite.cell_index, trial.volume,
                                               trial.plastic)
                        groups, coupled = asm.coupled_group_blocks(
                            np.flatnonzero(trial.plastic), trial.gradients, trial.volume,
                            hermite.values, hermite.laplacians, g.stress_kappa,
                            g.yield_strain, g.yield_kappa, self.gradient.c,
                            hermite.gradients if self.gradient.form == "gradient" else None,
                            h_mean, g.yield_kappa_mean)
                        diagonal = np.concatenate([inactive_dofs, np.zeros(asm.n_l_owned)])
                    matrix = asm.assemble_matrix(k_local, diagonal, coupled, groups)
                with self.timer("solve"):
                    asm.pack(rhs, -r, None if r_l is None else -r_l)
                    rows = bc_rows if l_fixed_rows is None else np.concatenate(
                        [bc_rows, l_fixed_rows]).astype(PETSc.IntType)
                    a, a_l = self._solve(asm, matrix, dofs, remaining, rows, x_bc, rhs,
                                         solution)
                    if control is not None:
                        # second solve on the same (factorised) matrix: K b = f_hat
                        asm.pack(rhs, np.where(free, f_unit, 0.0))
                        b, b_l = self._solve_again(asm, rhs, solution)
                        cb = asm.owned_dot(c, b, comm)
                        if cb == 0.0:
                            raise ConvergenceError("the controlled measure does not respond "
                                                   "to the load (c . K^-1 f = 0)")
                        d_lam = (gap - asm.owned_dot(c, a, comm)) / cb
                        a += d_lam * b
                        if a_l is not None:
                            a_l += d_lam * b_l
                        lam += d_lam
                    du += a
                    du.ravel()[dofs] = target  # exact, not target - du + du
                    if dl is not None:
                        dl += a_l
        finally:
            for v in (x_bc, solution, rhs):
                v.destroy()
        n_owned_dofs = asm.n_owned_nodes * dim  # each node's force counted by its owner
        reactions = {
            name: comm.allreduce(
                np.bincount(g[g < n_owned_dofs] % dim, weights=f_int.ravel()[g[g < n_owned_dofs]],
                            minlength=dim)
            )
            for name, g in self.scene.reaction_groups(stencil)
        }
        self._commit(stencil, du, trial, step)
        self.reactions = reactions
        if dl is not None:
            self.multiplier_increment.x.array[:] = dl
        asm.destroy()
        self.load_factor = lam
        self.path = path
        return iteration, residuals, int(comm.allreduce(int(active[: asm.n_owned_nodes].sum())))

    def _multiplier_residual(self, asm, hermite, trial, plastic_before):
        """R_l = -sum_p v h f over the plastic particles (eqs 29-30, second row); whether it
        and the plastic set have converged; the free multiplier dofs (local, ghosts included).

        A multiplier dof is free when every particle its function reaches is plastic; the others
        are fixed to zero. So the field and its gradient vanish on the boundary of the plastic
        zone, the boundary conditions of the gradient model (de Borst & Muehlhaus 1992).
        """
        comm = self.grid.comm
        plastic = trial.plastic
        p = np.flatnonzero(plastic)
        g = trial.gradient_response
        weights = trial.volume[p][:, None] * hermite.values[p]
        if self.gradient.form == "gradient":
            # integrated by parts: -sum v (h f_local - c grad h . grad kappa); the boundary term
            # vanishes because h and its gradient are zero on the zone boundary (fixed dofs)
            d = self.grid.dim
            grad_kappa = g.state["grad_kappa"][p, :d]
            local = (-weights * g.local_yield[p][:, None]
                     + self.gradient.c * trial.volume[p][:, None]
                     * np.einsum("pbj,pj->pb", hermite.gradients[p], grad_kappa))
        else:
            local = -weights * g.yield_value[p][:, None]
        r_l = asm.assemble_multiplier(local, hermite.dofs[p])
        ones = np.ones(hermite.dofs.shape)
        seen_plastic = asm.assemble_multiplier(ones[p], hermite.dofs[p]) > 0.0
        seen_elastic = asm.assemble_multiplier(ones[~plastic], hermite.dofs[~plastic]) > 0.0
        free = seen_plastic & ~seen_elastic
        r_l[~free] = 0.0
        yield_stress = self.material.yield_stress(self.points.state["eq_plastic_strain"][p],
                                                  self.points.state["sigma_y0"][p])
        scale = asm.assemble_multiplier(np.abs(weights) * yield_stress[:, None], hermite.dofs[p])
        owned = slice(0, asm.n_l_owned)
        r_norm = np.sqrt(comm.allreduce(float(np.sum(r_l[owned] ** 2))))
        reference = np.sqrt(comm.allreduce(float(np.sum(scale[owned] ** 2))))
        same_set = plastic_before is not None and np.array_equal(plastic_before, plastic)
        same_set = comm.allreduce(int(same_set), op=MPI.MIN) == 1
        converged = same_set and r_norm <= self.settings.rtol * max(reference, 1e-300)
        return r_l, converged, free

    def _evaluate(self, stencil: Stencil, du: npt.NDArray, dl=None, hermite=None,
                  plastic_before=None, asm=None, released=None) -> TrialState:
        """Stress, tangent, gradients and volumes at the points for a grid increment du (and a
        multiplier increment dl with gradient plasticity)."""
        points, dim = self.points, self.grid.dim
        grad = stencil.gradient(du)
        if self.finite_strain:
            with collectively(self.grid.comm):  # an inverted point on one rank stops all
                fs = hencky_update(self.material, grad, stencil.gradients, points.F, points.be,
                                   points.volume, points.state, dim)
            trial = TrialState(fs.stress, fs.tangent, fs.gradients, fs.volume, fs.state,
                               fs.elastic_strain, fs.F, fs.be)
        else:
            strain = points.strain + pad3(0.5 * (grad + grad.transpose(0, 2, 1)))
            F = np.einsum("pij,pjk->pik", pad3(grad) + np.eye(3), points.F)
            if hermite is not None:
                dkappa, grad_dkappa, lap = hermite.field(dl)
                c = self.gradient.c
                plastic = plastic_set(self.material, strain, points.state, dkappa, lap, c, dim,
                                      plastic_before)
                if released is not None:
                    plastic &= ~released
                dk_stress = None  # the elastic law takes the cell mean (GradientPlasticity)
                if self.gradient.plastic_strain == "cell":
                    dk_stress = cell_mean(dkappa, hermite.cell_index, points.volume, plastic)
                g = gradient_update(self.material, strain, points.state, dkappa, lap, plastic,
                                    c, dim, grad_dkappa, dk_stress)
                g.state["plastic_zone"] = plastic.astype(float)
                trial = TrialState(g.stress, g.tangent, stencil.gradients, points.volume,
                                   g.state, strain, F, None, plastic, g)
            elif self.bbar:
                # B-bar: the volumetric strain increment is the mean over the stencil group
                trace = np.trace(grad, axis1=1, axis2=2)
                mean_trace = asm.group_mean(trace, points.volume)
                d_strain = pad3(0.5 * (grad + grad.transpose(0, 2, 1)))
                d_strain += ((mean_trace - trace) / 3.0)[:, None, None] * np.eye(3)
                strain = points.strain + d_strain
                response = self.material.update(strain, points.state, 3)
                trial = TrialState(response.stress, response.tangent, stencil.gradients,
                                   points.volume, response.state, strain, F, None)
                trial.mean_gradients = asm.group_mean(stencil.gradients, points.volume)
            else:
                response = self.material.update(strain, points.state, dim)
                trial = TrialState(response.stress, response.tangent, stencil.gradients,
                                   points.volume, response.state, strain, F, None)
        finite = np.all(np.isfinite(trial.stress)) and np.all(np.isfinite(trial.tangent))
        finite = finite and all(np.all(np.isfinite(v)) for v in trial.state.values())
        if self.grid.comm.size > 1:
            finite = self.grid.comm.allreduce(bool(finite), op=MPI.LAND)
        if not finite:
            raise ConvergenceError("the material update returned NaN or Inf (stress, tangent "
                                   "or internal state)")
        return trial

    def _solve_again(self, asm, rhs, solution):
        """Solve with the last operator (and factorisation) for another right-hand side whose
        constrained rows are zero."""
        self._ksp.solve(rhs, solution)
        if self._ksp.getConvergedReason() < 0:
            raise ConvergenceError("the linear solver failed on the control solve")
        return asm.unpack(solution)

    def _solve(self, asm, matrix, dofs, remaining, bc_rows, x_bc, rhs, solution):
        """Lift the prescribed increments (MatZeroRowsColumns), solve, unpack the fields."""
        n_u = asm.n_owned_nodes * asm.dim
        values = np.zeros((asm.n_nodes, asm.dim))
        owned = dofs < n_u
        values.ravel()[dofs[owned]] = remaining[owned]
        asm.pack(x_bc, values)
        matrix.zeroRowsColumns(bc_rows, 1.0, x_bc, rhs)
        self._ksp.setOperators(matrix)
        self._ksp.solve(rhs, solution)
        reason = self._ksp.getConvergedReason()
        if reason < 0:
            raise ConvergenceError(f"the linear solver failed (PETSc KSP reason {reason})")
        if not np.all(np.isfinite(solution.getArray(readonly=True))):
            raise ConvergenceError("the linear solve returned NaN or Inf")
        return asm.unpack(solution)

    def _commit(self, stencil: Stencil, du, trial: TrialState, step: int) -> None:
        """Move the points (unless the scene keeps them fixed: a small-strain analysis with the
        points as fixed quadrature points), update domains and volumes, commit the state."""
        points, dim = self.points, self.grid.dim
        if not self.scene.move_points:
            points.F, points.stress, points.strain = trial.F, trial.stress, trial.strain
            if trial.state:
                points.state = trial.state
            self.increment.x.array[:] = du.ravel()
            return
        x = points.x + stencil.interpolate(du)
        J = np.linalg.det(trial.F)
        inverted = self.grid.comm.allreduce(int(np.sum(J <= 0.0)))
        if inverted:
            raise ConvergenceError(f"{inverted} points inverted (det F <= 0)")
        half_width = points.half_width
        if self.scene.scheme == "cpgimp":
            half_width = points.half_width0 * right_stretch_diagonal(trial.F, dim)
        moved = MaterialPoints(x=x, half_width=half_width, volume=points.volume0 * J,
                               mass=points.mass, x0=points.x0, ids=points.ids)
        check_points_in_grid(self.grid, moved, step)
        points.x, points.half_width, points.volume = x, half_width, moved.volume
        points.F, points.stress, points.strain = trial.F, trial.stress, trial.strain
        if trial.be is not None:
            points.be = trial.be
        if trial.state:
            points.state = trial.state
        self.increment.x.array[:] = du.ravel()
        if self.grid.comm.size > 1:  # particles that left this rank's cells go to their owner
            self.points = self.scene.points = migrate(self.grid, points)
