"""Newton on the background grid, generic over the terms of a run.

One load step's nonlinear solve: every iteration evaluates the terms at the iterate, sums
their residuals (plus the proportional external load -lambda f_hat and the constant blocks),
tests convergence, sums their tangent blocks, lifts the prescribed increments and solves.
The path control (load control, or indirect displacement control with its bordered solve) is
a strategy with three hooks (``begin``, ``satisfied``, ``correct``). Nothing here names a
physics; the order of the arithmetic is that of the seed's algorithm (eqs 10-14).

PETSc objects are owned: :class:`LinearSolver` holds the KSP and is destroyed by its owner
(:meth:`gimpx.Solver.close`), the vectors of a solve are destroyed on every path.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gimpx._dolfinx import PETSc
from gimpx.errors import ConvergenceError
from gimpx.solver.linear import create_ksp, describe_ksp, rigid_body_modes
from gimpx.solver.linear import solve as solve_linear
from gimpx.solver.reduction import Reduction
from gimpx.terms.base import Iterate, Residual, StepData, Tangent, Term
from gimpx.terms.dirichlet import constraint_dofs


class LinearSolver:
    """The PETSc KSP of a run (options prefix ``gimpx_``, :func:`gimpx.solver.linear.create_ksp`:
    command line > scene options > MUMPS defaults) and the solve with lifting.

    Args:
        comm: the grid's communicator.
        petsc_options: the scene's PETSc options (without the prefix).
    """

    prefix = "gimpx_"

    def __init__(self, comm, petsc_options: dict, problem: dict | None = None) -> None:
        self.ksp = create_ksp(comm, petsc_options, self.prefix, problem)
        self.description = describe_ksp(self.ksp)
        #: KSP iterations of each Newton iteration of the current attempt
        self.iterations: list[int] = []
        #: the map from reduced to full displacements of the current solve (or None)
        self.expand = None

    def solve(self, asm, matrix, dofs, remaining, bc_rows, x_bc, rhs, solution):
        """Lift the prescribed increments (MatZeroRowsColumns), solve, unpack the fields.

        Args:
            asm: the step's assembler.
            matrix: the assembled tangent (PETSc Mat).
            dofs: local constrained displacement dofs (n_c,).
            remaining: their remaining prescribed increments (n_c,).
            bc_rows: global rows to zero (constrained owned dofs and fixed field dofs).
            x_bc, rhs, solution: work vectors of the step's layout.

        Returns:
            The displacement correction (n_nodes, d) and the field correction (or None).
        """
        n_u = asm.n_owned_nodes * asm.dim
        values = np.zeros((asm.n_nodes, asm.dim))
        owned = dofs < n_u
        values.ravel()[dofs[owned]] = remaining[owned]
        asm.pack(x_bc, values)
        matrix.zeroRowsColumns(bc_rows, 1.0, x_bc, rhs)
        self._near_nullspace(asm, matrix, x_bc)
        if matrix.getAttr("gimpx_new_pattern"):
            # PETSc tells patterns apart by a per-matrix counter, which a matrix on new CSR
            # arrays shares with the last one: start the preconditioner (the factorisation's
            # analysis) afresh
            self.ksp.reset()
            matrix.setAttr("gimpx_new_pattern", False)
        self.ksp.setOperators(matrix)
        self.iterations.append(solve_linear(self.ksp, rhs, solution))
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            raise ConvergenceError(f"the linear solver failed (PETSc KSP reason {reason})",
                                   kind="singular")
        if not np.all(np.isfinite(solution.getArray(readonly=True))):
            raise ConvergenceError("the linear solve returned NaN or Inf", kind="singular")
        return self._unpack(asm, solution)

    def _near_nullspace(self, asm, matrix, template) -> None:
        """With GAMG on the displacement alone, the rigid-body modes as the matrix's
        near-nullspace (once per matrix; :func:`gimpx.solver.linear.rigid_body_modes`)."""
        if (asm.hermite is not None or self.ksp.getPC().getType() != "gamg"
                or matrix.getAttr("gimpx_near_nullspace")):
            return
        coordinates = asm.space.tabulate_dof_coordinates()[asm.owned_nodes_in_row_order()]
        space = rigid_body_modes(coordinates, asm.dim, template)
        matrix.setNearNullSpace(space)
        matrix.setAttr("gimpx_near_nullspace", space)

    def _unpack(self, asm, solution):
        nodal, field = asm.unpack(solution)
        return (nodal if self.expand is None else self.expand(nodal)), field

    def solve_again(self, asm, rhs, solution):
        """Solve with the last operator (and factorisation) for another right-hand side whose
        constrained rows are zero."""
        self.iterations[-1] += solve_linear(self.ksp, rhs, solution)
        if self.ksp.getConvergedReason() < 0:
            raise ConvergenceError("the linear solver failed on the control solve",
                                   kind="singular")
        return self._unpack(asm, solution)

    def destroy(self) -> None:
        self.ksp.destroy()


@contextmanager
def work_vectors(asm, count: int = 3) -> Iterator[list[PETSc.Vec]]:
    """``count`` vectors of the step's layout, destroyed on every path."""
    vectors = [asm.create_vector() for _ in range(count)]
    try:
        yield vectors
    finally:
        for v in vectors:
            v.destroy()


