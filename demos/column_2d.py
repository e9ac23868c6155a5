# %% [markdown]
# # Elastic column under self-weight (2D, plane strain)
#
# The default gimpx scene. A column of height l0 = 10 m, one cell wide, rests on a roller base
# with rollers on both sides (nu = 0, so the problem is one-dimensional). Under gravity the
# exact Cauchy stress is sigma_yy = -rho g (l0 - Y), with Y the initial height of a point. We
# run the implicit uGIMP solver, compare the particle stress with it and save a picture of the
# particles coloured by sigma_yy, the PVD series for ParaView and `summary.json`.

# %%
"""Elastic column under self-weight in plane strain: particle sigma_yy against rho g (l0 - Y)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.problems import (  # noqa: E402
    column_error,
    column_problem,
    column_stress_exact,
    gathered,
    prepare,
    provenance,
    save_results,
    say,
    write_result,
)


def build_problem(cells: int = 20, points_per_cell: int = 2, scheme: str = "ugimp",
                  steps: int = 5):
    """The column: 20 cells over l0, 2x2 points per cell, E = 1 MPa, rho = 80, g = 10."""
    return column_problem(2, cells, points_per_cell=points_per_cell, scheme=scheme,
                          steps=steps, E=1e6)


# %% [markdown]
# ## Run, compare, picture
# The error measure is the volume-weighted mean of |sigma_yy - exact| divided by rho g l0.

# %%
def main(out: str | Path = "results/column_2d", screenshot: bool = True) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    problem = build_problem()
    scene = problem.scene
    solver = scene.run(out, progress=_print_step, overwrite=True)  # the demo owns its folder
    error = column_error(problem)
    points = gathered(solver)  # all the points on rank 0, None on the others
    if points is None:
        return {}
    exact = column_stress_exact(points, **problem.parameters)
    print(f"column_2d: {points.count} points, error {error:.3e} (normalised by rho g l0)")

    fig, ax = plt.subplots(figsize=(4.5, 5))
    y0 = points.x0[:, 1]
    order = np.argsort(y0)
    ax.plot(-exact[order] / 1e3, y0[order], "k-", label="exact")
    ax.plot(-points.stress[:, 1, 1] / 1e3, y0, "o", ms=3, label="uGIMP particles")
    ax.set_xlabel("-sigma_yy (kPa)")
    ax.set_ylabel("initial height Y (m)")
    ax.legend()
    ax.set_title(f"column, 20 cells: error {error:.2e}")
    fig.tight_layout()
    fig.savefig(out / "stress_profile.png", dpi=120)
    plt.close(fig)
    if screenshot:
        from gimpx.plot import plot_points

        plot_points(points, field="stress_yy", screenshot=out / "particles.png",
                    title="sigma_yy (Pa)", show_grid=scene.grid, window_size=(500, 900))
    results = {"points": points.count, "error": error,
               "iterations": [r.iterations for r in solver.history]}
    save_results(out, "column_2d", results)
    write_result(out, {"demo": "column_2d", "cells": 20, "points_per_cell": 2, "steps": 5,
                       "scheme": "ugimp", "measure": "volume-weighted mean |sigma_yy - exact| "
                       "/ (rho g l0)", **results}, started)
    print(f"column_2d: outputs in {out}/ (particles.pvd, grid.pvd, reactions.csv, summary.json, "
          "particles.png, stress_profile.png)")
    return results


def _print_step(record, total):
    say(f"  step {record.step}/{total}  load factor {record.load_factor:.2f}  "
        f"Newton iterations {record.iterations}  residual {record.residuals[-1]:.1e}")


if __name__ == "__main__":
    main()
