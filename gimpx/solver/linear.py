"""The PETSc linear solver of the Newton iterations: options, creation, description.

Options reach the KSP the way FEniCSx passes them: through PETSc's options database under an
options prefix (``gimpx_``). Three sources are merged, highest precedence first:

1. the user's global options: the command line (``python script.py -gimpx_ksp_type cg``), the
   ``PETSC_OPTIONS`` environment variable, or ``PETSc.Options()["gimpx_ksp_type"] = "cg"``
   set before the solver is created;
2. the scene's ``[solver] petsc_options`` table (keys without the prefix);
3. the defaults, applied only when neither of the above picks a preconditioner (``pc_type``),
   and then key by key only where neither sets that key: a MUMPS LU factorisation
   (:data:`DEFAULT_PETSC_OPTIONS`), or, when neither source picks the Krylov method or the
   preconditioner and the system is a symmetric positive definite displacement system (linear
   elasticity at small strain, no extra field) of at least :data:`ITERATIVE_FROM` unknowns,
   CG + GAMG with the rigid-body near-nullspace (:data:`ITERATIVE_PETSC_OPTIONS`,
   :func:`default_solver`). The KSP records which and why (:func:`describe_ksp`, ``choice``).

No source overwrites a higher one. The scene's options (and the defaults) are removed from the
global database once the KSP has read them, so that they do not leak into another solver; the
user's global options are left where they are.

Unused scene options are errors. PETSc records which entries of the options database were
queried (``PetscOptionsUsed``, ``PETSc.Options().used``). Options named ``ksp_*`` and ``pc_*``
are read by ``KSPSetFromOptions``/``PCSetFromOptions``, so an unused one is reported by
:func:`create_ksp`. Options of the objects PETSc builds at set-up time (``mat_mumps_*`` of the
factor matrix, ``mg_levels_*`` of multigrid levels, ...) are read only when the operator is
factored or the hierarchy built: :func:`create_ksp` keeps them on the KSP, :func:`solve` puts
them in the database around every solve (a new operator is set up again) and reports the ones
still unused after the first solve.
"""

from __future__ import annotations

import difflib
import logging
import sys
from collections.abc import Mapping, Sequence

import numpy as np

from gimpx._dolfinx import MPI, PETSc
from gimpx.errors import GimpxError

LOGGER = logging.getLogger("gimpx")

DEFAULT_PETSC_OPTIONS = {
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
}

#: CG + GAMG (with the rigid-body modes as near-nullspace, :func:`rigid_body_modes`) for large
#: symmetric positive definite displacement systems; the residual norm is the true one, so that
#: one solve of an elastic step meets Newton's tolerance; the aggregation threshold 0.02 (weak
#: couplings of the wide GIMP stencils dropped from the aggregation graph) took 20-40 % fewer
#: iterations and 15-20 % less time than PETSc's 0 on the elastic block of
#: benchmarks/solver_crossover.py
ITERATIVE_PETSC_OPTIONS = {
    "ksp_type": "cg",
    "pc_type": "gamg",
    "ksp_rtol": 1e-10,
    "ksp_norm_type": "unpreconditioned",
    "pc_gamg_threshold": 0.02,
}

#: unknowns from which CG + GAMG beats MUMPS LU on one elastic load step, per dimension; None:
#: always direct. Measured by ``benchmarks/solver_crossover.py`` (benchmarks/results/
#: solver_crossover.json, CPU time of the whole step, uGIMP): in 2D LU was 2 % faster at
#: 66 248 unknowns and GAMG 10 % faster at 132 098; in 3D LU 21 % faster at 14 739 and GAMG
#: 17 % faster at 27 783. Above the crossover GAMG also needs far less memory.
ITERATIVE_FROM: dict[int, int | None] = {1: None, 2: 100_000, 3: 20_000}


