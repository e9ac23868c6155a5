"""What the gradient model's coupled system costs to build and to solve, against the local
model's, on the softening block of benchmarks/gradient_cost.py.

Both models run to the fifth load step (past the peak); the tangent of its first Newton
iteration (the operator the linear solver gets, the prescribed rows lifted) is copied, with
its right-hand side, and so is the step's assembler input. Then, one thread, best of
``--repeats``:

- the sizes of the two systems (rows, nonzeros);
- the numeric factorisation and solve with MUMPS (the default, and with row and column
  scaling by their infinity norms, ``mat_mumps_icntl_8 = 4``) after a first solve that does
  the analysis, and the relative residual;
- for the coupled system, FGMRES with PETSc's fieldsplit preconditioner (displacement and
  multiplier blocks, each factorised by MUMPS: multiplicative, additive, Schur lower, upper
  and full with the selfp approximation), to the direct solve's relative residual: the
  Krylov iterations and the time;
- the step's pattern: the coupled CSR matrix (:class:`gimpx.assembly.StencilAssembler`) and
  PETSc's COO preallocation of the same pattern (``csr=False``), with the number of COO
  entries.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 python benchmarks/gradient_solve.py [--cells 12]
"""

from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, parser, save, set_threads  # noqa: E402
from gradient_cost import DISPLACEMENTS  # noqa: E402

NAME = "gradient_solve"
STEP = 5  # the load step whose first tangent is taken (past the peak)
SPLITS = {
    "multiplicative": {"pc_fieldsplit_type": "multiplicative"},
    "additive": {"pc_fieldsplit_type": "additive"},
    "schur_lower": {"pc_fieldsplit_type": "schur", "pc_fieldsplit_schur_fact_type": "lower",
                    "pc_fieldsplit_schur_precondition": "a11"},
    "schur_upper": {"pc_fieldsplit_type": "schur", "pc_fieldsplit_schur_fact_type": "upper",
                    "pc_fieldsplit_schur_precondition": "a11"},
    "schur_full_selfp": {"pc_fieldsplit_type": "schur",
                         "pc_fieldsplit_schur_fact_type": "full",
                         "pc_fieldsplit_schur_precondition": "selfp"},
}


def capture(cells: int, gradient: bool) -> dict:
    """Run to load step STEP and keep its first operator, right-hand side and assembler
    input."""
    from gimpx import problems
    from gimpx.assembly import system
    from gimpx.solver import Solver

    newton = importlib.import_module("gimpx.solver.newton")
    kept: dict = {}
    solve, init = newton.LinearSolver.solve, system.StencilAssembler.__init__

    def keeping_solve(self, asm, matrix, *args):
        out = solve(self, asm, matrix, *args)
        if kept.get("step") == STEP and "matrix" not in kept:
            operator = self.ksp.getOperators()[0]
            kept["matrix"], kept["rhs"] = operator.copy(), args[5].copy()
            kept["n_u"] = asm.n_nodes * asm.dim
        return out

    def keeping_init(self, *args, **kwargs):
        init(self, *args, **kwargs)
        if kept.get("step") == STEP and "assembler" not in kept:
            kept["assembler"] = (args, kwargs)

    problem = problems.shear_band_block(
        cells, gradient=gradient, width=0.6, hardening=-20.0, displacements=DISPLACEMENTS,
        empty_cells=cells // 2 + 2, residual_yield=0.3, move_points=True, finite_strain=True,
        following_platen=True)
    problem.scene.solver.line_search = 8
    newton.LinearSolver.solve = keeping_solve
    system.StencilAssembler.__init__ = keeping_init
    try:
        solver = Solver(problem.scene)
        for k, factor in enumerate(problem.scene.loading.factors(), start=1):
            kept["step"] = k
            solver.advance(factor, k)
            if k == STEP:
                break
        solver.close()
    finally:
        newton.LinearSolver.solve = solve
        system.StencilAssembler.__init__ = init
    return kept