@dataclass
class NewtonResult:
    """A converged Newton solve of a load step.

    Attributes:
        iterations: Newton iterations taken.
        residuals: relative residual of each iteration.
        load_factor: the load factor at convergence.
        iterate: the converged iterate (increments and the points' trial response).
        residual: the residual of the last iteration (its parts give the reactions).
    """

    iterations: int
    residuals: list[float]
    load_factor: float
    iterate: Iterate
    residual: Residual


class NewtonSystem:
    """What Newton needs of a step besides the terms: constraints, free dofs, loads.

    Args:
        step: the step's data (assembler built).
        dofs: local constrained displacement dofs (n_c,) and ``target`` their increments.
        unit_load: the nodal external force at load factor 1 (n_nodes, d), ghosts summed.
    """

    def __init__(self, step: StepData, dofs: npt.NDArray[np.int64], target, unit_load) -> None:
        asm, dim = step.assembler, step.grid.dim
        self.dofs, self.target, self.unit_load = dofs, target, unit_load
        self.inactive = np.repeat(~step.active[: asm.n_owned_nodes], dim).astype(float)
        free = np.ones(asm.n_nodes * dim, dtype=bool)
        free[dofs] = False
        free &= np.repeat(step.active, dim)
        self.free = free.reshape(asm.n_nodes, dim)
        self.bc_rows = asm.global_dofs[dofs[dofs < asm.n_owned_nodes * dim]]
        #: the first iterate of the step's increment (n_nodes, d), or None (zero)
        self.predictor: npt.NDArray[np.float64] | None = None
        #: the attempt follows a failed one of the same sub-step: with a coupled field the
        #: line search then backtracks from the second iteration (:data:`COUPLED_SEARCH_FROM`)
        self.retry = False


def newton(terms, step: StepData, system: NewtonSystem, control, settings,
           linear: LinearSolver, timer, lam: float) -> NewtonResult:
    """Solve one load step: iterate until the residual, the constraints and every term's own
    conditions are satisfied.

    Args:
        terms: the run's terms, in order.
        step: the step's data (assembler built, ``field_data`` filled by the terms).
        system: constraints, free dofs and the unit load of the step.
        control: the path control (``satisfied``, ``correct``).
        settings: rtol and max_iterations.
        linear: the run's linear solver.
        timer: a phase timer (``timer(phase)`` is a context manager).
        lam: the load factor at the start of the iterations.

    Returns:
        The converged :class:`NewtonResult`.

    With ``settings.line_search`` = n > 0 a correction whose iterate inverts points or fails
    in the material update (ConvergenceError from a term's ``evaluate``), or, from the second
    correction on, raises the free residual norm |r_free| (the bordered Newton direction is a
    descent direction of |r_free|^2 once the linear path constraint holds), is halved up to n
    times (:func:`damp`); the smallest trial is then kept (or its error raised). With
    ``system.predictor`` the first iterate is that increment (expanded by the dof map;
    prescribed dofs at zero, lifted by the first solve) instead of zero.

    Raises:
        ConvergenceError: no convergence within ``settings.max_iterations`` (with the reason),
            a merit that stagnates over ``settings.stagnation`` iterations
            (:func:`stagnated`), a NaN residual, or a failed linear solve.
    """
    asm, dim = step.assembler, step.grid.dim
    fields = list(step.field_data)
    it = Iterate(np.zeros((asm.n_nodes, dim)), {name: np.zeros(asm.n_l) for name in fields})
    reduction = dof_reduction(terms, step, system)
    linear.expand = None if reduction is None else reduction.expand
    if system.predictor is not None:  # the first iterate: the predicted increment
        guess = np.where(step.active[:, None], system.predictor, 0.0)
        it.du[:] = guess if reduction is None else reduction.expand(guess)
        it.du.ravel()[system.dofs] = 0.0  # the prescribed increments: lifted by the first solve
    try:
        return _iterate(terms, step, system, control, settings, linear, timer, lam, it,
                        fields, reduction)
    finally:
        linear.expand = None
        if reduction is not None:
            reduction.destroy()