def default_solver(dofs: int, dim: int, spd: bool, why_not_spd: str = "") -> tuple[dict, str]:
    """The default linear solver of a system and the reason, in words.

    Args:
        dofs: the number of unknowns (all ranks).
        dim: the spatial dimension.
        spd: whether the system is known to be symmetric positive definite and of the
            displacement alone (CG needs symmetry and definiteness; GAMG's rigid-body
            near-nullspace the displacement).
        why_not_spd: what makes it not so (for the reason).

    Returns:
        The options (:data:`ITERATIVE_PETSC_OPTIONS` or :data:`DEFAULT_PETSC_OPTIONS`) and
        the reason.
    """
    limit = ITERATIVE_FROM.get(dim)
    if not spd:
        return DEFAULT_PETSC_OPTIONS, (
            f"default MUMPS LU: the system is not known to be symmetric positive definite "
            f"({why_not_spd or 'not a linear-elastic displacement system'}), where CG + GAMG "
            "may fail")
    if limit is None or dofs < limit:
        where = "in 1D" if limit is None else f"below the {dim}D crossover of {limit}"
        return DEFAULT_PETSC_OPTIONS, f"default MUMPS LU: {dofs} unknowns, {where}"
    return ITERATIVE_PETSC_OPTIONS, (
        f"default CG + GAMG with the rigid-body near-nullspace: a symmetric positive definite "
        f"displacement system of {dofs} unknowns, at least the {dim}D crossover of {limit}")


def system_kind(run, material, terms, fields, grid) -> dict:
    """The size and kind of a run's linear systems (for :func:`default_solver`).

    The system is taken as symmetric positive definite only for linear elasticity at small
    strain, with the displacement the only unknown field and gimpx's own terms: plasticity
    can make the tangent indefinite (softening) and non-associated flow non-symmetric, finite
    strain adds a geometric stiffness that compression makes indefinite, and the gradient
    model's multiplier field makes the system a saddle point; a user's term may be anything.

    Args:
        run: the prepared scene (its ``finite_strain``).
        material: the run's material.
        terms: the run's terms.
        fields: the extra unknown fields, name -> space (empty for none).
        grid: the background grid.

    Returns:
        ``{"dofs", "dim", "spd", "why_not_spd"}``: the displacement unknowns (all ranks), the
        dimension, whether the system is known to be SPD and, if not, why.
    """
    from gimpx.materials.linear_elastic import LinearElastic

    reasons = []
    if not isinstance(material, LinearElastic):
        reasons.append(f"material {type(material).__name__}")
    if run.finite_strain:
        reasons.append("finite strain")
    if fields:
        reasons.append(f"the extra field {', '.join(sorted(fields))}")
    own = [type(t).__name__ for t in terms if not type(t).__module__.startswith("gimpx.")]
    if own:
        reasons.append(f"the user's terms {', '.join(own)}")
    dofs = int(grid.space.dofmap.index_map.size_global * grid.dim)
    return {"dofs": dofs, "dim": grid.dim, "spd": not reasons,
            "why_not_spd": ", ".join(reasons)}


# option families read by KSPSetFromOptions / PCSetFromOptions (checked at creation)
_READ_AT_CREATION = ("ksp_", "pc_")
_DEFERRED_ATTR = "gimpx_setup_options"
_CHECKED_ATTR = "gimpx_setup_options_checked"
_CHOICE_ATTR = "gimpx_solver_choice"

# common option names, for the close-match suggestion of a misspelt key
KNOWN_OPTIONS = (
    "ksp_type", "ksp_rtol", "ksp_atol", "ksp_divtol", "ksp_max_it", "ksp_norm_type",
    "ksp_initial_guess_nonzero", "ksp_gmres_restart", "ksp_monitor", "ksp_view",
    "ksp_converged_reason", "ksp_error_if_not_converged", "ksp_pc_side",
    "pc_type", "pc_factor_mat_solver_type", "pc_factor_mat_ordering_type", "pc_factor_shift_type",
    "pc_gamg_type", "pc_gamg_threshold", "pc_gamg_agg_nsmooths", "pc_gamg_square_graph",
    "pc_gamg_coarse_eq_limit", "pc_gamg_sym_graph", "pc_mg_levels", "pc_mg_cycle_type",
    "pc_hypre_type", "pc_hypre_boomeramg_strong_threshold", "pc_jacobi_type",
    "mg_levels_ksp_type", "mg_levels_pc_type", "mg_levels_ksp_max_it", "mg_coarse_ksp_type",
    "mg_coarse_pc_type", "sub_ksp_type", "sub_pc_type",
    "mat_mumps_icntl_4", "mat_mumps_icntl_7", "mat_mumps_icntl_14", "mat_mumps_icntl_24",
    "mat_mumps_cntl_1", "mat_mumps_cntl_3",
)


