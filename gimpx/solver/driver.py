"""The load-step driver: steps, cuts, commit and migration (seed sec. 2.2).

One load step: locate the particles and weigh them (stencil), let the terms prepare the step,
build the COO pattern, solve with Newton (:func:`gimpx.solver.newton.newton`), then move the
particles, update their domains and volumes, commit stress and state, and discard the grid
increment (grid reset). A step that does not converge is cut in halves; the last converged
state is never touched by a failed attempt. The driver loops over the run's terms and names no
physics.
"""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import closing, contextmanager
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import MPI, dolfinx
from gimpx.assembly import StencilAssembler
from gimpx.errors import ConvergenceError, GimpxError, as_float, as_int
from gimpx.materials.dispatch import initial_state
from gimpx.parallel import migrate
from gimpx.points import MaterialPoints
from gimpx.solver.control import LoadControl
from gimpx.solver.linear import system_kind
from gimpx.solver.newton import (
    LinearSolver,
    NewtonResult,
    NewtonSystem,
    assemble_residual,
    dof_reduction,
    newton,
    reactions,
)
from gimpx.stencil import Stencil, build_stencil, check_points_in_grid
from gimpx.terms.base import Iterate, StepData

#: the start imbalance (:meth:`Solver.start_imbalance`) above which a failed step names it as
#: the cause; a converged footing step of particles starts 1 to 3 % out of balance
START_IMBALANCE = 0.05


@dataclass
class SolverSettings:
    """Newton and linear-solver settings.

    Attributes:
        rtol: Newton's relative tolerance on the free residual.
        max_iterations: Newton iterations before a step is cut.
        stagnation: with n > 0, an attempt whose merit (the largest relative residual of
            the fields) has not fallen in n iterations below a tenth of its least value
            before them is given up there, and the step cut, instead of running on to
            ``max_iterations`` (:func:`gimpx.solver.newton.stagnated`); 0 (the default)
            waits for ``max_iterations``. Some paths (a flow past a limit load with the
            line search) converge after a dozen slow iterations: a window of 8 cut such
            attempts in gimpx's tests.
        max_cuts: halvings of a step's increment before the run stops.
        predictor: the first Newton iterate of a step: "zero" (no increment), or "secant"
            (the last converged (sub-)step's grid increment scaled by the ratio of the path
            increments, du_0 = du_prev (path - path_n) / (path_prev - path_prev_n): a
            mechanism that keeps flowing starts on its way; the prescribed increments are
            lifted by the first solve as before).
        line_search: halvings of a Newton correction (backtracking) when the iterate it
            leads to inverts points or fails in the material update, or raises the merit:
            after the first correction of a step the free residual norm, and with a second
            unknown field (whose residual the displacement norm does not measure), from
            iteration :data:`gimpx.solver.newton.COUPLED_SEARCH_FROM` on, the largest of the
            fields' relative residuals; 0 takes every full Newton correction.
        adaptive: sub-step each load step with an increment that adapts: it starts at the
            step's own increment, is halved after a failure (as without adaptivity) and
            grows by ``growth`` after a sub-step that converged within ``easy`` Newton
            iterations; the size is kept from step to step (never beyond the step's own
            increment). The scene's steps then set only where the output is written.
        easy: the Newton iterations below which a sub-step counts as easy (adaptive).
        growth: the factor an easy sub-step's increment grows by (adaptive).
        petsc_options: PETSc options of the KSP without the prefix ``gimpx_`` (command-line
            ``-gimpx_...`` options take precedence; gimpx.solver.linear).
    """

    rtol: float = 1e-9
    max_iterations: int = 25
    stagnation: int = 0
    max_cuts: int = 6
    line_search: int = 0
    predictor: str = "zero"
    adaptive: bool = False
    easy: int = 10
    growth: float = 1.5
    petsc_options: dict = field(default_factory=dict)

    def check(self) -> None:
        rtol = as_float(self.rtol, "solver rtol")
        if not 0.0 < rtol < 1.0:
            raise GimpxError(f"solver rtol must lie in (0, 1) (got {self.rtol}).")
        self.max_iterations = as_int(self.max_iterations, "solver max_iterations", 1)
        self.stagnation = as_int(self.stagnation, "solver stagnation", 0)
        self.max_cuts = as_int(self.max_cuts, "solver max_cuts", 0)
        self.line_search = as_int(self.line_search, "solver line_search", 0)
        if self.predictor not in ("zero", "secant"):
            raise GimpxError(f"solver predictor must be 'zero' or 'secant' (got "
                             f"{self.predictor!r}).")
        if not isinstance(self.adaptive, bool):
            raise GimpxError(f"solver adaptive must be true or false (got {self.adaptive!r}).")
        self.easy = as_int(self.easy, "solver easy", 1)
        growth = as_float(self.growth, "solver growth")
        if not growth >= 1.0:
            raise GimpxError(f"solver growth must be >= 1 (got {self.growth}).")
        if not isinstance(self.petsc_options, dict):
            raise GimpxError(
                "solver petsc_options must be a table of PETSc options, e.g. "
                f"{{ksp_type = \"cg\", pc_type = \"gamg\"}} (got {self.petsc_options!r})."
            )


