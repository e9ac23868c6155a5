"""Where CG + GAMG (with the rigid-body near-nullspace) overtakes MUMPS LU on one elastic load
step, 2D and 3D: the crossover that sets gimpx's default linear solver
(gimpx.solver.linear.ITERATIVE_FROM).

The scene is ``_common.block_scene`` (uGIMP, 2 points per cell and axis, E = 1e6, nu = 0.3,
gravity, rollers), one load step, both solvers in the same process, each size repeated
(``--repeats``, best CPU time kept: the machine is shared). CPU time of the whole step
(locate, pattern, material, assembly, solve); the ratio LU / GAMG is printed per size and the
crossover is the first size from which GAMG stays faster.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import block_scene, machine_info, parser, save, set_threads, warm_up  # noqa: E402

NAME = "solver_crossover"
FULL = {2: (32, 64, 128, 181, 256, 362), 3: (6, 8, 10, 13, 16, 20)}
QUICK = {2: (16, 32), 3: (4, 6)}


def solvers():
    from gimpx.solver.linear import DEFAULT_PETSC_OPTIONS, ITERATIVE_PETSC_OPTIONS

    return {"lu": dict(DEFAULT_PETSC_OPTIONS), "gamg": dict(ITERATIVE_PETSC_OPTIONS)}


def one_step(dim: int, cells: int, options: dict) -> dict:
    import gimpx

    scene = block_scene(dim, cells, petsc_options=options)
    solver = gimpx.Solver(scene.validate())
    c0, t0 = time.process_time(), time.perf_counter()
    record = solver.advance(1.0, 1)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    out = {"cpu": cpu, "wall": wall, "newton_iterations": record.iterations,
           "ksp_iterations": record.linear_iterations if hasattr(record, "linear_iterations")
           else None, "solve_wall": solver.timer.totals.get("solve", 0.0),
           "points": scene.points.count,
           "dofs": int(scene.grid.space.dofmap.index_map.size_global * dim),
           "solver": solver.linear_solver}
    solver.close()
    return out


def main(argv: list[str] | None = None) -> dict:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    warm_up()
    sizes = QUICK if args.quick else FULL
    rows, crossover = [], {}
    for dim, cell_list in sizes.items():
        ratios = []
        for cells in cell_list:
            row = {"dim": dim, "cells": cells}
            for name, options in solvers().items():
                runs = [one_step(dim, cells, options) for _ in range(args.repeats)]
                best = min(runs, key=lambda r: r["cpu"])
                row[name] = {**best, "cpu_all": [r["cpu"] for r in runs]}
            row["points"], row["dofs"] = row["lu"]["points"], row["lu"]["dofs"]
            row["ratio_lu_over_gamg"] = row["lu"]["cpu"] / row["gamg"]["cpu"]
            ratios.append((row["dofs"], row["ratio_lu_over_gamg"]))
            rows.append(row)
            print(f"{dim}D {cells:4d} cells, {row['points']:8d} points, {row['dofs']:7d} dofs: "
                  f"LU {row['lu']['cpu']:.3f} s, GAMG {row['gamg']['cpu']:.3f} s CPU, "
                  f"LU/GAMG {row['ratio_lu_over_gamg']:.2f}", flush=True)
        faster = [i for i in range(len(ratios)) if all(r > 1.0 for _, r in ratios[i:])]
        crossover[str(dim)] = {
            "gamg_faster_from_dofs": ratios[faster[0]][0] if faster else None,
            "lu_faster_up_to_dofs": (ratios[faster[0] - 1][0] if faster and faster[0] > 0
                                     else None)}
    print("crossover (dofs):", crossover)
    save(args.out, NAME, machine,
         {"sizes": sizes, "repeats": args.repeats, "solvers": solvers(), "scheme": "ugimp",
          "points_per_cell": 2, "measure": "best CPU time of one elastic load step",
          "command": "python benchmarks/solver_crossover.py " + " ".join(argv or sys.argv[1:])},
         {"rows": rows, "crossover": crossover})
    return {"rows": rows, "crossover": crossover}


if __name__ == "__main__":
    main()