def command_line_options(argv: Sequence[str] | None = None,
                         prefix: str = "gimpx_") -> dict[str, str]:
    """The ``-<prefix>name [value]`` options of a command line.

    Args:
        argv: the command line (default ``sys.argv``; the first entry is the program).
        prefix: the options prefix.

    Returns:
        Option name (with the prefix, without the dash) -> value ("" for a flag).
    """
    argv = list(sys.argv if argv is None else argv)[1:]
    out: dict[str, str] = {}
    for i, token in enumerate(argv):
        if not token.startswith("-" + prefix):
            continue
        value = argv[i + 1] if i + 1 < len(argv) else ""
        if value.startswith("-") and not _is_number(value):
            value = ""
        out[token[1:]] = value
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _insert_command_line(prefix: str) -> None:
    """Put the command line's prefixed options in the global database (petsc4py does not read
    ``sys.argv`` unless ``petsc4py.init(sys.argv)`` was called); present entries are kept."""
    options = PETSc.Options()
    for name, value in command_line_options(prefix=prefix).items():
        if not options.hasName(name):
            options[name] = value


def _as_option_value(key: str, value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return str(value)
    raise GimpxError(
        f"[solver] petsc_options: the value of '{key}' must be a string, number or boolean "
        f"(got {value!r}), e.g. ksp_type = \"cg\", ksp_rtol = 1e-8."
    )


def _check_type_name(key: str, value: str, types: type) -> None:
    """A close-match error for an unknown ksp_type / pc_type value (before PETSc sees it)."""
    names = sorted({str(v) for k, v in vars(types).items() if not k.startswith("_")})
    if value not in names:
        close = difflib.get_close_matches(value, names, n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        raise GimpxError(
            f"[solver] petsc_options: unknown {key} '{value}'.{hint} PETSc offers: "
            f"{', '.join(names)}."
        )


def _unused_error(keys: Sequence[str], ksp: PETSc.KSP, when: str) -> GimpxError:
    key = sorted(keys)[0]
    candidates = sorted(set(KNOWN_OPTIONS) - {key})
    close = difflib.get_close_matches(key, candidates, n=1)
    hint = f" Did you mean '{close[0]}'?" if close else ""
    others = f" (also unused: {', '.join(sorted(keys)[1:])})" if len(keys) > 1 else ""
    return GimpxError(
        f"[solver] petsc_options: the PETSc option '{key}' was not used by the linear solver "
        f"(ksp_type {ksp.getType()}, pc_type {ksp.getPC().getType()}) {when}{others}: it is "
        f"misspelt or does not apply to these solver types.{hint} Fix or remove it (names as "
        "in the PETSc manual, without the leading '-' and the prefix)."
    )


def create_ksp(comm: MPI.Comm, petsc_options: Mapping[str, object] | None,
               prefix: str = "gimpx_", problem: Mapping[str, object] | None = None
               ) -> PETSc.KSP:
    """A PETSc KSP configured from the user's global options, the scene's and the defaults.

    Precedence: command line / global options database (``-gimpx_<name>``, ``PETSC_OPTIONS``,
    ``PETSc.Options()["gimpx_<name>"]``) > scene ``petsc_options`` > defaults (MUMPS LU:
    ``ksp_type preonly``, ``pc_type lu``, ``pc_factor_mat_solver_type mumps``). The defaults
    apply only when no higher source sets ``pc_type``, and only for the keys no higher source
    sets. A scene key that the global database already holds is ignored (logged at INFO).
    Scene options and defaults are removed from the global database after
    ``setFromOptions``; the user's global options stay. Scene options that PETSc reads only at
    set-up time (``mat_*``, ``mg_*``, ...) are kept on the KSP for :func:`solve`.

    Args:
        comm: the communicator of the operator.
        petsc_options: the scene's options, name (without prefix) -> value (str, number or
            bool; "" for a flag). None or {} for none.
        prefix: the options prefix of the KSP.
        problem: ``{"dofs", "dim", "spd", "why_not_spd"}`` of the system
            (:func:`default_solver`); None: the MUMPS defaults.

    Returns:
        The KSP (operators not set); ``describe_ksp(ksp)["choice"]`` says which source chose
        the solver and why.

    Raises:
        GimpxError: a value that is not a string/number/bool, an unknown ``ksp_type`` or
            ``pc_type``, options PETSc refuses, or a ``ksp_*``/``pc_*`` scene option that the
            KSP or PC did not read (misspelt or not applicable), naming it with a close match.
    """
    scene = dict(petsc_options or {})
    for key in scene:
        if not isinstance(key, str) or not key or key.startswith("-") or key.startswith(prefix):
            raise GimpxError(
                f"[solver] petsc_options: the key {key!r} must be a PETSc option name without "
                f"the leading '-' and without the prefix '{prefix}' (e.g. ksp_type)."
            )
    values = {key: _as_option_value(key, value) for key, value in scene.items()}
    _insert_command_line(prefix)
    options = PETSc.Options()
    user_global = {key for key in {*values, *DEFAULT_PETSC_OPTIONS, *ITERATIVE_PETSC_OPTIONS}
                   if options.hasName(prefix + key)}
    for key in sorted(user_global & set(values)):
        LOGGER.info("PETSc option %s%s = %s from the command line overrides the scene's %s",
                    prefix, key, options.getString(prefix + key), values[key])
    picks_pc = "pc_type" in values or "pc_type" in user_global
    picks_ksp = "ksp_type" in values or "ksp_type" in user_global
    if picks_pc:
        defaults, choice = {}, "the user's options (pc_type set)"
    elif picks_ksp or problem is None:
        defaults = DEFAULT_PETSC_OPTIONS
        choice = ("the user's ksp_type with the default MUMPS LU" if picks_ksp
                  else "default MUMPS LU")
    else:
        defaults, choice = default_solver(int(problem["dofs"]), int(problem["dim"]),
                                          bool(problem["spd"]),
                                          str(problem.get("why_not_spd", "")))
    LOGGER.info("linear solver: %s", choice)
    merged = {**defaults, **values}
    inserted = {key: value for key, value in merged.items() if key not in user_global}
    for key, types in (("ksp_type", PETSc.KSP.Type), ("pc_type", PETSc.PC.Type)):
        if key in values and key in inserted:
            _check_type_name(key, values[key], types)
    for key, value in inserted.items():
        options[prefix + key] = value
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    try:
        ksp.setFromOptions()
        ksp.getPC().setFromOptions()
        unused = [key for key in inserted if not options.used(prefix + key)]
    except PETSc.Error as exc:
        raise GimpxError(
            f"PETSc refused the solver options {merged}: {exc}. Check the names against "
            "the PETSc manual (e.g. ksp_type cg/gmres/preonly, pc_type gamg/lu/jacobi)."
        ) from exc
    finally:
        for key in inserted:  # the options live in this KSP now, not in the global database
            options.delValue(prefix + key)
    now = [key for key in unused if key.startswith(_READ_AT_CREATION)]
    if now:
        raise _unused_error(now, ksp, "when it was created")
    ksp.setAttr(_DEFERRED_ATTR, {key: inserted[key] for key in unused})
    ksp.setAttr(_CHOICE_ATTR, choice)
    ksp.setAttr(_CHECKED_ATTR, False)
    return ksp


def solve(ksp: PETSc.KSP, rhs: PETSc.Vec, solution: PETSc.Vec) -> int:
    """``ksp.solve(rhs, solution)`` with the scene's set-up-time options in place.

    The options :func:`create_ksp` kept (read when PETSc factors the operator or builds a
    multigrid hierarchy) are put in the global database for the solve and removed after it;
    after the first solve the ones PETSc did not read are reported.

    Args:
        ksp: a KSP from :func:`create_ksp` with its operators set.
        rhs: the right-hand side.
        solution: the solution vector (overwritten).

    Returns:
        The number of KSP iterations of this solve (:func:`iteration_count`).

    Raises:
        GimpxError: after the first solve, scene options that PETSc never read.
    """
    deferred = ksp.getAttr(_DEFERRED_ATTR) or {}
    prefix = ksp.getOptionsPrefix() or ""
    options = PETSc.Options()
    pushed = [key for key in deferred if not options.hasName(prefix + key)]
    for key in pushed:
        options[prefix + key] = deferred[key]
    try:
        ksp.solve(rhs, solution)
        unused = [key for key in pushed if not options.used(prefix + key)]
    finally:
        for key in pushed:
            options.delValue(prefix + key)
    if deferred and not ksp.getAttr(_CHECKED_ATTR):
        ksp.setAttr(_CHECKED_ATTR, True)
        if unused:
            raise _unused_error(unused, ksp, "in the first solve")
    return iteration_count(ksp)


def iteration_count(ksp: PETSc.KSP) -> int:
    """KSP iterations of the last solve (``KSPGetIterationNumber``; 1 for preonly).

    Args:
        ksp: a KSP after a solve.

    Returns:
        The iteration count.
    """
    return int(ksp.getIterationNumber())


def describe_ksp(ksp: PETSc.KSP) -> dict:
    """The linear solver a KSP uses, for the run's summary.

    Args:
        ksp: a configured KSP.

    Returns:
        ``{"ksp_type", "pc_type"}`` plus ``"factor_solver_type"`` (e.g. "mumps") when the
        preconditioner is a factorisation (lu, cholesky, ilu, icc), and ``"rtol"``,
        ``"atol"``, ``"max_it"`` when the KSP iterates (not preonly), and ``"choice"``: which
        source chose the solver and why (:func:`create_ksp`).
    """
    pc = ksp.getPC()
    out: dict = {"ksp_type": str(ksp.getType()), "pc_type": str(pc.getType())}
    choice = ksp.getAttr(_CHOICE_ATTR)
    if choice is not None:
        out["choice"] = str(choice)
    if out["pc_type"] in ("lu", "cholesky", "ilu", "icc"):
        out["factor_solver_type"] = str(pc.getFactorSolverType())
    if out["ksp_type"] != "preonly":
        rtol, atol, _divtol, max_it = ksp.getTolerances()
        out.update(rtol=float(rtol), atol=float(atol), max_it=int(max_it))
    return out


def rigid_body_modes(coordinates, dim: int, template: PETSc.Vec) -> PETSc.NullSpace:
    """The rigid-body modes of a displacement field, orthonormal, as PETSc's near-nullspace
    (GAMG builds its coarse spaces from them).

    Translations e_i and rotations (in 2D (-y, x); in 3D the three infinitesimal rotations
    about the axes through the origin), on the owned nodes, orthonormalised by modified
    Gram-Schmidt over all ranks.

    Args:
        coordinates: the owned nodes' coordinates (n_owned, >= dim), in the order of the
            owned rows (node n: rows n d ... n d + d - 1).
        dim: the spatial dimension.
        template: a vector of the matrix's layout (its local size n_owned d).

    Returns:
        The near-nullspace (d (d + 1) / 2 vectors; 1 in 1D).
    """
    x = coordinates[:, :dim]  # (no centring per rank: the rotations must be global)
    n = x.shape[0]
    modes = []
    for i in range(dim):
        m = np.zeros((n, dim))
        m[:, i] = 1.0
        modes.append(m)
    rotations = [(0, 1)] if dim == 2 else [(0, 1), (1, 2), (2, 0)] if dim == 3 else []
    for a, b in rotations:
        m = np.zeros((n, dim))
        m[:, a], m[:, b] = -x[:, b], x[:, a]
        modes.append(m)
    vectors = []
    for m in modes:
        v = template.duplicate()
        v.getArray()[:] = m.ravel()
        for w in vectors:
            v.axpy(-v.dot(w), w)
        v.normalize()
        vectors.append(v)
    return PETSc.NullSpace().create(vectors=vectors, comm=template.getComm())