def dof_reduction(terms, step: StepData, system: NewtonSystem) -> Reduction | None:
    """The terms' dof maps of the step as a :class:`Reduction` (None when no term maps a dof
    on any rank); the mapped dofs leave the free set and the unit load is reduced."""
    asm, comm = step.assembler, step.grid.comm
    maps = [m for m in (t.dof_map(step) for t in terms) if m is not None and m.nodes.size]
    if not comm.allreduce(len(maps)):
        return None
    reduction = Reduction(asm, maps, system.dofs, asm.matrix)
    free = system.free.copy()
    free.ravel()[reduction.rows] = False
    system.free = free
    system.unit_load = reduction.reduce(system.unit_load)
    return reduction


#: with a coupled field the line search starts at this iteration: the field's relative
#: residual may rise several-fold on the way to quadratic convergence, and backtracking there
#: slows a Newton that converges; one that has not converged by then (cycling between plastic
#: sets) backtracks on the merit. An attempt after a failed one (``NewtonSystem.retry``)
#: backtracks from the second iteration, as without a field
COUPLED_SEARCH_FROM = 6


def _iterate(terms, step, system, control, settings, linear, timer, lam, it, fields,
             reduction) -> NewtonResult:
    """The iterations of :func:`newton` (``reduction``: the dof map, or None)."""
    asm, comm = step.assembler, step.grid.comm
    residuals: list[float] = []
    merits: list[float] = []  # the largest relative residual of the fields, per iteration
    lifting = 0.0  # the force scale of the prescribed increments (after the first matrix)

    def norm(values):
        return asm.owned_norm(values, comm)

    halvings = getattr(settings, "line_search", 0)
    search_from = COUPLED_SEARCH_FROM if fields and not system.retry else 2
    last = None  # the last correction: see damp()

    def evaluate():
        with timer("material"):
            for term in terms:
                term.evaluate(step, it)
        with timer("assembly"):
            r = assemble_residual(terms, step, it, system, lam, norm)
            if reduction is not None:
                r.u = reduction.reduce(r.u)
            r_norm = norm(np.where(system.free, r.u, 0.0))
            reference = max(lifting, *r.scales)
            relative = r_norm / reference if reference > 0 else 0.0
            return r, r_norm, reference, max([relative, *r.relative.values()])

    with work_vectors(asm) as (x_bc, solution, rhs):
        for iteration in range(settings.max_iterations + 1):
            it.iteration = iteration
            alpha = 1.0
            while True:  # backtracking on the last correction (settings.line_search)
                try:
                    r, r_norm, reference, merit = evaluate()
                    # the merit: the displacement residual, or with a second field the
                    # largest of the relative residuals (a rise of the displacement
                    # residual alone says nothing of a coupled system's progress)
                    measure = merit if fields else r_norm
                    worse = (last is not None and halvings
                             and iteration >= search_from
                             and np.isfinite(r_norm) and measure > last[5])
                    if not (worse or (halvings and not np.isfinite(r_norm))):
                        break
                    cause = None
                except ConvergenceError as exc:  # an inverted point, a NaN in the update
                    if last is None or not halvings:
                        raise
                    cause = exc
                if alpha <= 0.5**halvings:
                    if cause is not None:
                        raise cause
                    break  # accept the smallest trial: Newton goes on from there
                alpha *= 0.5
                lam = damp(it, last, alpha, system)
            remaining = system.target - it.du.ravel()[system.dofs]
            constraint_done = control.satisfied(step, it, remaining)
            residuals.append(r_norm / reference if reference > 0 else 0.0)
            if not np.isfinite(r_norm):
                raise ConvergenceError("the residual is NaN or Inf")
            merits.append(merit)
            converged = constraint_done and r_norm <= settings.rtol * reference
            pending = [why for why in (t.converged(step, it, converged) for t in terms) if why]
            if converged and not pending:
                return NewtonResult(iteration, residuals, lam, it, r)
            window = getattr(settings, "stagnation", 0)
            if (window and iteration < settings.max_iterations and merit > settings.rtol
                    and stagnated(merits, window)):
                raise ConvergenceError(
                    f"Newton stagnated: after {iteration} iterations the relative residual "
                    f"{merit:.3e} has not fallen in {window} iterations below a tenth of its "
                    f"least value before them (solver stagnation = {window}; 0 runs on to "
                    "max_iterations)",
                    kind="stagnated")
            if iteration == settings.max_iterations:
                why = (f"relative residual {residuals[-1]:.3e} > rtol {settings.rtol:g}"
                       if residuals[-1] > settings.rtol else
                       pending[0] if pending else "the prescribed increments not reached")
                raise ConvergenceError(f"Newton reached {iteration} iterations with {why}",
                                       kind="stagnated" if stagnated(residuals) else None)
            with timer("assembly"):
                matrix = assemble_tangent(terms, step, it, system, fields)
                if iteration == 0:
                    lifting = lifting_scale(asm, matrix, system, x_bc, norm)
                if reduction is not None:
                    matrix = reduction.matrix(matrix)  # released below
            with timer("solve"):
                asm.pack(rhs, -r.u, -r.fields[fields[0]] if fields else None)
                rows = system.bc_rows
                if fields:
                    fixed = ~r.free[fields[0]][: asm.n_l_owned]
                    rows = np.concatenate([rows, asm.l_global[np.flatnonzero(fixed)]]).astype(
                        PETSc.IntType)
                lam_before = lam
                try:
                    a, a_f = linear.solve(asm, matrix, system.dofs, remaining, rows, x_bc,
                                          rhs, solution)
                    a, a_f, lam = control.correct(step, it, system, linear, rhs, solution, a,
                                                  a_f, lam)
                finally:
                    if reduction is not None:
                        reduction.release(matrix)
                if halvings:
                    last = (it.du.copy(), a, a_f,
                            None if not fields else it.fields[fields[0]].copy(),
                            (lam_before, lam), merit if fields else r_norm)
                it.du += a
                it.du.ravel()[system.dofs] = system.target  # exact, not target - du + du
                if fields:
                    it.fields[fields[0]] += a_f
    raise AssertionError("unreachable")  # pragma: no cover