@dataclass
class StepRecord:
    """What a converged load step reports (summary.json has one entry per step).

    Attributes:
        step: the step index (1-based).
        load_factor: the load factor at the end of the step.
        iterations: Newton iterations, over all attempts that converged (cut sub-steps).
        residuals: the relative residual of every iteration.
        cuts: how often the increment was halved.
        wall_time: seconds for the step.
        active_nodes: grid nodes with support at the last sub-step.
        reactions: constraint label -> force on its dofs (d components).
        path: the path parameter at the end (load factor, or the controlled measure).
        linear_iterations: KSP iterations of each Newton iteration (1 per solve with LU).
        terms: the terms' reports of the step (:meth:`gimpx.terms.Term.report`).
        substeps: the Newton iterations of each converged sub-step.
    """

    step: int
    load_factor: float
    iterations: int
    residuals: list[float]
    cuts: int
    wall_time: float
    active_nodes: int
    reactions: dict = field(default_factory=dict)
    path: float = 0.0
    linear_iterations: list[int] = field(default_factory=list)  # KSP its per Newton iteration
    #: what the terms report about the step (term name -> numbers), e.g. Kuhn-Tucker
    terms: dict = field(default_factory=dict)
    #: Newton iterations of each converged sub-step (one entry without cuts or adaptivity)
    substeps: list[int] = field(default_factory=list)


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


def right_stretch_diagonal(F: npt.NDArray, dim: int) -> npt.NDArray:
    """Diagonal of U = sqrt(F^T F) on the grid axes (N, dim), for cpGIMP domains."""
    f = F[:, :dim, :dim]
    c = np.einsum("pki,pkj->pij", f, f)
    lam, q = np.linalg.eigh(c)
    u = np.einsum("pik,pk,pjk->pij", q, np.sqrt(np.maximum(lam, 0.0)), q)
    return np.diagonal(u, axis1=1, axis2=2).copy()


