"""What the regularisation costs: the finite-strain gradient model against the local one.

The softening block of demos/compression_band.py (finite strain, moving points, a following
platen, 3 x 3 points per cell) on one grid, loaded to the peak and 8 steps of 1e-3 past it,
with and without `GradientPlasticity`. Measured per model (process CPU time, one numba
thread, the best of ``--repeats`` runs): the time of the load steps, the Newton iterations,
the time per Newton iteration and per point-iteration, the time per plastic point-iteration
(points that flowed in the step), and the solver's time by phase. The two models' runs
alternate, so that a slow spell of the shared machine falls on both; the ratios gradient /
local of the best runs, and the CPU ratio of each pair of runs, are printed and stored in
benchmarks/results/gradient_cost.json.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 python benchmarks/gradient_cost.py [--cells 12]
"""

from __future__ import annotations

import time

import numpy as np
from _common import machine_info, parser, save, set_threads

DISPLACEMENTS = [0.002] + [0.002 + 1e-3 * k for k in range(1, 9)]


def one_run(cells: int, gradient: bool) -> dict:
    from gimpx import problems
    from gimpx.solver import Solver

    problem = problems.shear_band_block(
        cells, gradient=gradient, width=0.6, hardening=-20.0, displacements=DISPLACEMENTS,
        empty_cells=cells // 2 + 2, residual_yield=0.3, move_points=True, finite_strain=True,
        following_platen=True)
    scene = problem.scene
    scene.solver.line_search = 8
    solver = Solver(scene)
    c0, t0 = time.process_time(), time.perf_counter()
    iterations, plastic_iterations = 0, 0
    for k, factor in enumerate(scene.loading.factors(), start=1):
        before = solver.points.state["eq_plastic_strain"].copy()
        record = solver.advance(factor, k)
        flowed = int(np.sum(solver.points.state["eq_plastic_strain"] > before))
        iterations += record.iterations
        plastic_iterations += flowed * record.iterations
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    phases = dict(solver.timer.totals)
    n = solver.points.count
    solver.close()
    return {"cpu_s": cpu, "wall_s": wall, "iterations": iterations, "points": n,
            "cpu_per_iteration_s": cpu / iterations,
            "cpu_per_point_iteration_us": 1e6 * cpu / (iterations * n),
            "cpu_per_plastic_point_iteration_us": (1e6 * cpu / plastic_iterations
                                                   if plastic_iterations else None),
            "phases_wall_s": phases}


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--cells", type=int, default=12)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    set_threads(args.threads or 1)
    machine = machine_info()
    cells = 6 if args.quick else args.cells
    # the two models alternate (local, gradient, local, ...) so that a slow spell of the
    # shared machine falls on both; the ratios are of the best runs, and each pair's ratio
    # is kept to show the spread
    runs: dict[str, list[dict]] = {"local": [], "gradient": []}
    for gradient in (False, True):  # untimed, on the same grid: numba compiles or loads
        one_run(cells, gradient)     # every kernel the timed runs call
    for _ in range(max(1, args.repeats)):
        for model, gradient in (("local", False), ("gradient", True)):
            runs[model].append(one_run(cells, gradient))
    out: dict = {}
    for model, series in runs.items():
        best = min(series, key=lambda r: r["cpu_s"])
        best["cpu_s_all"] = [r["cpu_s"] for r in series]
        out[model] = best
        print(f"{model}: {best['cpu_s']:.1f} s CPU, {best['iterations']} iterations, "
              f"{best['cpu_per_point_iteration_us']:.1f} us per point-iteration")
    g, loc = out["gradient"], out["local"]
    out["ratios"] = {
        "cpu": g["cpu_s"] / loc["cpu_s"],
        "iterations": g["iterations"] / loc["iterations"],
        "cpu_per_iteration": g["cpu_per_iteration_s"] / loc["cpu_per_iteration_s"],
        "cpu_per_plastic_point_iteration": (
            g["cpu_per_plastic_point_iteration_us"] / loc["cpu_per_plastic_point_iteration_us"]
            if g["cpu_per_plastic_point_iteration_us"]
            and loc["cpu_per_plastic_point_iteration_us"] else None)}
    out["cpu_ratio_per_pair"] = [a["cpu_s"] / b["cpu_s"]
                                 for a, b in zip(runs["gradient"], runs["local"], strict=True)]
    print("gradient / local:", {k: round(v, 3) for k, v in out["ratios"].items() if v})
    print("CPU ratio of each pair:", [round(v, 2) for v in out["cpu_ratio_per_pair"]])
    save(args.out, "gradient_cost", machine,
         {"cells": cells, "displacements": DISPLACEMENTS, "repeats": args.repeats,
          "threads": args.threads or 1}, out)


if __name__ == "__main__":
    main()
