"""A load step that reuses the last step's pattern against one that rebuilds it.

The 2D elastic self-weight column (uGIMP, 2 x 2 points per cell) with fixed points, so that no
point changes its stencil group: after an untimed first step, five load steps, each one Newton
iteration plus the check, timed with ``Solver.reuse_pattern`` on and off, alternating, three
repeats each; the CPU time per step (steadier than the wall time on a shared machine) and the
wall time, minima over the repeats. ``--quick``: 10 000 points instead of 40 000.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, parser, save, set_threads  # noqa: E402

NAME = "pattern_reuse"


def one_run(cells: int, reuse: bool) -> dict:
    """CPU and wall time per timed step, and the reuses, of one run."""
    import gimpx
    from gimpx.problems import self_weight_column

    scene = self_weight_column(2, cells, points_per_cell=2, steps=6)
    scene.move_points = False
    solver = gimpx.Solver(scene.validate())
    solver.reuse_pattern = reuse
    factors = scene.loading.factors()
    solver.advance(factors[0], 1)
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(1, 6):
        solver.advance(factors[k], k + 1)
    cpu, wall = (time.process_time() - c0) / 5, (time.perf_counter() - t0) / 5
    solver.close()
    return {"cpu_per_step": cpu, "wall_per_step": wall, "reuses": solver.pattern_reuses,
            "points": int(solver.points.count)}


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    set_threads(args.threads)
    machine = machine_info()
    cells = 2500 if args.quick else 10_000
    runs = {"rebuild": [], "reuse": []}
    for _ in range(3):
        for mode in ("rebuild", "reuse"):
            runs[mode].append(one_run(cells, mode == "reuse"))
    numbers = {mode: {"cpu_per_step_min": min(r["cpu_per_step"] for r in rs),
                      "wall_per_step_min": min(r["wall_per_step"] for r in rs),
                      "reuses": rs[0]["reuses"], "points": rs[0]["points"], "runs": rs}
               for mode, rs in runs.items()}
    numbers["cpu_ratio_reuse_over_rebuild"] = (numbers["reuse"]["cpu_per_step_min"]
                                               / numbers["rebuild"]["cpu_per_step_min"])
    for mode in ("rebuild", "reuse"):
        n = numbers[mode]
        print(f"{mode:8s} {n['points']} points: CPU {1e3 * n['cpu_per_step_min']:.1f} ms/step, "
              f"wall {1e3 * n['wall_per_step_min']:.1f} ms/step, {n['reuses']} reuses")
    print(f"CPU ratio reuse / rebuild: {numbers['cpu_ratio_reuse_over_rebuild']:.3f}")
    save(args.out, NAME, machine, {"cells": cells, "points_per_cell": 2, "steps_timed": 5,
                                   "repeats": 3, "move_points": False}, numbers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
