# %% [markdown]
# # Elastic column under self-weight (1D, uniaxial)
#
# The 1D version of the column: a bar of length l0 = 10 on a fixed base, loaded by its own
# weight. We refine the grid and print the stress error and its observed order for MPM and
# uGIMP at small strain (one load step).

# %%
"""1D column under self-weight: stress error and observed order under refinement."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.problems import (  # noqa: E402
    column_error,
    column_problem,
    is_root,
    prepare,
    provenance,
    save_results,
    say,
    write_result,
)

GRIDS = (5, 10, 20, 40, 80)


def main(out: str | Path = "results/column_1d", screenshot: bool = True) -> dict:
    out = prepare(out)
    started = provenance()  # the revision and date of the code that runs
    results = {}
    for scheme in ("mpm", "ugimp"):
        errors = []
        for cells in GRIDS:
            problem = column_problem(1, cells, scheme=scheme)
            problem.scene.run()
            errors.append(column_error(problem))
        orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:])).tolist()
        results[scheme] = {"cells": list(GRIDS), "error": errors, "order": orders}
        say(f"column_1d {scheme}: errors {np.round(errors, 6).tolist()}, orders "
            f"{np.round(orders, 3).tolist()}")
    if not is_root():
        return {}
    fig, ax = plt.subplots(figsize=(5, 4))
    for scheme, r in results.items():
        ax.loglog(10.0 / np.array(r["cells"]), r["error"], "o-", label=scheme)
    ax.set_xlabel("cell size h (m)")
    ax.set_ylabel("stress error / (rho g l0)")
    ax.legend()
    ax.set_title("1D column, small strain")
    fig.tight_layout()
    fig.savefig(out / "convergence.png", dpi=120)
    plt.close(fig)
    save_results(out, "column_1d", results)
    write_result(out, {"demo": "column_1d", "measure": "volume-weighted mean |sigma - exact| "
                      "/ (rho g l0), one load step", "schemes": results}, started)
    return results


if __name__ == "__main__":
    main()
