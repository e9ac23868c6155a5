# %% [markdown]
# # MPM against GIMP on a column that crosses cells
#
# With a soft column (E = 30 kPa, rho g l0 = 8 kPa) the top settles by about 12 % of its
# height over 20 load steps (12.3 % with cpGIMP on 40 cells), and the particles cross cell
# boundaries. Standard MPM's weights have discontinuous gradients at cell faces, so a
# particle that crosses one sees a jump in stiffness and the stress oscillates: its error
# does not fall under refinement (the cell-crossing error). uGIMP keeps its domains
# constant, so they open gaps and overlap under compression and its error stalls too;
# cpGIMP stretches the domains with the deformation and converges.

# %%
"""MPM, uGIMP and cpGIMP on a soft column with cell crossing: error under refinement."""

from __future__ import annotations

import time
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
    is_root,
    prepare,
    provenance,
    save_results,
    say,
    write_result,
)

GRIDS = (10, 20, 40, 80)
SCHEMES = ("mpm", "ugimp", "cpgimp")


def key_numbers(results: dict, profiles: dict, settlement: dict, scale: float) -> dict:
    """The numbers the documentation quotes (results/mpm_vs_gimp/result.json): per scheme the
    errors and orders under refinement and, on 40 cells, the mean point-to-point jump of the
    stress error along the column and its largest deviation (both over rho g l0) and the
    settlement of the top point over l0."""
    out: dict = {"demo": "mpm_vs_gimp", "E": 3e4, "steps": 20,
                 "measure": "volume-weighted mean |sigma_yy - exact| / (rho g l0)",
                 "schemes": {}}
    for scheme in SCHEMES:
        y0, s, exact = profiles[scheme]
        error = (s - exact)[np.argsort(y0)] / scale
        out["schemes"][scheme] = {
            **{k: results[scheme][k] for k in ("cells", "error", "order", "time")},
            "cells_40": {"mean_jump": float(np.mean(np.abs(np.diff(error)))),
                         "max_deviation": float(np.max(np.abs(error))),
                         "top_settlement_over_l0": settlement[scheme]}}
    return out


def main(out: str | Path = "results/mpm_vs_gimp", screenshot: bool = True) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    results: dict = {}
    profiles = {}
    settlement = {}
    for scheme in SCHEMES:
        errors, times = [], []
        for cells in GRIDS:
            problem = column_problem(2, cells, scheme=scheme, E=3e4, steps=20)
            scene = problem.scene
            scene.small_supports = "drop"  # the schemes on their own (see large_strain_column)
            t0 = time.perf_counter()
            scene.run()
            times.append(time.perf_counter() - t0)
            errors.append(column_error(problem))
            p = gathered(scene) if cells == 40 else None  # all the points, on rank 0
            if p is not None:
                profiles[scheme] = (p.x0[:, 1].copy(), p.stress[:, 1, 1].copy(),
                                    column_stress_exact(p, **problem.parameters))
                top = int(np.argmax(p.x0[:, 1]))
                settlement[scheme] = float(-p.displacement[top, 1]
                                           / problem.parameters["height"])
                scale = float(np.prod([problem.parameters[k]
                                       for k in ("density", "g", "height")]))
        orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:])).tolist()
        results[scheme] = {"cells": list(GRIDS), "error": errors, "order": orders,
                           "time": times}
        say(f"{scheme:7s} errors {np.round(errors, 5).tolist()} orders "
            f"{np.round(orders, 2).tolist()}")
    if not is_root():
        return {}
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.2))
    for scheme in SCHEMES:
        r = results[scheme]
        ax0.loglog(10.0 / np.array(r["cells"]), r["error"], "o-", label=scheme)
        y0, s, exact = profiles[scheme]
        ax1.plot(-s / 1e3, y0, ".", ms=3, label=scheme)
    y0, _, exact = profiles["cpgimp"]
    order = np.argsort(y0)
    ax1.plot(-exact[order] / 1e3, y0[order], "k-", label="exact")
    ax0.set_xlabel("cell size h (m)")
    ax0.set_ylabel("stress error / (rho g l0)")
    ax0.legend()
    ax0.set_title("error under refinement (20 load steps)")
    ax1.set_xlabel("-sigma_yy (kPa)")
    ax1.set_ylabel("initial height Y (m)")
    ax1.set_title("stress profile, 40 cells")
    ax1.legend()
    fig.tight_layout()
    fig.savefig(out / "mpm_vs_gimp.png", dpi=120)
    plt.close(fig)
    save_results(out, "mpm_vs_gimp", results)
    write_result(out, key_numbers(results, profiles, settlement, scale), started)
    return results


if __name__ == "__main__":
    main()