def timed_solve(matrix, rhs, options: dict, repeats: int, split_at: int | None = None) -> dict:
    """Best time of a solve with a fresh numeric setup (the first solve, untimed, does the
    analysis), its iterations and relative residual."""
    from gimpx._dolfinx import PETSc

    database = PETSc.Options()
    prefix = "bench_"
    for key, value in options.items():
        database[prefix + key] = value
    ksp = PETSc.KSP().create()
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(matrix)
    ksp.setFromOptions()
    if split_at is not None:
        n = matrix.getSize()[0]
        u = PETSc.IS().createGeneral(np.arange(split_at, dtype=PETSc.IntType))
        lam = PETSc.IS().createGeneral(np.arange(split_at, n, dtype=PETSc.IntType))
        ksp.getPC().setFieldSplitIS(("u", u), ("l", lam))
        ksp.setFromOptions()
    x = rhs.duplicate()
    ksp.solve(rhs, x)
    times = []
    for _ in range(repeats):
        matrix.stateIncrease()  # the same values as new ones: a numeric factorisation
        ksp.setOperators(matrix)
        t0 = time.perf_counter()
        ksp.solve(rhs, x)
        times.append(time.perf_counter() - t0)
    r = rhs.duplicate()
    matrix.mult(x, r)
    r.axpy(-1.0, rhs)
    out = {"seconds": min(times), "seconds_all": times, "iterations": ksp.getIterationNumber(),
           "converged_reason": int(ksp.getConvergedReason()),
           "relative_residual": r.norm() / rhs.norm()}
    for v in (x, r):
        v.destroy()
    ksp.destroy()
    for key in options:
        database.delValue(prefix + key)
    return out


def timed_pattern(assembler_input, repeats: int) -> dict:
    """Best time of building the step's assembler (pattern and matrix) as CSR and as COO."""
    from gimpx.assembly import StencilAssembler

    args, kwargs = assembler_input
    out = {}
    for label, csr in (("csr", True), ("coo", False)):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            asm = StencilAssembler(*args, **{**kwargs, "csr": csr})
            times.append(time.perf_counter() - t0)
            entries = int(asm._values.size) if not csr else None
            nonzeros = int(asm.matrix.getInfo()["nz_allocated"])
            asm.destroy()
        out[label] = {"seconds": min(times), "seconds_all": times, "nonzeros": nonzeros}
        if entries is not None:
            out[label]["coo_entries"] = entries
    return out


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells", type=int, default=12)
    p.add_argument("--repeats", type=int, default=9)
    args = p.parse_args()
    set_threads(args.threads or 1)
    machine = machine_info()
    cells = 6 if args.quick else args.cells
    direct = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}
    results: dict = {}
    for model, gradient in (("local", False), ("gradient", True)):
        kept = capture(cells, gradient)
        matrix, rhs = kept["matrix"], kept["rhs"]
        info = {"rows": int(matrix.getSize()[0]),
                "nonzeros": int(matrix.getInfo()["nz_used"]),
                "mumps": timed_solve(matrix, rhs, direct, args.repeats),
                "mumps_icntl_8_4": timed_solve(matrix, rhs, {**direct,
                                                             "mat_mumps_icntl_8": "4"},
                                               args.repeats)}
        if gradient:
            target = max(info["mumps"]["relative_residual"], 1e-14)
            block = {"ksp_type": "fgmres", "ksp_rtol": f"{target:.3e}", "ksp_max_it": "500",
                     "pc_type": "fieldsplit", **{f"fieldsplit_{f}_{k}": v for f in ("u", "l")
                                                 for k, v in direct.items()}}
            info["fieldsplit"] = {name: timed_solve(matrix, rhs, {**block, **extra},
                                                    args.repeats, split_at=kept["n_u"])
                                  for name, extra in SPLITS.items()}
            info["pattern"] = timed_pattern(kept["assembler"], args.repeats)
        results[model] = info
        for v in (matrix, rhs):
            v.destroy()
        print(model, {k: v for k, v in info.items() if k in ("rows", "nonzeros")},
              f"MUMPS {1e3 * info['mumps']['seconds']:.2f} ms, with icntl_8 = 4 "
              f"{1e3 * info['mumps_icntl_8_4']['seconds']:.2f} ms")
    for name, r in results["gradient"]["fieldsplit"].items():
        print(f"fieldsplit {name}: {r['iterations']} iterations, {1e3 * r['seconds']:.1f} ms")
    pattern = results["gradient"]["pattern"]
    print(f"pattern: CSR {1e3 * pattern['csr']['seconds']:.1f} ms, COO "
          f"{1e3 * pattern['coo']['seconds']:.1f} ms ({pattern['coo']['coo_entries']} entries)")
    save(args.out, NAME, machine, {"cells": cells, "step": STEP, "repeats": args.repeats,
                                   "threads": args.threads or 1}, results)


if __name__ == "__main__":
    main()
