"""A gradient-plasticity run that reuses the last step's two-field pattern against one that
rebuilds it in every step.

The gradient-regularised von Mises shear band of `gimpx.problems.shear_band_block` (a
``cells`` x 2 ``cells`` grid, the Hermite multiplier field, fixed points, so that no point
changes its stencil group or its Hermite cell), run through its whole displacement schedule
with ``Solver.reuse_pattern`` on and off, alternating, three repeats each; the CPU time of the
run (steadier than the wall time on a shared machine) and its wall time, minima over the
repeats, the steps, Newton iterations and reuses. ``--quick``: 10 x 20 cells instead of
20 x 40.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 python benchmarks/gradient_pattern_reuse.py --threads 1
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, parser, save, set_threads  # noqa: E402

NAME = "gradient_pattern_reuse"


def one_run(cells: int, reuse: bool) -> dict:
    """CPU and wall time of one run, its steps, iterations and reuses."""
    import gimpx
    from gimpx.problems import shear_band_block

    scene = shear_band_block(cells, gradient=True).scene
    solver = gimpx.Solver(scene.validate())
    solver.reuse_pattern = reuse
    c0, t0 = time.process_time(), time.perf_counter()
    solver.run()
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    solver.close()
    return {"cpu_s": cpu, "wall_s": wall, "reuses": solver.pattern_reuses,
            "steps": len(solver.history),
            "iterations": int(sum(r.iterations for r in solver.history)),
            "points": int(solver.points.count)}


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    cells = 10 if args.quick else 20
    one_run(cells, True)  # untimed: compiles and warms the caches
    runs = {"rebuild": [], "reuse": []}
    for _ in range(3):
        for mode in ("rebuild", "reuse"):
            runs[mode].append(one_run(cells, mode == "reuse"))
    numbers = {mode: {"cpu_s_min": min(r["cpu_s"] for r in rs),
                      "wall_s_min": min(r["wall_s"] for r in rs),
                      "cpu_s_all": [r["cpu_s"] for r in rs],
                      "reuses": rs[0]["reuses"], "steps": rs[0]["steps"],
                      "iterations": rs[0]["iterations"], "points": rs[0]["points"]}
               for mode, rs in runs.items()}
    numbers["cpu_ratio_reuse_over_rebuild"] = (numbers["reuse"]["cpu_s_min"]
                                               / numbers["rebuild"]["cpu_s_min"])
    for mode in ("rebuild", "reuse"):
        n = numbers[mode]
        print(f"{mode:8s} {n['points']} points, {n['steps']} steps, {n['iterations']} "
              f"iterations: CPU {n['cpu_s_min']:.2f} s, wall {n['wall_s_min']:.2f} s, "
              f"{n['reuses']} reuses")
    print(f"CPU ratio reuse / rebuild: {numbers['cpu_ratio_reuse_over_rebuild']:.3f}")
    save(args.out, NAME, machine, {"cells": cells, "repeats": 3, "move_points": False},
         numbers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