class Solver:
    """Runs a scene: ``run()`` goes through every load step.

    Args:
        scene: a :class:`gimpx.Scene` (validated here) or its prepared form
            (``scene.validate()``).
        writer: an output writer (:class:`gimpx.io.OutputWriter`) or None.
        progress: a callable ``progress(record, n_steps)`` after each step, or None.

    The solver owns a PETSc KSP; :meth:`close` (or ``with Solver(...) as solver``) destroys
    it, and it is created again if the solver is used after that.
    """

    def __init__(self, scene, writer=None, progress=None) -> None:
        run = scene.validate()  # a prepared scene is its own validation
        self.scene = run
        self.grid = run.grid
        run.points = run.points  # the run advances the scene's points (this rank's, in MPI)
        self.points: MaterialPoints = run.points
        self.material = run.material
        self.settings: SolverSettings = run.solver
        self.terms = run.terms
        self.control = run.loading.control or LoadControl()
        self.writer = writer
        self.progress = progress
        self.timer = PhaseTimer()
        self.history: list[StepRecord] = []
        #: step 0, the initial state a term set before the loading (None: none)
        self.initial_step: StepRecord | None = None
        self.load_factor = 0.0
        self.path = 0.0  # load factor, or the controlled measure under indirect control
        self._path_name = self.control.name
        self.step_index = 0
        self.increment = dolfinx.fem.Function(self.grid.space, name="displacement_increment")
        #: the grid increment of the whole step (the sum over its cut sub-steps)
        self.step_increment = dolfinx.fem.Function(self.grid.space,
                                                   name="step_displacement_increment")
        self.reactions: dict[str, npt.NDArray[np.float64]] = {}
        self._linear: LinearSolver | None = None
        self._attempt: StepData | None = None  # the data of the last attempted (sub-)step
        #: the adaptive sub-step size (SolverSettings.adaptive), None before the first step
        self._substep: float | None = None
        #: the last converged (sub-)step's grid increment and path increment (predictor)
        self._last_step: tuple[npt.NDArray[np.float64], float] | None = None
        #: reuse the last step's pattern when no point changed its stencil group
        self.reuse_pattern = True
        #: how many steps reused the last step's pattern
        self.pattern_reuses = 0
        for term in self.terms:  # (collective: every rank starts its solver)
            term.begin_run(self)
        self._kept: StencilAssembler | None = None
        self._kept_key = None
        if not self.points.state:
            self.points.state = initial_state(self.material, self.points.material)
        self.fields = {}
        for term in self.terms:
            for key, value in term.initial_state(self.points.count).items():
                self.points.state.setdefault(key, value)
            space = term.field(self.grid)
            if space is not None:
                self.fields[space.name] = space
        if len(self.fields) > 1:
            raise GimpxError(f"a run holds one extra unknown field; these terms bring "
                             f"{sorted(self.fields)}: list one of them.")
        self._ksp = self.linear.ksp

    # -- PETSc objects ------------------------------------------------------------------------
    @property
    def linear_solver(self) -> dict:
        """The linear solver actually used: KSP and PC types, factor package, tolerances."""
        return self._description

    def linear_problem(self) -> dict:
        """The size and kind of the linear systems, from which the default linear solver is
        chosen (:func:`gimpx.solver.linear.system_kind`)."""
        return system_kind(self.scene, self.material, self.terms, self.fields, self.grid)

    @property
    def linear(self) -> LinearSolver:
        """The run's linear solver (created on first use, again after :meth:`close`)."""
        if self._linear is None:
            self._linear = LinearSolver(self.grid.comm, self.settings.petsc_options,
                                        self.linear_problem())
            self._ksp = self._linear.ksp
            self._description = self._linear.description
        return self._linear

    def _drop_kept(self) -> None:
        if self._kept is not None:
            self._kept.destroy()
            self._kept, self._kept_key = None, None

    def close(self) -> None:
        """Destroy the PETSc objects the solver owns."""
        self._drop_kept()
        if self._linear is not None:
            self._linear.destroy()
            self._linear = None

    def __enter__(self) -> Solver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the load-step loop --------------------------------------------------------------------
    def run(self) -> list[StepRecord]:
        """Run the remaining load steps of the scene (from :attr:`step_index` on).

        Returns:
            The history of every completed step.
        """
        factors = self.scene.loading.factors()
        done = self.step_index
        if done == 0 and self.initial_step is None:
            self.before_loading()
        for k, target in enumerate(factors[done:], start=done + 1):
            record = self.advance(target, step=k)
            if self.writer is not None:
                with self.timer("output"):
                    self.writer.write_step(self, record)
            if self.progress is not None:
                self.progress(record, len(factors))
        return self.history

    def before_loading(self) -> StepRecord | None:
        """Step 0: let every term set the points' initial state (``Term.before_loading``);
        the first term that does gives :attr:`initial_step`, which is written as step 0.

        Returns:
            The record of step 0, or None when no term has one.
        """
        for term in self.terms:
            t0 = time.perf_counter()
            report = term.before_loading(self)
            if report is None:
                continue
            names = ("iterations", "residuals", "active_nodes", "reactions",
                     "linear_iterations")
            values = {k: report[k] for k in names if k in report}
            self.initial_step = StepRecord(
                0, 0.0, values.get("iterations", 0), list(values.get("residuals", [])), 0,
                time.perf_counter() - t0, values.get("active_nodes", 0),
                dict(values.get("reactions", {})), 0.0,
                list(values.get("linear_iterations", [])))
            if self.writer is not None:
                with self.timer("output"):
                    self.writer.write_step(self, self.initial_step)
            return self.initial_step
        return None

    def advance(self, target: float, step: int) -> StepRecord:
        """Go from the current path parameter to ``target``, cutting the increment on failure.

        Args:
            target: the path parameter at the end of the step (load factor, or the controlled
                measure under indirect control).
            step: the step's index (1-based), for the record and the messages.

        Returns:
            The step's :class:`StepRecord` (also appended to :attr:`history`).

        Raises:
            ConvergenceError: the step did not converge after ``max_cuts`` halvings (the last
                converged state is kept; the message names the cause a term detected).
        """
        t0 = time.perf_counter()
        start = self.path
        pending = [target]
        cuts, iterations, residuals, linear, substeps = 0, 0, [], [], []
        active = 0
        self.step_increment.x.array[:] = 0.0
        adaptive = self.settings.adaptive
        failed = 0  # failures since the last converged sub-step
        while pending:
            goal = pending[-1]
            remainder = True  # the sub-step ends where the step (or a cut) asks, not shorter
            if adaptive and self._substep is not None and abs(goal - self.path) > (
                    1.0 + 1e-12) * self._substep:
                goal = self.path + np.sign(goal - self.path) * self._substep
                pending.append(goal)
                remainder = False
            before = self.path
            try:
                result = self._load_step(self.path, goal, step, retry=failed > 0)
            except ConvergenceError as exc:
                if (failed if adaptive else cuts) >= self.settings.max_cuts:
                    error = self._failure(step, start, target, cuts, goal, exc)
                    error.cause = str(exc)  # the reason of the last attempt, without advice
                    raise error from exc
                cuts += 1
                failed += 1
                pending.append(0.5 * (self.path + goal))
                if adaptive:
                    self._substep = abs(pending[-1] - self.path)
                continue
            if adaptive:
                size = abs(goal - before)
                if remainder and self._substep is not None:
                    size = max(size, self._substep)  # a short remainder does not shrink it
                easy = failed == 0 and result[0] <= self.settings.easy
                self._substep = min(size * self.settings.growth, abs(target - start)) if easy \
                    else size
            failed = 0
            pending.pop()
            substeps.append(result[0])
            iterations += result[0]
            residuals.extend(result[1])
            active = result[2]
            linear.extend(result[3])
        self.step_index = step
        record = StepRecord(step, self.load_factor, iterations, residuals, cuts,
                            time.perf_counter() - t0, active,
                            {k: v.tolist() for k, v in self.reactions.items()}, target, linear,
                            {t.name: r for t in self.terms if (r := t.report()) is not None},
                            substeps)
        self.history.append(record)
        return record

    def _failure(self, step: int, start: float, target: float, cuts: int, goal: float,
                 exc: ConvergenceError) -> ConvergenceError:
        """The error of a step whose cuts ran out. When the path control prescribes the load
        factor (it declares ``follows_limit_points = False``), the scene applies loads and the
        last attempt lost equilibrium (a singular or indefinite tangent, or a Newton that
        stagnates: :attr:`ConvergenceError.LOSS_OF_EQUILIBRIUM`), the load exceeds the
        collapse load: say so, with the last converged load factor and how to go on. Otherwise
        the cause a term detects (``diagnose``), or the general advice.

        Args:
            step: the step's index.
            start: the path parameter at the start of the step.
            target: the path parameter it was to reach.
            cuts: the cuts made.
            goal: the target of the last attempt.
            exc: the last attempt's error.

        Returns:
            The error to raise (its ``cause`` is set by the caller).
        """
        collapse = (not self.control.follows_limit_points
                    and any(t.applies_loads for t in self.terms)
                    and exc.kind in ConvergenceError.LOSS_OF_EQUILIBRIUM)
        if collapse:
            return ConvergenceError(
                f"load step {step} ({self._path_name} {start:g} -> {target:g}): the load "
                f"exceeds the collapse load. Equilibrium was lost ({exc}) at every attempt, "
                f"down to an increment of {abs(goal - self.path):.3g} after {cuts} cuts; the "
                f"last converged load factor is {self.load_factor:g} (a lower estimate of "
                "the collapse load factor) and that state is kept. To follow the mechanism "
                "beyond collapse use displacement control (a prescribed displacement "
                "instead of the load) or indirect control (gimpx.IndirectControl).",
                kind="collapse")
        causes = [] if self._attempt is None else [
            c for c in (t.diagnose(self._attempt) for t in self.terms) if c]
        imbalance = self._safe_start_imbalance()
        if imbalance is not None and imbalance > START_IMBALANCE:
            causes.insert(0, (
                f"the last converged state is out of balance by {imbalance:.1%} of the force "
                "scale on the stencils of this step, before any increment (the points' move "
                "changed the discrete forces of the same stresses: new stencils and stencil "
                "groups), so that no cut of the increment removes it"
                + ("" if self.settings.line_search else
                   "; turn on the line search (solver line_search = 4), with which Newton "
                   "restores equilibrium from such a state")))
        advice = ("; ".join(causes) if causes else
                  "try more load steps, a looser rtol or more max_iterations" + (
                      " (and a longer solver stagnation, or 0)" if self.settings.stagnation
                      else ""))
        return ConvergenceError(
            f"load step {step} ({self._path_name} {start:g} -> {target:g}) did not "
            f"converge after {cuts} cuts of the increment: {exc}. The last "
            f"converged state ({self._converged_at()}) is kept; {advice}.", kind=exc.kind)

    def start_imbalance(self) -> float | None:
        """How far the last converged state is from equilibrium on the stencils the points
        have now: the free residual norm at zero increment and the current load factor,
        relative to the force scale of the residual (as Newton's test),
        ``norm(r_free) / max(norm(r_part))``.

        A step ends in equilibrium on the stencils of its start; the points then move, and
        the next step's stencils (the weights and their derivatives at the new positions, the
        stencil groups of B-bar and F-bar) give the same stresses other nodal forces. This
        is that difference, which the next step's Newton iterations must remove whatever its
        increment (collective; the points and the state are not changed).

        Returns:
            The relative imbalance, or None (an extra unknown field, or path control other
            than by the load factor).
        """
        if self.fields or self.scene.loading.control is not None:
            return None
        grid = self.grid
        data = self._step_data(self.step_index + 1)
        extra = [b for b in (t.constant_blocks(data) for t in self.terms) if b is not None]
        with closing(StencilAssembler(grid, data.stencil, None, None, extra)) as asm:
            data.assembler = asm
            unit_load = self._unit_load(data)
            lam, dofs, target = self._begin_path(data, self.path, self.path)
            system = NewtonSystem(data, dofs, target, unit_load)
            reduction = dof_reduction(self.terms, data, system)
            try:
                it = Iterate(np.zeros((asm.n_nodes, grid.dim)), {})
                for term in self.terms:
                    term.evaluate(data, it)

                def norm(values):
                    return asm.owned_norm(values, grid.comm)

                r = assemble_residual(self.terms, data, it, system, lam, norm)
                if reduction is not None:
                    r.u = reduction.reduce(r.u)
                scale = max(r.scales, default=0.0)
                free = norm(np.where(system.free, r.u, 0.0))
            finally:
                if reduction is not None:
                    reduction.destroy()
        return free / scale if scale > 0 else 0.0

    def _safe_start_imbalance(self) -> float | None:
        """:meth:`start_imbalance` for a failure message: None if it cannot be formed."""
        try:
            return self.start_imbalance()
        except (ConvergenceError, GimpxError, ValueError, FloatingPointError):
            return None

    def _converged_at(self) -> str:
        if self.scene.loading.control is None:
            return f"load factor {self.load_factor:g}"
        return f"control {self.path:g}, load factor {self.load_factor:g}"

    def _load_step(self, path_n: float, path: float, step: int, retry: bool = False
                   ) -> tuple[int, list[float], int, list[int]]:
        """One attempt at the step from path parameter path_n to path; commits on success.

        The path parameter is the load factor (load control) or the controlled displacement
        measure (indirect control, where the load factor is an unknown of the step).
        ``retry``: the attempt follows a failed one of the same sub-step
        (:attr:`gimpx.solver.newton.NewtonSystem.retry`).
        """
        grid, comm = self.grid, self.grid.comm
        self.linear.iterations = []
        with self.timer("locate_basis"):
            # (the last attempt is over: its stencil's arrays are written anew)
            last = None if self._attempt is None else self._attempt.stencil
            data = self._attempt = self._step_data(step, recycle=last)
        active = data.active
        with self.timer("assembly"):
            data.assembler = self._assembler(data)
        with self._owned(data.assembler) as asm:  # destroyed on every path, unless kept
            with self.timer("assembly"):
                unit_load = self._unit_load(data)
            lam, dofs, target = self._begin_path(data, path_n, path)
            system = NewtonSystem(data, dofs, target, unit_load)
            system.retry = retry
            if self.settings.predictor == "secant" and self._last_step is not None:
                du_prev, d_path_prev = self._last_step
                if d_path_prev != 0.0 and du_prev.shape == (asm.n_nodes, grid.dim):
                    system.predictor = du_prev * ((path - path_n) / d_path_prev)
            result = newton(self.terms, data, system, self.control, self.settings,
                            self.linear, self.timer, lam)
            forces = reactions(grid, self.scene.reaction_labels, result.residual, data,
                              result.iterate)
            self._commit(data, result)
            n_active = int(comm.allreduce(int(active[: asm.n_owned_nodes].sum())))
        self.reactions = forces
        self.load_factor = result.load_factor
        self._last_step = (result.iterate.du.copy(), path - path_n)
        self.path = path
        return result.iterations, result.residuals, n_active, self.linear.iterations

    def _step_data(self, step: int, recycle: Stencil | None = None) -> StepData:
        """The data of a step on the points as they are: their stencils (into the arrays of
        ``recycle``, a stencil no longer needed, where they fit:
        :func:`gimpx.stencil.build_stencil`), the active nodes, the terms'
        :meth:`begin_step` done (no assembler yet)."""
        stencil = build_stencil(self.grid, self.points, self.scene.scheme, recycle=recycle)
        active = stencil.active_nodes(self.scene.active_tolerance)
        data = StepData(step, self.grid, self.points, stencil, active, self.material,
                        rtol=self.settings.rtol)
        for term in self.terms:
            term.begin_step(data)
        return data

    def _begin_path(self, data: StepData, path_n: float, path: float
                    ) -> tuple[float, npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """The path control's start of a step from path_n to path: the load factor at the
        start of the iterations (also set in ``data``), the prescribed dofs and their
        targets."""
        lam, dofs, target = self.control.begin(self.grid, self.terms, self.load_factor,
                                               path_n, path)
        data.load_factor_start, data.load_factor = self.load_factor, lam
        self.control.prepare(data, self.points, data.stencil, path_n, path)
        return lam, dofs, target

    def _owned(self, asm: StencilAssembler):
        """The step's assembler as a context: closed at the end of the step (also when it
        fails) unless it is the one kept for the next step (:meth:`_assembler`); a kept one
        is dropped when the attempt fails, so that a cut starts from a fresh matrix."""
        return self._kept_unless_failed(asm) if asm is self._kept else closing(asm)

    @contextmanager
    def _kept_unless_failed(self, asm: StencilAssembler):
        try:
            yield asm
        except BaseException:
            self._drop_kept()
            raise

    def _assembler(self, data: StepData) -> StencilAssembler:
        """The step's matrix and vectors: the stencil pattern, the terms' constant blocks,
        the extra field and the points whose coupled blocks the pattern starts with.

        A step without constant blocks and without dof pairs beyond the stencils whose
        points start their stencils at the same nodes as the last step's (the same stencil
        groups: no point crossed into another group) and, with an extra field, sit in the
        same cells of it with the same coupled points, reuses the last step's assembler,
        pattern and PETSc matrix (with a field, the pattern as the last step left it: its
        coupled groups, grown where coupled points fell outside); the values are inserted
        anew in every iteration. ``reuse_pattern = False`` turns that off.
        """
        extra = [b for b in (t.constant_blocks(data) for t in self.terms) if b is not None]
        wide = [p for p in (t.tangent_pattern(data) for t in self.terms) if p is not None]
        if len(wide) > 1:
            raise GimpxError("two terms fill dof pairs beyond the stencil pairs; gimpx "
                             "reserves one such set per step.")
        wide = wide[0] if wide else None
        simple = not extra and wide is None
        if self.grid.comm.size > 1:  # a rank may have constant blocks where another has none
            simple = self.grid.comm.allreduce(bool(simple), op=MPI.LAND)
        coupled = None
        for term in self.terms:
            points = term.pattern_points(data)
            coupled = points if points is not None else coupled
        space = next(iter(self.fields.values()), None)
        field_dofs = None if space is None else data.field_data[space.name].dofs
        # (the pattern holds the pairs of the nodes each group weighs: the same groups and
        # the same weighed nodes give the same pattern)
        key = (data.stencil.first, tuple(data.stencil.widths), field_dofs, coupled,
               data.stencil.active)
        if simple and self.reuse_pattern and self._kept is not None:
            same = self._kept_key[1] == key[1] and all(
                (a is None and b is None) or (a is not None and b is not None
                                              and np.array_equal(a, b))
                for a, b in zip((self._kept_key[0], self._kept_key[2], self._kept_key[3],
                                 self._kept_key[4]),
                                (key[0], key[2], key[3], key[4]), strict=True))
            if self.grid.comm.size > 1:  # the pattern is collective: every rank or none
                same = self.grid.comm.allreduce(bool(same), op=MPI.LAND)
            if same:
                self.pattern_reuses += 1
                return self._kept
        self._drop_kept()
        if space is None:
            asm = StencilAssembler(self.grid, data.stencil, None, None, extra, wide=wide)
        else:
            asm = StencilAssembler(self.grid, data.stencil, space.space, field_dofs, extra,
                                   coupled_points=coupled, wide=wide)
        if simple and self.reuse_pattern:
            self._kept = asm
            self._kept_key = tuple(None if a is None else np.array(a, copy=True)
                                   if isinstance(a, np.ndarray) else a for a in key)
        return asm

    def _unit_load(self, data: StepData) -> npt.NDArray[np.float64]:
        """The terms' external force at load factor 1, summed over the ranks."""
        total = np.zeros((data.stencil.node_volume.size, self.grid.dim))
        for term in self.terms:
            force = term.unit_load(data)
            if force is not None:
                total += force
        if self.grid.comm.size > 1 or total.any():  # collective in parallel
            total = data.assembler.nodal_sum(total)
        return total

    def _commit(self, data: StepData, result: NewtonResult) -> None:
        """Move the points (unless the scene keeps them fixed: a small-strain analysis with the
        points as fixed quadrature points), update domains and volumes, commit the state and
        let every term keep its converged iterate."""
        points, dim, step, stencil = self.points, self.grid.dim, data.step, data.stencil
        du, trial = result.iterate.du, result.iterate.trial
        F = trial.resolved_F()
        moving = self.scene.move_points
        if moving:
            x = points.x + stencil.interpolate(du)
            J = np.linalg.det(F)
            inverted = self.grid.comm.allreduce(int(np.sum(J <= 0.0)))
            if inverted:
                raise ConvergenceError(f"{inverted} points inverted (det F <= 0)")
            half_width = points.half_width
            if self.scene.scheme == "cpgimp":
                half_width = points.half_width0 * right_stretch_diagonal(F, dim)
            moved = MaterialPoints(x=x, half_width=half_width, volume=points.volume0 * J,
                                   mass=points.mass, x0=points.x0, ids=points.ids)
            check_points_in_grid(self.grid, moved, step)
            points.x, points.half_width, points.volume = x, half_width, moved.volume
            if trial.be is not None:
                points.be = trial.be
        points.F, points.stress, points.strain = F, trial.stress, trial.strain
        if trial.state:
            points.state = trial.state
        self.increment.x.array[:] = du.ravel()
        self.step_increment.x.array[:] += du.ravel()
        for term in self.terms:
            term.commit(data, result.iterate)
        if moving and self.grid.comm.size > 1:  # points that left this rank's cells move
            self.points = self.scene.points = migrate(self.grid, points)