def damp(it: Iterate, last, alpha: float, system: NewtonSystem) -> float:
    """Go back to the iterate before the last correction and take ``alpha`` of it:
    du = du_prev + alpha a (prescribed dofs alpha of the way to their targets, so that the
    next iteration lifts the rest), the field and the load factor likewise.

    Args:
        it: the Newton iterate (changed in place).
        last: (du_prev, a, a_f, field_prev, (lam_prev, lam_full), residual norm).
        alpha: the fraction of the correction.
        system: the step's constraints.

    Returns:
        The damped load factor lam_prev + alpha (lam_full - lam_prev).
    """
    du_prev, a, a_f, field_prev, (lam_prev, lam_full), _ = last
    it.du[:] = du_prev + alpha * a
    prescribed = du_prev.ravel()[system.dofs]
    it.du.ravel()[system.dofs] = prescribed + alpha * (system.target - prescribed)
    if field_prev is not None:
        name = next(iter(it.fields))
        it.fields[name][:] = field_prev + alpha * a_f
    return lam_prev + alpha * (lam_full - lam_prev)


def stagnated(residuals: list[float], window: int = 5, factor: float = 10.0) -> bool:
    """Whether Newton stopped making progress: over the last ``window`` iterations the
    relative residual did not fall below 1/``factor`` of the least value before them (a Newton
    iteration on a solvable step gains orders of magnitude in a few iterations; one that has
    lost equilibrium wanders, and may dip below its last value without coming near its best).

    With ``window`` = :attr:`gimpx.SolverSettings.stagnation` (when set) Newton gives an
    attempt up at the first such iteration; with the default 5 it classifies an attempt that
    ran out of iterations (``kind="stagnated"``: under load control a lost equilibrium).

    Args:
        residuals: the relative residual of every iteration of the attempt.
        window: the iterations looked back over.
        factor: the gain they must make.

    Returns:
        True when the last ``window`` iterations gained less than ``factor``.
    """
    if len(residuals) <= window:
        return False
    return min(residuals[-window:]) > min(residuals[:-window]) / factor


