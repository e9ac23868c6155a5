"""One elastic load step with gimpx's default linear solver (no PETSc options given): wall and
CPU time by phase and the peak memory of the process, 1e6 points in 2D and 1e5 in 3D.

The scene is ``_common.block_scene`` (uGIMP, 2 points per cell and axis, E = 1e6, nu = 0.3,
gravity, rollers). Each size runs alone in a fresh process (its peak resident memory,
``getrusage`` ru_maxrss, is its own), ``--repeats`` times; the best step is reported with the
spread. The targets: the 1e6-point 2D step below 30 s and 3 GiB, the 1e5-point 3D step
below 10 s.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    BLOCK_COLUMN,
    block_scene,
    child_main,
    machine_info,
    parser,
    run_child,
    save,
    set_threads,
    warm_up,
)

NAME = "default_step"
FULL = [(2, 500), (3, 23)]
QUICK = [(2, 64), (3, 10)]
TARGETS = {"2": {"step_s": 30.0, "peak_gib": 3.0}, "3": {"step_s": 10.0}}


def measure(spec: dict) -> dict:
    import os

    import gimpx
    from gimpx.problems import column_error

    warm_up()
    dim, cells = spec["dim"], spec["cells"]
    scene = block_scene(dim, cells)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    solver = gimpx.Solver(scene.validate())
    setup = time.perf_counter() - t0
    c0, t0 = time.process_time(), time.perf_counter()
    record = solver.advance(1.0, 1)
    step_cpu, step = time.process_time() - c0, time.perf_counter() - t0
    out = {"dim": dim, "cells": cells, "points": scene.points.count,
           "dofs": int(scene.grid.space.dofmap.index_map.size_global * dim),
           "setup": setup, "step": step, "step_cpu": step_cpu,
           "phases": dict(solver.timer.totals), "newton_iterations": record.iterations,
           "ksp_iterations": record.linear_iterations, "linear_solver": solver.linear_solver,
           "stress_error": float(column_error(scene, **BLOCK_COLUMN)), "load_1min": load}
    solver.close()
    return out


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if child_main(argv, measure):
        return {}
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    rows = []
    for dim, cells in (QUICK if args.quick else FULL):
        runs = [run_child(Path(__file__), {"dim": dim, "cells": cells})
                for _ in range(args.repeats)]
        ok = [r for r in runs if "error" not in r]
        if not ok:
            rows.append({"dim": dim, "cells": cells, "errors": runs})
            print(f"{dim}D {cells} cells failed: {runs[0]['error']}")
            continue
        best = min(ok, key=lambda r: r["step"])
        steps = [r["step"] for r in ok]
        row = {**best, "step_all": steps, "step_spread": max(steps) / min(steps),
               "peak_rss_mib_all": [r["peak_rss_mib"] for r in ok]}
        rows.append(row)
        target = TARGETS[str(dim)]
        print(f"{dim}D {row['points']} points ({row['dofs']} dofs): step {row['step']:.2f} s "
              f"(CPU {row['step_cpu']:.2f} s, spread {row['step_spread']:.2f}), peak "
              f"{row['peak_rss_mib'] / 1024:.2f} GiB, {row['linear_solver']['ksp_type']} + "
              f"{row['linear_solver']['pc_type']} ({row['ksp_iterations']} iterations); "
              f"target {target}", flush=True)
    save(args.out, NAME, machine,
         {"cases": QUICK if args.quick else FULL, "repeats": args.repeats, "scheme": "ugimp",
          "points_per_cell": 2, "targets": TARGETS, "petsc_options": "none (the defaults)",
          "command": "python benchmarks/default_step.py " + " ".join(argv)},
         {"rows": rows})
    return {"rows": rows}


if __name__ == "__main__":
    main()
