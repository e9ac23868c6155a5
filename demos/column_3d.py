# %% [markdown]
# # Elastic column under self-weight (3D)
#
# A small 3D column, one hexahedral cell across, rollers on the four sides and the base. The
# same analytical stress sigma_zz = -rho g (l0 - Z) holds.

# %%
"""3D column under self-weight: particle sigma_zz against rho g (l0 - Z), with a picture."""

from __future__ import annotations

from pathlib import Path

from gimpx.problems import (
    column_error,
    column_problem,
    gathered,
    prepare,
    provenance,
    save_results,
    write_result,
)


def main(out: str | Path = "results/column_3d", screenshot: bool = True) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    problem = column_problem(3, 10, steps=2)
    solver = problem.scene.run(out, overwrite=True)  # the demo owns its folder
    error = column_error(problem)
    points = gathered(solver)  # all the points on rank 0, None on the others
    if points is None:
        return {}
    print(f"column_3d: {points.count} points, error {error:.3e}")
    if screenshot:
        from gimpx.plot import plot_points

        plot_points(points, field="stress_zz", screenshot=out / "particles.png",
                    title="sigma_zz (Pa)")
    results = {"points": points.count, "error": error}
    save_results(out, "column_3d", results)
    write_result(out, {"demo": "column_3d", "cells": 10, "points_per_cell": 2, "steps": 2,
                       "h_over_4_l0": 0.025, "measure": "volume-weighted mean |sigma_zz - "
                       "exact| / (rho g l0)", **results}, started)
    return results


if __name__ == "__main__":
    main()