def lifting_scale(asm, matrix, system: NewtonSystem, x_bc, norm) -> float:
    """The force scale of the prescribed increments: |K x_bc| on the free rows, with x_bc the
    step's prescribed increments (zero elsewhere) and K the first iteration's tangent.

    This is the force the prescribed motion would cause if the free dofs stayed put, so it
    is of the order E h^(d-2) |prescribed increment| and does not vanish for a stress-free
    solution (a rigid motion), where the internal and external forces are round-off: the
    convergence test is relative to max(|f_int|, |f_ext|, this scale).
    """
    values = np.zeros((asm.n_nodes, asm.dim))
    owned = system.dofs < asm.n_owned_nodes * asm.dim
    values.ravel()[system.dofs[owned]] = system.target[owned]
    asm.pack(x_bc, values)
    lift = x_bc.duplicate()
    try:
        matrix.mult(x_bc, lift)
        force, _ = asm.unpack(lift)
    finally:
        lift.destroy()
    return norm(np.where(system.free, force, 0.0))


def assemble_residual(terms, step: StepData, it: Iterate, system: NewtonSystem, lam: float,
                      norm) -> Residual:
    """The residual of the iterate: the terms' contributions, minus lambda f_hat, plus the
    constant blocks' K du (:meth:`gimpx.assembly.StencilAssembler.extra_force`)."""
    asm = step.assembler
    r = Residual(asm.n_nodes, step.grid.dim, norm)
    for term in terms:
        term.residual(step, it, r)
    r.add(lam * system.unit_load, "external_load", scale=True, sign=-1.0)
    constant = asm.extra_force(it.du)
    if constant is not None:
        r.add(constant, "constant_blocks")
    return r


def assemble_tangent(terms, step: StepData, it: Iterate, system: NewtonSystem, fields):
    """The tangent matrix of the iterate: the terms' blocks, the constant blocks (in the
    pattern) and ones on the diagonal of inactive displacement dofs."""
    asm = step.assembler
    k = Tangent()
    for term in terms:
        term.tangent(step, it, k)
    diagonal = system.inactive
    if fields:
        diagonal = np.concatenate([system.inactive, np.zeros(asm.n_l_owned)])
    groups, coupled = k.coupled if k.coupled is not None else (None, None)
    return asm.assemble_matrix(k.displacement, diagonal, coupled, groups, wide=k.wide)


def reactions(grid, labelled, r: Residual, step: StepData | None = None,
              it: Iterate | None = None) -> dict[str, npt.NDArray[np.float64]]:
    """The force each constraint takes: the full nodal force balance on its dofs (the whole
    residual before the free-dof mask: internal minus external force plus the constant
    blocks' K du), summed per component (every rank gets the global sums). At equilibrium
    the free rows vanish, so the reactions balance the applied loads exactly (a column's
    base reaction is its weight, body force on the base nodes included).

    Args:
        grid: the background grid.
        labelled: (label, term) of the constraining terms.
        r: the converged residual (``r.u`` (n_nodes, d), ghosts summed).
        step, it: the step's data and the converged iterate, for the terms with a reaction
            of their own (``Term.reaction``: a penalty's force), reported as they give it.
    """
    dim, comm = grid.dim, grid.comm
    force = r.u
    n_owned_dofs = grid.space.dofmap.index_map.size_local * dim
    out = {}
    for label, term in labelled:
        own = term.reaction(step, it) if step is not None else None
        if own is not None:
            out[label] = comm.allreduce(np.asarray(own, dtype=float))
            continue
        if type(term).constraints is Term.constraints:
            continue  # a term with a reaction of its own, without the step's data
        g = np.concatenate(constraint_dofs(grid, term)[0])
        g = g[g < n_owned_dofs]  # each node's force counted by its owner
        out[label] = comm.allreduce(np.bincount(g % dim, weights=force.ravel()[g],
                                                minlength=dim))
    return out
